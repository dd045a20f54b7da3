//! Class jobs: a teaching lab run for a list of students, as one job on the same queue,
//! store, progress, cancel and event streams as runs and sweeps. Each student is one
//! unit of work on a simulation thread (holding one worker permit, so students spread
//! over all workers): their variant from their id, the steps the questions need, the
//! answers ([`crate::labs::student_answers`], the computation of
//! [`coopsim_sim::labs::answers`]). Every student's row is written to the store as it
//! finishes, keyed by (job, index) like a sweep's runs ([`JobStore::put_sweep_row`]),
//! so a class interrupted by a crash or a stop resumes with the missing students only.
//! The result is the instructor sheet ([`crate::labs::LabClassSheet`]).
//!
//! [`JobStore::put_sweep_row`]: crate::store::JobStore::put_sweep_row

use super::sweep::assemble_rows;
use super::{
    CANCEL_FAILED, CANCEL_NONE, CANCEL_USER, LiveJob, Manager, PUBLISH_EVERY, internal, lock,
    panic_message, resolved,
};
use crate::labs::{self as class_labs, LabClassRow, VariantCost};
use crate::store::{Outcome, RowStored, StoreError};
use coopsim_api::{JobError, JobPhase, JobStatus, Lab, Progress};
use coopsim_sim::labs;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeSet, HashMap};
use std::panic::AssertUnwindSafe;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::OwnedSemaphorePermit;

/// What a class job runs; persisted as the job's spec.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClassSpec {
    /// The lab as it was at submission (a later change of a shipped lab does not change
    /// a stored job).
    pub lab: Lab,
    /// The students' ids (trimmed, unique).
    pub students: Vec<String>,
}

