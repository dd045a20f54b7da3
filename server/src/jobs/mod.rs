//! The job manager: claims work items from the store (the only coordination point
//! between instances), runs them on a fixed pool of simulation threads ([`crate::pool`];
//! a semaphore with one permit per worker; the async executor never runs a simulation,
//! a store call or a parse of a stored result), keeps their leases alive, and carries
//! cancel requests and progress through the store.
//!
//! Life of a job: submitted (`queued`, persisted with its work items first: one for a
//! single run, one per run of a sweep), started (`running`: an instance leased an item
//! and the attempt was counted), finished (`succeeded | failed | cancelled`, with the
//! result in the same write). Any failure after acceptance (the job cannot start, its
//! result cannot be stored, the runner panics) ends it `failed` with the reason, and
//! every event stream following it receives that final status.
//!
//! The dispatcher holds a free worker, then claims the oldest claimable item (queued, or
//! leased by an instance whose lease expired: a takeover); with nothing to claim it
//! sleeps until work is submitted here, another instance's `NOTIFY` arrives
//! ([`JobStore::wakeups`]), or half a lease has passed (to take over expired leases): no
//! busy polling. A heartbeat renews this instance's leases, records the progress of the
//! jobs it runs, and brings back cancel requests made through any instance.
//!
//! A shutdown gives its items back (`queued` again); a crash leaves them leased until
//! the lease expires (PostgreSQL: another instance takes them over) or the next start
//! ([`JobStore::recover`], SQLite): at-least-once execution, at most `max_attempts`
//! starts of an item.
//!
//! Each run of a sweep is an item of its own: the sweep resolves to its runs once per
//! instance (phase `resolving`), compiles each run right before it runs, keeps only the
//! row each run contributes and writes it to the store as it finishes
//! ([`JobStore::put_sweep_row`], once per run); the instance that stores the last row
//! assembles the table from the stored rows and ends the job. A worker runs up to
//! `lanes` ([`Limits`]) runs of a sweep together in SIMD lanes ([`coopsim_sim::sim::batch`]):
//! with the run it claimed it claims more of the sweep's ([`JobStore::claim_more`]) and
//! gives back at once those of another model ([`JobStore::unclaim`]).

mod class;
mod dispatch;
mod run;
mod sweep;

pub use class::ClassSpec;

use crate::metrics::Metrics;
use crate::pool::SimPool;
use crate::store::retry::{self, Health};
use crate::store::{AsyncReader, Claimed, JobRecord, JobStore, NewJob, StoreError, queued};
use crate::time::now_ms;
use coopsim_api::{JobError, JobKind, JobStatus, Progress, Scenario, SweepBase, SweepSpec};
use coopsim_sim::sim::batch::BATCH_LANES;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::{Notify, Semaphore, watch};

/// Limits of the service, all configurable.
#[derive(Debug, Clone)]
pub struct Limits {
    /// Simulations running at once.
    pub workers: usize,
    /// Jobs waiting in the (shared) queue before submissions get 429.
    pub queue_limit: usize,
    /// Integration steps of one job (all runs of a sweep together).
    pub max_job_steps: u64,
    /// Runs of one sweep.
    pub max_sweep_runs: usize,
    /// Stored jobs; beyond it the oldest finished ones are pruned.
    pub max_stored_jobs: u64,
    /// Recorded samples of one run (a run's result is stored whole, about 1.5 KB of
    /// JSON per sample; a sweep's runs are held in memory one per batch lane of each
    /// worker): checked at submission and again by the worker.
    pub max_run_samples: u64,
    /// Starts of one work item: a job whose every attempt was cut short (a crash or a
    /// lost lease; a graceful shutdown gives its work back uncharged) ends `failed`
    /// ("gave up after N attempts") instead of starting once more.
    pub max_attempts: u32,
    /// How long a lease lives without a heartbeat [ms]: an instance that died loses its
    /// work to the others after at most this long.
    pub lease_ms: u64,
    /// Runs of a sweep one worker runs together in SIMD lanes (1, 2, 4 or 8; 1: every
    /// run alone; another count is [`BATCH_LANES`]).
    pub lanes: usize,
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
            lease_ms: 10_000,
            lanes: BATCH_LANES,
        }
    }
}

