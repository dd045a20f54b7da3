// Runs simulations off the page's thread. Messages in: {id, scenario: JSON text} (a run,
// from app.js) or {id, labAnswers: {lab, seed}} (a lab variant's answers, from labs.js;
// `seed` is decimal text). Messages out: {id, progress: [t, duration]} for a run or
// {id, progress: [fraction, step]} for answers, then {id, result: JSON text, wallMs},
// {id, answers: JSON text, wallMs} or {id, error}. Cancelling terminates the worker (each
// job is one synchronous call); the pages keep a worker alive between jobs, so the
// engine's optimised code is reused.
import init, { run, lab_answers } from './pkg/coopsim_sim.js';

const ready = init();

self.onmessage = async (e) => {
  await ready;
  const { id, scenario, labAnswers } = e.data;
  const t0 = performance.now();
  const progress = (a, b) => {
    self.postMessage({ id, progress: [a, b] });
    return true;
  };
  try {
    if (labAnswers) {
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