impl Manager {
    pub(super) async fn run_class(
        self: &Arc<Self>,
        id: u64,
        spec: ClassSpec,
        live: &Arc<LiveJob>,
        permit: OwnedSemaphorePermit,
    ) -> (Outcome, Progress) {
        let started = Instant::now();
        let failed = |error: JobError| (Outcome::Failed { error }, live.progress());
        live.publish(Progress {
            phase: JobPhase::Resolving,
            ..live.progress()
        });
        // Each student's cost (variants and scenario parses: CPU work, on a simulation
        // thread), checked against the sample limit again as for any run.
        let spec = Arc::new(spec);
        let max_samples = self.limits.max_run_samples;
        let planned = {
            let spec = spec.clone();
            self.pool
                .run(move || {
                    std::panic::catch_unwind(AssertUnwindSafe(|| {
                        spec.students
                            .iter()
                            .map(|s| {
                                let v = labs::variant(&spec.lab, labs::seed_of(s), Some(s))
                                    .map_err(|e| format!("{s:?}: {e}"))?;
                                class_labs::variant_cost(&spec.lab, &v)
                                    .map_err(|e| format!("{s:?}: {e}"))
                            })
                            .collect::<Result<Vec<VariantCost>, String>>()
                    }))
                })
                .await
        };
        let costs = match resolved("class", planned) {
            Ok(c) => c,
            Err(e) => return failed(e),
        };
        if let Some((s, c)) = spec
            .students
            .iter()
            .zip(&costs)
            .find(|(_, c)| c.max_samples > max_samples)
        {
            return failed(JobError {
                code: "limit_exceeded".into(),
                message: format!(
                    "a run of {s:?}'s variant records {} samples, more than the limit of {max_samples} (--max-run-samples)",
                    c.max_samples
                ),
            });
        }
        let done: BTreeSet<u32> = match self
            .persist("reading a class's rows", move |s| s.sweep_rows(id))
            .await
        {
            Ok(rows) => rows.into_iter().map(|(i, _)| i).collect(),
            Err(e) => {
                return failed(internal(format!("cannot read the finished students: {e}")));
            }
        };
        let total = u32::try_from(spec.students.len()).unwrap_or(u32::MAX);
        let costs = Arc::new(costs);
        let all: f64 = costs.iter().map(|c| c.duration).sum();
        let duration_of = {
            let c = costs.clone();
            move |i: u32| c.get(i as usize).map_or(0.0, |c| c.duration)
        };
        if !done.is_empty() {
            tracing::info!(job = id, done = done.len(), total, "class resumes");
        }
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
            let (m, l, tr, pa, spec, failure, costs) = (
                self.clone(),
                live.clone(),
                tracker.clone(),
                publish_all.clone(),
                spec.clone(),
                failure.clone(),
                costs.clone(),
            );
            let d = duration_of(index);
            tasks.spawn(async move {
                let (l2, tr2, pa2, spec2) = (l.clone(), tr.clone(), pa.clone(), spec.clone());
                let (metrics, busy) = (m.metrics.clone(), m.metrics.clone());
                let out = m
                    .pool
                    .run(move || {
                        let _permit = permit;
                        let t0 = Instant::now();
                        let student = spec2
                            .students
                            .get(index as usize)
                            .cloned()
                            .unwrap_or_default();
                        let out = std::panic::catch_unwind(AssertUnwindSafe(|| {
                            let mut last = Instant::now();
                            class_labs::student_answers(&spec2.lab, &student, &mut |t| {
                                if l2.cancelled() {
                                    return false;
                                }
                                if last.elapsed() >= PUBLISH_EVERY {
                                    last = Instant::now();
                                    lock(&tr2).2.insert(index, t);
                                    pa2();
                                }
                                true
                            })
                        }));
                        busy.busy_seconds.inc_by(t0.elapsed().as_secs_f64());
                        (student, out)
                    })
                    .await;
                let (student, out) = match out {
                    Ok(x) => x,
                    Err(e) => {
                        lock(&failure).get_or_insert(internal(format!("worker failed: {e}")));
                        let _ = l.cancel.compare_exchange(
                            CANCEL_NONE,
                            CANCEL_FAILED,
                            Ordering::SeqCst,
                            Ordering::SeqCst,
                        );
                        return;
                    }
                };
                let seed = labs::seed_of(&student);
                let mut row = LabClassRow {
                    index,
                    student,
                    seed,
                    values: Vec::new(),
                    status: JobStatus::Succeeded,
                    error: None,
                    answers: Default::default(),
                };
                match out {
                    Ok(Ok((variant, answers))) => {
                        let cost = costs.get(index as usize).copied().unwrap_or_default();
                        let n = labs::steps_needed(&spec.lab).len() as u64;
                        metrics.compiles.inc_by(n);
                        metrics.runs.inc_by(n);
                        metrics.steps.inc_by(cost.steps);
                        metrics.simulated_seconds.inc_by(cost.duration);
                        row.values = variant.values;
                        row.answers = answers.answers;
                    }
                    Ok(Err(e)) => {
                        if l.cancelled() {
                            lock(&tr).2.remove(&index);
                            return; // not a row: the job is cancelled or interrupted
                        }
                        row.status = JobStatus::Failed;
                        row.error = Some(e.0);
                    }
                    Err(p) => {
                        row.status = JobStatus::Failed;
                        row.error = Some(format!("the computation panicked: {}", panic_message(p)));
                    }
                }
                if row.values.is_empty() {
                    // A failed student still gets their variant's values on the sheet.
                    if let Ok(v) = labs::variant(&spec.lab, seed, None) {
                        row.values = v.values;
                    }
                }
                let stored = match serde_json::to_string(&row) {
                    Ok(text) => {
                        m.persist("a student's row", move |s| {
                            s.put_sweep_row(id, index, &text)
                        })
                        .await
                    }
                    Err(e) => Err(StoreError::permanent(format!("student {index}: {e}"))),
                };
                match stored {
                    Ok(RowStored::Done { .. } | RowStored::Last) => {}
                    Ok(RowStored::NotRunning) => {
                        // The job no longer runs (deleted): stop the other students.
                        let _ = l.cancel.compare_exchange(
                            CANCEL_NONE,
                            CANCEL_USER,
                            Ordering::SeqCst,
                            Ordering::SeqCst,
                        );
                    }
                    Err(e) => {
                        lock(&failure).get_or_insert(internal(format!(
                            "the row of student {index} could not be stored: {e}"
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
                lock(&failure).get_or_insert(internal(format!("a student failed: {e}")));
            }
        }
        if let Some(error) = lock(&failure).take() {
            return failed(error);
        }
        let progress = live.progress();
        if live.cancelled() {
            return (Outcome::Cancelled, progress);
        }
        // Every student has a row in the store: the sheet is assembled from them (rows
        // of earlier attempts included), off the executor.
        let assembled = self
            .persist("assembling a class sheet", move |store| {
                assemble_rows(store, id, total, |rows: Vec<LabClassRow>| {
                    class_labs::class_sheet(&spec.lab, rows, started.elapsed().as_secs_f64())
                })
            })
            .await;
        let result = match assembled {
            Ok(r) => r,
            Err(e) => return failed(internal(format!("cannot assemble the sheet: {e}"))),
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
}
