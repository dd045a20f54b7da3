// Jobs on the server: submitted over REST, followed over SSE, problem documents read.
import { setStatus, setProgress } from './messages.js';

export async function problemText(r) {
  return (await problemError(r)).message;
}

// A problem document as an Error whose `problems` are its [{field, problem}].
export async function problemError(r) {
  let p = null;
  try { p = await r.json(); } catch (e) { p = null; }
  if (p && p.errors && p.errors.length) return Object.assign(new Error(p.errors.map((e) => `${e.field}: ${e.problem}`).join('\n')), { problems: p.errors });
  return new Error((p && (p.detail || p.title)) || `HTTP ${r.status}`);
}

// Submits a job and follows it over SSE; resolves with the finished job.
export async function submitAndFollow(body) {
  let r;
  try {
    r = await fetch('v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(body) });
  } catch (e) {
    throw new Error('no coopsim server answers here (serve the page with `coopsim serve` to run on the server)');
  }
  if (r.status !== 202) throw await problemError(r);
  const job = await r.json();
  setStatus(`Job ${job.id} queued on the server…`);
  return followJob(job.id);
}

// Following a job's event stream. After a dropped connection the browser reconnects by
// itself (readyState CONNECTING); after an HTTP error or a wrong content type it closes
// the stream (CLOSED), and the page opens a new one, waiting longer each time. A job's
// stream starts with its current state (its progress, or its final status when it has
// ended), so nothing is lost in between. Without a connection for SSE_GIVE_UP_MS the page
// stops following and says so (the job itself goes on on the server).
export const SSE_RETRY_FIRST_MS = 500;
export const SSE_RETRY_MAX_MS = 4000;
// Long enough for a server restart, short enough that a user is not left waiting.
export const SSE_GIVE_UP_MS = 20000;

export function followJob(id) {
  return new Promise((resolve, reject) => {
    let es = null;
    let retryMs = SSE_RETRY_FIRST_MS;
    let retryTimer = null;
    let giveUpTimer = null;
    let done = false;
    const stop = () => {
      done = true;
      clearTimeout(retryTimer);
      clearTimeout(giveUpTimer);
      if (es) es.close();
    };
    const giveUp = () => {
      stop();
      reject(new Error(`lost the event stream of job ${id}: no connection for ${SSE_GIVE_UP_MS / 1000} s. `
        + `The job may still be running on the server: its status is at v1/jobs/${id}`));
    };
    const connect = () => {
      retryTimer = null;
      es = new EventSource(`v1/jobs/${id}/events`);
      es.onopen = () => {
        retryMs = SSE_RETRY_FIRST_MS;
        clearTimeout(giveUpTimer);
        giveUpTimer = null;
      };
      es.addEventListener('progress', (e) => {
        const p = JSON.parse(e.data);
        setProgress(p.fraction);
        setStatus(`Job ${id} running on the server: ${(100 * p.fraction).toFixed(0)} %`);
      });
      es.addEventListener('status', (e) => {
        stop();
        const j = JSON.parse(e.data);
        if (j.status === 'succeeded') resolve(j);
        else reject(new Error(`job ${j.id} ${j.status}${j.error ? `: ${j.error.message}` : ''}`));
      });
      es.onerror = () => {
        if (done) return;
        if (giveUpTimer === null) giveUpTimer = setTimeout(giveUp, SSE_GIVE_UP_MS);
        setStatus(`Job ${id}: the event stream was interrupted, reconnecting…`);
        if (es.readyState === EventSource.CLOSED && retryTimer === null) {
          retryTimer = setTimeout(connect, retryMs);
          retryMs = Math.min(2 * retryMs, SSE_RETRY_MAX_MS);
        }
      };
    };
    connect();
  });
}
