//! A job's Server-Sent Events (`GET /v1/jobs/{id}/events`): its progress while it runs,
//! here or on another instance, then its end.

use super::{ApiResult, AppState, job_view, load, parse_id};
use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use coopsim_api::{Job, Problem, Progress};
use std::convert::Infallible;
use std::time::Duration;

fn event(kind: &str, data: &impl serde::Serialize) -> Event {
    let e = Event::default().event(kind);
    match serde_json::to_string(data) {
        Ok(text) => e.data(text),
        Err(err) => e.data(format!("{{\"error\": {:?}}}", err.to_string())),
    }
}

/// How often an event stream reads the job's record from the store (a job running on
/// another instance: its progress there, at least every second, and its end).
const STORE_POLL: Duration = Duration::from_millis(250);

/// Whether `p`, read from the store, may follow `last` on a stream: it differs and is not
/// behind it (phase, fraction, runs done), so that a stream's progress never goes back. A
/// store read that started before the job ended here can return the record as it was
/// (the last heartbeat's progress) after the stream has sent a later progress from the
/// live state; a job that another instance restarts from the beginning shows its
/// earlier progress until it passes it.
fn ahead_of(p: &Progress, last: &Progress) -> bool {
    p != last
        && p.phase >= last.phase
        && p.fraction >= last.fraction
        && p.runs_done >= last.runs_done
}

/// Server-Sent Events: `progress` events (data: Progress JSON) while the job runs, then
/// one `status` event (data: the Job) when it has ended, however it ended.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(("id" = u64, Path, description = "Job id", minimum = 1, maximum = 9223372036854775807_u64)),
    responses(
        (status = 200, description = "An event stream", body = String, content_type = "text/event-stream"),
        (status = 400, description = "Bad id", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn job_events(
    State(s): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<Sse<impl futures_util::Stream<Item = Result<Event, Infallible>>>> {
    let id = parse_id(&id)?;
    let m = s.manager.clone();
    // Subscribe before reading the record: an end published in between is not missed.
    let rx = m.follow(id);
    let rec = load(&m, id).await?;
    let rx = if rec.status.is_terminal() { None } else { rx };
    let first = job_view(&m, rec);
    enum Phase {
        Start(Box<Job>),
        Follow,
        Done,
    }
    let shutdown = m.shutdown_signal();
    let last = first.progress;
    let stream = futures_util::stream::unfold(
        (Phase::Start(Box::new(first)), rx, shutdown, m, last),
        move |(phase, mut rx, mut shutdown, m, mut last)| async move {
            match phase {
                Phase::Done => None,
                Phase::Start(job) => {
                    if job.status.is_terminal() {
                        let ev = event("status", &*job);
                        return Some((Ok(ev), (Phase::Done, rx, shutdown, m, last)));
                    }
                    let ev = event("progress", &job.progress);
                    Some((Ok(ev), (Phase::Follow, rx, shutdown, m, last)))
                }
                Phase::Follow => loop {
                    // The job's live state when it runs here (or was submitted here);
                    // the store, written by the instance running it, in any case.
                    let watched = async {
                        match rx.as_mut() {
                            Some(r) => r.changed().await.is_ok(),
                            None => std::future::pending().await,
                        }
                    };
                    tokio::select! {
                        open = watched => {
                            if !open {
                                rx = None; // dropped without an end: read the store
                                continue;
                            }
                            let Some(st) = rx.as_mut().map(|r| r.borrow_and_update().clone()) else {
                                continue;
                            };
                            if let Some(rec) = st.end {
                                let job = job_view(&m, (*rec).clone());
                                return Some((Ok(event("status", &job)), (Phase::Done, None, shutdown, m, last)));
                            }
                            last = st.progress;
                            return Some((Ok(event("progress", &st.progress)), (Phase::Follow, rx, shutdown, m, last)));
                        }
                        _ = tokio::time::sleep(STORE_POLL) => {
                            if rx.is_none() {
                                rx = m.follow(id);
                            }
                            let rec = m.get(id).await.ok()?;
                            let Some(rec) = rec else {
                                return None; // deleted
                            };
                            if rec.status.is_terminal() {
                                let job = job_view(&m, rec);
                                return Some((Ok(event("status", &job)), (Phase::Done, None, shutdown, m, last)));
                            }
                            if m.live_progress(id).is_none() && ahead_of(&rec.progress, &last) {
                                last = rec.progress;
                                return Some((Ok(event("progress", &rec.progress)), (Phase::Follow, rx, shutdown, m, last)));
                            }
                        }
                        _ = shutdown.changed() => return None,
                    }
                },
            }
        },
    );
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use coopsim_api::JobPhase;

    fn at(phase: JobPhase, fraction: f64, runs_done: u32) -> Progress {
        Progress {
            phase,
            fraction,
            simulated_time: 40.0 * fraction,
            simulated_duration: 40.0,
            runs_done,
            runs_total: 1,
        }
    }

    /// Regression (a CI run): a stream sent the live progress 1.0, then a store read that
    /// had started before the job ended returned its last heartbeat's 0.64, and the stream
    /// sent it: "progress went back".
    #[test]
    fn a_store_progress_behind_the_last_one_sent_is_not_sent() {
        let done = at(JobPhase::Done, 1.0, 1);
        let stale = at(JobPhase::Running, 0.6424, 0);
        assert!(!ahead_of(&stale, &done));
        assert!(
            !ahead_of(&at(JobPhase::Running, 1.0, 0), &done),
            "phase back"
        );
        assert!(!ahead_of(&done, &done), "the same progress again");
        assert!(ahead_of(&stale, &at(JobPhase::Running, 0.5, 0)));
        assert!(ahead_of(
            &at(JobPhase::Running, 0.0, 0),
            &at(JobPhase::Resolving, 0.0, 0)
        ));
        assert!(ahead_of(&done, &stale));
    }
}
