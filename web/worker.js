// Runs one simulation off the page's thread. Messages in: {scenario: JSON text}.
// Messages out: {progress: [t, duration]}, then {result: JSON text, wallMs} or {error}.
// Cancelling terminates the worker (the run is one synchronous call).
import init, { run } from './pkg/coopsim_sim.js';

const ready = init();

self.onmessage = async (e) => {
  await ready;
  const t0 = performance.now();
  try {
    const result = run(e.data.scenario, (t, d) => {
      self.postMessage({ progress: [t, d] });
      return true;
    });
    self.postMessage({ result, wallMs: performance.now() - t0 });
  } catch (err) {
    self.postMessage({ error: String(err && err.message ? err.message : err) });
  }
};
