//! The job manager: a FIFO queue of persisted jobs, a dispatcher, and simulations on
//! a fixed pool of simulation threads ([`crate::pool`]; a semaphore with one permit per
//! worker; the async executor never runs a simulation, a store call or a parse of a
//! stored result). Runs of a sweep take one permit each, so they spread over all workers.
//!
//! Life of a job: submitted (`queued`, persisted first), started (`running`, attempt
//! counted), finished (`succeeded | failed | cancelled`, with the result in the same
//! write). Any failure after acceptance (the job cannot start, its result cannot be
//! stored, the runner panics) ends it `failed` with the reason, and every event stream
//! following it receives that final status. A shutdown puts running jobs back to
//! `queued`; a crash leaves them `running`, and the next start re-queues them
//! ([`JobStore::recover`]): at-least-once execution, at most `max_attempts` starts.
//!
//! A sweep resolves to its runs on a simulation thread (phase `resolving`), compiles
//! each run once, right before it runs, keeps only the row each run contributes (the
//! run's full result is dropped on the simulation thread) and writes every row to the
//! store as it finishes ([`JobStore::put_sweep_row`]); a re-run after a crash or a
//! shutdown reads those rows back and runs only the missing runs.

mod class;

pub use class::ClassSpec;

use crate::metrics::Metrics;
use crate::pool::SimPool;
use crate::store::{JobRecord, JobStore, NewJob, Outcome, Started, StoreError};
use crate::time::now_ms;
use coopsim_api::{
    JobError, JobKind, JobPhase, JobStatus, Progress, Scenario, SimResult, SweepBase, SweepResult,
    SweepRow, SweepRunSummary, SweepSpec,
};
use coopsim_sim::{Simulation, sweep};
use futures_util::FutureExt;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeSet, HashMap, VecDeque};
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore, watch};

/// Limits of the service, all configurable.
#[derive(Debug, Clone)]
pub struct Limits {
    /// Simulations running at once.
    pub workers: usize,
    /// Jobs waiting in the queue before submissions get 429.
    pub queue_limit: usize,
    /// Integration steps of one job (all runs of a sweep together).
    pub max_job_steps: u64,
    /// Runs of one sweep.
    pub max_sweep_runs: usize,
    /// Stored jobs; beyond it the oldest finished ones are pruned.
    pub max_stored_jobs: u64,
    /// Recorded samples of one run (a run's result is stored whole, about 1.5 KB of
    /// JSON per sample; a sweep's runs are held in memory one per worker): checked at
    /// submission and again by the worker.
    pub max_run_samples: u64,
    /// Starts of one job: a job whose every attempt was cut short (crash, shutdown)
    /// ends `failed` ("gave up after N attempts") instead of starting once more.
    pub max_attempts: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            workers: std::thread::available_parallelism().map_or(1, |n| n.get()),
            queue_limit: 1000,
            max_job_steps: 1_000_000_000,
            max_sweep_runs: 4096,
            max_stored_jobs: 10_000,
            max_run_samples: 100_000,
            max_attempts: 3,
        }
    }
}

/// What a worker runs; persisted as the job's spec (resolved at submission, so a later
/// change of a preset does not change a stored job). `Class`: a teaching lab for a class
/// ([`class`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum JobSpec {
    Run { scenario: Box<Scenario> },
    Sweep { sweep: SweepSpec },
    Class { class: ClassSpec },
}

/// A submission that passed validation.
pub struct Submission {
    pub spec: JobSpec,
    pub label: Option<String>,
    pub name: Option<String>,
    pub progress: Progress,
}

const CANCEL_NONE: u8 = 0;
const CANCEL_USER: u8 = 1;
const CANCEL_SHUTDOWN: u8 = 2;
/// A sweep stops its runs because one of them could not be recorded.
const CANCEL_FAILED: u8 = 3;

/// What an event stream sees of a job that has not ended: its progress, and once it has
/// ended, its final record (published before the live entry is dropped, so a stream
/// never depends on reading the store back).
#[derive(Debug, Clone)]
pub struct LiveState {
    pub progress: Progress,
    pub end: Option<Arc<JobRecord>>,
}

/// In-memory state of a job that has not ended: its cancel flag, live progress, and
/// its record as last known (the base of the final record when the store fails).
pub struct LiveJob {
    cancel: AtomicU8,
    state: watch::Sender<LiveState>,
    record: Mutex<JobRecord>,
}

