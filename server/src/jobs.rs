//! The job manager: a FIFO queue of persisted jobs, a dispatcher, and simulations on
//! a fixed pool of simulation threads ([`crate::pool`]; a semaphore with one permit per
//! worker; the async executor never runs a simulation). Runs of a sweep take one permit each, so
//! they spread over all workers.
//!
//! Life of a job: submitted (`queued`, persisted first), started (`running`), finished
//! (`succeeded | failed | cancelled`, with the result in the same write). A shutdown
//! puts running jobs back to `queued`; a crash leaves them `running`, and the next
//! start re-queues them ([`JobStore::recover`]): at-least-once execution.

use crate::pool::SimPool;
use crate::store::{JobRecord, JobStore, NewJob, Outcome, StoreError};
use crate::time::now_ms;
use coopsim_api::{
    JobError, JobKind, JobStatus, Progress, Scenario, SweepBase, SweepResult, SweepRow, SweepSpec,
};
use coopsim_sim::{Simulation, sweep};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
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
    /// Recorded samples of one run (its result is stored whole: about 1.5 KB of JSON
    /// per sample).
    pub max_run_samples: u64,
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
        }
    }
}

/// What a worker runs; persisted as the job's spec (resolved at submission, so a later
/// change of a preset does not change a stored job).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum JobSpec {
    Run { scenario: Box<Scenario> },
    Sweep { sweep: SweepSpec },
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

/// In-memory state of a job that has not ended: its cancel flag and live progress.
pub struct LiveJob {
    cancel: AtomicU8,
    progress: watch::Sender<Progress>,
}

impl LiveJob {
    fn new(p: Progress) -> Arc<LiveJob> {
        Arc::new(LiveJob {
            cancel: AtomicU8::new(CANCEL_NONE),
            progress: watch::Sender::new(p),
        })
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed) != CANCEL_NONE
    }
}

