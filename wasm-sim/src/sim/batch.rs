//! Batches: several runs that share their chain model advance together, one run per SIMD
//! lane ([`Lanes`]), through the same generic code as a single run, so that each run's
//! result equals its own [`Simulation::run`] bit for bit (every sample, the summary, the
//! warnings; only the wall time differs).
//!
//! A lane whose run ends (its last step, a failure, a cancellation) is refilled with the
//! next run at once, so runs of different durations keep the lanes busy. Runs that
//! cannot share a batch ([`batchable`]: another chain model, time step or integrator, a
//! law of another structure) wait for a batch of their own (up to [`LOOKAHEAD`] of
//! them), so runs are grouped by model; runs with the projection on run alone.
//!
//! Per-lane decisions are masks, not branches: the quaternion signs, saturation and the
//! sampled force sensor act per lane (see [`evaluate_lanes_into`]).

use crate::control::controller::Stage;
use crate::control::laws::{ControllerState, TaskSpaceLaw};
use crate::dynamics::chain::ChainData;
use crate::dynamics::spatial::*;
use crate::sim::closed_loop::*;
use crate::sim::simulation::{
    JointLimitWatch, OBSERVE_EVERY, Recorder, Simulation, StepMaxima, check_finite,
};
use coopsim_api::SimResult;

/// Lanes of a batch: one SIMD register of `f64`, measured best (BENCHMARKS.md, "Batches
/// in SIMD lanes"): 4 with AVX (the project's native builds on a CPU that has it:
/// `target-cpu=native` in `.cargo/config.toml`), else 2 (SSE2, a generic x86-64 build;
/// simd128 in wasm32).
pub const BATCH_LANES: usize = if cfg!(target_feature = "avx") { 4 } else { 2 };

/// Whether `b` can run in one batch with `a`: the same chain model (arms, object,
/// grasps, gravity, stabilisation), time step and integrator, no projection (it has no
/// lane form), and controllers of the same structure.
pub fn batchable(a: &Simulation, b: &Simulation) -> bool {
    a.dt == b.dt
        && a.integrator == b.integrator
        && !a.model.stabilization.projection
        && a.model == b.model
        && TaskSpaceLaw::<Lanes<2>>::gather(&[&a.controller, &b.controller]).is_ok()
}

/// One run in a lane.
struct Slot {
    /// The caller's index of the run.
    index: usize,
    sim: Simulation,
    recorder: Recorder,
    /// Its step.
    n: u64,
}

/// Runs every simulation of `runs` (index, compiled run), [`BATCH_LANES`] at a time when
/// they share their model, and hands each run's result to `done(index, result)` as soon
/// as it ends (not in index order). `progress(index, t, duration)` is called as
/// [`crate::Observer::progress`] is in a single run; `false` cancels that run.
pub fn run_all(
    runs: &mut dyn Iterator<Item = (usize, Simulation)>,
    progress: &mut dyn FnMut(usize, f64, f64) -> bool,
    done: &mut dyn FnMut(usize, Result<SimResult, SimError>),
) {
    run_with_lanes(BATCH_LANES, runs, progress, done)
}

/// [`run_all`] with `lanes` lanes: 1 (every run alone), 2, 4 or 8; another count runs
/// with [`BATCH_LANES`] (in wasm32 every count but 1 does).
///
/// Not generic, so that the batch code is compiled here, with this crate's
/// optimisation level: instantiated in a caller's crate it takes the caller's (the
/// server's debug build ran batches 70x slower than single runs).
pub fn run_with_lanes(
    lanes: usize,
    runs: &mut dyn Iterator<Item = (usize, Simulation)>,
    progress: &mut dyn FnMut(usize, f64, f64) -> bool,
    done: &mut dyn FnMut(usize, Result<SimResult, SimError>),
) {
    match lanes {
        1 => {
            for (index, sim) in runs {
                done(index, sim.run(&mut |t, d| progress(index, t, d)));
            }
        }
        // The browser module carries one lane count (each is a copy of the dynamics).
        #[cfg(not(target_arch = "wasm32"))]
        2 => run_lanes::<2>(runs, progress, done),
        #[cfg(not(target_arch = "wasm32"))]
        4 => run_lanes::<4>(runs, progress, done),
        #[cfg(not(target_arch = "wasm32"))]
        8 => run_lanes::<8>(runs, progress, done),
        _ => run_lanes::<BATCH_LANES>(runs, progress, done),
    }
}

