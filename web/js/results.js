// A result shown: its plots (drawn by the same Rust plotting code as the server's SVGs),
// their captions, the summary table, the initial configuration, the 3D view at the
// scrubbed sample, and the series as CSV.
import { ResultView, Skeleton } from '../pkg/coopsim_sim.js';
import { $, escapeHtml } from './dom.js';
import { state } from './state.js';
import { hook } from './hook.js';
import { resultShown } from './events.js';
import { fmt } from './format.js';
import { DEG } from './rotations.js';
import { setStatus, setProgress } from './messages.js';
import { fitView, drawView, drawInitial } from './view3d.js';

// Shows a result (its JSON `text`) of `scenarioText` run in the browser or on the server
// (`source`: 'local' or 'server'); `extra` is said in the status line.
export function showResult(text, source, extra, scenarioText) {
  state.resultText = text;
  const result = JSON.parse(text);
  state.result = result;
  hook.result = result;
  hook.resultSource = source;
  if (state.view) state.view.free();
  state.view = new ResultView(text);
  const scrub = $('scrub');
  scrub.max = String(state.view.samples() - 1);
  scrub.value = scrub.max;
  drawPlots(null);
  if (state.resultSkeleton) state.resultSkeleton.free();
  try {
    state.resultSkeleton = new Skeleton(scenarioText);
  } catch (e) {
    state.resultSkeleton = null;
  }
  state.resultArms = result.arms && result.arms.length === 2 ? result.arms : null;
  fitView(state.resultSkeleton);
  scrubTo(state.view.samples() - 1, false);
  showSummary(result);
  showCaptions(result);
  if (state.resultArms) showInitialConfiguration(state.resultArms, `the ${source === 'local' ? 'browser' : 'server'} run`);
  $('download-json').disabled = false;
  $('download-csv').disabled = false;
  setProgress(1);
  setStatus(`${source === 'local' ? 'Browser' : 'Server'} run done: ${result.summary.steps} steps${extra ? `, ${extra}` : ''}. ${result.warnings.join(' ')}`);
  resultShown({ text, source, scenarioText }); // for the Labs view (labs.js)
}

// Canvases are drawn at their displayed size (CSS pixels), so that the plot's text
// keeps a readable size on a phone instead of being scaled down with the picture.
export function fitCanvas(c) {
  if (!c.dataset.aspect) c.dataset.aspect = String(c.height / c.width);
  const w = Math.max(280, Math.round(c.clientWidth || c.width));
  const h = Math.round(w * Number(c.dataset.aspect) * (w < 500 ? 1.3 : 1));
  if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  return c;
}

export function drawPlots(cursor) {
  if (!state.view) return;
  for (const [id, kind] of [['plot-abs', 'abs-errors'], ['plot-rel', 'rel-errors'], ['plot-hint', 'internal-forces'], ['plot-lyapunov', 'lyapunov']]) {
    state.view.draw(fitCanvas($(id)), kind, cursor);
  }
}

// Each plot's text alternative (its caption): what it shows and the final values.
export function showCaptions(r) {
  const s = r.series;
  if (!s || s.length === 0) return;
  const last = s[s.length - 1];
  const f = r.summary.final;
  const e = (x) => x.toExponential(3);
  const span = `t = ${fmt(s[0].t)} to ${fmt(last.t)} s, ${s.length} samples`;
  const peak = (key) => Math.max(...s.map((x) => x[key]));
  $('plot-abs-caption').textContent = `Absolute errors against time (${span}): position error |p_ad − p_a| `
    + `${e(last.abs_pos_err_norm)} m at the end (largest ${e(peak('abs_pos_err_norm'))} m), orientation error angle ${e(last.abs_ori_err_angle)} rad at the end (largest ${e(peak('abs_ori_err_angle'))} rad).`;
  $('plot-rel-caption').textContent = `Relative errors against time (${span}): position error |p_rd − p_r| `
    + `${e(last.rel_pos_err_norm)} m at the end (largest ${e(peak('rel_pos_err_norm'))} m), orientation error angle ${e(last.rel_ori_err_angle)} rad at the end (largest ${e(peak('rel_ori_err_angle'))} rad).`;
  const p = r.summary.prediction;
  const vec = (v) => `(${v.map((x) => x.toPrecision(4)).join(', ')})`;
  $('plot-hint-caption').textContent = `Internal forces and moments against time (${span}): at the end f_int = ${vec(f.h_int.slice(0, 3))} N, `
    + `μ_int = ${vec(f.h_int.slice(3))} N m${p ? `; predicted (${p.method.replace(/_/g, ' ')}) f_int = ${vec(p.h_int.slice(0, 3))} N, μ_int = ${vec(p.h_int.slice(3))} N m` : ''}.`;
  $('plot-lyapunov-caption').textContent = `The Lyapunov function V against time (${span}): from ${e(s[0].lyapunov)} J to ${e(last.lyapunov)} J at the end.`;
}

