// coopsim browser page: the lab form and the JSON editor edit one v1 scenario; runs go
// to a Web Worker (wasm) or to the server (REST + SSE); plots are drawn by the same Rust
// plotting code as the server's SVGs. window.coopsimResult holds the last result.
import init, { presets, validate, ResultView, Skeleton, draw_sweep_plot } from './pkg/coopsim_sim.js';

// Local runs are capped so that they finish in about a second (≈ 15 µs per RK4 step in
// wasm on a laptop-class core); longer ones go to the server.
const LOCAL_MAX_STEPS = 60000;

const $ = (id) => document.getElementById(id);
let PRESETS = [];
let scenario = null;       // the scenario being edited (JS object)
let view = null;           // ResultView of the last run result
let skeleton = null;       // Skeleton for the 3D view
let lastResultText = null;
let worker = null;         // the simulation Web Worker (kept between runs)
let busy = false;          // a local run is in progress
let runId = 0;
let playing = false;

// ---------- JSON pointer helpers ----------
const unescapeToken = (t) => t.replace(/~1/g, '/').replace(/~0/g, '~');
function getPtr(obj, ptr) {
  return ptr.split('/').slice(1).map(unescapeToken).reduce((o, k) => (o == null ? undefined : o[k]), obj);
}
function setPtr(obj, ptr, value) {
  const keys = ptr.split('/').slice(1).map(unescapeToken);
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k];
  o[keys[keys.length - 1]] = value;
}

// ---------- URL sharing ----------
function encodeScenario(s) {
  const bytes = new TextEncoder().encode(JSON.stringify(s));
  let bin = '';
  bytes.forEach((b) => { bin += String.fromCharCode(b); });
  return btoa(bin).replace(/\+/g, '-').replace(/\//g, '_').replace(/=+$/, '');
}
function decodeScenario(text) {
  const bin = atob(text.replace(/-/g, '+').replace(/_/g, '/'));
  return JSON.parse(new TextDecoder().decode(Uint8Array.from(bin, (c) => c.charCodeAt(0))));
}

// ---------- form <-> scenario ----------
const fmt = (x) => (typeof x === 'number' ? String(Number(x.toPrecision(12))) : String(x));
const parseList = (text) => text.split(/[\s,;]+/).filter((t) => t !== '').map(Number);

function buildSigmaSliders() {
  const box = $('sigma-sliders');
  const names = ['f_x', 'f_y', 'f_z', 'μ_x', 'μ_y', 'μ_z'];
  for (let k = 0; k < 6; k++) {
    const row = document.createElement('div');
    row.className = 'sigma';
    row.innerHTML = `<label for="sigma-${k}">Σ ${names[k]}</label><input type="range" id="sigma-${k}" min="0" max="1" step="0.05" data-path="/controller/sigma/${k}" data-kind="slider"><output id="sigma-${k}-value"></output>`;
    box.appendChild(row);
  }
}

function formFields() {
  return [...document.querySelectorAll('#lab [data-kind]')];
}

function fillForm() {
  for (const el of formFields()) {
    const kind = el.dataset.kind;
    const c = scenario.controller;
    if (kind === 'slider') {
      el.value = getPtr(scenario, el.dataset.path);
      $(`${el.id}-value`).textContent = fmt(Number(el.value));
    } else if (kind === 'num') el.value = fmt(getPtr(scenario, el.dataset.path));
    else if (kind === 'vec3' || kind === 'vec') el.value = getPtr(scenario, el.dataset.path).map(fmt).join(', ');
    else if (kind === 'linkscale') {
      const s = c.gravity_compensation.link_mass_scale;
      el.value = s && s.every((x) => x === s[0]) ? fmt(s[0]) : s ? 'mixed (see JSON)' : '1';
    } else if (kind === 'qrd') {
      const q = scenario.setpoint.q_rd;
      el.value = fmt((2 * Math.atan2(q.z, q.w) * 180) / Math.PI);
    } else if (kind === 'ffmode') el.value = c.force_feedback ? c.force_feedback.mode : 'none';
    else if (kind === 'ffvec') {
      el.value = c.force_feedback ? c.force_feedback[el.dataset.key].map(fmt).join(', ') : '';
      el.disabled = !c.force_feedback;
    }
  }
  $('scenario-json').value = JSON.stringify(scenario, null, 2);
}

// Applies one form field to the scenario; returns an error message or null.
function applyField(el) {
  const kind = el.dataset.kind;
  const c = scenario.controller;
  const v = el.value.trim();
  const num = Number(v);
  switch (kind) {
    case 'slider':
      setPtr(scenario, el.dataset.path, Number(el.value));
      $(`${el.id}-value`).textContent = fmt(Number(el.value));
      return null;
    case 'num':
      if (v === '' || !Number.isFinite(num)) return `not a number: "${v}"`;
      setPtr(scenario, el.dataset.path, num);
      return null;
    case 'vec3':
    case 'vec': {
      const xs = parseList(v);
      if (xs.some((x) => !Number.isFinite(x))) return 'give numbers separated by commas';
      if (kind === 'vec3' && xs.length !== 3) return `give 3 numbers, got ${xs.length}`;
      setPtr(scenario, el.dataset.path, xs);
      return null;
    }
    case 'linkscale':
      if (v.startsWith('mixed')) return null;
      if (v === '' || !Number.isFinite(num)) return `not a number: "${v}"`;
      c.gravity_compensation.link_mass_scale = num === 1 ? null : Array(12).fill(num);
      return null;
    case 'qrd': {
      if (v === '' || !Number.isFinite(num)) return `not a number: "${v}"`;
      const h = (num * Math.PI) / 360;
      scenario.setpoint.q_rd = { w: Math.cos(h), x: 0, y: 0, z: Math.sin(h) };
      return null;
    }
    case 'ffmode':
      if (v === 'none') c.force_feedback = null;
      else if (c.force_feedback) c.force_feedback.mode = v;
      else c.force_feedback = { kf: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5], h_int_d: [0, 0, 0, 0, 0, 0], mode: v };
      fillForm();
      return null;
    case 'ffvec': {
      if (!c.force_feedback) return null;
      const xs = parseList(v);
      if (xs.length !== 6 || xs.some((x) => !Number.isFinite(x))) return `give 6 numbers, got ${xs.length}`;
      c.force_feedback[el.dataset.key] = xs;
      return null;
    }
    default:
      return null;
  }
}

