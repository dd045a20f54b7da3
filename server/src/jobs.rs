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

pub use class::ClassSpec;

use crate::metrics::Metrics;
use crate::pool::SimPool;
use crate::store::{
    AsyncReader, Claimed, JobRecord, JobStore, NewJob, Outcome, RowStored, Started, StoreError,
    queued,
};
use crate::time::now_ms;
use coopsim_api::{
    JobError, JobKind, JobPhase, JobStatus, Progress, Scenario, SimResult, SweepBase, SweepRow,
    SweepRunSummary, SweepSpec,
};
use coopsim_sim::sim::batch::{self, BATCH_LANES};
use coopsim_sim::sim::closed_loop::SimError;
use coopsim_sim::sweep::SweepPlan;
use coopsim_sim::{Simulation, sweep};
use futures_util::FutureExt;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore, watch};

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

/// A sweep as this instance knows it: its runs, and the progress of its own runs.
struct SweepCtx {
    plan: SweepPlan,
    all: f64,
    total: u32,
    started: Instant,
    /// Batches formed here (more than one run of the lead's model claimed) and batches
    /// that found none (see [`SweepCtx::batching`]).
    batches: Mutex<(u32, u32)>,
    /// Runs a batch gave back, compiled (at most [`batch::LOOKAHEAD`], about 8 KB
    /// each): a worker here that claims one again runs it without compiling it twice.
    spare: Mutex<HashMap<u32, Simulation>>,
    /// Rows stored (by every instance, as last heard from the store), and the simulated
    /// time of the runs running here.
    tracker: Mutex<(u32, HashMap<u32, f64>)>,
}

impl SweepCtx {
    /// Whether a worker here claims more runs with its own: not once the batches that
    /// found no run of their lead's model outnumber the ones formed by two (a sweep of
    /// the true model, or one whose model changes from run to run: its consecutive runs
    /// never share lanes, and each try would compile and give back a run).
    fn batching(&self) -> bool {
        let (formed, alone) = *lock(&self.batches);
        alone <= formed + 1
    }
    fn tried_batch(&self, formed: bool) {
        let mut g = lock(&self.batches);
        if formed {
            g.0 += 1;
        } else {
            g.1 += 1;
        }
    }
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
    sweep: tokio::sync::Mutex<Option<Arc<SweepCtx>>>,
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

/// The outcome of one simulation on a worker.
enum RunOutcome<T> {
    Done(T),
    Failed(JobError),
    Cancelled,
}

/// A run of a sweep this worker holds: its claim and its job's record at its start.
struct HeldRun {
    item: Claimed,
    rec: JobRecord,
    /// Claimed with the batch's first run ([`JobStore::claim_more`]).
    extra: bool,
}

/// What a batch's simulation thread reports of its runs.
enum BatchNews {
    /// The run cannot share the batch's lanes: it goes back to the queue.
    Alone(u32),
    /// The run ended.
    Ended(u32, Box<RunOutcome<SweepRunSummary>>),
}

/// Builds a run on a simulation thread: its sample count checked against `max_samples`,
/// compiled once (counted in `metrics`).
fn compile(
    scenario: Result<Scenario, String>,
    max_samples: u64,
    metrics: &Metrics,
) -> Result<Simulation, JobError> {
    let fail = |code: &str, message: String| JobError {
        code: code.into(),
        message,
    };
    let scenario =
        scenario.map_err(|e| fail("simulation_error", format!("invalid scenario: {e}")))?;
    let samples = scenario.sim.samples();
    if samples > max_samples {
        return Err(fail(
            "limit_exceeded",
            format!(
                "the run records {samples} samples, more than the limit of {max_samples} (--max-run-samples)"
            ),
        ));
    }
    metrics.compiles.inc();
    Simulation::new(&scenario)
        .map_err(|e| fail("simulation_error", format!("invalid scenario: {e}")))
}

/// What the simulation thread hands back of a run: the job's result JSON for a single
/// run, the row's summary for a sweep run (the full result is dropped there).
type Finish<T> = Box<dyn FnOnce(SimResult) -> Result<T, String> + Send>;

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
        match &self.reader {
            Some(r) => r.get(id).await,
            None => self.with_store(move |store| store.get(id)).await,
        }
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
                .map_err(|e| SubmitError::Store(StoreError(format!("job spec: {e}"))))?,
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
                store.prune(keep)?;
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