impl LiveJob {
    fn new(rec: JobRecord) -> Arc<LiveJob> {
        Arc::new(LiveJob {
            cancel: AtomicU8::new(CANCEL_NONE),
            state: watch::Sender::new(LiveState {
                progress: rec.progress,
                end: None,
            }),
            record: Mutex::new(rec),
        })
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed) != CANCEL_NONE
    }
    fn publish(&self, progress: Progress) {
        self.state.send_modify(|s| s.progress = progress);
    }
    fn progress(&self) -> Progress {
        self.state.borrow().progress
    }
}

/// Locks a mutex, also after a panic elsewhere poisoned it (the data are counters and
/// maps that stay consistent).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Why a submission was refused.
#[derive(Debug)]
pub enum SubmitError {
    QueueFull { retry_after_s: u64 },
    ShuttingDown,
    Store(StoreError),
}

/// Why a cancel or delete was refused.
#[derive(Debug)]
pub enum ControlError {
    NotFound,
    Finished(JobStatus),
    Store(StoreError),
}

pub struct Manager {
    pub store: Arc<dyn JobStore>,
    pub limits: Limits,
    pub metrics: Arc<Metrics>,
    queue: Mutex<VecDeque<u64>>,
    queue_notify: Notify,
    permits: Arc<Semaphore>,
    /// Submissions being validated at once (each compiles its scenario or sweep base).
    resolve_permits: Arc<Semaphore>,
    pool: SimPool,
    live: Mutex<HashMap<u64, Arc<LiveJob>>>,
    shutting_down: AtomicBool,
    shutdown_tx: watch::Sender<bool>,
    active_tasks: AtomicU64,
    idle: Notify,
}