// Which form field shows the validator's message for a JSON pointer.
function fieldFor(pointer) {
  let best = null;
  for (const el of formFields()) {
    const p = el.dataset.path;
    if (p && (pointer === p || pointer.startsWith(`${p}/`)) && (!best || p.length > best.dataset.path.length)) best = el;
  }
  if (best) return best;
  if (pointer.startsWith('/controller/force_feedback/kf')) return $('kf');
  if (pointer.startsWith('/controller/force_feedback/h_int_d')) return $('h_int_d');
  if (pointer.startsWith('/controller/gravity_compensation/link_mass_scale')) return $('link_mass_scale');
  if (pointer.startsWith('/setpoint/q_rd')) return $('q_rd_angle');
  return null;
}

function clearErrors() {
  document.querySelectorAll('.field-error').forEach((e) => e.remove());
  document.querySelectorAll('.invalid').forEach((e) => e.classList.remove('invalid'));
  $('errors').textContent = '';
}

function showFieldError(el, message) {
  el.classList.add('invalid');
  const p = document.createElement('p');
  p.className = 'field-error';
  p.textContent = message;
  const anchor = el.closest('.sigma') || el.closest('label') || el;
  anchor.after(p);
}

// Validates the scenario with the same validator as the CLI and the server.
function check() {
  clearErrors();
  const errors = JSON.parse(validate(JSON.stringify(scenario)));
  const unplaced = [];
  for (const e of errors) {
    const el = fieldFor(e.field);
    if (el) showFieldError(el, e.problem);
    else unplaced.push(`${e.field || '(scenario)'}: ${e.problem}`);
  }
  if (unplaced.length) $('errors').textContent = unplaced.join('\n');
  const steps = Math.round(scenario.sim.duration / scenario.sim.dt);
  const tooLong = steps > LOCAL_MAX_STEPS;
  $('run-local').disabled = errors.length > 0 || tooLong || busy;
  $('run-server').disabled = errors.length > 0;
  $('run-local').title = tooLong ? `${steps} steps is more than a browser run should take (${LOCAL_MAX_STEPS}): run it on the server` : '';
  if (tooLong && errors.length === 0) setStatus(`This run has ${steps} steps (more than ${LOCAL_MAX_STEPS}, about a second in the browser): use "Run on server".`);
  return errors.length === 0;
}

