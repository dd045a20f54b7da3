// The scenario in the page's URL (#scenario=…, base64url of its JSON): links carry it, and
// the URL follows the last valid scenario.
import { state } from './state.js';

export function encodeScenario(s) {
  const bytes = new TextEncoder().encode(JSON.stringify(s));
  let bin = '';
  bytes.forEach((b) => { bin += String.fromCharCode(b); });
  return btoa(bin).replace(/\+/g, '-').replace(/\//g, '_').replace(/=+$/, '');
}
export function decodeScenario(text) {
  const bin = atob(text.replace(/-/g, '+').replace(/_/g, '/'));
  return JSON.parse(new TextDecoder().decode(Uint8Array.from(bin, (c) => c.charCodeAt(0))));
}

// The URL carries the last valid scenario. A slider drag fires an input event per step
// and Safari allows 100 history.replaceState calls per 30 s (then it throws), so the URL
// is rewritten once the edits pause for this long (and at once when the page is left).
const URL_UPDATE_DELAY_MS = 300;
const pendingUrl = { timer: null, hash: null };
export function flushUrl() {
  clearTimeout(pendingUrl.timer);
  pendingUrl.timer = null;
  if (pendingUrl.hash !== null) history.replaceState(null, '', pendingUrl.hash);
  pendingUrl.hash = null;
}
export function scheduleUrl() {
  pendingUrl.hash = `#scenario=${encodeScenario(state.scenario)}`;
  clearTimeout(pendingUrl.timer);
  pendingUrl.timer = setTimeout(flushUrl, URL_UPDATE_DELAY_MS);
}
