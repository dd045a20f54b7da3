//! Dispatch: the loop that holds a free worker and claims an item, the heartbeat that
//! renews this instance's leases and carries progress and cancel requests, and the life
//! of one claimed item from its start to the write of its end (or its release at a
//! shutdown).

use super::{
    CANCEL_FAILED, CANCEL_SHUTDOWN, CANCEL_USER, JobSpec, LiveJob, Manager, internal, lock,
    panic_message,
};
use crate::store::retry;
use crate::store::{Claimed, JobRecord, JobStore, Outcome, Started, StoreError};
use crate::time::now_ms;
use coopsim_api::{JobStatus, Progress};
use futures_util::FutureExt;
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tokio::sync::OwnedSemaphorePermit;

impl Manager {
    /// Holds a free worker, then claims an item; sleeps when there is none until work
    /// is queued (here or, through the store's wake-ups, elsewhere) or half a lease has
    /// passed (expired leases of dead instances are taken over then).
    pub(super) async fn dispatch(self: Arc<Self>) {
        let mut shutdown = self.shutdown_tx.subscribe();
        let lease = self.limits.lease();
        let idle_wait = Duration::from_millis((lease / 2).max(50) as u64);
        let mut backoff = retry::Backoff::new();
        loop {
            let permit = tokio::select! {
                p = self.permits.clone().acquire_owned() => match p {
                    Ok(p) => p,
                    Err(_) => return,
                },
                _ = shutdown.changed() => return,
            };
            if self.is_shutting_down() {
                return;
            }
            let owner = self.instance.clone();
            let claimed = self
                .store_once(Arc::new(move |store: &dyn JobStore| {
                    store.claim(&owner, now_ms(), lease)
                }))
                .await;
            let wait = match claimed {
                Ok(Some(item)) => {
                    backoff = retry::Backoff::new();
                    self.active_tasks.fetch_add(1, Ordering::SeqCst);
                    lock(&self.held).insert((item.job, item.index));
                    let m = self.clone();
                    tokio::spawn(async move {
                        m.clone().run_item(item, permit).await;
                        lock(&m.held).remove(&(item.job, item.index));
                        if m.active_tasks.fetch_sub(1, Ordering::SeqCst) == 1 {
                            m.idle.notify_waiters();
                        }
                    });
                    continue;
                }
                Ok(None) => {
                    backoff = retry::Backoff::new();
                    idle_wait
                }
                Err(e) => {
                    let wait = backoff.next_wait();
                    if backoff.failures == 1 || !e.is_transient() {
                        tracing::error!(error = %e, "cannot claim work; trying again");
                    }
                    wait
                }
            };
            drop(permit);
            tokio::select! {
                _ = self.wake.notified() => {}
                _ = tokio::time::sleep(wait) => {}
                _ = shutdown.changed() => return,
            }
        }
    }

