// The sweep panel: one or two parameters with their values (checked at the fields), run in
// the browser's worker (small sweeps, in SIMD batches) or on the server, and plotted
// against the parameter picked.
import { draw_sweep_plot } from '../pkg/coopsim_sim.js';
import { $ } from './dom.js';
import { state, LOCAL_MAX_SWEEP_RUNS, LOCAL_MAX_SWEEP_STEPS } from './state.js';
import { hook } from './hook.js';
import * as sim from './sim.js';
import { fmt } from './format.js';
import { setStatus, showFieldError, unmarkInvalid } from './messages.js';
import { check } from './form.js';
import { fitCanvas } from './results.js';
import { submitAndFollow, problemText } from './server.js';
import { startLocal } from './runs.js';

// A sweep's values: decimal numbers separated by commas or spaces. An empty entry (two
// commas in a row), a word or a number out of range is refused with its position.
const DECIMAL = /^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$/;
export function parseSweepValues(text) {
  const t = text.trim();
  if (t === '') return { error: 'give at least one value (numbers separated by commas)' };
  const parts = t.split(/\s*[,;]\s*|\s+/);
  const values = [];
  for (const [k, part] of parts.entries()) {
    if (part === '') return { error: `value ${k + 1} is empty (two commas in a row, or a comma at an end)` };
    const x = Number(part);
    if (!DECIMAL.test(part) || !Number.isFinite(x)) return { error: `value ${k + 1}, "${part}", is not a number` };
    values.push(x);
  }
  return { values };
}

// The sweep's axes from its panel, each field's problem shown at the field; null when
// one is wrong.
export function sweepGrid() {
  clearSweepErrors();
  const axes = [];
  let ok = true;
  for (const [pathId, valuesId, optional] of [['sweep-path', 'sweep-values', false], ['sweep-path-2', 'sweep-values-2', true]]) {
    const path = $(pathId).value.trim();
    const text = $(valuesId).value;
    if (optional && path === '' && text.trim() === '') continue;
    if (!path.startsWith('/')) {
      showFieldError($(pathId), path === '' ? 'give the parameter as a JSON pointer, e.g. /controller/sigma/0' : `"${path}" is not a JSON pointer: it starts with /`);
      ok = false;
    } else if (axes.some((a) => a.path === path)) {
      showFieldError($(pathId), `${path} is already the first parameter`);
      ok = false;
    }
    const parsed = parseSweepValues(text);
    if (parsed.error) { showFieldError($(valuesId), parsed.error); ok = false; }
    axes.push({ path, values: parsed.values });
  }
  return ok ? axes : null;
}

export function clearSweepErrors() {
  document.querySelectorAll('#sweep-panel .field-error').forEach((e) => e.remove());
  document.querySelectorAll('#sweep-panel [aria-invalid]').forEach(unmarkInvalid);
}

// The sweep's plot against the parameter picked under "plot against", and its caption:
// the plotted points as text.
export function drawSweep() {
  const r = state.sweep;
  if (!r) return;
  const against = $('sweep-against');
  const parameter = Math.min(Number(against.value) || 0, r.parameters.length - 1);
  const quantity = $('sweep-quantity').value;
  draw_sweep_plot(fitCanvas($('plot-sweep')), JSON.stringify(r), parameter, quantity);
  const value = (summary) => {
    const m = quantity.match(/^h_int_(\d)$/);
    return m ? summary.h_int[Number(m[1])] : summary[quantity];
  };
  const rows = r.rows.filter((row) => row.summary).sort((a, b) => a.values[parameter] - b.values[parameter]);
  const points = rows.map((row) => [row.values[parameter], value(row.summary)]);
  const failed = r.rows.length - points.length;
  hook.sweepPlot = { parameter, path: r.parameters[parameter], quantity, points };
  // Each point with the other parameters' values, so that the text tells the runs apart.
  const others = (row) => r.parameters.map((p, k) => (k === parameter ? null : `${p} = ${fmt(row.values[k])}`)).filter(Boolean).join(', ');
  $('plot-sweep-caption').textContent = `${quantity} against ${r.parameters[parameter]} (${points.length} runs${failed ? `, ${failed} failed` : ''}): `
    + rows.map((row, k) => `${fmt(points[k][0])}${r.parameters.length > 1 ? ` (${others(row)})` : ''} → ${points[k][1].toPrecision(4)}`).join('; ');
}

