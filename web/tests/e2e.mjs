// End-to-end test of the page in headless Chromium (Debian's /usr/bin/chromium, driven by
// playwright-core) against the real server (`coopsim serve`). Checks: no console errors;
// a local (wasm) run of a preset completes, draws non-blank plots with captions that give
// the final values, and equals the native `coopsim run` of the same scenario in every
// sample of every series; a server run round-trips, and survives a failed event stream
// (reconnects; gives up after a bounded time with a visible message); sweeps validate
// their values at the field and plot against the chosen parameter; invalid input shows the
// validator's message next to the field (aria-invalid, aria-describedby); Q_rd shows its
// true angle and axis; the URL follows slider drags debounced; axe-core finds no serious
// or critical violation; arms of other robots (a Panda and a UR5 equal native sample by
// sample; a URDF file picked for an arm, set up from the object's pose; a malformed URDF's
// error with its line). Leaves screenshots in target/e2e/.
//
//   COOPSIM_BIN=target/debug/coopsim node web/tests/e2e.mjs
import { startServer, launchBrowser, openPage } from './harness.mjs';
import { execFileSync } from 'node:child_process';
import { get as httpGet } from 'node:http';
import { writeFileSync, mkdirSync, readFileSync } from 'node:fs';
import { join, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';

const root = join(dirname(fileURLToPath(import.meta.url)), '../..');
const bin = process.env.COOPSIM_BIN || join(root, 'target/debug/coopsim');
// The browser and native runs execute the same Rust code, and SPEC says wasm = native:
// every number of every sample of every series is compared (issue 9, item 24), to 1e-12
// relative to the number's size (and absolutely below 1). Not bit for bit: the joint
// angles' sine and cosine are the project's own arithmetic (wasm-sim/src/dynamics/trig.rs,
// the same bits everywhere), but Rust's f64 atan2, acos (and sin, cos of model parameters)
// call glibc natively and the libm crate (the musl port, inside compiler-builtins) in
// wasm32, and the two differ in the last bit for 3 to 18 % of arguments (measured over
// 10^6 random arguments). The first difference is at t = 0
// (abs_ori_err_angle = 2 atan2(|v|, |w|), one ulp, with equal states); the largest over a
// 5 s run was 1.8e-12 N absolute on h_ext of 30 N (6e-14 relative) for inconsistent_pd
// and 8.6e-13 N m on a torque of 23 N m for panda_ur5. The check prints both measures.
const NATIVE_TOL = 1e-12;
// A canvas is "drawn" when enough of its pixels have a series' colour: the axes, grid and
// labels alone (thousands of non-white pixels) do not count, so a curve that is not drawn
// (NaN, one sample) fails. The colours: the plots' curves (wasm-sim/src/plot.rs,
// AXIS_COLORS; the sweep plot's points in the last) and the 3D view's two arms (the last
// and the first, web/js/view3d.js).
const SERIES_COLORS = [[214, 39, 40], [44, 160, 44], [31, 119, 180]];
// A pixel has a series' colour when each channel is within this of it: a curve's
// anti-aliased edge blends into white, and the axes, grid and text are grey.
const SERIES_COLOR_TOLERANCE = 40;
// A plot's curves: at least this many pixels of a series' colour. The legend's swatches
// alone give about 40 a series (16 x 2 px; at most 6 in a plot); one curve across the
// narrowest plot (a phone's, about 250 px of plot area) at its 2 px stroke gives 500.
const MIN_SERIES_PIXELS = 400;
// The 3D view's arms: the legend (two 14 x 4 swatches) and the bases (two 12 x 8
// squares) give 304 pixels of the arms' colours; two arms of 6 or 7 links at 5 px give
// thousands.
const MIN_ARM_PIXELS = 1000;
// The sweep plot: a point is a filled circle of radius 3 (about 28 pixels).
const MIN_POINT_PIXELS = 15;
const TIMEOUT_MS = 60000;
// A bound for the 5 s local run that a loaded machine stays far below (its target is 1 s;
// 1.2 s was seen on a clone whose machine was building at the same time).
const LOCAL_RUN_BOUND_MS = 20000;
// A guard on the compressed wasm download, not a target (BENCHMARKS.md, "Browser module
// size"). The "Arms from URDF" issue's target of 320 KB is missed: the URDF reader,
// n-generic kernels, inverse kinematics and the task-space prediction took the 280 KB
// PUMA-only module to 394 KB (the cuts that would reach 320 KB cost the simulation 7x in
// speed), and the teaching labs took it to 472 KB (serde for the lab format, the SVG
// figure export's second copy of the plot code, the lab engine, the six lab files). The
// guard stops growth beyond that; loading the labs as a second module only when the Labs
// view opens is the way back under 400 KB for the simulator.
const WASM_GZIP_BUDGET = 480 * 1024;
// SSE_GIVE_UP_MS of web/js/server.js: how long the page tries to reconnect a job's event stream.
const PAGE_SSE_GIVE_UP_MS = 20000;
// Within that time the page retries with a backoff from 0.5 s to 4 s: about 8 attempts,
// never a tight loop (this bound), and more than one (it did retry).
const MAX_SSE_ATTEMPTS = 20;
// Impacts of axe-core violations that fail the test (issue 9, item 21).
const AXE_FAILING_IMPACTS = ['serious', 'critical'];

let failures = 0;
const results = [];
function check(name, ok, detail = '') {
  results.push(`${ok ? 'ok  ' : 'FAIL'} ${name}${detail ? `: ${detail}` : ''}`);
  if (!ok) failures += 1;
}

function nativeResult(scenario, tmp, full = false) {
  const file = join(tmp, 'scenario.json');
  writeFileSync(file, JSON.stringify(scenario));
  const args = full ? ['run', file] : ['run', file, '--summary-only'];
  return JSON.parse(execFileSync(bin, args, { maxBuffer: 1 << 28 }).toString());
}

// The largest difference between two JSON values and where: |a - b|, or with `scaled`
// |a - b| / max(1, |a|, |b|). Different shapes or non-numbers that differ: Infinity.
function maxDiff(a, b, path = '', scaled = false) {
  if (typeof a === 'number' && typeof b === 'number') {
    return [Math.abs(a - b) / (scaled ? Math.max(1, Math.abs(a), Math.abs(b)) : 1), path];
  }
  if (Array.isArray(a) && Array.isArray(b)) {
    if (a.length !== b.length) return [Infinity, `${path} (length)`];
    return a.reduce((m, x, i) => { const d = maxDiff(x, b[i], `${path}/${i}`, scaled); return d[0] > m[0] ? d : m; }, [0, path]);
  }
  if (a && b && typeof a === 'object' && typeof b === 'object' && !Array.isArray(a) && !Array.isArray(b)) {
    const keys = new Set([...Object.keys(a), ...Object.keys(b)]);
    let m = [0, path];
    for (const k of keys) { const d = maxDiff(a[k], b[k], `${path}/${k}`, scaled); if (d[0] > m[0]) m = d; }
    return m;
  }
  return [a === b ? 0 : Infinity, path];
}

// Every number of two results (every sample of every series, the summary, the arms),
// except the wall-clock time.
function compareAll(name, got, want) {
  const strip = (r) => ({ ...r, summary: { ...r.summary, wall_time_s: 0 } });
  const rel = maxDiff(strip(got), strip(want), '', true);
  const abs = maxDiff(strip(got), strip(want));
  check(name, rel[0] <= NATIVE_TOL && got.series.length > 1 && got.series.length === want.series.length,
    `${got.series.length} samples; largest difference ${rel[0].toExponential(2)} relative at ${rel[1] || '-'}, ${abs[0].toExponential(2)} absolute at ${abs[1] || '-'}`);
}

// The page's URL carries the scenario shown in the JSON editor (it is rewritten once the
// edits pause).
async function urlCaughtUp(page) {
  await page.waitForFunction(() => {
    const m = location.hash.match(/^#scenario=(.+)$/);
    if (!m) return false;
    const bin = atob(m[1].replace(/-/g, '+').replace(/_/g, '/'));
    const text = new TextDecoder().decode(Uint8Array.from(bin, (c) => c.charCodeAt(0)));
    return JSON.stringify(JSON.parse(text)) === JSON.stringify(JSON.parse(document.getElementById('scenario-json').value));
  }, null, { timeout: TIMEOUT_MS });
}

// A server run: resolves when its result is shown or the status says it failed.
async function serverRunOutcome(page) {
  await page.waitForFunction(() => (window.coopsim.result && window.coopsim.resultSource === 'server')
    || /failed/.test(document.getElementById('status').textContent), null, { timeout: TIMEOUT_MS + PAGE_SSE_GIVE_UP_MS });
  return page.evaluate(() => ({ result: window.coopsim.result, status: document.getElementById('status').textContent }));
}

// axe-core's serious and critical violations on the page as it is now. The script is
// evaluated (not added as a <script>: the page's Content-Security-Policy forbids inline
// scripts, and it stays as the server sends it).
const axeSource = readFileSync(join(root, 'web/node_modules/axe-core/axe.min.js'), 'utf8');
async function axeViolations(page) {
  if (!(await page.evaluate(() => typeof window.axe === 'object'))) await page.evaluate(axeSource);
  const violations = await page.evaluate(async () => (await window.axe.run(document, { resultTypes: ['violations'] })).violations
    .map((v) => ({ id: v.id, impact: v.impact, help: v.help, nodes: v.nodes.map((n) => n.target.join(' ')).slice(0, 5) })));
  return violations.filter((v) => AXE_FAILING_IMPACTS.includes(v.impact));
}
const describeViolations = (vs) => vs.map((v) => `${v.impact} ${v.id} (${v.help}): ${v.nodes.join(', ')}`).join(' | ') || 'none';

// The pixels of canvas `id` that have one of the series' colours.
async function seriesPixels(page, id) {
  return page.evaluate(([id, colors, tol]) => {
    const c = document.getElementById(id);
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) {
      if (d[i + 3] > 0 && colors.some((k) => Math.abs(d[i] - k[0]) <= tol && Math.abs(d[i + 1] - k[1]) <= tol && Math.abs(d[i + 2] - k[2]) <= tol)) n += 1;
    }
    return n;
  }, [id, SERIES_COLORS, SERIES_COLOR_TOLERANCE]);
}

// Paints canvases white: a check after a step then sees only what that step drew (a
// path that never redraws would otherwise pass on an earlier step's drawing).
async function blank(page, ids) {
  await page.evaluate((ids) => {
    for (const id of ids) {
      const c = document.getElementById(id);
      const g = c.getContext('2d');
      g.save();
      g.setTransform(1, 0, 0, 1, 0, 0);
      g.fillStyle = '#fff';
      g.fillRect(0, 0, c.width, c.height);
      g.restore();
    }
  }, ids);
}
const RUN_CANVASES = ['plot-abs', 'plot-rel', 'plot-hint', 'plot-lyapunov', 'view3d'];

mkdirSync(join(root, 'target/e2e'), { recursive: true });
const { proc, base, tmp } = await startServer(bin, root, TIMEOUT_MS);
const context = await launchBrowser({ width: 1280, height: 1800 });
// Counts the page's URL rewrites (the debounce check).
await context.addInitScript(() => {
  const replace = History.prototype.replaceState;
  window.coopsimReplaceStateCalls = 0;
  History.prototype.replaceState = function counted(...args) { window.coopsimReplaceStateCalls += 1; return replace.apply(this, args); };
});
// Console errors a step provokes on purpose (a refused event stream, a 422), while it runs.
let expectedConsoleErrors = null;
try {
  // Every URL requested by the page and its workers (the sweep module's is checked).
  const requested = [];
  context.on('request', (r) => requested.push(r.url()));
  const page = await context.newPage();
  const consoleErrors = [];
  page.on('console', (m) => {
    if (m.type() !== 'error') return;
    if (expectedConsoleErrors && expectedConsoleErrors.test(m.text())) return;
    consoleErrors.push(m.text());
  });
  page.on('pageerror', (e) => consoleErrors.push(String(e)));
  await openPage(page, `${base}/`, { consoleErrors });
  await page.waitForFunction(() => window.coopsim?.ready === true, null, { timeout: TIMEOUT_MS });
  const presetCount = await page.locator('#preset option').count();
  check('preset picker lists the presets', presetCount >= 10, `${presetCount} presets`);
  const stableIds = ['run-local', 'run-server', 'preset', 'progress', 'plot-abs', 'plot-rel', 'plot-hint', 'plot-lyapunov'];
  for (const id of stableIds) check(`element #${id} exists`, (await page.locator(`#${id}`).count()) === 1);

  // A 5 s preset run locally (the issue's timing case), then compared with native.
  await page.selectOption('#preset', 'inconsistent_pd');
  await page.fill('#duration', '5');
  await page.dispatchEvent('#duration', 'change');
  await blank(page, RUN_CANVASES);
  const t0 = Date.now();
  await page.click('#run-local');
  await page.waitForFunction(() => window.coopsim.result && window.coopsim.resultSource === 'local', null, { timeout: TIMEOUT_MS });
  const wallMs = Date.now() - t0;
  const timing = await page.evaluate(() => window.coopsim.timing);
  const local = await page.evaluate(() => window.coopsim.result);
  const scenario = await page.evaluate(() => JSON.parse(document.getElementById('scenario-json').value));
  check('local run reaches the duration', local.summary.final.t === 5, `t = ${local.summary.final.t}`);
  // The page's target is 1 s click to plots (measured by web/bench/bench-page.mjs, BENCHMARKS.md);
  // a test on a loaded 2-core machine asserts only that the run completes within a bound
  // no scheduling delay reaches, and that the worker's simulation is part of the time.
  check(`a 5 s preset completes in the browser within ${LOCAL_RUN_BOUND_MS / 1000} s, plots included`,
    wallMs < LOCAL_RUN_BOUND_MS && timing.simulateMs <= wallMs,
    `${wallMs} ms click to result (simulation ${timing.simulateMs.toFixed(0)} ms in the worker)`);
  for (const id of RUN_CANVASES) {
    const ink = await seriesPixels(page, id);
    const min = id === 'view3d' ? MIN_ARM_PIXELS : MIN_SERIES_PIXELS;
    check(`#${id} is drawn`, ink > min, `${ink} pixels of the series' colours`);
  }
  compareAll('inconsistent_pd: browser equals native in every sample of every series (1e-12 relative)', local, nativeResult(scenario, tmp, true));
  // Each plot's text alternative: a caption with the final values, its canvas's name.
  const captions = await page.evaluate(() => Object.fromEntries(['plot-abs', 'plot-rel', 'plot-hint', 'plot-lyapunov']
    .map((id) => [id, document.getElementById(`${id}-caption`)?.textContent ?? ''])));
  const last = local.series[local.series.length - 1];
  const e3 = (x) => x.toExponential(3);
  const captionWants = {
    'plot-abs': [e3(last.abs_pos_err_norm), e3(last.abs_ori_err_angle)],
    'plot-rel': [e3(last.rel_pos_err_norm), e3(last.rel_ori_err_angle)],
    'plot-hint': local.summary.final.h_int.map((x) => x.toPrecision(4)),
    'plot-lyapunov': [e3(last.lyapunov)],
  };
  for (const [id, wants] of Object.entries(captionWants)) {
    const named = await page.getByRole('img', { name: captions[id], exact: true }).count();
    check(`#${id} has a caption with the final values, and it names the canvas`,
      wants.every((w) => captions[id].includes(w)) && named === 1 && /at the end/.test(captions[id]), JSON.stringify(captions[id].slice(0, 160)));
  }
  check('the play button has an accessible name', (await page.getByRole('button', { name: 'play the motion' }).count()) === 1);
  check('the progress bar has a label', (await page.getByRole('progressbar', { name: 'progress of the run' }).count()) === 1);
  const axeAfterRun = await axeViolations(page);
  check('axe-core: no serious or critical violation after a browser run', axeAfterRun.length === 0, describeViolations(axeAfterRun));

  // Σ = 0 makes the internal forces vanish (the newcomer's experiment).
  for (let k = 0; k < 6; k++) {
    await page.fill(`#sigma-${k}`, '0');
    await page.dispatchEvent(`#sigma-${k}`, 'input');
  }
  await page.evaluate(() => { window.coopsim.result = null; });
  await page.click('#run-local');
  await page.waitForFunction(() => window.coopsim.result && window.coopsim.resultSource === 'local', null, { timeout: TIMEOUT_MS });
  const filtered = await page.evaluate(() => window.coopsim.result.summary.final.h_int);
  const hmax = Math.max(...filtered.map(Math.abs));
  const before = Math.max(...local.summary.final.h_int.map(Math.abs));
  check('Σ = 0 removes the internal forces', hmax < 1e-6 * Math.max(1, before), `|h_int| ${hmax.toExponential(2)} (was ${before.toFixed(3)})`);

  // A slider drag (31 input events in one burst) rewrites the URL once, after the edits
  // pause: not once per event (issue 9, item 18). Then Σ_fx goes back to 0 for the checks
  // below.
  await urlCaughtUp(page);
  await page.evaluate(() => { window.coopsimReplaceStateCalls = 0; });
  const dragEvents = await page.evaluate(() => {
    const el = document.getElementById('sigma-0');
    let n = 0;
    for (let k = 40; k >= 10; k--) {
      el.value = String((k % 21) * 0.05);
      el.dispatchEvent(new Event('input', { bubbles: true }));
      n += 1;
    }
    return n;
  });
  await urlCaughtUp(page);
  const replaceCalls = await page.evaluate(() => window.coopsimReplaceStateCalls);
  const draggedTo = await page.evaluate(() => JSON.parse(document.getElementById('scenario-json').value).controller.sigma[0]);
  check('a slider drag rewrites the URL once, debounced', replaceCalls === 1 && draggedTo === 0.5,
    `${replaceCalls} history.replaceState calls for ${dragEvents} input events; Σ_fx ${draggedTo} in the URL`);
  await page.fill('#sigma-0', '0');
  await page.dispatchEvent('#sigma-0', 'input');
  await urlCaughtUp(page);

  // Cancel stops a local run and leaves the page ready for the next one.
  await page.fill('#duration', '50');
  await page.dispatchEvent('#duration', 'change');
  await page.evaluate(() => { window.coopsim.result = null; });
  await page.click('#run-local');
  await page.waitForFunction(() => document.getElementById('progress').value > 0.05, null, { timeout: TIMEOUT_MS });
  await page.click('#cancel');
  const status = await page.locator('#status').textContent();
  check('cancel stops a browser run', status.includes('Cancelled') && !(await page.locator('#run-local').isDisabled()), status);
  await page.waitForTimeout(300);
  check('a cancelled run leaves no result', await page.evaluate(() => window.coopsim.result === null));

  // Server run of the same scenario: round trip through POST, SSE, result.
  await page.selectOption('#preset', 'general_grasp');
  await page.fill('#duration', '2');
  await page.dispatchEvent('#duration', 'change');
  await page.evaluate(() => { window.coopsim.result = null; });
  await blank(page, RUN_CANVASES);
  await page.click('#run-server');
  await page.waitForFunction(() => window.coopsim.result && window.coopsim.resultSource === 'server', null, { timeout: TIMEOUT_MS });
  const server = await page.evaluate(() => window.coopsim.result);
  const scenario2 = await page.evaluate(() => JSON.parse(document.getElementById('scenario-json').value));
  compareAll('server run equals native coopsim run in every sample (1e-12 relative)', server, nativeResult(scenario2, tmp, true));
  const serverInk = await Promise.all(RUN_CANVASES.map((id) => seriesPixels(page, id)));
  check('server run draws the plots', serverInk.every((n, k) => n > (RUN_CANVASES[k] === 'view3d' ? MIN_ARM_PIXELS : MIN_SERIES_PIXELS)),
    RUN_CANVASES.map((id, k) => `${id} ${serverInk[k]}`).join(', '));

  // The job's event stream fails once (503): the page reconnects and gets the result.
  // Then it fails every time: the page gives up after a bounded time and says so.
  let eventsRequests = 0;
  let failEvents = () => true;
  const eventsRoute = '**/v1/jobs/*/events';
  await page.route(eventsRoute, (route) => {
    eventsRequests += 1;
    if (failEvents(eventsRequests)) {
      return route.fulfill({ status: 503, contentType: 'application/problem+json', body: '{"title": "e2e: the event stream fails"}' });
    }
    return route.continue();
  });
  expectedConsoleErrors = /EventSource|status of 503/;
  failEvents = (n) => n === 1;
  await page.evaluate(() => { window.coopsim.result = null; });
  await page.click('#run-server');
  const recovered = await serverRunOutcome(page);
  check('a failed event stream is reconnected and the server run completes',
    eventsRequests >= 2 && recovered.result !== null && maxDiff(recovered.result.series, server.series)[0] === 0,
    `${eventsRequests} event-stream requests; status ${JSON.stringify(recovered.status)}`);
  eventsRequests = 0;
  failEvents = () => true;
  await page.evaluate(() => { window.coopsim.result = null; });
  const tGiveUp = Date.now();
  await page.click('#run-server');
  const gaveUp = await serverRunOutcome(page);
  const giveUpMs = Date.now() - tGiveUp;
  check(`an event stream that keeps failing is given up after ${PAGE_SSE_GIVE_UP_MS / 1000} s, with a visible message`,
    gaveUp.result === null && /lost the event stream/.test(gaveUp.status) && await page.isVisible('#status')
      && giveUpMs >= PAGE_SSE_GIVE_UP_MS && eventsRequests > 1 && eventsRequests <= MAX_SSE_ATTEMPTS && !(await page.locator('#run-server').isDisabled()),
    `after ${giveUpMs} ms and ${eventsRequests} attempts: ${JSON.stringify(gaveUp.status)}`);
  await page.unroute(eventsRoute);
  expectedConsoleErrors = null;

  // A sweep on the server, plotted against the swept parameter.
  await page.click('#sweep-panel summary');
  await page.fill('#sweep-path', '/controller/sigma/0');
  await page.fill('#sweep-values', '0, 0.5, 1');
  await blank(page, ['plot-sweep']);
  await page.click('#run-sweep');
  await page.waitForFunction(() => window.coopsim.sweep && window.coopsim.sweep.runs === 3, null, { timeout: TIMEOUT_MS });
  const sweep = await page.evaluate(() => window.coopsim.sweep);
  check('a server sweep completes', sweep.succeeded === 3, `${sweep.succeeded} of ${sweep.runs}`);
  check('the sweep is plotted', (await seriesPixels(page, 'plot-sweep')) > 3 * MIN_POINT_PIXELS);

  // The same sweep in the browser (the sweep module, its runs in SIMD batches): the
  // server's table, every number to NATIVE_TOL (wasm's libm, see there), every status,
  // value and count equal. The sweep module is fetched for it, not before.
  const moduleFetched = () => requested.some((u) => u.includes('/pkg/sweep/coopsim_sim_bg.wasm'));
  const notBefore = !moduleFetched();
  await page.evaluate(() => { window.coopsim.sweep = null; });
  await blank(page, ['plot-sweep']);
  await page.click('#run-sweep-local');
  await page.waitForFunction(() => window.coopsim.sweep || /Browser sweep failed/.test(document.getElementById('status').textContent), null, { timeout: TIMEOUT_MS });
  const localSweep = await page.evaluate(() => window.coopsim.sweep);
  const sweepDiff = localSweep ? maxDiff({ ...localSweep, wall_time_s: 0 }, { ...sweep, wall_time_s: 0 }, '', true) : [Infinity, 'no table'];
  check('a browser sweep gives the server\'s table (every number to 1e-12 relative)', sweepDiff[0] <= NATIVE_TOL && localSweep.runs === 3,
    `${await page.locator('#status').textContent()} largest difference ${sweepDiff[0].toExponential(2)} at ${sweepDiff[1] || '-'}`);
  check('the sweep module is loaded for the first browser sweep, not with the page', notBefore && moduleFetched(), `fetched before: ${!notBefore}`);
  check('the browser sweep is plotted', /Browser sweep done/.test(await page.locator('#status').textContent()) && (await seriesPixels(page, 'plot-sweep')) > 3 * MIN_POINT_PIXELS);
  // The browser's objection to a value out of range is shown at the field, as the server's.
  await page.fill('#sweep-values', '0, 2');
  await page.click('#run-sweep-local');
  await page.waitForFunction(() => /Browser sweep failed/.test(document.getElementById('status').textContent), null, { timeout: TIMEOUT_MS });
  const localObjection = await page.evaluate(() => {
    const el = document.getElementById('sweep-values');
    const ids = (el.getAttribute('aria-describedby') || '').split(' ').filter(Boolean);
    return { invalid: el.getAttribute('aria-invalid'), described: ids.map((id) => document.getElementById(id)?.textContent ?? '').join(' ') };
  });
  check('a browser sweep\'s objection to a value is shown at the field', localObjection.invalid === 'true' && /must lie in \[0, 1\], got 2/.test(localObjection.described), JSON.stringify(localObjection));

  // Sweep values are validated at the field: nothing is submitted (issue 9, item 20).
  let jobPosts = 0;
  const countPosts = (r) => { if (r.method() === 'POST' && /\/v1\/jobs$/.test(r.url())) jobPosts += 1; };
  page.on('request', countPosts);
  for (const [values, want] of [['0, , 1', /value 2 is empty/], ['0, abc', /value 2, "abc", is not a number/], ['', /at least one value/], ['0, 1,', /value 3 is empty/]]) {
    await page.fill('#sweep-values', values);
    await page.click('#run-sweep');
    const info = await page.evaluate(() => {
      const el = document.getElementById('sweep-values');
      const ids = (el.getAttribute('aria-describedby') || '').split(' ').filter(Boolean);
      return { invalid: el.getAttribute('aria-invalid'), described: ids.map((id) => document.getElementById(id)?.textContent ?? '').join(' ') };
    });
    check(`sweep values ${JSON.stringify(values)} are refused at the field, nothing submitted`,
      info.invalid === 'true' && want.test(info.described) && jobPosts === 0, JSON.stringify(info.described));
  }
  const axeSweepError = await axeViolations(page);
  check('axe-core: no serious or critical violation with a sweep field in error', axeSweepError.length === 0, describeViolations(axeSweepError));
  page.off('request', countPosts);
  // What only the server can tell (a value out of the parameter's range, a field the
  // scenario lacks) comes back at the field too.
  const fieldInfo = (sel) => page.evaluate((sel) => {
    const el = document.querySelector(sel);
    const ids = (el.getAttribute('aria-describedby') || '').split(' ').filter(Boolean);
    return { invalid: el.getAttribute('aria-invalid'), described: ids.map((id) => document.getElementById(id)?.textContent ?? '').join(' ') };
  }, sel);
  for (const [path, values, field, want] of [['/controller/sigma/0', '0, 2', '#sweep-values', /must lie in \[0, 1\], got 2/],
    ['/controller/nope', '1', '#sweep-path', /no field \/controller\/nope/]]) {
    expectedConsoleErrors = /status of 422/;
    await page.fill('#sweep-path', path);
    await page.fill('#sweep-values', values);
    await page.evaluate(() => { document.getElementById('status').textContent = ''; });
    await page.click('#run-sweep');
    await page.waitForFunction(() => /Sweep failed|Sweep job/.test(document.getElementById('status').textContent), null, { timeout: TIMEOUT_MS });
    const info = await fieldInfo(field);
    check(`the server's objection to the sweep (${path}: ${values}) is shown at ${field}`, info.invalid === 'true' && want.test(info.described), JSON.stringify(info.described));
  }
  expectedConsoleErrors = null;
  await page.fill('#sweep-path', '/controller/sigma/0');

  // Two parameters, plotted against the second one.
  await page.fill('#sweep-values', '0, 1');
  await page.fill('#sweep-path-2', '/object/mass');
  await page.fill('#sweep-values-2', '3, 3.5');
  await page.evaluate(() => { window.coopsim.sweep = null; document.getElementById('status').textContent = ''; });
  await blank(page, ['plot-sweep']);
  await page.click('#run-sweep');
  await page.waitForFunction(() => window.coopsim.sweep || /Sweep failed|not submitted/.test(document.getElementById('status').textContent), null, { timeout: TIMEOUT_MS });
  const sweepStatus = [await page.locator('#status').textContent(), ...await page.locator('#sweep-panel .field-error').allTextContents()].join(' | ');
  check('a two-parameter sweep runs and clears the field messages', (await page.evaluate(() => window.coopsim.sweep?.runs)) === 4
    && (await page.locator('#sweep-panel .field-error').count()) === 0 && (await page.getAttribute('#sweep-values', 'aria-invalid')) === null, sweepStatus);
  await page.selectOption('#sweep-against', '1', { timeout: 5000 });
  const plot2 = await page.evaluate(() => ({ ...window.coopsim.sweepPlot, caption: document.getElementById('plot-sweep-caption').textContent }));
  const sweep2 = await page.evaluate(() => window.coopsim.sweep);
  const xs = (plot2.points || []).map((p) => p[0]);
  check('the sweep is plotted against the chosen parameter',
    sweep2.parameters[1] === '/object/mass' && plot2.parameter === 1 && xs.length === 4 && xs.every((x) => x === 3 || x === 3.5)
      && String(plot2.caption).startsWith(`${plot2.quantity} against /object/mass`) && (await seriesPixels(page, 'plot-sweep')) > 4 * MIN_POINT_PIXELS,
    JSON.stringify(String(plot2.caption).slice(0, 140)));
  await page.fill('#sweep-path-2', '');
  await page.fill('#sweep-values-2', '');

  // Phone-sized screen: the plots redraw at the narrow width.
  await blank(page, ['plot-abs']);
  await page.setViewportSize({ width: 390, height: 844 });
  await page.waitForTimeout(400);
  const narrow = await page.evaluate(() => document.getElementById('plot-abs').width);
  check('plots redraw at a phone width', narrow <= 390 && (await seriesPixels(page, 'plot-abs')) > MIN_SERIES_PIXELS, `${narrow} px wide`);
  await page.screenshot({ path: join(root, 'target/e2e/phone.png'), fullPage: false });
  await page.setViewportSize({ width: 1280, height: 1800 });
  await page.waitForTimeout(400);

  // Invalid input: the validator's message appears next to the field, runs are disabled.
  await page.fill('#object_mass', '-2');
  await page.dispatchEvent('#object_mass', 'change');
  const msg = await page.locator('#object_mass + .field-error, label:has(#object_mass) + .field-error').first().textContent({ timeout: 5000 }).catch(() => '');
  check('invalid object mass shows the validator message', msg.includes('must be > 0'), JSON.stringify(msg));
  check('invalid input disables the runs', await page.locator('#run-local').isDisabled());
  const aria = await page.evaluate(() => {
    const el = document.getElementById('object_mass');
    const ids = (el.getAttribute('aria-describedby') || '').split(' ').filter(Boolean);
    return { invalid: el.getAttribute('aria-invalid'), described: ids.map((id) => document.getElementById(id)?.textContent ?? '').join(' ') };
  });
  check('the invalid field is aria-invalid and described by its message', aria.invalid === 'true' && aria.described.includes('must be > 0'), JSON.stringify(aria));
  const axeInvalid = await axeViolations(page);
  check('axe-core: no serious or critical violation with an invalid field', axeInvalid.length === 0, describeViolations(axeInvalid));
  await page.fill('#object_mass', '3');
  await page.dispatchEvent('#object_mass', 'change');
  check('fixing the field re-enables the run', !(await page.locator('#run-local').isDisabled()));
  check('the fixed field is no longer aria-invalid', (await page.getAttribute('#object_mass', 'aria-invalid')) === null
    && (await page.getAttribute('#object_mass', 'aria-describedby')) === null);

  // An invalid edit of the full JSON is listed under the editor and changes nothing.
  await page.click('#json-panel summary');
  const jsonBefore = await page.locator('#scenario-json').inputValue();
  await page.fill('#scenario-json', jsonBefore.replace('"integrator": "rk4"', '"integrator": "rk5"'));
  await page.click('#apply-json');
  const jsonErr = await page.locator('#errors').textContent();
  check('an invalid JSON edit names the field', jsonErr.includes('/sim/integrator') && jsonErr.includes('unknown variant'), JSON.stringify(jsonErr));
  await page.fill('#scenario-json', jsonBefore);
  await page.click('#apply-json');
  check('a valid JSON edit clears the message', (await page.locator('#errors').textContent()) === '');

  // Q_rd shows its true rotation: 250° about (0, 0.6, 0.8), not 2 atan2(z, w); a new angle
  // keeps the axis (issue 9, item 17).
  const rot = JSON.parse(jsonBefore);
  const half = (250 * Math.PI) / 360;
  rot.setpoint.q_rd = { w: Math.cos(half), x: 0, y: 0.6 * Math.sin(half), z: 0.8 * Math.sin(half) };
  await page.fill('#scenario-json', JSON.stringify(rot, null, 2));
  await page.click('#apply-json');
  const qrdShown = { angle: await page.inputValue('#q_rd_angle'), axis: await page.inputValue('#q_rd_axis') };
  check('the Q_rd fields show the rotation angle and axis', Math.abs(Number(qrdShown.angle) - 250) < 1e-9
    && qrdShown.axis.split(',').map(Number).every((x, k) => Math.abs(x - [0, 0.6, 0.8][k]) < 1e-9), JSON.stringify(qrdShown));
  await page.fill('#q_rd_angle', '90');
  await page.dispatchEvent('#q_rd_angle', 'change');
  const qrdSet = await page.evaluate(() => JSON.parse(document.getElementById('scenario-json').value).setpoint.q_rd);
  const s45 = Math.SQRT1_2;
  check('a new Q_rd angle keeps the axis', maxDiff([qrdSet.w, qrdSet.x, qrdSet.y, qrdSet.z], [s45, 0, 0.6 * s45, 0.8 * s45])[0] < 1e-12, JSON.stringify(qrdSet));
  await page.fill('#scenario-json', jsonBefore);
  await page.click('#apply-json');

  // The scenario travels in the URL.
  await urlCaughtUp(page);
  const url = page.url();
  const page2 = await context.newPage();
  await openPage(page2, url);
  await page2.waitForFunction(() => window.coopsim?.ready === true, null, { timeout: TIMEOUT_MS });
  const shared = await page2.evaluate(() => JSON.parse(document.getElementById('scenario-json').value));
  check('a shared link restores the scenario', JSON.stringify(shared) === JSON.stringify(scenario2));
  await page2.close();

  // ---------- Arms of other robots ----------
  // A Panda (7 joints) and a UR5 (6) run in the browser equal the native run in every
  // sample of every series.
  await page.selectOption('#preset', 'panda_ur5');
  await page.evaluate(() => { window.coopsim.result = null; });
  await blank(page, ['view3d']);
  await page.click('#run-local');
  await page.waitForFunction(() => window.coopsim.result && window.coopsim.resultSource === 'local', null, { timeout: TIMEOUT_MS });
  const pandaUr5 = await page.evaluate(() => window.coopsim.result);
  const pandaUr5Scenario = await page.evaluate(() => JSON.parse(document.getElementById('scenario-json').value));
  check('panda_ur5 runs in the browser with 7 + 6 joints',
    pandaUr5.arms.map((a) => a.n).join('+') === '7+6' && pandaUr5.series.every((x) => x.q.length === 13 && x.tau.length === 13),
    pandaUr5.arms.map((a) => `${a.model} ${a.n}`).join(', '));
  compareAll('panda_ur5: browser equals native in every sample of every series (1e-12 relative)', pandaUr5, nativeResult(pandaUr5Scenario, tmp, true));
  const pandaUr5Ink = await seriesPixels(page, 'view3d');
  check('the 3D view is drawn for a Panda and a UR5', pandaUr5Ink > MIN_ARM_PIXELS, `${pandaUr5Ink} pixels of the arms' colours`);
  // The tool pose of its UR5 (arm 2), as the form shows it, for the URDF check below.
  await page.click('#arm-1 details.poses summary');
  const ur5Tool = { pos: await page.inputValue('#tool-pos-1'), rpy: await page.inputValue('#tool-rpy-1') };
  const [download] = await Promise.all([page.waitForEvent('download', { timeout: TIMEOUT_MS }), page.click('#download-csv')]);
  const csv = readFileSync(await download.path(), 'utf8');
  const head = csv.split('\n')[0].split(',');
  check('the series CSV has n_1 + n_2 joint columns', head.includes('q13') && !head.includes('q14') && head.includes('tau13') && csv.split('\n').length === pandaUr5.series.length + 2,
    `${head.length} columns`);

  // A Panda pair: the generic 3D view draws both 7-joint chains.
  await blank(page, ['view3d']);
  await page.selectOption('#preset', 'panda_pair');
  await page.waitForTimeout(200);
  const pairInk = await seriesPixels(page, 'view3d');
  check('the 3D view is drawn for a Panda pair', pairInk > MIN_ARM_PIXELS, `${pairInk} pixels of the arms' colours`);
  await page.locator('#view3d').screenshot({ path: join(root, 'target/e2e/view-panda-pair.png') });
  check('the K_D label counts the Panda pair\'s joints', (await page.locator('#kd-count').textContent()) === '7 or 14');

  // The inverse-kinematics preset runs, and its solved q0 is shown with joint names.
  await page.selectOption('#preset', 'panda_pair_ik');
  check('panda_pair_ik is set up from the object\'s pose', await page.isChecked('#mode-pose0'));
  await page.fill('#duration', '1');
  await page.dispatchEvent('#duration', 'change');
  await page.evaluate(() => { window.coopsim.result = null; });
  await page.click('#run-local');
  await page.waitForFunction(() => window.coopsim.result && window.coopsim.resultSource === 'local', null, { timeout: TIMEOUT_MS });
  const ik = await page.evaluate(() => window.coopsim.result);
  const ikTable = await page.locator('#q0-summary').textContent();
  check('panda_pair_ik runs in the browser with q0 solved by inverse kinematics',
    ik.summary.final.t === 1 && ik.arms.every((a) => a.q0_source === 'inverse_kinematics') && ikTable.includes('panda_joint7') && ikTable.includes('inverse kinematics'));

  // An object pose out of reach: the inverse kinematics' message next to the set-up.
  const pose0 = await page.inputValue('#pose0-pos');
  await page.fill('#pose0-pos', '3, 0, 0.35');
  await page.dispatchEvent('#pose0-pos', 'change');
  const ikErr = await page.locator('#pose0-fields .field-error').first().textContent({ timeout: 5000 }).catch(() => '');
  check('an unreachable object pose shows the inverse-kinematics error next to the set-up', /cannot reach/.test(ikErr) && await page.locator('#run-local').isDisabled(), JSON.stringify(ikErr.slice(0, 90)));
  await page.fill('#pose0-pos', pose0);
  await page.dispatchEvent('#pose0-pos', 'change');

  // Arm 2 from a URDF file: the UR5's own URDF, chain base_link -> tool0, with the tool
  // pose of the panda_ur5 preset's UR5 so that the grasp is in reach.
  const ur5Path = join(root, 'wasm-sim/src/model/robots/ur5_robot.urdf');
  await page.selectOption('#robot-1', 'urdf-file');
  check('"URDF file..." shows the file picker', await page.isVisible('#urdf-file-1'));
  await page.setInputFiles('#urdf-file-1', ur5Path);
  await page.waitForFunction(() => document.getElementById('base-link-1').options.length > 0, null, { timeout: TIMEOUT_MS });
  await page.selectOption('#base-link-1', 'base_link');
  const tips = await page.locator('#tip-link-1 option').evaluateAll((os) => os.map((o) => o.value));
  check('the tip picker lists only links below the base', tips.includes('tool0') && !tips.includes('base_link') && !tips.includes('world'), tips.join(' '));
  await page.selectOption('#tip-link-1', 'tool0');
  const kdNote = await page.locator('#kd-note').textContent();
  check('a URDF arm gets a default K_D, and the page says so', /default of 5 N m s\/rad/.test(kdNote), kdNote);
  await page.fill('#tool-pos-1', ur5Tool.pos);
  await page.dispatchEvent('#tool-pos-1', 'change');
  await page.fill('#tool-rpy-1', ur5Tool.rpy);
  await page.dispatchEvent('#tool-rpy-1', 'change');
  const urdfScenario = await page.evaluate(() => JSON.parse(document.getElementById('scenario-json').value));
  const fieldErrors = await page.locator('.field-error').allTextContents();
  const m1 = urdfScenario.arms[1].model;
  check('the URDF arm validates (inverse kinematics from the object\'s pose)',
    fieldErrors.length === 0 && !(await page.locator('#run-local').isDisabled()) && m1.base_link === 'base_link' && m1.tip_link === 'tool0'
      && m1.urdf.startsWith('<?xml') && urdfScenario.controller.kd.length === 13 && !urdfScenario.arms[1].q0 && !!urdfScenario.object.pose0,
    fieldErrors.join(' | ') || `kd ${urdfScenario.controller.kd.length} values`);
  const q0Before = await page.locator('#q0-summary').textContent();
  check('the solved q0 of the URDF arm is shown before the run', q0Before.includes('shoulder_pan_joint') && q0Before.includes('wrist_3_joint'));
  await page.evaluate(() => { window.coopsim.result = null; });
  await page.click('#run-local');
  await page.waitForFunction(() => window.coopsim.result && window.coopsim.resultSource === 'local', null, { timeout: TIMEOUT_MS });
  const urdfRun = await page.evaluate(() => window.coopsim.result);
  const q0After = await page.locator('#q0-summary').textContent();
  check('the URDF arm runs, and the resolved q0 is shown',
    urdfRun.arms[1].n === 6 && urdfRun.arms[1].q0_source === 'inverse_kinematics' && q0After.includes('shoulder_pan_joint')
      && q0After.includes(urdfRun.arms[1].q0[0].toFixed(5)),
    `arm 2 q0 ${urdfRun.arms[1].q0.map((x) => x.toFixed(3)).join(', ')}`);
  compareAll('the URDF-arm run equals native coopsim run in every sample (1e-12 relative)', urdfRun, nativeResult(urdfScenario, tmp, true));
  await page.screenshot({ path: join(root, 'target/e2e/urdf-arm.png'), fullPage: true });

  // A malformed URDF (a closing tag removed): its error, with the line, next to the picker;
  // the arm keeps its chain.
  const broken = readFileSync(ur5Path, 'utf8').replace('</link>', '');
  await page.setInputFiles('#urdf-file-1', { name: 'broken.urdf', mimeType: 'application/xml', buffer: Buffer.from(broken) });
  await page.waitForFunction(() => !document.getElementById('urdf-error-1').hidden, null, { timeout: TIMEOUT_MS }).catch(() => {});
  const urdfErr = await page.locator('#urdf-error-1').textContent();
  const kept = await page.evaluate(() => JSON.parse(document.getElementById('scenario-json').value).arms[1].model.tip_link);
  check('a malformed URDF shows its error with the line next to the picker', /line \d+, column \d+/.test(urdfErr) && kept === 'tool0', JSON.stringify(urdfErr.slice(0, 120)));
  await page.locator('#arm-1').screenshot({ path: join(root, 'target/e2e/urdf-error.png') });

  // The wasm download.
  const wasm = await page.evaluate(async () => {
    const r = await fetch('pkg/coopsim_sim_bg.wasm', { headers: { 'accept-encoding': 'gzip' } });
    return { type: r.headers.get('content-type'), bytes: (await r.arrayBuffer()).byteLength };
  });
  check('wasm is served as application/wasm', wasm.type === 'application/wasm', wasm.type);
  const gz = await new Promise((resolve, reject) => {
    httpGet(`${base}/pkg/coopsim_sim_bg.wasm`, { headers: { 'accept-encoding': 'gzip' } }, (res) => {
      let n = 0;
      res.on('data', (d) => { n += d.length; });
      res.on('end', () => resolve({ n, enc: res.headers['content-encoding'] }));
    }).on('error', reject);
  });
  check(`the compressed wasm download is under ${WASM_GZIP_BUDGET / 1024} KB`, gz.enc === 'gzip' && gz.n < WASM_GZIP_BUDGET, `${gz.n} bytes (${gz.enc})`);

  await page.screenshot({ path: join(root, 'target/e2e/page.png'), fullPage: true });
  const benign = consoleErrors.filter((e) => !/favicon/.test(e));
  check('no console errors', benign.length === 0, benign.join(' | '));
  writeFileSync(join(root, 'target/e2e/timing.json'), JSON.stringify({ wallMs, ...timing, wasmBytes: wasm.bytes, wasmGzipBytes: gz.n }, null, 2));
} catch (e) {
  // A step that threw (a wait that timed out): a failure, reported with the checks so far.
  const pages = await Promise.all(context.pages().map((pg) => pg.evaluate(() => `${location.href}: ready ${window.coopsim?.ready === true}, status ${JSON.stringify(document.getElementById('status')?.textContent ?? null)}, body ${JSON.stringify(document.body?.textContent.slice(0, 120) ?? null)}`).catch((err) => String(err))));
  check('the test runs to its end', false, `${String(e && e.stack ? e.stack : e).split('\n').slice(0, 3).join(' ')} (pages: ${pages.join('; ')})`);
} finally {
  await context.close();
  proc.kill('SIGTERM');
}
console.log(results.join('\n'));
console.log(`${results.length - failures} passed, ${failures} failed`);
process.exit(failures ? 1 : 0);