impl Limits {
    /// [`Limits::lanes`] as the batch runner takes it.
    fn lanes(&self) -> usize {
        if [1, 2, 4, 8].contains(&self.lanes) {
            self.lanes
        } else {
            BATCH_LANES
        }
    }
    fn lease(&self) -> i64 {
        i64::try_from(self.lease_ms.max(100)).unwrap_or(i64::MAX)
    }
    /// The heartbeat period: a quarter lease, at most 250 ms (a cancel made through
    /// another instance reaches the worker within it).
    fn heartbeat(&self) -> Duration {
        Duration::from_millis((self.lease_ms / 4).clamp(10, 250))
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
/// A sweep stops its runs here because one of them could not be recorded.
const CANCEL_FAILED: u8 = 3;

/// What an event stream sees of a job that has not ended: its progress, and once it has
/// ended, its final record (published before the live entry is dropped, so a stream
/// never depends on reading the store back).
#[derive(Debug, Clone)]
pub struct LiveState {
    pub progress: Progress,
    pub end: Option<Arc<JobRecord>>,
}

/// In-memory state of a job that has not ended and that this instance runs or follows
/// (it was submitted here): its cancel flag, live progress, and its record as last
/// known (the base of the final record when the store fails).
pub struct LiveJob {
    cancel: AtomicU8,
    state: watch::Sender<LiveState>,
    record: Mutex<JobRecord>,
    /// Work items of the job running here now.
    items: AtomicU32,
    sweep: tokio::sync::Mutex<Option<Arc<sweep::SweepCtx>>>,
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
            items: AtomicU32::new(0),
            sweep: tokio::sync::Mutex::new(None),
        })
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed) != CANCEL_NONE
    }
    fn stop(&self, why: u8) {
        let _ = self
            .cancel
            .compare_exchange(CANCEL_NONE, why, Ordering::SeqCst, Ordering::SeqCst);
    }
    fn publish(&self, progress: Progress) {
        self.state.send_modify(|s| s.progress = progress);
    }
    fn progress(&self) -> Progress {
        self.state.borrow().progress
    }
    fn running_here(&self) -> bool {
        self.items.load(Ordering::SeqCst) > 0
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

/// A store call that can be tried again ([`Manager::persist`]).
type StoreCall<T> = Arc<dyn Fn(&dyn JobStore) -> Result<T, StoreError> + Send + Sync>;

pub struct Manager {
    pub store: Arc<dyn JobStore>,
    /// The store's async status reads, if it has them ([`JobStore::async_reader`]).
    reader: Option<Arc<dyn AsyncReader>>,
    pub limits: Limits,
    pub metrics: Arc<Metrics>,
    /// This instance's name on the leases it holds (host, process id, start time).
    pub instance: String,
    /// Wakes the dispatcher: work submitted here, or queued elsewhere (NOTIFY).
    wake: Arc<Notify>,
    permits: Arc<Semaphore>,
    /// Submissions being validated at once (each compiles its scenario or sweep base).
    resolve_permits: Arc<Semaphore>,
    pool: SimPool,
    live: Mutex<HashMap<u64, Arc<LiveJob>>>,
    /// Work items leased by this instance.
    held: Mutex<HashSet<(u64, u32)>>,
    shutting_down: AtomicBool,
    shutdown_tx: watch::Sender<bool>,
    active_tasks: AtomicU64,
    idle: Notify,
    /// What the store's last calls said (`/healthz`).
    pub health: Health,
}

fn panic_message(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// The outcome of a resolution (a sweep's plan, a class's variants) run on the
/// simulation pool under `catch_unwind`: its value, or the job's error naming `what`.
pub(crate) fn resolved<T, E: std::fmt::Display>(
    what: &str,
    planned: Result<std::thread::Result<Result<T, E>>, String>,
) -> Result<T, JobError> {
    match planned {
        Ok(Ok(Ok(v))) => Ok(v),
        Ok(Ok(Err(e))) => Err(JobError {
            code: "simulation_error".into(),
            message: format!("the {what} no longer resolves: {e}"),
        }),
        Ok(Err(p)) => Err(internal(format!(
            "{what} resolution panicked: {}",
            panic_message(p)
        ))),
        Err(e) => Err(internal(format!("{what} resolution failed: {e}"))),
    }
}

fn internal(message: impl Into<String>) -> JobError {
    JobError {
        code: "internal_error".into(),
        message: message.into(),
    }
}

const PUBLISH_EVERY: Duration = Duration::from_millis(50);

/// A name for this instance: host, process id and start time (unique per start).
fn instance_name() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "host".into());
    format!("{host}-{}-{}", std::process::id(), now_ms())
}