/// Counters for `/metrics`.
#[derive(Default)]
pub struct Metrics {
    pub steps_total: AtomicU64,
    /// Simulated time in microseconds.
    pub simulated_us_total: AtomicU64,
    /// Wall time spent simulating, in microseconds.
    pub busy_us_total: AtomicU64,
    pub runs_total: AtomicU64,
    pub jobs_finished: AtomicU64,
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
    pub metrics: Metrics,
    queue: Mutex<VecDeque<u64>>,
    queue_notify: Notify,
    permits: Arc<Semaphore>,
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

/// The outcome of one simulation on a worker.
enum RunOutcome {
    Done(Box<coopsim_api::SimResult>),
    Failed(JobError),
    Cancelled,
}

const PUBLISH_EVERY: Duration = Duration::from_millis(50);

impl Manager {
    /// Opens the manager over `store`: re-queues jobs interrupted by a crash and starts
    /// the dispatcher (call from inside a tokio runtime).
    pub fn start(store: Arc<dyn JobStore>, limits: Limits) -> Result<Arc<Manager>, StoreError> {
        let queued = store.recover()?;
        let mut live = HashMap::new();
        for &id in &queued {
            let p = store.get(id)?.map(|r| r.progress).unwrap_or_default();
            live.insert(id, LiveJob::new(p));
        }
        let workers = limits.workers.max(1);
        let m = Arc::new(Manager {
            store,
            limits,
            metrics: Metrics::default(),
            queue: Mutex::new(queued.into()),
            queue_notify: Notify::new(),
            permits: Arc::new(Semaphore::new(workers)),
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

    fn live_job(&self, id: u64) -> Option<Arc<LiveJob>> {
        self.live.lock().unwrap().get(&id).cloned()
    }

    /// Jobs waiting to start.
    pub fn queue_len(&self) -> usize {
        self.queue.lock().unwrap().len()
    }

    /// A receiver that turns true when the server shuts down.
    pub fn shutdown_signal(&self) -> watch::Receiver<bool> {
        self.shutdown_tx.subscribe()
    }

    pub fn is_shutting_down(&self) -> bool {
        self.shutting_down.load(Ordering::SeqCst)
    }

    /// Live progress of a job that has not ended.
    pub fn live_progress(&self, id: u64) -> Option<watch::Receiver<Progress>> {
        self.live_job(id).map(|l| l.progress.subscribe())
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
            },
            label: sub.label,
            name: sub.name,
            spec: serde_json::to_string(&sub.spec).expect("a job spec serialises"),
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
        self.live
            .lock()
            .unwrap()
            .insert(rec.id, LiveJob::new(rec.progress));
        self.queue.lock().unwrap().push_back(rec.id);
        self.queue_notify.notify_waiters();
        tracing::info!(job = rec.id, kind = ?rec.kind, "job queued");
        Ok(rec)
    }

    /// Seconds until a queue slot is likely free: the queue's work at the mean job time.
    fn retry_after(&self, queued: usize) -> u64 {
        let done = self.metrics.jobs_finished.load(Ordering::Relaxed).max(1);
        let busy_s = self.metrics.busy_us_total.load(Ordering::Relaxed) as f64 * 1e-6;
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
                    self.queue.lock().unwrap().retain(|&j| j != id);
                    self.live.lock().unwrap().remove(&id);
                } else {
                    // It started meanwhile: cancel the run.
                    if let Some(l) = self.live_job(id) {
                        l.cancel.store(CANCEL_USER, Ordering::SeqCst);
                    }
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
            let mut q = self.queue.lock().unwrap();
            let before = q.len();
            q.retain(|&j| j != id);
            q.len() < before
        };
        if was_queued {
            // It will never start, so nothing else drops its live entry (and with it the
            // event streams that follow it).
            self.live.lock().unwrap().remove(&id);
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
            if !self.queue.lock().unwrap().is_empty() {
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
            let Some(id) = self.queue.lock().unwrap().pop_front() else {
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

    async fn run_job(self: Arc<Self>, id: u64, permit: OwnedSemaphorePermit) {
        let rec = match self
            .with_store(move |store| store.start(id, now_ms()))
            .await
        {
            Ok(Some(rec)) => rec,
            Ok(None) => {
                // Cancelled or deleted while queued.
                self.live.lock().unwrap().remove(&id);
                return;
            }
            Err(e) => {
                tracing::error!(job = id, error = %e, "cannot start job");
                return;
            }
        };
        let live = self
            .live_job(id)
            .unwrap_or_else(|| LiveJob::new(rec.progress));
        self.live.lock().unwrap().insert(id, live.clone());
        tracing::info!(job = id, attempt = rec.attempts, "job started");
        let started = Instant::now();
        let (outcome, progress) = match serde_json::from_str::<JobSpec>(&rec.spec) {
            Ok(JobSpec::Run { scenario }) => self.run_single(*scenario, &live, permit).await,
            Ok(JobSpec::Sweep { sweep }) => self.run_sweep(sweep, &live, permit).await,
            Err(e) => (
                Outcome::Failed {
                    error: JobError {
                        code: "internal_error".into(),
                        message: format!("stored job spec unreadable: {e}"),
                    },
                },
                rec.progress,
            ),
        };
        let wall = started.elapsed();
        let flag = live.cancel.load(Ordering::SeqCst);
        let write = if flag == CANCEL_SHUTDOWN {
            tracing::info!(job = id, "job interrupted by shutdown: re-queued");
            self.with_store(move |store| store.requeue(id)).await
        } else {
            let outcome = if flag == CANCEL_USER {
                Outcome::Cancelled
            } else {
                outcome
            };
            let status = outcome.status().as_str();
            tracing::info!(
                job = id,
                status,
                wall_s = wall.as_secs_f64(),
                "job finished"
            );
            self.metrics.jobs_finished.fetch_add(1, Ordering::Relaxed);
            self.with_store(move |store| store.finish(id, outcome, &progress, now_ms()).map(|_| ()))
                .await
        };
        if let Err(e) = write {
            tracing::error!(job = id, error = %e, "cannot record the end of a job");
        }
        // Dropping the live entry closes the progress channel: SSE streams then read the
        // final status from the store.
        self.live.lock().unwrap().remove(&id);
    }

    /// One simulation on a blocking thread, holding `permit`.
    async fn simulate(
        &self,
        scenario: Scenario,
        permit: OwnedSemaphorePermit,
        live: Arc<LiveJob>,
        on_progress: Arc<dyn Fn(f64) + Send + Sync>,
    ) -> RunOutcome {
        let task = self.pool.run(move || {
            let _permit = permit;
            let started = Instant::now();
            let out = std::panic::catch_unwind(AssertUnwindSafe(|| {
                let sim = Simulation::new(&scenario).map_err(|e| JobError {
                    code: "simulation_error".into(),
                    message: format!("invalid scenario: {e}"),
                })?;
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
                Ok::<_, JobError>(result)
            }));
            let wall = started.elapsed();
            (out, wall, scenario.sim.steps(), scenario.sim.duration)
        });
        let (out, wall, steps, duration) = match task.await {
            Ok(x) => x,
            Err(e) => {
                return RunOutcome::Failed(JobError {
                    code: "internal_error".into(),
                    message: format!("worker failed: {e}"),
                });
            }
        };
        self.metrics
            .busy_us_total
            .fetch_add(wall.as_micros() as u64, Ordering::Relaxed);
        match out {
            Err(p) => RunOutcome::Failed(JobError {
                code: "internal_error".into(),
                message: format!("the simulation panicked: {}", panic_message(p)),
            }),
            Ok(Err(e)) => RunOutcome::Failed(e),
            Ok(Ok(Err(coopsim_sim::sim::closed_loop::SimError::Cancelled { .. }))) => {
                RunOutcome::Cancelled
            }
            Ok(Ok(Err(e))) => RunOutcome::Failed(JobError {
                code: "simulation_error".into(),
                message: e.to_string(),
            }),
            Ok(Ok(Ok(r))) => {
                self.metrics.steps_total.fetch_add(steps, Ordering::Relaxed);
                self.metrics
                    .simulated_us_total
                    .fetch_add((duration * 1e6) as u64, Ordering::Relaxed);
                self.metrics.runs_total.fetch_add(1, Ordering::Relaxed);
                RunOutcome::Done(Box::new(r))
            }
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
        let publish = Arc::new(move |t: f64| {
            l.progress.send_replace(Progress {
                fraction: (t / duration).clamp(0.0, 1.0),
                simulated_time: t,
                simulated_duration: duration,
                runs_done: 0,
                runs_total: 1,
            });
        });
        let out = self.simulate(scenario, permit, live.clone(), publish).await;
        let mut progress = *live.progress.borrow();
        match out {
            RunOutcome::Done(r) => {
                progress = Progress {
                    fraction: 1.0,
                    simulated_time: duration,
                    simulated_duration: duration,
                    runs_done: 1,
                    runs_total: 1,
                };
                live.progress.send_replace(progress);
                let result = serde_json::to_string(&*r).expect("a result serialises");
                (Outcome::Succeeded { result }, progress)
            }
            RunOutcome::Failed(error) => (Outcome::Failed { error }, progress),
            RunOutcome::Cancelled => (Outcome::Cancelled, progress),
        }
    }

    async fn run_sweep(
        self: &Arc<Self>,
        spec: SweepSpec,
        live: &Arc<LiveJob>,
        permit: OwnedSemaphorePermit,
    ) -> (Outcome, Progress) {
        let started = Instant::now();
        let max_runs = self.limits.max_sweep_runs;
        let plan = tokio::task::spawn_blocking(move || sweep::expand_sweep(&spec, max_runs)).await;
        let plan = match plan {
            Ok(Ok(p)) => p,
            Ok(Err(e)) => {
                let error = JobError {
                    code: "simulation_error".into(),
                    message: format!("the sweep no longer expands: {e}"),
                };
                return (Outcome::Failed { error }, *live.progress.borrow());
            }
            Err(e) => {
                let error = JobError {
                    code: "internal_error".into(),
                    message: format!("sweep expansion failed: {e}"),
                };
                return (Outcome::Failed { error }, *live.progress.borrow());
            }
        };
        let total = plan.runs.len() as u32;
        let durations: Vec<f64> = plan
            .runs
            .iter()
            .map(|r| r.scenario.as_ref().map_or(0.0, |s| s.sim.duration))
            .collect();
        let all = plan.simulated_duration();
        // Progress: finished runs' simulated time plus the running ones' current time.
        let tracker = Arc::new(Mutex::new((0.0_f64, 0_u32, HashMap::<u32, f64>::new())));
        let publish_all = {
            let (tracker, live) = (tracker.clone(), live.clone());
            move || {
                let (done_t, done_n, active) = &*tracker.lock().unwrap();
                let t = done_t + active.values().sum::<f64>();
                live.progress.send_replace(Progress {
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
            }
        };
        let publish_all = Arc::new(publish_all);
        let mut tasks = tokio::task::JoinSet::new();
        let mut first = Some(permit);
        for (index, run) in plan.runs.iter().enumerate() {
            let index = index as u32;
            let Ok(scenario) = run.scenario.clone() else {
                continue;
            };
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
            let (m, l, tr, pa) = (
                self.clone(),
                live.clone(),
                tracker.clone(),
                publish_all.clone(),
            );
            let d = durations[index as usize];
            tasks.spawn(async move {
                let tr2 = tr.clone();
                let pa2 = pa.clone();
                let on = Arc::new(move |t: f64| {
                    tr2.lock().unwrap().2.insert(index, t);
                    pa2();
                });
                let out = m.simulate(scenario, permit, l, on).await;
                {
                    let mut g = tr.lock().unwrap();
                    g.2.remove(&index);
                    g.0 += d;
                    g.1 += 1;
                }
                pa();
                (index, out)
            });
        }
        let mut outcomes: HashMap<u32, RunOutcome> = HashMap::new();
        while let Some(joined) = tasks.join_next().await {
            match joined {
                Ok((i, o)) => {
                    outcomes.insert(i, o);
                }
                Err(e) => tracing::error!(error = %e, "sweep run task failed"),
            }
        }
        let progress = *live.progress.borrow();
        if live.cancelled() {
            return (Outcome::Cancelled, progress);
        }
        let mut rows = Vec::with_capacity(plan.runs.len());
        for (i, run) in plan.runs.iter().enumerate() {
            let (status, error, summary) = match (&run.scenario, outcomes.remove(&(i as u32))) {
                (Err(e), _) => (JobStatus::Failed, Some(e.clone()), None),
                (Ok(_), Some(RunOutcome::Done(r))) => {
                    (JobStatus::Succeeded, None, Some(sweep::summarize(&r)))
                }
                (Ok(_), Some(RunOutcome::Failed(e))) => (
                    JobStatus::Failed,
                    Some(format!("{}: {}", e.code, e.message)),
                    None,
                ),
                (Ok(_), Some(RunOutcome::Cancelled)) | (Ok(_), None) => {
                    (JobStatus::Cancelled, Some("not run".into()), None)
                }
            };
            rows.push(SweepRow {
                index: i as u32,
                values: run.values.clone(),
                status,
                error,
                summary,
            });
        }
        let succeeded = rows
            .iter()
            .filter(|r| r.status == JobStatus::Succeeded)
            .count() as u32;
        let result = SweepResult {
            format: coopsim_api::SWEEP_FORMAT.into(),
            name: plan.name.clone(),
            parameters: plan.parameters.clone(),
            runs: total,
            succeeded,
            failed: total - succeeded,
            aggregates: sweep::aggregates(&rows),
            rows,
            wall_time_s: started.elapsed().as_secs_f64(),
        };
        let progress = Progress {
            fraction: 1.0,
            simulated_time: all,
            simulated_duration: all,
            runs_done: total,
            runs_total: total,
        };
        live.progress.send_replace(progress);
        let result = serde_json::to_string(&result).expect("a sweep result serialises");
        (Outcome::Succeeded { result }, progress)
    }

    /// Graceful shutdown: refuse new jobs, stop the dispatcher, interrupt running jobs
    /// (they are re-queued and re-run at the next start) and wait up to `grace` for the
    /// workers to record that.
    pub async fn shutdown(&self, grace: Duration) {
        self.shutting_down.store(true, Ordering::SeqCst);
        self.shutdown_tx.send_replace(true);
        for l in self.live.lock().unwrap().values() {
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
