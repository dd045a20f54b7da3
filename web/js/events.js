// Events between the page's two views: the simulator (app.js) says when it has started and
// each result it shows; the Labs view (labs.js) listens.

const started = {};
// Resolves once the simulator view has started (its form is filled, the worker started).
export const simulatorReady = new Promise((resolve) => { started.resolve = resolve; });
export function simulatorStarted() { started.resolve(); }

const resultListeners = new Set();
// `fn({text, source, scenarioText})` for every result the simulator shows.
export function onResult(fn) { resultListeners.add(fn); }
export function resultShown(detail) {
  for (const fn of resultListeners) fn(detail);
}
