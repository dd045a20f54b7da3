// Shared by the page's end-to-end tests (e2e.mjs, e2e-labs.mjs) and its benchmark (web/bench/bench-page.mjs):
// start the real server on a free port, and launch Debian's Chromium through
// playwright-core with the flags this machine needs (no background networking).
import { chromium } from 'playwright-core';
import { spawn } from 'node:child_process';
import { mkdtempSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

/// Starts `coopsim serve` with the page of `root/web`; resolves to {proc, base, tmp}.
export function startServer(bin, root, timeoutMs, extraArgs = []) {
  const tmp = mkdtempSync(join(tmpdir(), 'coopsim-e2e-'));
  const proc = spawn(bin, ['serve', '--addr', '127.0.0.1:0', '--workers', '2', '--db', join(tmp, 'e2e.db'), '--web-dir', join(root, 'web'), ...extraArgs], {
    env: { ...process.env, COOPSIM_LOG: 'warn' }, stdio: ['ignore', 'ignore', 'pipe'],
  });
  return new Promise((resolve, reject) => {
    let buf = '';
    const timer = setTimeout(() => reject(new Error(`server did not start: ${buf}`)), timeoutMs);
    proc.stderr.on('data', (d) => {
      buf += d.toString();
      // The whole address: stderr may arrive cut anywhere (a chunk ending in "http://127"
      // was seen on a loaded machine), so the address counts once a space follows it.
      const m = buf.match(/coopsim serving on (http:\/\/\S+)\s/);
      if (m) { clearTimeout(timer); resolve({ proc, base: m[1], tmp }); }
    });
    proc.on('exit', (code) => reject(new Error(`server exited with ${code}: ${buf}`)));
  });
}

/// Headless Chromium in a fresh profile.
export function launchBrowser(viewport) {
  const userDir = mkdtempSync(join(tmpdir(), 'coopsim-chromium-'));
  return chromium.launchPersistentContext(userDir, {
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    // --no-proxy-server: the page is on this machine; a proxy named in the environment
    // (http_proxy and the like, which Chromium on Linux follows) must not stand between.
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync', '--no-proxy-server'],
    viewport,
  });
}

/// How many times a navigation is tried when the browser gets another answer than the
/// server gives (see `openPage`).
export const NAV_ATTEMPTS = 3;

/// Navigates `page` (to `url`, or with `navigate()`, say `() => page.reload()`) and
/// returns the response. When the browser's answer is not a 200, the server is asked
/// directly (Node's fetch, outside Chromium, on the same URL):
/// - the server answers anything but 200 too: that is the server's defect; it fails at
///   once with both answers;
/// - the server answers 200: something between this machine's Chromium and the server
///   answered instead (CI saw a 403 on `/` of a page with none of ours, while no coopsim
///   route answers 403 to a GET). The navigation is tried again, up to `NAV_ATTEMPTS`
///   times, each refused attempt reported on stderr with who answered (address,
///   headers, body); the console errors of a refused attempt are moved from
///   `consoleErrors` into that report, so that the test's "no console errors" check is
///   about the page that loaded.
export async function openPage(page, url, { consoleErrors = [], navigate = () => page.goto(url) } = {}) {
  for (let attempt = 1; ; attempt += 1) {
    const before = consoleErrors.length;
    const response = await navigate();
    const status = response ? response.status() : null;
    // A reload revalidates (Cache-Control: no-cache): 304 is the page unchanged.
    if (status === 200 || status === 304) return response;
    const browser = {
      status,
      from: response ? await response.serverAddr().catch(() => null) : null,
      headers: response ? response.headers() : null,
      body: response ? (await response.text().catch((e) => String(e))).slice(0, 300) : null,
    };
    const direct = await fetch(url)
      .then(async (r) => ({ status: r.status, csp: r.headers.get('content-security-policy') !== null, body: (await r.text()).slice(0, 120) }))
      .catch((e) => ({ error: String(e) }));
    // The refused load's console errors arrive after the navigation resolves.
    await new Promise((r) => setTimeout(r, 1000 * attempt));
    const errors = consoleErrors.splice(before);
    const said = `the browser got ${JSON.stringify(browser)}; the server answers ${JSON.stringify(direct)}; console errors: ${JSON.stringify(errors)}`;
    if (direct.status !== 200) throw new Error(`${url} does not load, and the server itself answers so: ${said}`);
    if (attempt >= NAV_ATTEMPTS) throw new Error(`${url} did not load in the browser in ${attempt} attempts while the server answers 200: ${said}`);
    console.error(`note: attempt ${attempt} of ${url} was answered by something else than the server (${said}); trying again`);
  }
}