// The "plot against" picker lists the sweep's parameters.
export function fillSweepAgainst(parameters) {
  const sel = $('sweep-against');
  const keep = Number(sel.value) || 0;
  sel.replaceChildren(...parameters.map((p, k) => { const o = document.createElement('option'); o.value = String(k); o.textContent = p; return o; }));
  sel.value = String(Math.min(keep, parameters.length - 1));
}

// A finished sweep's table: plotted, with `what` and its counts in the status line.
export function showSweep(table, what) {
  state.sweep = table;
  hook.sweep = table;
  fillSweepAgainst(table.parameters);
  drawSweep();
  setStatus(`${what}: ${table.succeeded} of ${table.runs} runs succeeded.`);
}

// The objections to a sweep (the server's problem document, or the browser's) go to the
// fields of the grid axis they name; the status line says `what` and why.
export function showSweepProblems(e, what) {
  for (const p of e.problems || []) {
    const m = p.field.match(/^\/sweep\/grid\/([01])\/(path|values)/);
    if (m) showFieldError($(`sweep-${m[2]}${m[1] === '1' ? '-2' : ''}`), p.problem);
  }
  setStatus(`${what}: ${e.message}`);
}

// A browser sweep's error (the wasm binding's message; `{"problems": [...]}` for a sweep
// that does not plan) as an Error with its `problems`.
export function sweepError(message) {
  try {
    const problems = JSON.parse(message).problems;
    if (Array.isArray(problems)) {
      const err = new Error(problems.map((p) => `${p.field}: ${p.problem}`).join('; '));
      err.problems = problems;
      return err;
    }
  } catch { /* a plain message */ }
  return new Error(message);
}

export async function runSweep() {
  if (!check()) return;
  const grid = sweepGrid();
  if (!grid) { setStatus('The sweep is not submitted: see the messages at its fields.'); return; }
  $('run-sweep').disabled = true;
  try {
    const job = await submitAndFollow({ sweep: { base: { scenario: state.scenario }, grid }, label: 'browser sweep' });
    const r = await fetch(`v1/jobs/${job.id}/result`);
    if (!r.ok) throw new Error(await problemText(r));
    showSweep(JSON.parse(await r.text()), `Sweep job ${job.id} done`);
  } catch (e) {
    showSweepProblems(e, 'Sweep failed');
  } finally {
    $('run-sweep').disabled = false;
  }
}

// A small sweep runs in the browser's worker, in SIMD batches, with the same table as
// the server's; a larger one is left to the server.
export function runSweepLocal() {
  if (!check() || state.busy) return;
  const grid = sweepGrid();
  if (!grid) { setStatus('The sweep is not run: see the messages at its fields.'); return; }
  const runs = grid.reduce((n, a) => n * a.values.length, 1);
  // At most the longest duration over the smallest step, when an axis sweeps them.
  const axis = (path, fallback, pick) => {
    const a = grid.find((g) => g.path === path);
    return a ? pick(...a.values) : fallback;
  };
  const duration = axis('/sim/duration', state.scenario.sim.duration, Math.max);
  const dt = axis('/sim/dt', state.scenario.sim.dt, Math.min);
  const steps = runs * Math.round(duration / dt);
  // (A step of zero or less is left to the planner, which names its field.)
  if (runs > LOCAL_MAX_SWEEP_RUNS || (dt > 0 && steps > LOCAL_MAX_SWEEP_STEPS)) {
    setStatus(`This sweep has ${runs} runs and ${steps} steps in all (more than ${LOCAL_MAX_SWEEP_RUNS} runs or ${LOCAL_MAX_SWEEP_STEPS} steps, a few seconds in the browser): use "Run sweep on server".`);
    return;
  }
  $('run-local').disabled = true;
  $('run-sweep-local').disabled = true;
  const sweep = JSON.stringify({ sweep: { base: { scenario: state.scenario }, grid } });
  const { job, ended } = startLocal({ sweep, maxRuns: LOCAL_MAX_SWEEP_RUNS });
  setStatus(`Running ${runs} runs in the browser…`);
  job.done.then((m) => {
    if (ended()) showSweep(JSON.parse(m.sweepResult), `Browser sweep done in ${(m.wallMs / 1000).toFixed(2)} s`);
  }, (e) => {
    if (!ended()) return;
    if (e.workerFailed) { setStatus(`Browser run failed: ${e.message}`); return; }
    // A fresh worker for what follows (an error may have been a trap in the module).
    sim.restart();
    showSweepProblems(sweepError(e.message), 'Browser sweep failed');
  });
}
