// Runs of the edited scenario: in the browser (the simulator's worker, sim.js; progress,
// cancel) or on the server (submitted, followed over SSE, its result fetched).
import { $ } from './dom.js';
import { state } from './state.js';
import { hook } from './hook.js';
import * as sim from './sim.js';
import { setStatus, setProgress } from './messages.js';
import { check } from './form.js';
import { showResult } from './results.js';
import { submitAndFollow, problemText } from './server.js';

// The simulator's warm-up: a short run of the first preset.
export function warmUpWorker() {
  const warm = structuredClone(state.presets[0].scenario);
  warm.sim.duration = warm.sim.record_dt * 20;
  sim.setWarmUp({ scenario: JSON.stringify(warm) });
}

// Starts a local job (a run or a sweep): the page is busy until it ends; Cancel ends it.
export function startLocal(message) {
  const job = sim.start(message, (a, b) => setProgress(a / b));
  state.busy = true;
  state.localJob = job;
  $('cancel').disabled = false;
  setProgress(0);
  // Once it has ended (and was not cancelled), the page is ready for the next one.
  const ended = () => {
    if (state.localJob !== job) return false;
    state.localJob = null;
    state.busy = false;
    $('cancel').disabled = true;
    check();
    return true;
  };
  return { job, ended };
}

export function runLocal() {
  if (!check()) return;
  $('run-local').disabled = true;
  const scenarioText = JSON.stringify(state.scenario);
  const { job, ended } = startLocal({ scenario: scenarioText });
  setStatus('Running in the browser…');
  const started = performance.now();
  job.done.then((m) => {
    if (!ended()) return;
    showResult(m.result, 'local', `${(m.wallMs / 1000).toFixed(2)} s of simulation`, scenarioText);
    hook.timing = { simulateMs: m.wallMs, totalMs: performance.now() - started };
  }, (e) => {
    if (ended()) setStatus(`Browser run failed: ${e.message}`);
  });
}

export function cancelLocal() {
  const job = state.localJob;
  state.localJob = null;
  state.busy = false;
  $('cancel').disabled = true;
  if (job) sim.cancel(job);
  check();
  setProgress(0);
  setStatus('Cancelled.');
}

export async function runServer() {
  if (!check()) return;
  $('run-server').disabled = true;
  setProgress(0);
  const text = JSON.stringify(state.scenario);
  try {
    const job = await submitAndFollow({ scenario: JSON.parse(text), label: 'browser' });
    const r = await fetch(`v1/jobs/${job.id}/result`);
    if (!r.ok) throw new Error(await problemText(r));
    showResult(await r.text(), 'server', `job ${job.id}`, text);
  } catch (e) {
    setStatus(`Server run failed: ${e.message}`);
  } finally {
    check();
  }
}