fn panic_message(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

fn internal(message: impl Into<String>) -> JobError {
    JobError {
        code: "internal_error".into(),
        message: message.into(),
    }
}

/// The outcome of one simulation on a worker.
enum RunOutcome<T> {
    Done(T),
    Failed(JobError),
    Cancelled,
}

/// What the simulation thread hands back of a run: the job's result JSON for a single
/// run, the row's summary for a sweep run (the full result is dropped there).
type Finish<T> = Box<dyn FnOnce(SimResult) -> Result<T, String> + Send>;

const PUBLISH_EVERY: Duration = Duration::from_millis(50);

impl Manager {
    /// Opens the manager over `store`: re-queues jobs interrupted by a crash and starts
    /// the dispatcher (call from inside a tokio runtime).
    pub fn start(store: Arc<dyn JobStore>, limits: Limits) -> Result<Arc<Manager>, StoreError> {
        let queued = store.recover()?;
        let mut live = HashMap::new();
        for &id in &queued {
            if let Some(rec) = store.get(id)? {
                live.insert(id, LiveJob::new(rec));
            }
        }
        let workers = limits.workers.max(1);
        let m = Arc::new(Manager {
            store,
            metrics: Arc::new(Metrics::new(workers)),
            limits,
            queue: Mutex::new(queued.into()),
            queue_notify: Notify::new(),
            permits: Arc::new(Semaphore::new(workers)),
            resolve_permits: Arc::new(Semaphore::new(workers)),
            pool: SimPool::new(workers),
            live: Mutex::new(live),
            shutting_down: AtomicBool::new(false),
            shutdown_tx: watch::Sender::new(false),
            active_tasks: AtomicU64::new(0),
            idle: Notify::new(),
        });
        tokio::spawn(m.clone().dispatch());
        Ok(m)
    }

    /// Runs a store call on the blocking pool (the store is synchronous).
    pub async fn with_store<T: Send + 'static>(
        &self,
        f: impl FnOnce(&dyn JobStore) -> Result<T, StoreError> + Send + 'static,
    ) -> Result<T, StoreError> {
        let store = self.store.clone();
        tokio::task::spawn_blocking(move || f(&*store))
            .await
            .map_err(|e| StoreError(format!("store task failed: {e}")))?
    }

    /// Validates a submission (`resolve`: CPU work that compiles the scenario or the
    /// sweep's base) on the blocking pool, at most `workers` at once.
    pub async fn validate<T: Send + 'static>(
        &self,
        resolve: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, String> {
        let _permit = self
            .resolve_permits
            .clone()
            .acquire_owned()
            .await
            .map_err(|e| e.to_string())?;
        tokio::task::spawn_blocking(resolve)
            .await
            .map_err(|e| format!("validation task failed: {e}"))
    }

    fn live_job(&self, id: u64) -> Option<Arc<LiveJob>> {
        lock(&self.live).get(&id).cloned()
    }

    /// Jobs waiting to start.
    pub fn queue_len(&self) -> usize {
        lock(&self.queue).len()
    }

    /// A receiver that turns true when the server shuts down.
    pub fn shutdown_signal(&self) -> watch::Receiver<bool> {
        self.shutdown_tx.subscribe()
    }

    pub fn is_shutting_down(&self) -> bool {
        self.shutting_down.load(Ordering::SeqCst)
    }

    /// Follows a job that has not ended: its progress, then its final record.
    pub fn follow(&self, id: u64) -> Option<watch::Receiver<LiveState>> {
        self.live_job(id).map(|l| l.state.subscribe())
    }

    /// Live progress of a job that has not ended.
    pub fn live_progress(&self, id: u64) -> Option<Progress> {
        self.live_job(id).map(|l| l.progress())
    }

    /// Validates, persists and queues a job.
    pub async fn submit(self: &Arc<Self>, sub: Submission) -> Result<JobRecord, SubmitError> {
        if self.is_shutting_down() {
            return Err(SubmitError::ShuttingDown);
        }
        let queued = self.queue_len();
        if queued >= self.limits.queue_limit {
            return Err(SubmitError::QueueFull {
                retry_after_s: self.retry_after(queued),
            });
        }
        let job = NewJob {
            kind: match sub.spec {
                JobSpec::Run { .. } => JobKind::Run,
                JobSpec::Sweep { .. } => JobKind::Sweep,
                JobSpec::Class { .. } => JobKind::Class,
            },
            label: sub.label,
            name: sub.name,
            spec: serde_json::to_string(&sub.spec)
                .map_err(|e| SubmitError::Store(StoreError(format!("job spec: {e}"))))?,
            progress: sub.progress,
        };
        let keep = self.limits.max_stored_jobs;
        let rec = self
            .with_store(move |store| {
                let rec = store.insert(&job, now_ms())?;
                store.prune(keep)?;
                Ok(rec)
            })
            .await
            .map_err(SubmitError::Store)?;
        lock(&self.live).insert(rec.id, LiveJob::new(rec.clone()));
        lock(&self.queue).push_back(rec.id);
        self.queue_notify.notify_waiters();
        tracing::info!(job = rec.id, kind = ?rec.kind, "job queued");
        Ok(rec)
    }

    /// Seconds until a queue slot is likely free: the queue's work at the mean job time.
    fn retry_after(&self, queued: usize) -> u64 {
        let done = self.metrics.jobs_finished.get().max(1);
        let busy_s = self.metrics.busy_seconds.get();
        let mean = (busy_s / done as f64).max(0.1);
        let est = mean * queued as f64 / self.limits.workers.max(1) as f64;
        (est.ceil() as u64).clamp(1, 3600)
    }

    /// Cancels a job: a queued one at once, a running one within one observer period
    /// (32 steps, well under 100 ms).
    pub async fn cancel(self: &Arc<Self>, id: u64) -> Result<JobRecord, ControlError> {
        let rec = self
            .with_store(move |store| store.get(id))
            .await
            .map_err(ControlError::Store)?
            .ok_or(ControlError::NotFound)?;
        match rec.status {
            JobStatus::Queued => {
                let ok = self
                    .with_store(move |store| store.cancel_queued(id, now_ms()))
                    .await
                    .map_err(ControlError::Store)?;
                if ok {
                    lock(&self.queue).retain(|&j| j != id);
                    let end = self
                        .with_store(move |store| store.get(id))
                        .await
                        .ok()
                        .flatten();
                    match end {
                        Some(rec) => self.end_job(rec),
                        None => {
                            lock(&self.live).remove(&id);
                        }
                    }
                } else if let Some(l) = self.live_job(id) {
                    // It started meanwhile: cancel the run.
                    l.cancel.store(CANCEL_USER, Ordering::SeqCst);
                }
            }
            JobStatus::Running => {
                if let Some(l) = self.live_job(id) {
                    l.cancel.store(CANCEL_USER, Ordering::SeqCst);
                }
            }
            s => return Err(ControlError::Finished(s)),
        }
        self.with_store(move |store| store.get(id))
            .await
            .map_err(ControlError::Store)?
            .ok_or(ControlError::NotFound)
    }

    /// Deletes a job and its result (cancelling it first if it has not ended).
    pub async fn delete(self: &Arc<Self>, id: u64) -> Result<(), ControlError> {
        if let Some(l) = self.live_job(id) {
            l.cancel.store(CANCEL_USER, Ordering::SeqCst);
        }
        let was_queued = {
            let mut q = lock(&self.queue);
            let before = q.len();
            q.retain(|&j| j != id);
            q.len() < before
        };
        if was_queued {
            // It will never start, so nothing else drops its live entry (and with it the
            // event streams that follow it).
            lock(&self.live).remove(&id);
        }
        let found = self
            .with_store(move |store| store.delete(id))
            .await
            .map_err(ControlError::Store)?;
        if found {
            Ok(())
        } else {
            Err(ControlError::NotFound)
        }
    }

    /// Waits until a job is queued; false on shutdown.
    async fn wait_for_work(&self) -> bool {
        let mut shutdown = self.shutdown_tx.subscribe();
        loop {
            if *shutdown.borrow() {
                return false;
            }
            let notified = self.queue_notify.notified();
            if !lock(&self.queue).is_empty() {
                return true;
            }
            tokio::select! {
                _ = notified => {}
                _ = shutdown.changed() => {}
            }
        }
    }

    /// Waits for work first and only then for a worker: a dispatcher holding an idle
    /// permit would starve the further runs of a sweep (deadlock with one worker).
    async fn dispatch(self: Arc<Self>) {
        let mut shutdown = self.shutdown_tx.subscribe();
        while self.wait_for_work().await {
            let permit = tokio::select! {
                p = self.permits.clone().acquire_owned() => match p {
                    Ok(p) => p,
                    Err(_) => return,
                },
                _ = shutdown.changed() => return,
            };
            let Some(id) = lock(&self.queue).pop_front() else {
                continue; // cancelled meanwhile: the permit goes back
            };
            self.active_tasks.fetch_add(1, Ordering::SeqCst);
            let m = self.clone();
            tokio::spawn(async move {
                m.clone().run_job(id, permit).await;
                if m.active_tasks.fetch_sub(1, Ordering::SeqCst) == 1 {
                    m.idle.notify_waiters();
                }
            });
        }
    }

    /// Publishes a job's final record to the streams following it and drops its live
    /// entry (which closes their channel after they have read it).
    fn end_job(&self, rec: JobRecord) {
        if let Some(live) = lock(&self.live).remove(&rec.id) {
            live.state.send_replace(LiveState {
                progress: rec.progress,
                end: Some(Arc::new(rec)),
            });
        }
    }

    /// Ends a job `failed` with `error` after a failure outside its simulation: in the
    /// store if it still answers, and for the event streams in any case.
    async fn fail_job(&self, id: u64, error: JobError) {
        tracing::error!(job = id, error = %error.message, "job failed");
        let e = error.clone();
        let stored = self
            .with_store(move |store| {
                store.fail(id, &e, now_ms())?;
                store.get(id)
            })
            .await;
        let rec = match stored {
            Ok(Some(rec)) if rec.status.is_terminal() => rec,
            Ok(None) => {
                lock(&self.live).remove(&id); // deleted meanwhile
                return;
            }
            other => {
                if let Err(e) = other {
                    tracing::error!(job = id, error = %e, "cannot record the failure; the job runs again at the next start");
                }
                let Some(live) = self.live_job(id) else {
                    return;
                };
                let mut rec = lock(&live.record).clone();
                rec.status = JobStatus::Failed;
                rec.error = Some(error);
                rec.finished_ms = Some(now_ms());
                rec.progress = live.progress();
                rec
            }
        };
        self.end_job(rec);
    }

    /// Runs a job to its end; whatever fails on the way (even a panic in this code)
    /// ends it `failed` with the reason.
    async fn run_job(self: Arc<Self>, id: u64, permit: OwnedSemaphorePermit) {
        let run = AssertUnwindSafe(self.clone().run_job_inner(id, permit)).catch_unwind();
        if let Err(p) = run.await {
            let why = format!("the job runner failed: {}", panic_message(p));
            self.fail_job(id, internal(why)).await;
        }
    }

    async fn run_job_inner(self: Arc<Self>, id: u64, permit: OwnedSemaphorePermit) {
        let max_attempts = self.limits.max_attempts;
        let rec = match self
            .with_store(move |store| store.start(id, now_ms(), max_attempts))
            .await
        {
            Ok(Started::Running(rec)) => rec,
            Ok(Started::GaveUp(rec)) => {
                tracing::warn!(job = id, attempts = rec.attempts, "job given up");
                self.end_job(rec);
                return;
            }
            Ok(Started::NotQueued) => {
                // Cancelled or deleted while queued.
                lock(&self.live).remove(&id);
                return;
            }
            Err(e) => {
                self.fail_job(id, internal(format!("the job could not start: {e}")))
                    .await;
                return;
            }
        };
        let live = match self.live_job(id) {
            Some(l) => l,
            None => {
                let l = LiveJob::new(rec.clone());
                lock(&self.live).insert(id, l.clone());
                l
            }
        };
        *lock(&live.record) = rec.clone();
        tracing::info!(job = id, attempt = rec.attempts, "job started");
        let started = Instant::now();
        let (outcome, progress) = match serde_json::from_str::<JobSpec>(&rec.spec) {
            Ok(JobSpec::Run { scenario }) => self.run_single(*scenario, &live, permit).await,
            Ok(JobSpec::Sweep { sweep }) => self.run_sweep(id, sweep, &live, permit).await,
            Ok(JobSpec::Class { class }) => self.run_class(id, class, &live, permit).await,
            Err(e) => (
                Outcome::Failed {
                    error: internal(format!("stored job spec unreadable: {e}")),
                },
                rec.progress,
            ),
        };
        let wall = started.elapsed();
        let flag = live.cancel.load(Ordering::SeqCst);
        if flag == CANCEL_SHUTDOWN {
            tracing::info!(job = id, "job interrupted by shutdown: re-queued");
            if let Err(e) = self.with_store(move |store| store.requeue(id)).await {
                tracing::error!(job = id, error = %e, "cannot re-queue; it is re-queued at the next start");
            }
            lock(&self.live).remove(&id);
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
        tracing::info!(
            job = id,
            status = status.as_str(),
            wall_s = wall.as_secs_f64(),
            "job finished"
        );
        self.metrics.jobs_finished.inc();
        let end_ms = now_ms();
        let written = self
            .with_store(move |store| store.finish(id, outcome, &progress, end_ms))
            .await;
        match written {
            Ok(true) => {
                let mut end = rec;
                end.status = status;
                end.error = error;
                end.finished_ms = Some(end_ms);
                end.progress = progress;
                self.end_job(end);
            }
            Ok(false) => {
                lock(&self.live).remove(&id); // deleted meanwhile
            }
            Err(e) => {
                let what = if status == JobStatus::Succeeded {
                    "the result could not be stored"
                } else {
                    "the end of the job could not be stored"
                };
                self.fail_job(id, internal(format!("{what}: {e}"))).await;
            }
        }
    }

    /// One simulation on a simulation thread, holding `permit`: builds the scenario
    /// (`scenario`, also on that thread), checks its sample count, compiles it once,
    /// runs it and hands the result to `finish` there.
    async fn simulate<T: Send + 'static>(
        &self,
        scenario: impl FnOnce() -> Result<Scenario, String> + Send + 'static,
        permit: OwnedSemaphorePermit,
        live: Arc<LiveJob>,
        on_progress: Arc<dyn Fn(f64) + Send + Sync>,
        finish: Finish<T>,
    ) -> RunOutcome<T> {
        let metrics = self.metrics.clone();
        let max_samples = self.limits.max_run_samples;
        let task = self.pool.run(move || {
            let _permit = permit;
            let started = Instant::now();
            let out = std::panic::catch_unwind(AssertUnwindSafe(|| {
                let fail = |code: &str, message: String| {
                    RunOutcome::Failed(JobError {
                        code: code.into(),
                        message,
                    })
                };
                let scenario = match scenario() {
                    Ok(s) => s,
                    Err(e) => return fail("simulation_error", format!("invalid scenario: {e}")),
                };
                let samples = scenario.sim.samples();
                if samples > max_samples {
                    return fail(
                        "limit_exceeded",
                        format!(
                            "the run records {samples} samples, more than the limit of {max_samples} (--max-run-samples)"
                        ),
                    );
                }
                metrics.compiles.inc();
                let sim = match Simulation::new(&scenario) {
                    Ok(sim) => sim,
                    Err(e) => return fail("simulation_error", format!("invalid scenario: {e}")),
                };
                let mut last = Instant::now();
                let result = sim.run(&mut |t: f64, _d: f64| {
                    if live.cancelled() {
                        return false;
                    }
                    if last.elapsed() >= PUBLISH_EVERY {
                        last = Instant::now();
                        on_progress(t);
                    }
                    true
                });
                match result {
                    Err(coopsim_sim::sim::closed_loop::SimError::Cancelled { .. }) => {
                        RunOutcome::Cancelled
                    }
                    Err(e) => fail("simulation_error", e.to_string()),
                    Ok(r) => {
                        metrics.steps.inc_by(scenario.sim.steps());
                        metrics.simulated_seconds.inc_by(scenario.sim.duration);
                        metrics.runs.inc();
                        match finish(r) {
                            Ok(t) => RunOutcome::Done(t),
                            Err(e) => fail("internal_error", e),
                        }
                    }
                }
            }));
            metrics.busy_seconds.inc_by(started.elapsed().as_secs_f64());
            out
        });
        match task.await {
            Ok(Ok(out)) => out,
            Ok(Err(p)) => RunOutcome::Failed(internal(format!(
                "the simulation panicked: {}",
                panic_message(p)
            ))),
            Err(e) => RunOutcome::Failed(internal(format!("worker failed: {e}"))),
        }
    }

    async fn run_single(
        &self,
        scenario: Scenario,
        live: &Arc<LiveJob>,
        permit: OwnedSemaphorePermit,
    ) -> (Outcome, Progress) {
        let duration = scenario.sim.duration;
        let l = live.clone();
        let progress_at = move |t: f64, phase: JobPhase| Progress {
            phase,
            fraction: (t / duration).clamp(0.0, 1.0),
            simulated_time: t,
            simulated_duration: duration,
            runs_done: 0,
            runs_total: 1,
        };
        live.publish(progress_at(0.0, JobPhase::Running));
        let publish = Arc::new(move |t: f64| l.publish(progress_at(t, JobPhase::Running)));
        // The result is serialised on the simulation thread, not on the executor.
        let finish: Finish<String> =
            Box::new(|r: SimResult| serde_json::to_string(&r).map_err(|e| e.to_string()));
        let out = self
            .simulate(move || Ok(scenario), permit, live.clone(), publish, finish)
            .await;
        let progress = live.progress();
        match out {
            RunOutcome::Done(result) => {
                let progress = Progress {
                    phase: JobPhase::Done,
                    fraction: 1.0,
                    simulated_time: duration,
                    simulated_duration: duration,
                    runs_done: 1,
                    runs_total: 1,
                };
                live.publish(progress);
                (Outcome::Succeeded { result }, progress)
            }
            RunOutcome::Failed(error) => (Outcome::Failed { error }, progress),
            RunOutcome::Cancelled => (Outcome::Cancelled, progress),
        }
    }

    async fn run_sweep(
        self: &Arc<Self>,
        id: u64,
        spec: SweepSpec,
        live: &Arc<LiveJob>,
        permit: OwnedSemaphorePermit,
    ) -> (Outcome, Progress) {
        let started = Instant::now();
        let failed = |error: JobError| (Outcome::Failed { error }, live.progress());
        live.publish(Progress {
            phase: JobPhase::Resolving,
            ..live.progress()
        });
        // Resolve on a simulation thread (the job holds its first permit meanwhile),
        // and read back the rows of an interrupted attempt.
        let max_runs = self.limits.max_sweep_runs;
        let planned = self
            .pool
            .run(move || {
                std::panic::catch_unwind(|| {
                    sweep::plan_sweep(&spec, max_runs, sweep::Check::Stored).map(|plan| {
                        let durations = plan.durations();
                        (plan, durations)
                    })
                })
            })
            .await;
        let (plan, durations) = match planned {
            Ok(Ok(Ok(p))) => p,
            Ok(Ok(Err(e))) => {
                return failed(JobError {
                    code: "simulation_error".into(),
                    message: format!("the sweep no longer resolves: {e}"),
                });
            }
            Ok(Err(p)) => {
                return failed(internal(format!(
                    "sweep resolution panicked: {}",
                    panic_message(p)
                )));
            }
            Err(e) => return failed(internal(format!("sweep resolution failed: {e}"))),
        };
        let done: BTreeSet<u32> = match self.with_store(move |s| s.sweep_rows(id)).await {
            Ok(rows) => rows.into_iter().map(|(i, _)| i).collect(),
            Err(e) => return failed(internal(format!("cannot read the finished runs: {e}"))),
        };
        let plan = Arc::new(plan);
        let total = u32::try_from(plan.len()).unwrap_or(u32::MAX);
        let all: f64 = durations.iter().sum();
        let durations = Arc::new(durations);
        let duration_of = {
            let d = durations.clone();
            move |i: u32| d.get(i as usize).copied().unwrap_or(0.0)
        };
        if !done.is_empty() {
            tracing::info!(job = id, done = done.len(), total, "sweep resumes");
        }
        // Progress: finished runs' simulated time plus the running ones' current time.
        let done_t: f64 = done.iter().map(|&i| duration_of(i)).sum();
        let tracker = Arc::new(Mutex::new((
            done_t,
            done.len() as u32,
            HashMap::<u32, f64>::new(),
        )));
        let publish_all = {
            let (tracker, live) = (tracker.clone(), live.clone());
            Arc::new(move || {
                let g = lock(&tracker);
                let (done_t, done_n, active) = &*g;
                let t = done_t + active.values().sum::<f64>();
                live.publish(Progress {
                    phase: JobPhase::Running,
                    fraction: if all > 0.0 {
                        (t / all).clamp(0.0, 1.0)
                    } else {
                        0.0
                    },
                    simulated_time: t,
                    simulated_duration: all,
                    runs_done: *done_n,
                    runs_total: total,
                });
            })
        };
        publish_all();
        let failure: Arc<Mutex<Option<JobError>>> = Arc::new(Mutex::new(None));
        let mut tasks = tokio::task::JoinSet::new();
        let mut first = Some(permit);
        for index in (0..total).filter(|i| !done.contains(i)) {
            let permit = match first.take() {
                Some(p) => p,
                None => match self.permits.clone().acquire_owned().await {
                    Ok(p) => p,
                    Err(_) => break,
                },
            };
            if live.cancelled() {
                break;
            }
            let (m, l, tr, pa, plan, failure) = (
                self.clone(),
                live.clone(),
                tracker.clone(),
                publish_all.clone(),
                plan.clone(),
                failure.clone(),
            );
            let d = duration_of(index);
            tasks.spawn(async move {
                let (tr2, pa2) = (tr.clone(), pa.clone());
                let on = Arc::new(move |t: f64| {
                    lock(&tr2).2.insert(index, t);
                    pa2();
                });
                let p2 = plan.clone();
                let finish: Finish<SweepRunSummary> =
                    Box::new(|r: SimResult| Ok(sweep::summarize(&r)));
                let out = m
                    .simulate(
                        move || p2.scenario(index as usize),
                        permit,
                        l.clone(),
                        on,
                        finish,
                    )
                    .await;
                let (status, error, summary) = match out {
                    RunOutcome::Done(s) => (JobStatus::Succeeded, None, Some(s)),
                    RunOutcome::Failed(e) => (
                        JobStatus::Failed,
                        Some(format!("{}: {}", e.code, e.message)),
                        None,
                    ),
                    RunOutcome::Cancelled => {
                        lock(&tr).2.remove(&index);
                        return; // not a row: the job is cancelled or interrupted
                    }
                };
                let row = SweepRow {
                    index,
                    values: plan.values(index as usize),
                    status,
                    error,
                    summary,
                };
                let stored = match serde_json::to_string(&row) {
                    Ok(text) => {
                        m.with_store(move |s| s.put_sweep_row(id, index, &text))
                            .await
                    }
                    Err(e) => Err(StoreError(format!("row {index}: {e}"))),
                };
                match stored {
                    Ok(true) => {}
                    Ok(false) => {
                        // The job no longer runs (deleted): stop the other runs.
                        let _ = l.cancel.compare_exchange(
                            CANCEL_NONE,
                            CANCEL_USER,
                            Ordering::SeqCst,
                            Ordering::SeqCst,
                        );
                    }
                    Err(e) => {
                        lock(&failure).get_or_insert(internal(format!(
                            "the row of run {index} could not be stored: {e}"
                        )));
                        let _ = l.cancel.compare_exchange(
                            CANCEL_NONE,
                            CANCEL_FAILED,
                            Ordering::SeqCst,
                            Ordering::SeqCst,
                        );
                    }
                }
                {
                    let mut g = lock(&tr);
                    g.2.remove(&index);
                    g.0 += d;
                    g.1 += 1;
                }
                pa();
            });
        }
        while let Some(joined) = tasks.join_next().await {
            if let Err(e) = joined {
                lock(&failure).get_or_insert(internal(format!("a sweep run failed: {e}")));
            }
        }
        if let Some(error) = lock(&failure).take() {
            return failed(error);
        }
        let progress = live.progress();
        if live.cancelled() {
            return (Outcome::Cancelled, progress);
        }
        // Every run has its row in the store: the result is assembled from them (rows
        // of earlier attempts included), off the executor.
        let name = plan.name.clone();
        let parameters = plan.parameters.clone();
        let assembled = self
            .with_store(move |store| {
                let rows = store.sweep_rows(id)?;
                let rows: Vec<SweepRow> = rows
                    .iter()
                    .map(|(i, text)| {
                        serde_json::from_str(text)
                            .map_err(|e| StoreError(format!("stored row {i} unreadable: {e}")))
                    })
                    .collect::<Result<_, _>>()?;
                if rows.len() != total as usize {
                    return Err(StoreError(format!(
                        "{} of the {total} rows are stored",
                        rows.len()
                    )));
                }
                let succeeded = rows
                    .iter()
                    .filter(|r| r.status == JobStatus::Succeeded)
                    .count() as u32;
                let result = SweepResult {
                    format: coopsim_api::SWEEP_FORMAT.into(),
                    name,
                    parameters,
                    runs: total,
                    succeeded,
                    failed: total - succeeded,
                    aggregates: sweep::aggregates(&rows),
                    rows,
                    wall_time_s: started.elapsed().as_secs_f64(),
                };
                serde_json::to_string(&result).map_err(|e| StoreError(e.to_string()))
            })
            .await;
        let result = match assembled {
            Ok(r) => r,
            Err(e) => return failed(internal(format!("cannot assemble the sweep: {e}"))),
        };
        let progress = Progress {
            phase: JobPhase::Done,
            fraction: 1.0,
            simulated_time: all,
            simulated_duration: all,
            runs_done: total,
            runs_total: total,
        };
        live.publish(progress);
        (Outcome::Succeeded { result }, progress)
    }

    /// Graceful shutdown: refuse new jobs, stop the dispatcher, interrupt running jobs
    /// (they are re-queued and re-run at the next start) and wait up to `grace` for the
    /// workers to record that.
    pub async fn shutdown(&self, grace: Duration) {
        self.shutting_down.store(true, Ordering::SeqCst);
        self.shutdown_tx.send_replace(true);
        for l in lock(&self.live).values() {
            let _ = l.cancel.compare_exchange(
                CANCEL_NONE,
                CANCEL_SHUTDOWN,
                Ordering::SeqCst,
                Ordering::SeqCst,
            );
        }
        let wait = async {
            while self.active_tasks.load(Ordering::SeqCst) > 0 {
                let idle = self.idle.notified();
                if self.active_tasks.load(Ordering::SeqCst) == 0 {
                    break;
                }
                let _ = tokio::time::timeout(Duration::from_millis(50), idle).await;
            }
        };
        if tokio::time::timeout(grace, wait).await.is_err() {
            tracing::warn!(
                "shutdown grace period over with jobs still running; they will re-run at the next start"
            );
        }
    }
}

/// Resolves a sweep's base once, so that the stored spec no longer depends on presets.
pub fn freeze_sweep(mut spec: SweepSpec, base: serde_json::Value) -> SweepSpec {
    spec.base = SweepBase {
        scenario: Some(base),
        preset: None,
        overrides: None,
    };
    spec
}