/// How many runs of other models a batch looks past for runs of its own model: the
/// runs it passes wait (compiled, a few kilobytes each) and form the next batches, so
/// a sweep whose runs alternate between models still runs in full batches.
pub const LOOKAHEAD: usize = 64;

/// [`run_all`] with `L` lanes.
fn run_lanes<const L: usize>(
    runs: &mut dyn Iterator<Item = (usize, Simulation)>,
    progress: &mut dyn FnMut(usize, f64, f64) -> bool,
    done: &mut dyn FnMut(usize, Result<SimResult, SimError>),
) {
    // Runs passed over by a batch of another model, in their order.
    let mut waiting: std::collections::VecDeque<(usize, Simulation)> = Default::default();
    while let Some((index, sim)) = waiting.pop_front().or_else(|| runs.next()) {
        if L == 1 || sim.model.stabilization.projection {
            done(index, sim.run(&mut |t, d| progress(index, t, d)));
            continue;
        }
        // A batch of this run and the later ones that share its model (the waiting
        // ones first); the runs of other models it passes wait for the next batches.
        let mut batch = Batch::<L>::new(sim.clone());
        let mut first = Some((index, sim));
        loop {
            while let Some(k) = batch.free_lane() {
                let candidate = first
                    .take()
                    .or_else(|| next_of_model(&batch.lead, &mut waiting, runs));
                let Some((i, s)) = candidate else {
                    batch.park_free_lanes();
                    break;
                };
                if let Err(e) = batch.admit(k, i, s) {
                    done(i, Err(e));
                }
            }
            if batch.active() == 0 {
                break;
            }
            batch.step(progress, done);
        }
    }
}

/// The next run that can join `lead`'s batch: the first such waiting run, else the
/// next one of `runs`, passing over (into `waiting`, up to [`LOOKAHEAD`]) those that
/// cannot.
fn next_of_model(
    lead: &Simulation,
    waiting: &mut std::collections::VecDeque<(usize, Simulation)>,
    runs: &mut dyn Iterator<Item = (usize, Simulation)>,
) -> Option<(usize, Simulation)> {
    if let Some(at) = waiting.iter().position(|(_, s)| batchable(lead, s)) {
        return waiting.remove(at);
    }
    while waiting.len() < LOOKAHEAD {
        let (i, s) = runs.next()?;
        if batchable(lead, &s) {
            return Some((i, s));
        }
        waiting.push_back((i, s));
    }
    None
}

/// L lanes of runs that share one model.
struct Batch<const L: usize> {
    /// The run the batch was formed on (its model, time step, integrator and law
    /// structure are every lane's).
    lead: Simulation,
    slots: [Option<Slot>; L],
    ctrl: TaskSpaceLaw<Lanes<L>>,
    cstate: ControllerState<Lanes<L>>,
    x: State<Lanes<L>>,
    data: ChainData<Lanes<L>>,
    eval: Evaluation<Lanes<L>>,
    stage: Evaluation<Lanes<L>>,
    /// A lane's data as one run's, for its recorded samples (one buffer for the lanes,
    /// written in place: see [`ChainData::lane_into`]).
    sample_data: Box<ChainData>,
    /// Each lane's controller as a single run's (the batch's is gathered from these when
    /// a lane is refilled).
    lane_ctrl: Vec<TaskSpaceLaw>,
    /// Lanes without a run that hold the lead's start.
    parked: [bool; L],
    /// Each lane's drift and maxima, updated in the lanes at every step and handed to
    /// its run's recorder at each sample.
    maxima: StepMaxima<Lanes<L>>,
    /// The joint limits of the batch's model (to find, for all lanes at once, the lanes
    /// in which a joint is outside its range).
    limits: JointLimitWatch,
}