impl Manager {
    /// Opens the manager over `store` (SQLite: re-queues the work a crash interrupted)
    /// and starts the dispatcher and the heartbeat (call from inside a tokio runtime).
    pub fn start(store: Arc<dyn JobStore>, limits: Limits) -> Result<Arc<Manager>, StoreError> {
        let queued = store.recover()?;
        let workers = limits.workers.max(1);
        let m = Arc::new(Manager {
            reader: store.async_reader(),
            store: store.clone(),
            metrics: Arc::new(Metrics::new(workers)),
            limits,
            instance: instance_name(),
            wake: Arc::new(Notify::new()),
            permits: Arc::new(Semaphore::new(workers)),
            resolve_permits: Arc::new(Semaphore::new(workers)),
            pool: SimPool::new(workers),
            live: Mutex::new(HashMap::new()),
            held: Mutex::new(HashSet::new()),
            shutting_down: AtomicBool::new(false),
            shutdown_tx: watch::Sender::new(false),
            active_tasks: AtomicU64::new(0),
            idle: Notify::new(),
            health: Health::default(),
        });
        tracing::info!(instance = %m.instance, queued, "job manager started");
        if let Some(remote) = store.wakeups() {
            let (wake, mut shutdown) = (m.wake.clone(), m.shutdown_tx.subscribe());
            tokio::spawn(async move {
                loop {
                    tokio::select! {
                        _ = remote.notified() => wake.notify_one(),
                        _ = shutdown.changed() => return,
                    }
                }
            });
        }
        m.wake.notify_one();
        tokio::spawn(m.clone().dispatch());
        tokio::spawn(m.clone().heartbeat());
        Ok(m)
    }

    /// One job's record: on this runtime where the store reads asynchronously
    /// (PostgreSQL), else on the blocking pool.
    pub async fn get(&self, id: u64) -> Result<Option<JobRecord>, StoreError> {
        let Some(r) = &self.reader else {
            return self.with_store(move |store| store.get(id)).await;
        };
        let deadline = Instant::now() + retry::HANDLER_BUDGET;
        let mut backoff = retry::Backoff::new();
        loop {
            let out = r.get(id).await;
            self.health.record(&out);
            match out {
                Err(e) if e.is_transient() && !self.is_shutting_down() => {
                    let wait = backoff.next_wait();
                    if Instant::now() + wait > deadline {
                        return Err(e);
                    }
                    tokio::time::sleep(wait).await;
                }
                out => return out,
            }
        }
    }