function onScenarioChanged() {
  const ok = check();
  if (ok) {
    history.replaceState(null, '', `#scenario=${encodeScenario(scenario)}`);
    $('scenario-json').value = JSON.stringify(scenario, null, 2);
  }
}

function loadScenario(s, description) {
  scenario = s;
  $('preset-description').textContent = description || scenario.description || '';
  fillForm();
  onScenarioChanged();
  try {
    skeleton = new Skeleton(JSON.stringify(scenario));
    drawView(scenario.arms.flatMap((a) => a.q0), null);
  } catch (e) {
    skeleton = null;
  }
}

// ---------- status, progress ----------
function setStatus(text) { $('status').textContent = text; }
function setProgress(f) { $('progress').value = Math.max(0, Math.min(1, f)); }

// ---------- results ----------
function showResult(text, source, extra) {
  lastResultText = text;
  const result = JSON.parse(text);
  window.coopsimResult = result;
  window.coopsimResultSource = source;
  if (view) view.free();
  view = new ResultView(text);
  const scrub = $('scrub');
  scrub.max = String(view.samples() - 1);
  scrub.value = scrub.max;
  drawPlots(null);
  try {
    skeleton = new Skeleton(JSON.stringify(scenario));
  } catch (e) {
    skeleton = null;
  }
  scrubTo(view.samples() - 1, false);
  showSummary(result);
  $('download-json').disabled = false;
  $('download-csv').disabled = false;
  setProgress(1);
  setStatus(`${source === 'local' ? 'Browser' : 'Server'} run done: ${result.summary.steps} steps${extra ? `, ${extra}` : ''}. ${result.warnings.join(' ')}`);
}

// Canvases are drawn at their displayed size (CSS pixels), so that the plot's text
// keeps a readable size on a phone instead of being scaled down with the picture.
function fitCanvas(c) {
  if (!c.dataset.aspect) c.dataset.aspect = String(c.height / c.width);
  const w = Math.max(280, Math.round(c.clientWidth || c.width));
  const h = Math.round(w * Number(c.dataset.aspect) * (w < 500 ? 1.3 : 1));
  if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  return c;
}

function drawPlots(cursor) {
  if (!view) return;
  for (const [id, kind] of [['plot-abs', 'abs-errors'], ['plot-rel', 'rel-errors'], ['plot-hint', 'internal-forces'], ['plot-lyapunov', 'lyapunov']]) {
    view.draw(fitCanvas($(id)), kind, cursor);
  }
}

function showSummary(r) {
  const f = r.summary.final;
  const p = r.summary.prediction;
  const rows = [['', 'f_x', 'f_y', 'f_z', 'μ_x', 'μ_y', 'μ_z']];
  rows.push(['h_int final [N, N m]', ...f.h_int]);
  if (p) rows.push([`h_int predicted (${p.method.replace(/_/g, ' ')})`, ...p.h_int]);
  const norm = (v) => Math.hypot(...v);
  let html = rows.map((row, i) => `<tr>${row.map((c) => (i === 0 ? `<th>${c}</th>` : `<td>${typeof c === 'number' ? c.toPrecision(5) : c}</td>`)).join('')}</tr>`).join('');
  html += `<tr><td>|abs pos err| [m]</td><td colspan="2">${norm(f.abs_pos_err).toExponential(3)}</td><td>abs ori [rad]</td><td colspan="3">${f.abs_ori_err_angle.toExponential(3)}</td></tr>`;
  html += `<tr><td>|rel pos err| [m]</td><td colspan="2">${norm(f.rel_pos_err).toExponential(3)}</td><td>rel ori [rad]</td><td colspan="3">${f.rel_ori_err_angle.toExponential(3)}</td></tr>`;
  $('summary').innerHTML = html;
}

// ---------- 3D view (orthographic projection, drag to rotate) ----------
let azimuth = -0.6;
let elevation = 0.35;
function project(p, w, h, scale) {
  const [x, y, z] = p;
  const ca = Math.cos(azimuth), sa = Math.sin(azimuth), ce = Math.cos(elevation), se = Math.sin(elevation);
  const xr = ca * x - sa * y;
  const yr = sa * x + ca * y;
  const u = xr;
  const v = ce * z - se * yr;
  return [w / 2 + scale * u, h * 0.78 - scale * v];
}