    /// Every [`Limits::heartbeat`]: renews this instance's leases, records the progress
    /// of the jobs running here, stops the ones cancelled (or deleted, or ended) through
    /// another instance, and ends the live entries of jobs that ended elsewhere.
    pub(super) async fn heartbeat(self: Arc<Self>) {
        let mut shutdown = self.shutdown_tx.subscribe();
        let period = self.limits.heartbeat();
        let lease = self.limits.lease();
        loop {
            tokio::select! {
                _ = tokio::time::sleep(period) => {}
                _ = shutdown.changed() => return,
            }
            let lives: Vec<(u64, Arc<LiveJob>)> = lock(&self.live)
                .iter()
                .map(|(id, l)| (*id, l.clone()))
                .collect();
            if lives.is_empty() && self.leases_held() == 0 {
                continue;
            }
            let progress: Vec<(u64, Progress)> = lives
                .iter()
                .filter(|(_, l)| l.running_here())
                .map(|(id, l)| (*id, l.progress()))
                .collect();
            let follow: Vec<u64> = lives.iter().map(|(id, _)| *id).collect();
            let owner = self.instance.clone();
            let beat = self
                .with_store(move |store| {
                    let states = store.heartbeat(&owner, now_ms(), lease, &progress, &follow)?;
                    // The final records of jobs that ended elsewhere.
                    let mut ended = Vec::new();
                    for st in &states {
                        if st.status.is_some_and(|s| s.is_terminal())
                            && let Some(rec) = store.get(st.id)?
                        {
                            ended.push(rec);
                        }
                    }
                    Ok((states, ended))
                })
                .await;
            let (states, ended) = match beat {
                Ok(b) => b,
                Err(e) => {
                    tracing::warn!(error = %e, "heartbeat failed; the leases expire unless the next one succeeds");
                    continue;
                }
            };
            for st in states {
                let Some(live) = lives.iter().find(|(id, _)| *id == st.id).map(|(_, l)| l) else {
                    continue;
                };
                let gone_or_ended = st.status.is_none_or(|s| s.is_terminal());
                if live.running_here() {
                    if st.cancel_requested || gone_or_ended {
                        live.stop(CANCEL_USER);
                    }
                } else if st.status.is_none() {
                    lock(&self.live).remove(&st.id);
                } else if let Some(rec) = ended.iter().find(|r| r.id == st.id) {
                    self.end_job(rec.clone());
                }
            }
        }
    }

    /// Runs one work item to its end; whatever fails on the way (even a panic in this
    /// code) ends the job `failed` with the reason.
    pub(super) async fn run_item(self: Arc<Self>, item: Claimed, permit: OwnedSemaphorePermit) {
        let run = AssertUnwindSafe(self.clone().run_item_inner(item, permit)).catch_unwind();
        if let Err(p) = run.await {
            let why = format!("the job runner failed: {}", panic_message(p));
            self.fail_job(item.job, internal(why)).await;
        }
    }

    /// A store failure `what` of job `id` that ends it: a permanent one fails it; a
    /// transient one is left only at a shutdown (the work runs again after its lease).
    pub(super) async fn store_failed(&self, id: u64, what: &str, e: StoreError) {
        if e.is_transient() {
            tracing::warn!(job = id, error = %e, "{what} at shutdown; the work runs again");
        } else {
            self.fail_job(id, internal(format!("{what}: {e}"))).await;
        }
    }

    /// Gives an item back to the store (a shutdown interrupted it).
    pub(super) async fn release(&self, item: Claimed) {
        let owner = self.instance.clone();
        if let Err(e) = self
            .persist("giving work back", move |store| {
                store.release(&item, &owner)
            })
            .await
        {
            tracing::error!(job = item.job, error = %e, "cannot give the work back; it is taken over when its lease expires");
        }
    }

