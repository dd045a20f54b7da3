//! Single runs on a worker: the scenario compiled and run on a simulation thread
//! (also the compile step of a sweep's runs, [`compile`]), its progress published, its
//! result serialised there.

use super::{LiveJob, Manager, PUBLISH_EVERY, internal, panic_message};
use crate::metrics::Metrics;
use crate::store::Outcome;
use coopsim_api::{JobError, JobPhase, Progress, Scenario, SimResult};
use coopsim_sim::Simulation;
use coopsim_sim::sim::closed_loop::SimError;
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::OwnedSemaphorePermit;

/// The outcome of one simulation on a worker.
pub(super) enum RunOutcome<T> {
    Done(T),
    Failed(JobError),
    Cancelled,
}

/// Builds a run on a simulation thread: its sample count checked against `max_samples`,
/// compiled once (counted in `metrics`).
pub(super) fn compile(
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
pub(super) type Finish<T> = Box<dyn FnOnce(SimResult) -> Result<T, String> + Send>;

impl Manager {
    /// One simulation on a simulation thread, holding `permit`: builds the scenario
    /// (`scenario`, also on that thread), checks its sample count, compiles it once,
    /// runs it and hands the result to `finish` there.
    pub(super) async fn simulate<T: Send + 'static>(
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

    pub(super) async fn run_single(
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
}