export function showSummary(r) {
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

// Each arm's initial configuration (given, or solved by inverse kinematics) with its
// joint names: `arms` is a result's `arms` (or Skeleton.arms()).
export function showInitialConfiguration(arms, what) {
  const source = (a) => (a.q0_source === 'inverse_kinematics' ? 'solved by inverse kinematics' : 'given');
  const tables = arms.map((a, i) => {
    const rows = a.q0.map((q0, k) => {
      const q = Math.abs(q0) < 5e-6 ? 0 : q0;
      const value = a.joint_types[k] === 'prismatic' ? `${q.toFixed(5)} m` : `${q.toFixed(5)} rad (${(q / DEG).toFixed(2)}°)`;
      return `<tr><td>${k + 1}</td><td class="joint-name">${escapeHtml(a.joint_names[k])}</td><td class="value">${value}</td></tr>`;
    }).join('');
    return `<table><caption>arm ${i + 1}: ${escapeHtml(a.model)}, ${a.n} joints, ${source(a)}</caption><tr><th>#</th><th>joint</th><th>q<sub>0</sub></th></tr>${rows}</table>`;
  });
  $('q0-summary').innerHTML = `<h2>Initial configuration q<sub>0</sub> of ${escapeHtml(what)}</h2><div class="q0-tables">${tables.join('')}</div>`;
}

export function scrubTo(i, redrawPlots = true) {
  if (!state.view) return;
  const s = state.view.state(i);
  const t = state.view.time(i);
  $('scrub-time').textContent = `t = ${t.toFixed(2)} s`;
  const sk = state.resultSkeleton;
  if (sk) {
    const n = Array.from(sk.dofs());
    const N = n[0] + n[1];
    if (s.length === N + 7) {
      if (!state.viewShowsResult) fitView(sk);
      drawView(sk, Array.from(s.slice(0, N)), { p: Array.from(s.slice(N, N + 3)), q: Array.from(s.slice(N + 3, N + 7)) });
      state.viewShowsResult = true;
    }
  }
  if (redrawPlots) drawPlots(t);
}

// The 3D view again (after a turn, a resize): the result's sample, or the scenario at t = 0.
export function redrawView() {
  if (state.viewShowsResult && state.view) scrubTo(Number($('scrub').value), false); else drawInitial();
}

// The series as CSV: joint columns q1..qN and tau1..tauN (N = n_1 + n_2, arm 1 first).
export function seriesCsv(r) {
  const axes = ['fx', 'fy', 'fz', 'mx', 'my', 'mz'];
  const N = r.arms && r.arms.length === 2 ? r.arms[0].n + r.arms[1].n : (r.series[0] ? r.series[0].q.length : 0);
  const head = ['t', ...Array.from({ length: N }, (_, i) => `q${i + 1}`), ...axes.map((a) => `h_int_${a}`), ...axes.map((a) => `h_ext_${a}`),
    'abs_pos_err_norm', 'abs_ori_err_angle', 'rel_pos_err_norm', 'rel_ori_err_angle', 'lyapunov', 'drift_position', 'drift_orientation',
    ...Array.from({ length: N }, (_, i) => `tau${i + 1}`)];
  const lines = [head.join(',')];
  for (const s of r.series) {
    lines.push([s.t, ...s.q, ...s.h_int, ...s.h_ext, s.abs_pos_err_norm, s.abs_ori_err_angle, s.rel_pos_err_norm, s.rel_ori_err_angle,
      s.lyapunov, s.constraint_drift.position, s.constraint_drift.orientation, ...s.tau].join(','));
  }
  return `${lines.join('\n')}\n`;
}

// The play button: plays the motion from the scrubbed sample (from the start once at the
// end) to the end, or pauses it.
export function togglePlay() {
  if (!state.view) return;
  state.playing = !state.playing;
  $('play').textContent = state.playing ? '⏸' : '▶';
  $('play').setAttribute('aria-label', state.playing ? 'pause the motion' : 'play the motion');
  const n = state.view.samples();
  if (Number($('scrub').value) >= n - 1) $('scrub').value = '0';
  const tick = () => {
    if (!state.playing || !state.view) return;
    const i = Math.min(n - 1, Number($('scrub').value) + Math.max(1, Math.round(n / 240)));
    $('scrub').value = String(i);
    scrubTo(i, i === n - 1);
    if (i < n - 1) requestAnimationFrame(tick);
    else { state.playing = false; $('play').textContent = '▶'; $('play').setAttribute('aria-label', 'play the motion'); }
  };
  requestAnimationFrame(tick);
}