function quatRotate(q, v) {
  const [w, x, y, z] = q;
  const tx = 2 * (y * v[2] - z * v[1]), ty = 2 * (z * v[0] - x * v[2]), tz = 2 * (x * v[1] - y * v[0]);
  return [v[0] + w * tx + (y * tz - z * ty), v[1] + w * ty + (z * tx - x * tz), v[2] + w * tz + (x * ty - y * tx)];
}

function drawView(q, object) {
  const c = $('view3d');
  c.width = c.clientWidth || 640;
  c.height = Math.round(c.width * 0.5);
  const g = c.getContext('2d');
  g.fillStyle = '#fff';
  g.fillRect(0, 0, c.width, c.height);
  if (!skeleton) return;
  const scale = c.width / 2.4;
  const P = (p) => project(p, c.width, c.height, scale);
  g.strokeStyle = '#e3e3e3';
  g.lineWidth = 1;
  for (let i = -5; i <= 5; i++) {
    for (const [a, b] of [[[i * 0.2, -1, 0], [i * 0.2, 1, 0]], [[-1, i * 0.2, 0], [1, i * 0.2, 0]]]) {
      const [x0, y0] = P(a), [x1, y1] = P(b);
      g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke();
    }
  }
  const pts = skeleton.points(new Float64Array(q));
  const colors = ['#1f77b4', '#d62728'];
  for (let arm = 0; arm < 2; arm++) {
    g.strokeStyle = colors[arm];
    g.lineWidth = 5;
    g.lineCap = 'round';
    g.beginPath();
    for (let k = 0; k < 8; k++) {
      const [x, y] = P([pts[24 * arm + 3 * k], pts[24 * arm + 3 * k + 1], pts[24 * arm + 3 * k + 2]]);
      if (k === 0) g.moveTo(x, y); else g.lineTo(x, y);
    }
    g.stroke();
  }
  if (object) {
    const he = skeleton.object_half_extents();
    const corners = [];
    for (const sx of [-1, 1]) for (const sy of [-1, 1]) for (const sz of [-1, 1]) {
      const r = quatRotate(object.q, [sx * he[0], sy * he[1], sz * he[2]]);
      corners.push(P([object.p[0] + r[0], object.p[1] + r[1], object.p[2] + r[2]]));
    }
    g.strokeStyle = '#333';
    g.lineWidth = 1.5;
    for (let a = 0; a < 8; a++) for (let b = a + 1; b < 8; b++) {
      const d = (a ^ b);
      if (d === 1 || d === 2 || d === 4) {
        g.beginPath(); g.moveTo(...corners[a]); g.lineTo(...corners[b]); g.stroke();
      }
    }
  }
}

function scrubTo(i, redrawPlots = true) {
  if (!view) return;
  const s = view.state(i);
  const t = view.time(i);
  $('scrub-time').textContent = `t = ${t.toFixed(2)} s`;
  drawView(Array.from(s.slice(0, 12)), { p: Array.from(s.slice(12, 15)), q: Array.from(s.slice(15, 19)) });
  if (redrawPlots) drawPlots(t);
}

function enableViewRotation() {
  const c = $('view3d');
  let drag = null;
  c.addEventListener('pointerdown', (e) => { drag = [e.clientX, e.clientY, azimuth, elevation]; c.setPointerCapture(e.pointerId); });
  c.addEventListener('pointermove', (e) => {
    if (!drag) return;
    azimuth = drag[2] + (e.clientX - drag[0]) * 0.01;
    elevation = Math.max(-1.2, Math.min(1.2, drag[3] + (e.clientY - drag[1]) * 0.01));
    if (view) scrubTo(Number($('scrub').value), false); else drawView(scenario.arms.flatMap((a) => a.q0), null);
  });
  c.addEventListener('pointerup', () => { drag = null; });
}

// ---------- runs ----------
// The worker is started at page load and warmed with a short run, so that the first
// real run already uses the engine's optimised code (the first call runs about 1.6x
// slower while it tiers up).
function ensureWorker() {
  if (worker) return worker;
  worker = new Worker('worker.js', { type: 'module' });
  worker.onmessage = onWorkerMessage;
  worker.onerror = (e) => { stopWorker(); setStatus(`Browser run failed: ${e.message}`); };
  const warm = structuredClone(PRESETS[0].scenario);
  warm.sim.duration = warm.sim.record_dt * 20;
  worker.postMessage({ id: 'warm-up', scenario: JSON.stringify(warm) });
  return worker;
}

