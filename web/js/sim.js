// The simulator: the page's one Web Worker (worker.js, the wasm engine), shared by the
// simulator view (runs and sweeps, app.js) and the Labs view (a variant's answers,
// labs.js). Jobs run one at a time, in the order they are started:
//
//   const job = start({scenario: text} | {sweep: text, maxRuns} | {labAnswers: {lab, seed}}, onProgress);
//   job.done  // resolves with the worker's answer ({result | sweepResult | answers, wallMs});
//             // rejects with an Error: the simulation's message, or with `workerFailed`
//             // (the worker itself failed) or `cancelled` (cancel(job)) set
//
// A job is one synchronous call in the worker, so cancelling the running job terminates
// the worker and starts a new one for the jobs after it; a job still waiting is only
// dropped. The worker is kept between jobs so that the engine's optimised code is reused,
// and every new worker first runs the warm-up (setWarmUp): the first call runs about
// 1.6x slower while the engine tiers up.

const worker = {
  current: null, // the Worker
  warmUp: null, // the message every new worker gets first
  running: null, // the job in the worker
  waiting: [], // the jobs after it, in order
  nextId: 1,
};

// The message posted to every new worker before its first job (a short run).
export function setWarmUp(message) {
  worker.warmUp = message;
  if (!worker.current) spawn();
}

function spawn() {
  const w = new Worker(new URL('../worker.js', import.meta.url), { type: 'module' });
  w.onmessage = (e) => onMessage(w, e.data);
  w.onerror = (e) => {
    if (w !== worker.current) return;
    stop();
    finish(worker.running, null, Object.assign(new Error(e.message), { workerFailed: true }));
  };
  worker.current = w;
  if (worker.warmUp) w.postMessage({ ...worker.warmUp, id: 'warm-up' });
  return w;
}

function stop() {
  if (worker.current) worker.current.terminate();
  worker.current = null;
}

function onMessage(w, m) {
  const job = worker.running;
  if (w !== worker.current || !job || m.id !== job.id) return; // the warm-up, or a cancelled job
  if (m.progress) {
    job.onProgress(m.progress[0], m.progress[1]);
    return;
  }
  if (m.error !== undefined) finish(job, null, new Error(m.error));
  else finish(job, m, null);
}

// Ends `job` (the running one) and starts the next.
function finish(job, answer, error) {
  if (!job) return;
  worker.running = null;
  next();
  if (error) job.reject(error); else job.resolve(answer);
}

function next() {
  if (worker.running || worker.waiting.length === 0) return;
  const job = worker.waiting.shift();
  worker.running = job;
  (worker.current || spawn()).postMessage({ ...job.message, id: job.id });
}

// Starts (or queues) a job; `onProgress(a, b)` gets the worker's progress messages.
export function start(message, onProgress = () => {}) {
  const job = { id: worker.nextId++, message, onProgress };
  job.done = new Promise((resolve, reject) => { job.resolve = resolve; job.reject = reject; });
  worker.waiting.push(job);
  next();
  return job;
}

// Cancels `job`: its `done` rejects with `cancelled`. The running job takes the worker
// with it (a new one starts at once, warmed up, for the jobs after it).
export function cancel(job) {
  const cancelled = Object.assign(new Error('cancelled'), { cancelled: true });
  const k = worker.waiting.indexOf(job);
  if (k >= 0) {
    worker.waiting.splice(k, 1);
    job.reject(cancelled);
  } else if (worker.running === job) {
    stop();
    spawn();
    finish(job, null, cancelled);
  }
}

// A fresh worker for what follows (after an error that may have been a trap in the
// module): the running job, if any, starts again in it.
export function restart() {
  stop();
  spawn();
  if (worker.running) worker.current.postMessage({ ...worker.running.message, id: worker.running.id });
}
