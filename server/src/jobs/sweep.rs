//! Sweeps on a worker: the sweep's runs resolved once per instance ([`SweepCtx`]),
//! batches of its runs in SIMD lanes (claimed together, the ones of another model given
//! back), each run's row stored as it ends, and the table assembled from the stored rows
//! by the instance that stored the last one ([`assemble_rows`], shared with class jobs).

use super::run::{RunOutcome, compile};
use super::{
    CANCEL_FAILED, CANCEL_USER, LiveJob, Manager, PUBLISH_EVERY, internal, lock, panic_message,
    resolved,
};
use crate::store::{Claimed, JobRecord, JobStore, Outcome, RowStored, Started, StoreError};
use crate::time::now_ms;
use coopsim_api::{JobError, JobPhase, Progress, SweepRow, SweepRunSummary, SweepSpec};
use coopsim_sim::sim::batch;
use coopsim_sim::sim::closed_loop::SimError;
use coopsim_sim::sweep::SweepPlan;
use coopsim_sim::{Simulation, sweep};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::OwnedSemaphorePermit;

/// A sweep as this instance knows it: its runs, and the progress of its own runs.
pub(super) struct SweepCtx {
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

/// A run of a sweep this worker holds: its claim and its job's record at its start.
pub(super) struct HeldRun {
    item: Claimed,
    rec: JobRecord,
    /// Claimed with the batch's first run ([`JobStore::claim_more`]).
    extra: bool,
}

/// What a batch's simulation thread reports of its runs.
pub(super) enum BatchNews {
    /// The run cannot share the batch's lanes: it goes back to the queue.
    Alone(u32),
    /// The run ended.
    Ended(u32, Box<RunOutcome<SweepRunSummary>>),
}

impl Manager {
    /// The sweep's runs as this instance knows them: resolved once (on a simulation
    /// thread, phase `resolving`), with the number of rows already stored.
    pub(super) async fn sweep_ctx(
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
            .persist("reading a sweep's rows", move |s| s.sweep_rows(id))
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
    pub(super) fn publish_sweep(ctx: &SweepCtx, live: &LiveJob) {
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
    pub(super) async fn run_sweep_item(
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
    pub(super) async fn claim_batch(&self, id: u64, live: &Arc<LiveJob>) -> Vec<HeldRun> {
        let owner = self.instance.clone();
        let lease = self.limits.lease();
        let max = u32::try_from(self.limits.lanes().saturating_sub(1)).unwrap_or(0);
        let claimed = match self
            .store_once(Arc::new(move |s: &dyn JobStore| {
                s.claim_more(id, &owner, now_ms(), lease, max)
            }))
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
                .persist("a run's start", move |store| {
                    store.start(&item, now_ms(), max_attempts)
                })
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
    pub(super) async fn give_back(&self, run: HeldRun, live: &Arc<LiveJob>) -> Result<(), HeldRun> {
        let item = run.item;
        let owner = self.instance.clone();
        if let Err(e) = self
            .store_once(Arc::new(move |store: &dyn JobStore| {
                store.unclaim(&item, &owner)
            }))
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
    pub(super) fn run_left(&self, run: &HeldRun, live: &LiveJob) {
        if run.extra {
            live.items.fetch_sub(1, Ordering::SeqCst);
            lock(&self.held).remove(&(run.item.job, run.item.index));
        }
    }

    /// One run of a sweep ended: its row is stored; the last row ends the job.
    pub(super) async fn sweep_run_ended(
        &self,
        run: HeldRun,
        ctx: &Arc<SweepCtx>,
        live: &Arc<LiveJob>,
        out: RunOutcome<SweepRunSummary>,
    ) {
        self.sweep_row(&run, ctx, live, out).await;
        self.run_left(&run, live);
    }

    pub(super) async fn sweep_row(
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
                self.persist("a sweep's row", move |s| s.put_sweep_row(id, index, &text))
                    .await
            }
            Err(e) => Err(StoreError::permanent(format!("row {index}: {e}"))),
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
                let what = format!("the row of run {index} could not be stored");
                self.store_failed(id, &what, e).await;
                self.release(item).await;
            }
        }
    }

    /// Runs `indices` of a sweep on one simulation thread, holding `permit`: each run is
    /// built and compiled there; the ones that share the first one's model run in SIMD
    /// lanes ([`batch::run_with_lanes`]), the others are reported [`BatchNews::Alone`]; each
    /// run is reported [`BatchNews::Ended`] as it ends, with its row's summary.
    #[allow(clippy::too_many_arguments)]
    pub(super) async fn simulate_batch(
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
    pub(super) async fn assemble(
        &self,
        id: u64,
        ctx: &Arc<SweepCtx>,
    ) -> Result<(Outcome, Progress), JobError> {
        let total = ctx.total;
        let started = ctx.started;
        let plan_ctx = ctx.clone();
        let assembled = self
            .persist("assembling a sweep", move |store| {
                assemble_rows(store, id, total, |rows: Vec<SweepRow>| {
                    sweep::table(&plan_ctx.plan, rows, started.elapsed().as_secs_f64())
                })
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
}

/// The result of a job made of stored rows (a sweep's runs, a class's students; rows of
/// every instance and attempt): the `total` rows of job `id` read back, each parsed as
/// an `R`, and `build`'s value of them serialised. An error when a row is unreadable or
/// missing.
pub(super) fn assemble_rows<R: DeserializeOwned, T: Serialize>(
    store: &dyn JobStore,
    id: u64,
    total: u32,
    build: impl FnOnce(Vec<R>) -> T,
) -> Result<String, StoreError> {
    let rows = store.sweep_rows(id)?;
    let rows: Vec<R> = rows
        .iter()
        .map(|(i, text)| {
            serde_json::from_str(text)
                .map_err(|e| StoreError::permanent(format!("stored row {i} unreadable: {e}")))
        })
        .collect::<Result<_, _>>()?;
    if rows.len() != total as usize {
        return Err(StoreError::permanent(format!(
            "{} of the {total} rows are stored",
            rows.len()
        )));
    }
    serde_json::to_string(&build(rows)).map_err(|e| StoreError::permanent(e.to_string()))
}