function stopWorker() {
  if (worker) worker.terminate();
  worker = null;
  busy = false;
  $('cancel').disabled = true;
  check();
}

let runStarted = 0;
function onWorkerMessage(e) {
  const m = e.data;
  if (m.id !== runId) return; // the warm-up, or a cancelled run
  if (m.progress) {
    setProgress(m.progress[0] / m.progress[1]);
    return;
  }
  busy = false;
  $('cancel').disabled = true;
  check();
  if (m.result) {
    showResult(m.result, 'local', `${(m.wallMs / 1000).toFixed(2)} s of simulation`);
    window.coopsimTiming = { simulateMs: m.wallMs, totalMs: performance.now() - runStarted };
  } else if (m.error) {
    setStatus(`Browser run failed: ${m.error}`);
  }
}

function runLocal() {
  if (!check()) return;
  runId += 1;
  busy = true;
  $('run-local').disabled = true;
  $('cancel').disabled = false;
  setProgress(0);
  setStatus('Running in the browser…');
  runStarted = performance.now();
  ensureWorker().postMessage({ id: runId, scenario: JSON.stringify(scenario) });
}

function cancelLocal() {
  runId += 1;
  stopWorker();
  ensureWorker();
  setProgress(0);
  setStatus('Cancelled.');
}

async function problemText(r) {
  try {
    const p = await r.json();
    if (p.errors && p.errors.length) return p.errors.map((e) => `${e.field}: ${e.problem}`).join('\n');
    return p.detail || p.title || `HTTP ${r.status}`;
  } catch (e) {
    return `HTTP ${r.status}`;
  }
}

