// coopsim browser page, the simulator view: the lab form and the JSON editor edit one v1
// scenario; runs go to the simulator's Web Worker (wasm, js/sim.js) or to the server
// (REST + SSE); plots are drawn by the same Rust plotting code as the server's SVGs.
// This module starts the page and wires its controls; the rest is in js/ (one concern per
// module, the state in js/state.js, the tests' view of it in js/hook.js, the events the
// Labs view listens to in js/events.js).
//
// Nothing here assumes a number of joints: arm i has n_i joints (6 to 10), known from the
// compiled scenario (Skeleton.dofs()) or, while the scenario does not compile, from its
// models (built-in robots, the chain cut out of a URDF document, an inline DH table).
import init, { presets, robots, validate } from './pkg/coopsim_sim.js';
import { $, download } from './js/dom.js';
import { state } from './js/state.js';
import { hook } from './js/hook.js';
import { simulatorStarted } from './js/events.js';
import { setStatus, clearErrors, clearFieldError } from './js/messages.js';
import { encodeScenario, decodeScenario, flushUrl } from './js/share.js';
import { showUrdfError } from './js/urdf.js';
import { buildArmFieldsets, buildSigmaSliders, formFields, onFieldEvent, onUrdfFile, loadScenario } from './js/form.js';
import { enableViewRotation, drawInitial } from './js/view3d.js';
import { scrubTo, redrawView, togglePlay, seriesCsv } from './js/results.js';
import { warmUpWorker, runLocal, cancelLocal, runServer } from './js/runs.js';
import { runSweep, runSweepLocal, drawSweep } from './js/sweep.js';

async function main() {
  await init();
  state.presets = JSON.parse(presets());
  state.robots = JSON.parse(robots());
  const sel = $('preset');
  for (const p of state.presets) {
    const o = document.createElement('option');
    o.value = p.name;
    o.textContent = `${p.name}: ${p.title}`;
    sel.appendChild(o);
  }
  buildSigmaSliders();
  buildArmFieldsets();
  for (const el of formFields()) {
    el.addEventListener(el.dataset.kind === 'slider' ? 'input' : 'change', () => onFieldEvent(el));
  }
  for (const i of [0, 1]) $(`urdf-file-${i}`).addEventListener('change', () => { onUrdfFile(i).catch((e) => showUrdfError(i, `The file cannot be read: ${e.message}`)); });
  sel.addEventListener('change', () => {
    const p = state.presets.find((x) => x.name === sel.value);
    loadScenario(structuredClone(p.scenario), p.description);
  });
  $('apply-json').addEventListener('click', () => {
    clearErrors();
    let s;
    try {
      s = JSON.parse($('scenario-json').value);
    } catch (e) {
      $('errors').textContent = `The JSON does not parse: ${e.message}`;
      return;
    }
    // The edited JSON replaces the scenario only when it is valid; otherwise its errors
    // are listed under the editor and the form keeps the last valid scenario.
    const errors = JSON.parse(validate(JSON.stringify(s)));
    if (errors.length) {
      $('errors').textContent = errors.map((e) => `${e.field || '(scenario)'}: ${e.problem}`).join('\n');
      return;
    }
    loadScenario(s, $('preset-description').textContent);
  });
  $('run-local').addEventListener('click', runLocal);
  $('cancel').addEventListener('click', cancelLocal);
  $('run-server').addEventListener('click', runServer);
  $('run-sweep').addEventListener('click', runSweep);
  $('run-sweep-local').addEventListener('click', runSweepLocal);
  $('sweep-quantity').addEventListener('change', drawSweep);
  $('sweep-against').addEventListener('change', drawSweep);
  // The sweep's fields are checked when it is submitted; typing in a field takes its message
  // away (checking on "change" would move the button under a click that blurs the field).
  for (const id of ['sweep-path', 'sweep-values', 'sweep-path-2', 'sweep-values-2']) $(id).addEventListener('input', () => clearFieldError($(id)));
  $('scrub').addEventListener('input', () => scrubTo(Number($('scrub').value)));
  $('play').addEventListener('click', togglePlay);
  $('download-json').addEventListener('click', () => download('coopsim-result.json', 'application/json', state.resultText));
  $('download-csv').addEventListener('click', () => download('coopsim-series.csv', 'text/csv', seriesCsv(state.result)));
  $('share').addEventListener('click', async () => {
    const url = `${location.origin}${location.pathname}#scenario=${encodeScenario(state.scenario)}`;
    try { await navigator.clipboard.writeText(url); setStatus('Link copied.'); } catch (e) { setStatus(url); }
  });
  enableViewRotation(redrawView);
  window.addEventListener('pagehide', flushUrl);
  const resize = { timer: null };
  window.addEventListener('resize', () => {
    clearTimeout(resize.timer);
    resize.timer = setTimeout(() => { if (state.viewShowsResult && state.view) scrubTo(Number($('scrub').value)); else drawInitial(); }, 150);
  });

  const m = location.hash.match(/^#scenario=(.+)$/);
  let loaded = false;
  if (m) {
    try {
      const s = decodeScenario(m[1]);
      const match = state.presets.find((p) => p.name === s.name);
      if (match) sel.value = match.name;
      loadScenario(s, match ? match.description : s.description);
      loaded = true;
    } catch (e) {
      setStatus(`The link's scenario does not decode (${e.message}); showing a preset.`);
    }
  }
  if (!loaded) {
    sel.value = state.presets.some((p) => p.name === 'inconsistent_pd') ? 'inconsistent_pd' : state.presets[0].name;
    const p = state.presets.find((x) => x.name === sel.value);
    loadScenario(structuredClone(p.scenario), p.description);
  }
  warmUpWorker();
  hook.ready = true;
  simulatorStarted();
}

main().catch((e) => { setStatus(`The page failed to start: ${e.message}`); console.error(e); });
