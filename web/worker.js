// Runs simulations off the page's thread. Messages in: {id, scenario: JSON text}.
// Messages out: {id, progress: [t, duration]}, then {id, result: JSON text, wallMs} or
// {id, error}. Cancelling terminates the worker (a run is one synchronous call); the page
// keeps one worker alive between runs, so the engine's optimised code is reused.
import init, { run } from './pkg/coopsim_sim.js';

const ready = init();

self.onmessage = async (e) => {
  await ready;
  const { id, scenario } = e.data;
  const t0 = performance.now();
  try {
    const result = run(scenario, (t, d) => {
      self.postMessage({ id, progress: [t, d] });
      return true;
    });
    self.postMessage({ id, result, wallMs: performance.now() - t0 });
  } catch (err) {
    self.postMessage({ id, error: String(err && err.message ? err.message : err) });
  }
};