impl<const L: usize> Batch<L> {
    fn new(lead: Simulation) -> Self {
        let ctrls = vec![lead.controller.clone(); L];
        let refs: Vec<&TaskSpaceLaw> = ctrls.iter().collect();
        let Ok(ctrl) = TaskSpaceLaw::gather(&refs) else {
            unreachable!("one controller gathers with itself")
        };
        let mut data = ChainData::default();
        let cstate0 = lead.initial_controller_state(&mut data);
        let cstate = ControllerState::gather(&vec![&cstate0; L]);
        let x = State::gather(&vec![&lead.x0; L]);
        Self {
            slots: std::array::from_fn(|_| None),
            ctrl,
            cstate,
            x,
            data: ChainData::default(),
            eval: Evaluation::default(),
            stage: Evaluation::default(),
            sample_data: Box::default(),
            lane_ctrl: ctrls,
            parked: [true; L],
            maxima: StepMaxima::default(),
            limits: JointLimitWatch::new(&lead.model),
            lead,
        }
    }

    /// A lane without a run.
    fn free_lane(&self) -> Option<usize> {
        self.slots.iter().position(Option::is_none)
    }

    fn active(&self) -> usize {
        self.slots.iter().filter(|s| s.is_some()).count()
    }

    /// Puts run `index` into free lane `k`, starting as [`Simulation::run`] starts.
    fn admit(&mut self, k: usize, index: usize, sim: Simulation) -> Result<(), SimError> {
        let mut data = ChainData::default();
        let start = sim.start_state(&mut data)?;
        self.set_lane(k, &sim.controller, start, sim.x0)?;
        self.maxima.reset_lane(k);
        self.parked[k] = false;
        self.slots[k] = Some(Slot {
            index,
            recorder: Recorder::new(&sim),
            sim,
            n: 0,
        });
        Ok(())
    }

    /// Lanes without a run take the lead run's start (a finished or failed run's state
    /// would go on being integrated, possibly to non-finite values).
    fn park_free_lanes(&mut self) {
        for k in 0..L {
            if self.slots[k].is_none() && !self.parked[k] {
                let mut data = ChainData::default();
                let start = self.lead.initial_controller_state(&mut data);
                let (ctrl, x0) = (self.lead.controller.clone(), self.lead.x0);
                if self.set_lane(k, &ctrl, start, x0).is_ok() {
                    self.parked[k] = true;
                }
            }
        }
    }

    /// Lane `k` takes a run's controller, controller state and state: every lane's
    /// values as single runs, lane `k` replaced, gathered again (the lane views are
    /// exact, so the other lanes keep their bits).
    fn set_lane(
        &mut self,
        k: usize,
        ctrl: &TaskSpaceLaw,
        cstate: ControllerState,
        x: State,
    ) -> Result<(), SimError> {
        let mut states: Vec<ControllerState> = (0..L).map(|j| self.cstate.lane(j)).collect();
        let mut xs: Vec<State> = (0..L).map(|j| self.x.lane(j)).collect();
        states[k] = cstate;
        xs[k] = x;
        self.lane_ctrl[k] = ctrl.clone();
        let refs: Vec<&TaskSpaceLaw> = self.lane_ctrl.iter().collect();
        self.ctrl = TaskSpaceLaw::gather(&refs).map_err(|_| SimError::Singular {
            t: 0.0,
            what: "internal: a batched run's law does not match its batch".into(),
        })?;
        self.cstate = ControllerState::gather(&states.iter().collect::<Vec<_>>());
        self.x = State::gather(&xs.iter().collect::<Vec<_>>());
        Ok(())
    }

