// Runs simulations off the page's thread. Messages in: {id, scenario: JSON text} (a run,
// from app.js), {id, sweep: JSON text, maxRuns} (a sweep job's body, from app.js: its runs
// in SIMD batches, by the sweep module) or {id, labAnswers: {lab, seed}} (a lab variant's answers, from
// labs.js; `seed` is decimal text). Messages out: {id, progress: [t, duration]} for a
// run, {id, progress: [runs done, runs]} for a sweep or {id, progress: [fraction, step]}
// for answers, then {id, result: JSON text, wallMs}, {id, sweepResult: JSON text,
// wallMs}, {id, answers: JSON text, wallMs} or {id, error}. Cancelling terminates the worker (each
// job is one synchronous call); the pages keep a worker alive between jobs, so the
// engine's optimised code is reused.
import init, { run, lab_answers } from './pkg/coopsim_sim.js';

const ready = init();
// The sweep module (the batch lanes, a module of its own so that the page's stays
// small), loaded at the first sweep.
let sweepModule = null;
const loadSweepModule = () => (sweepModule ??= import('./pkg/sweep/coopsim_sim.js').then(async (m) => {
  await m.default();
  return m;
}).catch((err) => {
  sweepModule = null; // a failed download is tried again at the next sweep
  throw err;
}));

self.onmessage = async (e) => {
  await ready;
  const { id, scenario, sweep, maxRuns, labAnswers } = e.data;
  const t0 = performance.now();
  const progress = (a, b) => {
    self.postMessage({ id, progress: [a, b] });
    return true;
  };
  try {
    if (sweep) {
      const { run_sweep } = await loadSweepModule();
      const sweepResult = run_sweep(sweep, maxRuns, 0, progress);
      self.postMessage({ id, sweepResult, wallMs: performance.now() - t0 });
    } else if (labAnswers) {
      const answers = lab_answers(labAnswers.lab, labAnswers.seed, progress);
      self.postMessage({ id, answers, wallMs: performance.now() - t0 });
    } else {
      const result = run(scenario, progress);
      self.postMessage({ id, result, wallMs: performance.now() - t0 });
    }
  } catch (err) {
    self.postMessage({ id, error: String(err && err.message ? err.message : err) });
  }
};