    pub(super) async fn run_item_inner(
        self: Arc<Self>,
        item: Claimed,
        permit: OwnedSemaphorePermit,
    ) {
        let id = item.job;
        if item.took_over {
            self.metrics.takeovers.inc();
            tracing::warn!(
                job = id,
                run = item.index,
                "lease taken over from an instance that stopped renewing it"
            );
        }
        let max_attempts = self.limits.max_attempts;
        let (rec, spec) = match self
            .persist("a job's start", move |store| {
                store.start(&item, now_ms(), max_attempts)
            })
            .await
        {
            Ok(Started::Running { record, spec }) => (record, spec),
            Ok(Started::GaveUp(rec)) => {
                tracing::warn!(job = id, attempts = rec.attempts, "job given up");
                self.end_job(rec);
                return;
            }
            Ok(Started::NotQueued) => return, // cancelled or deleted meanwhile
            Err(e) => {
                self.store_failed(id, "the job could not start", e).await;
                self.release(item).await;
                return;
            }
        };
        let live = {
            let mut map = lock(&self.live);
            map.entry(id)
                .or_insert_with(|| LiveJob::new(rec.clone()))
                .clone()
        };
        live.items.fetch_add(1, Ordering::SeqCst);
        *lock(&live.record) = rec.clone();
        if rec.status == JobStatus::Running && live.cancel.load(Ordering::SeqCst) == CANCEL_SHUTDOWN
        {
            live.items.fetch_sub(1, Ordering::SeqCst);
            self.release(item).await;
            return;
        }
        tracing::debug!(
            job = id,
            run = item.index,
            attempt = item.attempts,
            "work item started"
        );
        match serde_json::from_str::<JobSpec>(&spec) {
            Ok(JobSpec::Run { scenario }) => {
                tracing::info!(job = id, attempt = rec.attempts, "job started");
                let started = Instant::now();
                let (outcome, progress) = self.run_single(*scenario, &live, permit).await;
                live.items.fetch_sub(1, Ordering::SeqCst);
                self.end_item(item, rec, &live, outcome, progress, started)
                    .await;
            }
            Ok(JobSpec::Sweep { sweep }) => {
                self.run_sweep_item(item, rec, sweep, &live, permit).await;
                live.items.fetch_sub(1, Ordering::SeqCst);
            }
            Ok(JobSpec::Class { class }) => {
                // One work item: its students spread over this instance's workers.
                tracing::info!(job = id, attempt = rec.attempts, "class job started");
                let started = Instant::now();
                let (outcome, progress) = self.run_class(id, class, &live, permit).await;
                live.items.fetch_sub(1, Ordering::SeqCst);
                self.end_item(item, rec, &live, outcome, progress, started)
                    .await;
            }
            Err(e) => {
                live.items.fetch_sub(1, Ordering::SeqCst);
                let progress = rec.progress;
                let outcome = Outcome::Failed {
                    error: internal(format!("stored job spec unreadable: {e}")),
                };
                self.end_item(item, rec, &live, outcome, progress, Instant::now())
                    .await;
            }
        }
    }

    /// Records how a job ended (single runs, a cancelled or failed sweep, the sweep's
    /// last row): gives the item back on a shutdown, else writes the outcome.
    pub(super) async fn end_item(
        &self,
        item: Claimed,
        rec: JobRecord,
        live: &Arc<LiveJob>,
        outcome: Outcome,
        progress: Progress,
        started: Instant,
    ) {
        let id = item.job;
        let flag = live.cancel.load(Ordering::SeqCst);
        if flag == CANCEL_SHUTDOWN {
            tracing::info!(job = id, "job interrupted by shutdown: re-queued");
            self.release(item).await;
            if !live.running_here() {
                lock(&self.live).remove(&id);
            }
            return;
        }
        if flag == CANCEL_FAILED && !matches!(outcome, Outcome::Failed { .. }) {
            // The run that could not be stored has ended the job; this item goes back
            // (nothing if the job's failure was recorded: its items are gone).
            self.release(item).await;
            return;
        }
        let outcome = if flag == CANCEL_USER {
            Outcome::Cancelled
        } else {
            outcome
        };
        let status = outcome.status();
        let error = match &outcome {
            Outcome::Failed { error } => Some(error.clone()),
            _ => None,
        };
        let end_ms = now_ms();
        let written = self
            .persist("a job's end", move |store| {
                store.finish(id, outcome.clone(), &progress, end_ms)
            })
            .await;
        match written {
            Ok(true) => {
                tracing::info!(
                    job = id,
                    status = status.as_str(),
                    wall_s = started.elapsed().as_secs_f64(),
                    "job finished"
                );
                self.metrics.jobs_finished.inc();
                let mut end = rec;
                end.status = status;
                end.error = error;
                end.finished_ms = Some(end_ms);
                end.progress = progress;
                self.end_job(end);
            }
            Ok(false) => {
                // Deleted, or ended by another instance (its heartbeat ends the streams).
                if !live.running_here() && self.get(id).await.ok().flatten().is_none() {
                    lock(&self.live).remove(&id);
                }
            }
            Err(e) => {
                let what = if status == JobStatus::Succeeded {
                    "the result could not be stored"
                } else {
                    "the end of the job could not be stored"
                };
                self.store_failed(id, what, e).await;
            }
        }
    }
}