    /// One step of every lane, in the order of [`Simulation::run`]'s loop.
    fn step(
        &mut self,
        progress: &mut dyn FnMut(usize, f64, f64) -> bool,
        done: &mut dyn FnMut(usize, Result<SimResult, SimError>),
    ) {
        let dt = self.lead.dt;
        let time = |slots: &[Option<Slot>; L]| {
            Lanes(std::array::from_fn(|k| {
                slots[k].as_ref().map_or(0.0, |s| s.n as f64 * dt)
            }))
        };
        let t = time(&self.slots);
        let mut errors: [Option<SimError>; L] = std::array::from_fn(|_| None);
        evaluate_lanes_into(
            &self.lead.model,
            &self.ctrl,
            &mut &self.ctrl,
            &self.cstate,
            &self.x,
            t,
            Stage::START,
            &mut self.data,
            &mut self.eval,
            &mut |k, e| {
                errors[k].get_or_insert(e);
            },
        );
        // Simulation::evaluate_at: the sign references follow the state.
        self.cstate.q_ref = self.eval.action.q;
        // Recorder::watch, in the lanes.
        self.maxima
            .update(self.lead.model.dofs(), &self.eval.tau, &self.data.drift);
        let outside = self.limits.outside(&self.x.q);
        for k in 0..L {
            let Some(slot) = &mut self.slots[k] else {
                continue;
            };
            let ended = if let Some(e) = errors[k].take() {
                Some(Err(e))
            } else {
                let (x, eval, data) = (&self.x, &self.eval, &self.data);
                let q = ((outside >> k) & 1 != 0).then(|| lane_of(&x.q, k));
                let saturated = (eval.saturated >> k) & 1 != 0;
                let sampled = slot
                    .recorder
                    .note_step(&slot.sim, slot.n, q.as_ref(), saturated);
                let recorded = if sampled {
                    slot.recorder.maxima = self.maxima.lane(k);
                    data.lane_into(k, &mut self.sample_data);
                    slot.recorder.sample(
                        &slot.sim,
                        slot.n,
                        &x.lane(k),
                        &eval.lane(k),
                        &self.sample_data,
                    )
                } else {
                    Ok(None)
                };
                match recorded {
                    Err(e) => Some(Err(e)),
                    Ok(Some(result)) => {
                        let d = slot.sim.duration();
                        progress(slot.index, d, d);
                        Some(Ok(result))
                    }
                    Ok(None) => {
                        let t = slot.n as f64 * dt;
                        (slot.n.is_multiple_of(OBSERVE_EVERY)
                            && !progress(slot.index, t, slot.sim.duration()))
                        .then_some(Err(SimError::Cancelled { t }))
                    }
                }
            };
            if let Some(result) = ended {
                let index = slot.index;
                self.slots[k] = None;
                done(index, result);
            }
        }
        if self.active() == 0 {
            return;
        }
        step_lanes(
            &self.lead.model,
            &self.ctrl,
            self.lead.integrator,
            dt,
            &mut self.x,
            &self.eval,
            &self.cstate,
            t,
            &mut self.data,
            &mut self.stage,
            &mut |k, e| {
                errors[k].get_or_insert(e);
            },
        );
        if let Some(ff) = &self.ctrl.force_feedback
            && ff.mode == coopsim_api::ForceFeedbackMode::Sampled
        {
            self.cstate.measure(ff, &self.eval.h_int, dt, false);
        }
        let nonfinite = self.x.nonfinite_lanes();
        for k in 0..L {
            let Some(slot) = &mut self.slots[k] else {
                continue;
            };
            let t = slot.n as f64 * dt;
            let failed = match errors[k].take() {
                Some(e) => Some(e),
                None if nonfinite & (1 << k) != 0 => check_finite(&self.x.lane(k), t).err(),
                None => None,
            };
            if let Some(e) = failed {
                let index = slot.index;
                self.slots[k] = None;
                done(index, Err(e));
            } else {
                slot.n += 1;
            }
        }
    }
}