    /// A store call on the blocking pool, once (the store is synchronous); its outcome
    /// recorded for `/healthz` ([`Manager::store_health`]).
    async fn store_once<T: Send + 'static>(&self, f: StoreCall<T>) -> Result<T, StoreError> {
        let store = self.store.clone();
        let out = tokio::task::spawn_blocking(move || f(&*store))
            .await
            .map_err(|e| StoreError::permanent(format!("store task failed: {e}")))?;
        self.health.record(&out);
        out
    }

    /// A store call from a request handler: tried again after a transient failure
    /// ([`StoreError::is_transient`]) for at most [`retry::HANDLER_BUDGET`], then the
    /// failure (answered 503 with `Retry-After`).
    pub async fn with_store<T: Send + 'static>(
        &self,
        f: impl Fn(&dyn JobStore) -> Result<T, StoreError> + Send + Sync + 'static,
    ) -> Result<T, StoreError> {
        let f: StoreCall<T> = Arc::new(f);
        let deadline = Instant::now() + retry::HANDLER_BUDGET;
        let mut backoff = retry::Backoff::new();
        loop {
            match self.store_once(f.clone()).await {
                Err(e) if e.is_transient() && !self.is_shutting_down() => {
                    let wait = backoff.next_wait();
                    if Instant::now() + wait > deadline {
                        return Err(e);
                    }
                    tokio::time::sleep(wait).await;
                }
                out => return out,
            }
        }
    }

    /// A store call of a worker: tried again after every transient failure, with capped
    /// backoff, until the store answers (what the call writes, a result or a row, waits
    /// in memory meanwhile), fails for good, or the server shuts down (then the transient
    /// failure: the caller leaves the item to its lease, and the work runs again).
    pub(crate) async fn persist<T: Send + 'static>(
        &self,
        what: &str,
        f: impl Fn(&dyn JobStore) -> Result<T, StoreError> + Send + Sync + 'static,
    ) -> Result<T, StoreError> {
        let f: StoreCall<T> = Arc::new(f);
        let mut backoff = retry::Backoff::new();
        loop {
            match self.store_once(f.clone()).await {
                Err(e) if e.is_transient() && !self.is_shutting_down() => {
                    let wait = backoff.next_wait();
                    if backoff.failures == 1 {
                        tracing::warn!(error = %e, "{what}: the store does not answer; trying again until it does");
                    }
                    tokio::time::sleep(wait).await;
                }
                Ok(v) => {
                    if backoff.failures > 0 {
                        tracing::info!(tries = backoff.failures + 1, "{what}: stored");
                    }
                    return Ok(v);
                }
                Err(e) => return Err(e),
            }
        }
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

    /// Work items this instance holds leases on.
    pub fn leases_held(&self) -> usize {
        lock(&self.held).len()
    }

    /// A receiver that turns true when the server shuts down.
    pub fn shutdown_signal(&self) -> watch::Receiver<bool> {
        self.shutdown_tx.subscribe()
    }

    pub fn is_shutting_down(&self) -> bool {
        self.shutting_down.load(Ordering::SeqCst)
    }

    /// Follows a job that has not ended and that this instance runs or was submitted
    /// to: its progress, then its final record.
    pub fn follow(&self, id: u64) -> Option<watch::Receiver<LiveState>> {
        self.live_job(id).map(|l| l.state.subscribe())
    }

    /// Live progress of a job running on this instance (others: the store's record,
    /// written by the heartbeat of the instance running it).
    pub fn live_progress(&self, id: u64) -> Option<Progress> {
        self.live_job(id)
            .filter(|l| l.running_here())
            .map(|l| l.progress())
    }

    /// Validates, persists and queues a job.
    pub async fn submit(self: &Arc<Self>, sub: Submission) -> Result<JobRecord, SubmitError> {
        if self.is_shutting_down() {
            return Err(SubmitError::ShuttingDown);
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
                .map_err(|e| SubmitError::Store(StoreError::permanent(format!("job spec: {e}"))))?,
            progress: sub.progress,
        };
        let keep = self.limits.max_stored_jobs;
        let limit = self.limits.queue_limit as u64;
        let rec = self
            .with_store(move |store| {
                // The limit counts the shared queue, whichever instance queued its jobs.
                let waiting = queued(&store.counts()?);
                if waiting >= limit {
                    return Ok(Err(waiting));
                }
                let rec = store.insert(&job, now_ms())?;
                // Not a failure of the submission (its job is stored, and a retry of
                // this call would store it twice): the next submission prunes.
                if let Err(e) = store.prune(keep) {
                    tracing::warn!(error = %e, "cannot prune finished jobs");
                }
                Ok(Ok(rec))
            })
            .await
            .map_err(SubmitError::Store)?
            .map_err(|waiting| SubmitError::QueueFull {
                retry_after_s: self.retry_after(waiting),
            })?;
        lock(&self.live).insert(rec.id, LiveJob::new(rec.clone()));
        self.wake.notify_one();
        tracing::info!(job = rec.id, kind = ?rec.kind, "job queued");
        Ok(rec)
    }

    /// Seconds until a queue slot is likely free: the queue's work at the mean job time.
    fn retry_after(&self, queued: u64) -> u64 {
        let done = self.metrics.jobs_finished.get().max(1);
        let busy_s = self.metrics.busy_seconds.get();
        let mean = (busy_s / done as f64).max(0.1);
        let est = mean * queued as f64 / self.limits.workers.max(1) as f64;
        (est.ceil() as u64).clamp(1, 3600)
    }

    /// Cancels a job: a queued one at once; a running one here within one observer
    /// period (32 steps, well under 100 ms), on another instance at its next heartbeat
    /// (250 ms).
    pub async fn cancel(self: &Arc<Self>, id: u64) -> Result<JobRecord, ControlError> {
        let rec = self
            .get(id)
            .await
            .map_err(ControlError::Store)?
            .ok_or(ControlError::NotFound)?;
        let mut running = rec.status == JobStatus::Running;
        match rec.status {
            JobStatus::Queued => {
                let ok = self
                    .with_store(move |store| store.cancel_queued(id, now_ms()))
                    .await
                    .map_err(ControlError::Store)?;
                if ok {
                    let end = self.get(id).await.ok().flatten();
                    match end {
                        Some(rec) => self.end_job(rec),
                        None => {
                            lock(&self.live).remove(&id);
                        }
                    }
                } else {
                    running = true; // it started meanwhile
                }
            }
            JobStatus::Running => {}
            s => return Err(ControlError::Finished(s)),
        }
        if running {
            let local = self.live_job(id).filter(|l| l.running_here());
            if let Some(l) = &local {
                l.stop(CANCEL_USER);
            }
            // Every instance running it hears of it at its next heartbeat.
            let asked = self.with_store(move |store| store.request_cancel(id)).await;
            if let Err(e) = asked {
                if local.is_none() {
                    return Err(ControlError::Store(e));
                }
                tracing::warn!(job = id, error = %e, "cancel request not stored; stopped here");
            }
        }
        self.get(id)
            .await
            .map_err(ControlError::Store)?
            .ok_or(ControlError::NotFound)
    }

    /// Deletes a job and its result (stopping it first if it runs).
    pub async fn delete(self: &Arc<Self>, id: u64) -> Result<(), ControlError> {
        if let Some(l) = self.live_job(id) {
            l.stop(CANCEL_USER);
            if !l.running_here() {
                // Nothing here will end it, so drop its live entry (and with it the
                // event streams that follow it).
                lock(&self.live).remove(&id);
            }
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
            .persist("a job's failure", move |store| {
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
                    tracing::error!(job = id, error = %e, "cannot record the failure; the job runs again later");
                    // Its items go back to the queue (this instance's heartbeat would
                    // renew their leases for ever).
                    let items: Vec<u32> = lock(&self.held)
                        .iter()
                        .filter(|(j, _)| *j == id)
                        .map(|(_, i)| *i)
                        .collect();
                    for index in items {
                        let item = Claimed {
                            job: id,
                            index,
                            attempts: 0,
                            released: 0,
                            took_over: false,
                        };
                        let owner = self.instance.clone();
                        let _ = self
                            .with_store(move |store| store.release(&item, &owner))
                            .await;
                    }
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

    /// Graceful shutdown: refuse new jobs, stop the dispatcher, interrupt the work
    /// running here (it is given back to the queue, for any instance) and wait up to
    /// `grace` for the workers to record that.
    pub async fn shutdown(&self, grace: Duration) {
        self.shutting_down.store(true, Ordering::SeqCst);
        self.shutdown_tx.send_replace(true);
        for l in lock(&self.live).values() {
            l.stop(CANCEL_SHUTDOWN);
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
                "shutdown grace period over with jobs still running; their leases expire and they run again"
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