    /// Holds a free worker, then claims an item; sleeps when there is none until work
    /// is queued (here or, through the store's wake-ups, elsewhere) or half a lease has
    /// passed (expired leases of dead instances are taken over then).
    async fn dispatch(self: Arc<Self>) {
        let mut shutdown = self.shutdown_tx.subscribe();
        let lease = self.limits.lease();
        let idle_wait = Duration::from_millis((lease / 2).max(50) as u64);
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
                .with_store(move |store| store.claim(&owner, now_ms(), lease))
                .await;
            let wait = match claimed {
                Ok(Some(item)) => {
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
                Ok(None) => idle_wait,
                Err(e) => {
                    tracing::error!(error = %e, "cannot claim work; retrying in a second");
                    Duration::from_secs(1)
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
    async fn heartbeat(self: Arc<Self>) {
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
                    tracing::error!(job = id, error = %e, "cannot record the failure; the job runs again later");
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

    /// Runs one work item to its end; whatever fails on the way (even a panic in this
    /// code) ends the job `failed` with the reason.
    async fn run_item(self: Arc<Self>, item: Claimed, permit: OwnedSemaphorePermit) {
        let run = AssertUnwindSafe(self.clone().run_item_inner(item, permit)).catch_unwind();
        if let Err(p) = run.await {
            let why = format!("the job runner failed: {}", panic_message(p));
            self.fail_job(item.job, internal(why)).await;
        }
    }

    /// Gives an item back to the store (a shutdown interrupted it).
    async fn release(&self, item: Claimed) {
        let owner = self.instance.clone();
        if let Err(e) = self
            .with_store(move |store| store.release(&item, &owner))
            .await
        {
            tracing::error!(job = item.job, error = %e, "cannot give the work back; it is taken over when its lease expires");
        }
    }

    async fn run_item_inner(self: Arc<Self>, item: Claimed, permit: OwnedSemaphorePermit) {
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
            .with_store(move |store| store.start(&item, now_ms(), max_attempts))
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
                self.fail_job(id, internal(format!("the job could not start: {e}")))
                    .await;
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
    async fn end_item(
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
            return; // the run that could not be stored has ended the job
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
            .with_store(move |store| store.finish(id, outcome, &progress, end_ms))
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
                self.fail_job(id, internal(format!("{what}: {e}"))).await;
            }
        }
    }

    /// The sweep's runs as this instance knows them: resolved once (on a simulation
    /// thread, phase `resolving`), with the number of rows already stored.
    async fn sweep_ctx(
        &self,
        id: u64,
        spec: SweepSpec,
        live: &Arc<LiveJob>,
    ) -> Result<Arc<SweepCtx>, JobError> {
        let mut slot = live.sweep.lock().await;
        if let Some(ctx) = &*slot {
            return Ok(ctx.clone());
        }
        live.publish(Progress {
            phase: JobPhase::Resolving,
            ..live.progress()
        });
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
        let (plan, durations) = resolved("sweep", planned)?;
        let stored = self
            .with_store(move |s| s.sweep_rows(id))
            .await
            .map_err(|e| internal(format!("cannot read the finished runs: {e}")))?
            .len() as u32;
        let total = u32::try_from(plan.len()).unwrap_or(u32::MAX);
        if stored > 0 {
            tracing::info!(job = id, done = stored, total, "sweep resumes");
        }
        let ctx = Arc::new(SweepCtx {
            all: durations.iter().sum(),
            plan,
            total,
            started: Instant::now(),
            batches: Mutex::new((0, 0)),
            spare: Mutex::new(HashMap::new()),
            tracker: Mutex::new((stored, HashMap::new())),
        });
        *slot = Some(ctx.clone());
        Ok(ctx)
    }

    /// A sweep's progress: stored rows' simulated time (at the mean run duration) plus
    /// the current time of the runs running here.
    fn publish_sweep(ctx: &SweepCtx, live: &LiveJob) {
        let g = lock(&ctx.tracker);
        let (done_n, active) = &*g;
        let mean = if ctx.total > 0 {
            ctx.all / f64::from(ctx.total)
        } else {
            0.0
        };
        let t = (f64::from(*done_n) * mean + active.values().sum::<f64>()).min(ctx.all);
        live.publish(Progress {
            phase: JobPhase::Running,
            fraction: if ctx.all > 0.0 {
                (t / ctx.all).clamp(0.0, 1.0)
            } else {
                0.0
            },
            simulated_time: t,
            simulated_duration: ctx.all,
            runs_done: *done_n,
            runs_total: ctx.total,
        });
    }

    /// A batch of a sweep's runs: `item` and up to [`Limits::lanes`] − 1 more of the
    /// sweep's queued runs claimed with it run together on one worker in SIMD lanes
    /// ([`coopsim_sim::sim::batch`]; each run's result is its own run's, bit for bit),
    /// and each run's row is stored as the run ends; the last row ends the job. Runs that
    /// cannot share the lanes (another model) are given back at once for any worker.
    async fn run_sweep_item(
        self: &Arc<Self>,
        item: Claimed,
        rec: JobRecord,
        spec: SweepSpec,
        live: &Arc<LiveJob>,
        permit: OwnedSemaphorePermit,
    ) {
        let id = item.job;
        // The item keeps its worker while the sweep resolves.
        let ctx = match self.sweep_ctx(id, spec, live).await {
            Ok(c) => c,
            Err(error) => {
                let progress = live.progress();
                let outcome = Outcome::Failed { error };
                self.end_item(item, rec, live, outcome, progress, Instant::now())
                    .await;
                return;
            }
        };
        Self::publish_sweep(&ctx, live);
        if live.cancelled() {
            let progress = live.progress();
            self.end_item(item, rec, live, Outcome::Cancelled, progress, ctx.started)
                .await;
            return;
        }
        let primary = item.index;
        let mut runs = HashMap::from([(
            item.index,
            HeldRun {
                item,
                rec,
                extra: false,
            },
        )]);
        if self.limits.lanes() > 1 && ctx.batching() {
            for r in self.claim_batch(id, live).await {
                runs.insert(r.item.index, r);
            }
        }
        // The claimed run leads (its model is the batch's), the others follow by index.
        let mut order: Vec<u32> = runs.keys().copied().filter(|&i| i != primary).collect();
        order.sort_unstable();
        order.insert(0, primary);
        let mut permit = Some(permit);
        let mut retried = false;
        loop {
            let permit = match permit.take() {
                Some(p) => p,
                // The retry waits for a worker like any other run.
                None => match self.permits.clone().acquire_owned().await {
                    Ok(p) => p,
                    Err(_) => break,
                },
            };
            let (lanes, give_back) = if retried {
                (1, false)
            } else {
                (self.limits.lanes(), true)
            };
            let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
            let simulation = self.simulate_batch(
                ctx.clone(),
                std::mem::take(&mut order),
                permit,
                live.clone(),
                tx,
                lanes,
                give_back,
            );
            let news = async {
                while let Some(n) = rx.recv().await {
                    match n {
                        BatchNews::Alone(index) => {
                            // A run that cannot be given back (the store failed) stays
                            // here and runs alone after the batch.
                            if let Some(run) = runs.remove(&index)
                                && let Err(run) = self.give_back(run, live).await
                            {
                                runs.insert(index, run);
                            }
                        }
                        BatchNews::Ended(index, out) => {
                            if let Some(run) = runs.remove(&index) {
                                self.sweep_run_ended(run, &ctx, live, *out).await;
                            }
                        }
                    }
                }
            };
            let (ran, ()) = tokio::join!(simulation, news);
            if runs.is_empty() {
                break;
            }
            // Runs not reported (a panic took the batch down) or kept after a failed
            // give-back: once more, each alone; then a run that fails so has its row say
            // why (a cancelled job's runs end cancelled, or go back at a shutdown).
            let why = match ran {
                Ok(Ok(())) => "the batch ended without its result".to_string(),
                Ok(Err(p)) => format!("the simulation panicked: {}", panic_message(p)),
                Err(e) => format!("worker failed: {e}"),
            };
            if retried || live.cancelled() {
                let mut left: Vec<HeldRun> = std::mem::take(&mut runs).into_values().collect();
                left.sort_unstable_by_key(|r| r.item.index);
                for run in left {
                    let out = if live.cancelled() {
                        RunOutcome::Cancelled
                    } else {
                        RunOutcome::Failed(internal(why.clone()))
                    };
                    self.sweep_run_ended(run, &ctx, live, out).await;
                }
                break;
            }
            tracing::warn!(job = id, runs = runs.len(), reason = %why, "runs of a batch run again, each alone");
            retried = true;
            order = runs.keys().copied().collect();
            order.sort_unstable();
        }
    }

    /// Up to [`Limits::lanes`] − 1 more queued runs of sweep `id`, claimed and started.
    async fn claim_batch(&self, id: u64, live: &Arc<LiveJob>) -> Vec<HeldRun> {
        let owner = self.instance.clone();
        let lease = self.limits.lease();
        let max = u32::try_from(self.limits.lanes().saturating_sub(1)).unwrap_or(0);
        let claimed = match self
            .with_store(move |s| s.claim_more(id, &owner, now_ms(), lease, max))
            .await
        {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(job = id, error = %e, "cannot claim more runs; the run goes alone");
                return Vec::new();
            }
        };
        let max_attempts = self.limits.max_attempts;
        let mut runs = Vec::with_capacity(claimed.len());
        for item in claimed {
            lock(&self.held).insert((id, item.index));
            if item.took_over {
                self.metrics.takeovers.inc();
                tracing::warn!(
                    job = id,
                    run = item.index,
                    "lease taken over from an instance that stopped renewing it"
                );
            }
            match self
                .with_store(move |store| store.start(&item, now_ms(), max_attempts))
                .await
            {
                Ok(Started::Running { record, .. }) => {
                    live.items.fetch_add(1, Ordering::SeqCst);
                    runs.push(HeldRun {
                        item,
                        rec: record,
                        extra: true,
                    });
                    continue;
                }
                Ok(Started::GaveUp(rec)) => {
                    // The job has ended failed: the batch stops at once.
                    tracing::warn!(job = id, attempts = rec.attempts, "job given up");
                    live.stop(CANCEL_USER);
                    self.end_job(rec);
                }
                Ok(Started::NotQueued) => {}
                Err(e) => {
                    tracing::warn!(job = id, run = item.index, error = %e, "cannot start a run of the batch; giving it back");
                    self.release(item).await;
                }
            }
            lock(&self.held).remove(&(id, item.index));
        }
        runs
    }

    /// Gives a run of a batch that cannot share its lanes back to the queue, as if it
    /// had not been claimed, and wakes a worker for it; the run back when the store
    /// fails (this instance's heartbeat would renew its lease for ever).
    async fn give_back(&self, run: HeldRun, live: &Arc<LiveJob>) -> Result<(), HeldRun> {
        let item = run.item;
        let owner = self.instance.clone();
        if let Err(e) = self
            .with_store(move |store| store.unclaim(&item, &owner))
            .await
        {
            tracing::warn!(job = item.job, run = item.index, error = %e, "cannot give a run back; it runs here alone");
            return Err(run);
        }
        self.run_left(&run, live);
        self.wake.notify_one();
        Ok(())
    }

    /// A run of a batch this worker no longer holds (the batch's first run is held
    /// until the batch ends, by [`Manager::run_item`]'s caller).
    fn run_left(&self, run: &HeldRun, live: &LiveJob) {
        if run.extra {
            live.items.fetch_sub(1, Ordering::SeqCst);
            lock(&self.held).remove(&(run.item.job, run.item.index));
        }
    }

    /// One run of a sweep ended: its row is stored; the last row ends the job.
    async fn sweep_run_ended(
        &self,
        run: HeldRun,
        ctx: &Arc<SweepCtx>,
        live: &Arc<LiveJob>,
        out: RunOutcome<SweepRunSummary>,
    ) {
        self.sweep_row(&run, ctx, live, out).await;
        self.run_left(&run, live);
    }

    async fn sweep_row(
        &self,
        run: &HeldRun,
        ctx: &Arc<SweepCtx>,
        live: &Arc<LiveJob>,
        out: RunOutcome<SweepRunSummary>,
    ) {
        let (item, rec) = (run.item, run.rec.clone());
        let (id, index) = (item.job, item.index);
        lock(&ctx.tracker).1.remove(&index);
        let outcome = match out {
            RunOutcome::Done(s) => Ok(s),
            RunOutcome::Failed(e) => Err(format!("{}: {}", e.code, e.message)),
            RunOutcome::Cancelled => {
                let progress = live.progress();
                self.end_item(item, rec, live, Outcome::Cancelled, progress, ctx.started)
                    .await;
                return;
            }
        };
        let row = sweep::row(&ctx.plan, index, outcome);
        let stored = match serde_json::to_string(&row) {
            Ok(text) => {
                self.with_store(move |s| s.put_sweep_row(id, index, &text))
                    .await
            }
            Err(e) => Err(StoreError(format!("row {index}: {e}"))),
        };
        match stored {
            Ok(RowStored::NotRunning) => {
                // Cancelled, deleted or ended meanwhile: stop the other runs here.
                live.stop(CANCEL_USER);
            }
            Ok(RowStored::Done { done }) => {
                {
                    let mut g = lock(&ctx.tracker);
                    g.0 = g.0.max(done);
                }
                Self::publish_sweep(ctx, live);
            }
            Ok(RowStored::Last) => {
                let (outcome, progress) = match self.assemble(id, ctx).await {
                    Ok(done) => done,
                    Err(error) => (Outcome::Failed { error }, live.progress()),
                };
                live.publish(progress);
                self.end_item(item, rec, live, outcome, progress, ctx.started)
                    .await;
            }
            Err(e) => {
                live.stop(CANCEL_FAILED);
                self.fail_job(
                    id,
                    internal(format!("the row of run {index} could not be stored: {e}")),
                )
                .await;
            }
        }
    }

    /// Runs `indices` of a sweep on one simulation thread, holding `permit`: each run is
    /// built and compiled there; the ones that share the first one's model run in SIMD
    /// lanes ([`batch::run_with_lanes`]), the others are reported [`BatchNews::Alone`]; each
    /// run is reported [`BatchNews::Ended`] as it ends, with its row's summary.
    #[allow(clippy::too_many_arguments)]
    async fn simulate_batch(
        &self,
        ctx: Arc<SweepCtx>,
        indices: Vec<u32>,
        permit: OwnedSemaphorePermit,
        live: Arc<LiveJob>,
        tx: tokio::sync::mpsc::UnboundedSender<BatchNews>,
        lanes: usize,
        give_back: bool,
    ) -> Result<std::thread::Result<()>, String> {
        let metrics = self.metrics.clone();
        let max_samples = self.limits.max_run_samples;
        self.pool
            .run(move || {
                let _permit = permit;
                let started = Instant::now();
                let out = std::panic::catch_unwind(AssertUnwindSafe(|| {
                    let send = |n: BatchNews| {
                        let _ = tx.send(n); // the job's task has gone: nothing to report
                    };
                    let mut sims: Vec<(usize, Simulation)> = Vec::with_capacity(indices.len());
                    let mut sizes = HashMap::new();
                    for &index in &indices {
                        let scenario = ctx.plan.scenario(index as usize);
                        if let Ok(s) = &scenario {
                            sizes.insert(index as usize, (s.sim.steps(), s.sim.duration));
                        }
                        if let Some(sim) = lock(&ctx.spare).remove(&index) {
                            sims.push((index as usize, sim));
                            continue;
                        }
                        match compile(scenario, max_samples, &metrics) {
                            Ok(sim) => sims.push((index as usize, sim)),
                            Err(e) => {
                                send(BatchNews::Ended(index, Box::new(RunOutcome::Failed(e))))
                            }
                        }
                    }
                    // The first run's model is the batch's; the others go back (or, on
                    // a retry, run here too).
                    let mut batch = Vec::with_capacity(sims.len());
                    let mut others = 0;
                    for (index, sim) in sims {
                        match batch.first() {
                            Some((_, lead)) if give_back && !batch::batchable(lead, &sim) => {
                                others += 1;
                                let mut spare = lock(&ctx.spare);
                                if spare.len() < batch::LOOKAHEAD {
                                    spare.insert(index as u32, sim);
                                }
                                drop(spare);
                                send(BatchNews::Alone(index as u32));
                            }
                            _ => batch.push((index, sim)),
                        }
                    }
                    if give_back && batch.len() + others > 1 {
                        ctx.tried_batch(batch.len() > 1);
                    }
                    let batched = lanes > 1 && batch.len() > 1;
                    let mut last = Instant::now();
                    batch::run_with_lanes(
                        lanes,
                        &mut batch.into_iter(),
                        &mut |index, t, _| {
                            if live.cancelled() {
                                return false;
                            }
                            lock(&ctx.tracker).1.insert(index as u32, t);
                            if last.elapsed() >= PUBLISH_EVERY {
                                last = Instant::now();
                                Self::publish_sweep(&ctx, &live);
                            }
                            true
                        },
                        &mut |index, result| {
                            let out = match result {
                                Err(SimError::Cancelled { .. }) => RunOutcome::Cancelled,
                                Err(e) => RunOutcome::Failed(JobError {
                                    code: "simulation_error".into(),
                                    message: e.to_string(),
                                }),
                                Ok(r) => {
                                    if let Some(&(steps, duration)) = sizes.get(&index) {
                                        metrics.steps.inc_by(steps);
                                        metrics.simulated_seconds.inc_by(duration);
                                    }
                                    metrics.runs.inc();
                                    if batched {
                                        metrics.batched_runs.inc();
                                    }
                                    RunOutcome::Done(sweep::summarize(&r))
                                }
                            };
                            send(BatchNews::Ended(index as u32, Box::new(out)));
                        },
                    );
                }));
                metrics.busy_seconds.inc_by(started.elapsed().as_secs_f64());
                out
            })
            .await
    }

    /// Every run has its row in the store: the result is assembled from them (rows of
    /// every instance and attempt), off the executor.
    async fn assemble(
        &self,
        id: u64,
        ctx: &Arc<SweepCtx>,
    ) -> Result<(Outcome, Progress), JobError> {
        let total = ctx.total;
        let started = ctx.started;
        let plan_ctx = ctx.clone();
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
                let result = sweep::table(&plan_ctx.plan, rows, started.elapsed().as_secs_f64());
                serde_json::to_string(&result).map_err(|e| StoreError(e.to_string()))
            })
            .await;
        let result = assembled.map_err(|e| internal(format!("cannot assemble the sweep: {e}")))?;
        Ok((
            Outcome::Succeeded { result },
            Progress {
                phase: JobPhase::Done,
                fraction: 1.0,
                simulated_time: ctx.all,
                simulated_duration: ctx.all,
                runs_done: total,
                runs_total: total,
            },
        ))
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
                let scenario = scenario();
                let size = scenario
                    .as_ref()
                    .ok()
                    .map(|s| (s.sim.steps(), s.sim.duration));
                let sim = match compile(scenario, max_samples, &metrics) {
                    Ok(sim) => sim,
                    Err(e) => return RunOutcome::Failed(e),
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
                    Err(SimError::Cancelled { .. }) => RunOutcome::Cancelled,
                    Err(e) => fail("simulation_error", e.to_string()),
                    Ok(r) => {
                        if let Some((steps, duration)) = size {
                            metrics.steps.inc_by(steps);
                            metrics.simulated_seconds.inc_by(duration);
                        }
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