// Submits a job and follows it over SSE; resolves with the finished job.
async function submitAndFollow(body) {
  let r;
  try {
    r = await fetch('v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(body) });
  } catch (e) {
    throw new Error('no coopsim server answers here (serve the page with `coopsim serve` to run on the server)');
  }
  if (r.status !== 202) throw new Error(await problemText(r));
  const job = await r.json();
  setStatus(`Job ${job.id} queued on the server…`);
  return new Promise((resolve, reject) => {
    const es = new EventSource(`v1/jobs/${job.id}/events`);
    es.addEventListener('progress', (e) => {
      const p = JSON.parse(e.data);
      setProgress(p.fraction);
      setStatus(`Job ${job.id} running on the server: ${(100 * p.fraction).toFixed(0)} %`);
    });
    es.addEventListener('status', (e) => {
      es.close();
      const j = JSON.parse(e.data);
      if (j.status === 'succeeded') resolve(j);
      else reject(new Error(`job ${j.id} ${j.status}${j.error ? `: ${j.error.message}` : ''}`));
    });
    es.onerror = () => { es.close(); reject(new Error('lost the event stream')); };
  });
}

async function runServer() {
  if (!check()) return;
  $('run-server').disabled = true;
  setProgress(0);
  try {
    const job = await submitAndFollow({ scenario, label: 'browser' });
    const r = await fetch(`v1/jobs/${job.id}/result`);
    if (!r.ok) throw new Error(await problemText(r));
    showResult(await r.text(), 'server', `job ${job.id}`);
  } catch (e) {
    setStatus(`Server run failed: ${e.message}`);
  } finally {
    check();
  }
}

async function runSweep() {
  if (!check()) return;
  const path = $('sweep-path').value.trim();
  const values = parseList($('sweep-values').value);
  $('run-sweep').disabled = true;
  try {
    const job = await submitAndFollow({ sweep: { base: { scenario }, grid: [{ path, values }] }, label: 'browser sweep' });
    const r = await fetch(`v1/jobs/${job.id}/result`);
    if (!r.ok) throw new Error(await problemText(r));
    const text = await r.text();
    window.coopsimSweep = JSON.parse(text);
    draw_sweep_plot(fitCanvas($('plot-sweep')), text, 0, $('sweep-quantity').value);
    setStatus(`Sweep job ${job.id} done: ${window.coopsimSweep.succeeded} of ${window.coopsimSweep.runs} runs succeeded.`);
  } catch (e) {
    setStatus(`Sweep failed: ${e.message}`);
  } finally {
    $('run-sweep').disabled = false;
  }
}

// ---------- downloads ----------
function download(name, type, text) {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(new Blob([text], { type }));
  a.download = name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

function seriesCsv(r) {
  const axes = ['fx', 'fy', 'fz', 'mx', 'my', 'mz'];
  const head = ['t', ...Array.from({ length: 12 }, (_, i) => `q${i + 1}`), ...axes.map((a) => `h_int_${a}`), ...axes.map((a) => `h_ext_${a}`),
    'abs_pos_err_norm', 'abs_ori_err_angle', 'rel_pos_err_norm', 'rel_ori_err_angle', 'lyapunov', 'drift_position', 'drift_orientation',
    ...Array.from({ length: 12 }, (_, i) => `tau${i + 1}`)];
  const lines = [head.join(',')];
  for (const s of r.series) {
    lines.push([s.t, ...s.q, ...s.h_int, ...s.h_ext, s.abs_pos_err_norm, s.abs_ori_err_angle, s.rel_pos_err_norm, s.rel_ori_err_angle,
      s.lyapunov, s.constraint_drift.position, s.constraint_drift.orientation, ...s.tau].join(','));
  }
  return `${lines.join('\n')}\n`;
}

// ---------- start ----------
async function main() {
  await init();
  PRESETS = JSON.parse(presets());
  const sel = $('preset');
  for (const p of PRESETS) {
    const o = document.createElement('option');
    o.value = p.name;
    o.textContent = `${p.name}: ${p.title}`;
    sel.appendChild(o);
  }
  buildSigmaSliders();
  for (const el of formFields()) {
    el.addEventListener(el.dataset.kind === 'slider' ? 'input' : 'change', () => {
      const err = applyField(el);
      if (err) { clearErrors(); showFieldError(el, err); return; }
      onScenarioChanged();
    });
  }
  sel.addEventListener('change', () => {
    const p = PRESETS.find((x) => x.name === sel.value);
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
  $('sweep-quantity').addEventListener('change', () => {
    if (window.coopsimSweep) draw_sweep_plot(fitCanvas($('plot-sweep')), JSON.stringify(window.coopsimSweep), 0, $('sweep-quantity').value);
  });
  $('scrub').addEventListener('input', () => scrubTo(Number($('scrub').value)));
  $('play').addEventListener('click', () => {
    if (!view) return;
    playing = !playing;
    $('play').textContent = playing ? '⏸' : '▶';
    const n = view.samples();
    if (Number($('scrub').value) >= n - 1) $('scrub').value = '0';
    const tick = () => {
      if (!playing || !view) return;
      const i = Math.min(n - 1, Number($('scrub').value) + Math.max(1, Math.round(n / 240)));
      $('scrub').value = String(i);
      scrubTo(i, i === n - 1);
      if (i < n - 1) requestAnimationFrame(tick); else { playing = false; $('play').textContent = '▶'; }
    };
    requestAnimationFrame(tick);
  });
  $('download-json').addEventListener('click', () => download('coopsim-result.json', 'application/json', lastResultText));
  $('download-csv').addEventListener('click', () => download('coopsim-series.csv', 'text/csv', seriesCsv(window.coopsimResult)));
  $('share').addEventListener('click', async () => {
    const url = `${location.origin}${location.pathname}#scenario=${encodeScenario(scenario)}`;
    try { await navigator.clipboard.writeText(url); setStatus('Link copied.'); } catch (e) { setStatus(url); }
  });
  enableViewRotation();
  let resizeTimer = null;
  window.addEventListener('resize', () => {
    clearTimeout(resizeTimer);
    resizeTimer = setTimeout(() => { if (view) scrubTo(Number($('scrub').value)); }, 150);
  });

  const m = location.hash.match(/^#scenario=(.+)$/);
  let loaded = false;
  if (m) {
    try {
      const s = decodeScenario(m[1]);
      const match = PRESETS.find((p) => p.name === s.name);
      if (match) sel.value = match.name;
      loadScenario(s, match ? match.description : s.description);
      loaded = true;
    } catch (e) {
      setStatus(`The link's scenario does not decode (${e.message}); showing a preset.`);
    }
  }
  if (!loaded) {
    sel.value = PRESETS.some((p) => p.name === 'inconsistent_pd') ? 'inconsistent_pd' : PRESETS[0].name;
    const p = PRESETS.find((x) => x.name === sel.value);
    loadScenario(structuredClone(p.scenario), p.description);
  }
  ensureWorker();
  window.coopsimReady = true;
}

main().catch((e) => { setStatus(`The page failed to start: ${e.message}`); console.error(e); });
