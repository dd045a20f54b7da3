//! The `Simulation` facade: a scenario compiled into models once
//! ([`crate::model::compile`], validating everything and naming the offending field),
//! then stepped and recorded, with progress reported to an [`Observer`] that can cancel.

use crate::analysis::energy::{lyapunov, total_energy};
use crate::control::controller::{Controller, Stage};
use crate::control::laws::*;
use crate::control::taskspace::*;
use crate::dynamics::chain::*;
use crate::dynamics::spatial::*;
use crate::sim::closed_loop::*;
use coopsim_api::{
    ArmReport, Drift, EnergyReport, FinalState, ForceFeedbackMode, Integrator, Prediction,
    RESULT_FORMAT, Sample, SimResult, Summary, ValidationErrors,
};

/// Steps between observer calls: about 0.4 ms of computation, so that a cancellation
/// takes effect well within 100 ms (also for each run of a batch).
pub(crate) const OBSERVE_EVERY: u64 = 32;

/// Receives progress; returning `false` cancels the run.
pub trait Observer {
    fn progress(&mut self, t: f64, duration: f64) -> bool;
}

/// An observer that never cancels.
pub struct NoObserver;

impl Observer for NoObserver {
    fn progress(&mut self, _t: f64, _duration: f64) -> bool {
        true
    }
}

impl<F: FnMut(f64, f64) -> bool> Observer for F {
    fn progress(&mut self, t: f64, duration: f64) -> bool {
        self(t, duration)
    }
}

/// A compiled scenario, ready to run (any number of times, from any thread).
#[derive(Debug, Clone)]
pub struct Simulation {
    pub model: ChainModel,
    pub controller: TaskSpaceLaw,
    pub setpoints: CooperativeSetpoints,
    pub x0: State,
    pub dt: f64,
    pub steps: u64,
    pub record_every: u64,
    pub integrator: Integrator,
    pub name: Option<String>,
    pub description: Option<String>,
    /// The paper's prediction (or why it failed), computed at compile time.
    pub prediction: Option<Result<Prediction, String>>,
    /// Warnings found at compile time.
    pub warnings: Vec<String>,
    /// The arms as compiled (model, joints, initial configuration), for the result.
    pub arms: [ArmReport; 2],
}

impl Simulation {
    /// Simulated duration [s].
    pub fn duration(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    /// Initial controller state (quaternion signs chosen by the branch).
    pub fn initial_controller_state(&self, data: &mut ChainData) -> ControllerState {
        update_positions(&self.model, &self.x0.q, data);
        ControllerState::new(&self.controller, data)
    }

    /// Advances `x` by one step; `eval` is the evaluation at `x` (its k1).
    pub fn step(
        &self,
        x: &State,
        eval: &Evaluation,
        cstate: &ControllerState,
        t: f64,
        data: &mut ChainData,
    ) -> Result<State, SimError> {
        self.step_with(&mut &self.controller, x, eval, cstate, t, data)
    }

    /// [`Self::step`] under the law `law` (evaluated at each of the integrator's stages).
    pub fn step_with<L: Controller + ?Sized>(
        &self,
        law: &mut L,
        x: &State,
        eval: &Evaluation,
        cstate: &ControllerState,
        t: f64,
        data: &mut ChainData,
    ) -> Result<State, SimError> {
        let mut stage = Evaluation::default();
        let mut next = *x;
        integrate_step(
            self.integrator,
            self.model.dofs(),
            &mut next,
            eval,
            self.dt,
            &mut stage,
            |xs, at, stage| {
                evaluate_with_into(
                    &self.model,
                    &self.controller,
                    law,
                    cstate,
                    xs,
                    t,
                    at,
                    data,
                    stage,
                )
            },
        )?;
        if self.model.stabilization.projection {
            project(&self.model, &mut next.q, &mut next.qd, data).map_err(|_| {
                SimError::Singular {
                    t: t + self.dt,
                    what: "the projection onto the grasp constraint failed: M or J_c M^-1 J_c^T is singular (a massless body, or both arms lost rank in a common direction)".into(),
                }
            })?;
        }
        Ok(next)
    }

    /// Evaluates at `x` and then makes the controller state follow it: the quaternion
    /// sign references become the signed Q_i at `x` (the reference for all stages of the
    /// step from `x`), and the sampled force loop measures.
    pub fn evaluate_at(
        &self,
        x: &State,
        cstate: &mut ControllerState,
        t: f64,
        data: &mut ChainData,
    ) -> Result<Evaluation, SimError> {
        self.evaluate_at_with(&mut &self.controller, x, cstate, t, data)
    }

    /// [`Self::evaluate_at`] under the law `law`.
    pub fn evaluate_at_with<L: Controller + ?Sized>(
        &self,
        law: &mut L,
        x: &State,
        cstate: &mut ControllerState,
        t: f64,
        data: &mut ChainData,
    ) -> Result<Evaluation, SimError> {
        let mut eval = Evaluation::default();
        evaluate_with_into(
            &self.model,
            &self.controller,
            law,
            cstate,
            x,
            t,
            Stage::START,
            data,
            &mut eval,
        )?;
        cstate.q_ref = eval.action.q;
        Ok(eval)
    }

    /// The controller state a run starts from: quaternion signs from the branch, and in
    /// the sampled force loop the sensor's first reading, taken once before the loop
    /// closes (no feedback term yet).
    pub fn start_state(&self, data: &mut ChainData) -> Result<ControllerState, SimError> {
        let mut cstate = self.initial_controller_state(data);
        if let Some(ff) = &self.sampled_force_feedback() {
            let mut probe = self.controller.clone();
            probe.force_feedback = None;
            let e0 = evaluate(&self.model, &probe, &cstate, &self.x0, 0.0, data)?;
            cstate.measure(ff, &e0.h_int, self.dt, true);
        }
        Ok(cstate)
    }

    /// The force loop when it is sampled (it measures once per step).
    pub fn sampled_force_feedback(&self) -> Option<ForceFeedback> {
        self.controller
            .force_feedback
            .filter(|f| f.mode == ForceFeedbackMode::Sampled)
    }

    /// Runs the whole scenario under its own law.
    pub fn run(&self, observer: &mut dyn Observer) -> Result<SimResult, SimError> {
        let cstate = |data: &mut ChainData| self.start_state(data);
        self.run_law(
            &mut &self.controller,
            cstate,
            self.sampled_force_feedback(),
            observer,
        )
    }

    /// Runs the whole scenario under the law `law` instead of the scenario's own
    /// (`controller.law` and its force loop are not applied; the scenario's set-points,
    /// gains and torque limits still define the recorded errors (21), the Lyapunov
    /// function (44) and the clamping). Everything is recorded as for a built-in law.
    pub fn run_with<L: Controller + ?Sized>(
        &self,
        law: &mut L,
        observer: &mut dyn Observer,
    ) -> Result<SimResult, SimError> {
        let cstate = |data: &mut ChainData| Ok(self.initial_controller_state(data));
        self.run_law(law, cstate, None, observer)
    }

    fn run_law<L: Controller + ?Sized>(
        &self,
        law: &mut L,
        start: impl FnOnce(&mut ChainData) -> Result<ControllerState, SimError>,
        sampled: Option<ForceFeedback>,
        observer: &mut dyn Observer,
    ) -> Result<SimResult, SimError> {
        let mut recorder = Recorder::new(self);
        let mut data = ChainData::default();
        let mut cstate = start(&mut data)?;
        let mut x = self.x0;
        let duration = self.duration();
        let mut n = 0u64;
        loop {
            let t = n as f64 * self.dt;
            let eval = self.evaluate_at_with(law, &x, &mut cstate, t, &mut data)?;
            let sampled_step =
                recorder.watch(self, n, &x.q, &eval.tau, eval.saturated != 0, &data.drift);
            if sampled_step && let Some(result) = recorder.sample(self, n, &x, &eval, &data)? {
                observer.progress(duration, duration);
                return Ok(result);
            }
            if n.is_multiple_of(OBSERVE_EVERY) && !observer.progress(t, duration) {
                return Err(SimError::Cancelled { t });
            }
            let next = self.step_with(law, &x, &eval, &cstate, t, &mut data)?;
            if let Some(ff) = &sampled {
                cstate.measure(ff, &eval.h_int, self.dt, false);
            }
            check_finite(&next, t)?;
            x = next;
            n += 1;
        }
    }

    /// Kinetic plus gravitational potential energy (relative to z = 0) [J].
    pub fn total_energy(&self, x: &State, data: &ChainData) -> f64 {
        total_energy(&self.model, &x.qd, data)
    }

    /// Lyapunov function V (44), plus U_g - U_g-hat (63) under imperfect compensation [J].
    pub fn lyapunov(&self, x: &State, eval: &Evaluation, data: &ChainData) -> f64 {
        lyapunov(&self.model, &self.controller, &x.qd, &eval.action, data)
    }

    /// Arm and joint index of stacked entry `k`.
    pub fn joint_of(&self, k: usize) -> (usize, usize) {
        let n1 = self.model.arms[0].n;
        if k < n1 { (0, k) } else { (1, k - n1) }
    }

    /// The first `n_1 + n_2` entries of a stacked vector.
    fn wire(&self, v: &ChainVec) -> Vec<f64> {
        v.as_slice()[..self.model.dofs()].to_vec()
    }

    fn cooperative_errors(
        &self,
        t: f64,
        data: &ChainData,
    ) -> Result<(Vec3, f64, Vec3, f64), SimError> {
        let c = cooperative(
            &data.p(0),
            &data.kin[0].tool.quat(),
            &data.p(1),
            &data.kin[1].tool.quat(),
        )
        .map_err(|e| SimError::Diverged {
            t,
            what: e.to_string(),
        })?;
        let sp = &self.setpoints;
        Ok((
            sp.p_ad - c.p_a,
            abs_ori_err_angle(&sp.q_ad, &c.q_a),
            sp.p_rd - c.p_r,
            rel_ori_err_angle(&c.q_r, &sp.q_rd),
        ))
    }

    fn sample(
        &self,
        t: f64,
        x: &State,
        eval: &Evaluation,
        data: &ChainData,
        drift: Drift,
    ) -> Result<Sample, SimError> {
        let (ap, ao, rp, ro) = self.cooperative_errors(t, data)?;
        let q_o = data.object.quat();
        Ok(Sample {
            t,
            q: self.wire(&x.q),
            h_int: eval.h_int.into(),
            h_ext: data.grasp.w(&eval.accel.h).into(),
            abs_pos_err_norm: ap.norm(),
            abs_ori_err_angle: ao,
            rel_pos_err_norm: rp.norm(),
            rel_ori_err_angle: ro,
            lyapunov: self.lyapunov(x, eval, data),
            constraint_drift: drift,
            tau: self.wire(&eval.tau),
            object_position: data.object.pos.into(),
            object_orientation: [q_o.w, q_o.i, q_o.j, q_o.k],
        })
    }

    fn final_state(
        &self,
        t: f64,
        x: &State,
        eval: &Evaluation,
        data: &ChainData,
    ) -> Result<FinalState, SimError> {
        let (ap, ao, rp, ro) = self.cooperative_errors(t, data)?;
        let e = &eval.action.e;
        Ok(FinalState {
            t,
            q: self.wire(&x.q),
            qd: self.wire(&x.qd),
            ee_errors: std::array::from_fn(|i| std::array::from_fn(|k| e[6 * i + k])),
            abs_pos_err: ap.into(),
            abs_ori_err_angle: ao,
            rel_pos_err: rp.into(),
            rel_ori_err_angle: ro,
            h: eval.accel.h.into(),
            h_int: eval.h_int.into(),
            h_ext: data.grasp.w(&eval.accel.h).into(),
            lyapunov: self.lyapunov(x, eval, data),
            tau: self.wire(&eval.tau),
        })
    }
}

/// The error for a next state that is not finite (its time `t` is the last finite one).
pub fn check_finite(next: &State, t: f64) -> Result<(), SimError> {
    if next.q.iter().chain(next.qd.iter()).all(|v| v.is_finite()) {
        return Ok(());
    }
    let what = if next.q.iter().all(|v| v.is_finite()) {
        "the joint velocities became non-finite in the next step"
    } else {
        "the joint positions became non-finite in the next step"
    };
    Err(SimError::Diverged {
        t,
        what: what.into(),
    })
}

/// What a run records as it goes: the series, the maxima, the warnings' inputs and, at
/// its last step, the [`SimResult`]. One recorder per run, for single runs and for each
/// run of a batch alike.
pub(crate) struct Recorder {
    clock: crate::sim::clock::Clock,
    series: Vec<Sample>,
    /// The step [`Recorder::watch`] saw last.
    watched: Option<u64>,
    /// The drift of that step and the maxima so far (a batch keeps them in its lanes and
    /// hands them over at each sample, [`Recorder::note_step`]).
    pub(crate) maxima: StepMaxima,
    limits: JointLimitWatch,
    saturated_steps: u64,
    max_v_increase: f64,
    last_v: Option<f64>,
    energy0: Option<f64>,
    lyap0: f64,
}

impl Recorder {
    pub(crate) fn new(sim: &Simulation) -> Self {
        Self {
            clock: crate::sim::clock::Clock::start(),
            series: Vec::with_capacity((sim.steps / sim.record_every + 2) as usize),
            watched: None,
            maxima: StepMaxima::default(),
            limits: JointLimitWatch::new(&sim.model),
            saturated_steps: 0,
            max_v_increase: 0.0,
            last_v: None,
            energy0: None,
            lyap0: 0.0,
        }
    }

    /// Step `n`'s bookkeeping that every step needs, from its joint positions `q`, torques
    /// `tau`, whether they were saturated and the constraint drift of its state; true at
    /// the steps that are sampled, which [`Self::sample`] is then called for.
    pub(crate) fn watch(
        &mut self,
        sim: &Simulation,
        n: u64,
        q: &ChainVec,
        tau: &ChainVec,
        saturated: bool,
        drift: &Vec6,
    ) -> bool {
        self.maxima.update(sim.model.dofs(), tau, drift);
        self.note_step(sim, n, Some(q), saturated)
    }

    /// [`Self::watch`] without the maxima, which a batch updates in its lanes
    /// ([`StepMaxima`]; it sets [`Self::maxima`] before each sample): `q` is `None` when
    /// no joint can be outside its limits ([`JointLimitWatch::outside`], found for all
    /// lanes at once). Copying every lane's positions, torques and drift out of the lanes
    /// at every step for [`Self::watch`] was about 2 % of a four-lane sweep's instructions.
    pub(crate) fn note_step(
        &mut self,
        sim: &Simulation,
        n: u64,
        q: Option<&ChainVec>,
        saturated: bool,
    ) -> bool {
        self.watched = Some(n);
        if let Some(q) = q {
            self.limits.check(q, n as f64 * sim.dt);
        }
        if saturated {
            self.saturated_steps += 1;
        }
        n.is_multiple_of(sim.record_every) || n == sim.steps
    }

    /// The sample of step `n` (after [`Self::watch`] returned true for it) at state `x`
    /// with its evaluation and chain data; the result at the last step.
    pub(crate) fn sample(
        &mut self,
        sim: &Simulation,
        n: u64,
        x: &State,
        eval: &Evaluation,
        data: &ChainData,
    ) -> Result<Option<SimResult>, SimError> {
        let t = n as f64 * sim.dt;
        let nt = sim.model.dofs();
        debug_assert_eq!(
            self.watched,
            Some(n),
            "a sample follows the watch of its step"
        );
        let drift = self.maxima.last_drift();
        let last = n == sim.steps;
        let sample = sim.sample(t, x, eval, data, drift)?;
        if let Some(prev) = self.last_v {
            self.max_v_increase = self.max_v_increase.max(sample.lyapunov - prev);
        } else {
            self.lyap0 = sample.lyapunov;
            self.energy0 = Some(sim.total_energy(x, data));
        }
        self.last_v = Some(sample.lyapunov);
        self.series.push(sample);
        if !last {
            return Ok(None);
        }
        let final_state = sim.final_state(t, x, eval, data)?;
        let energy = EnergyReport {
            initial_total: self.energy0.unwrap_or(0.0),
            final_total: sim.total_energy(x, data),
            actuator_work: x.energy[0],
            damping_dissipated: x.energy[1],
            friction_dissipated: x.energy[2],
            lyapunov_initial: self.lyap0,
        };
        let mut warnings = sim.warnings.clone();
        warnings.extend(self.limits.warnings(&sim.model));
        let saturated_steps = self.saturated_steps;
        let max_tau = &self.maxima.max_tau;
        if saturated_steps > 0 {
            warnings.push(format!(
                "joint torques were saturated at the torque limits during {saturated_steps} steps ({:.3} s)",
                saturated_steps as f64 * sim.dt
            ));
        } else if sim.controller.saturation.is_none() {
            let over: Vec<String> = (0..nt)
                .filter_map(|k| {
                    let (i, j) = sim.joint_of(k);
                    let lim = sim.model.arms[i].torque_limits?[j];
                    (max_tau[k] > lim).then(|| {
                        format!(
                            "arm {} joint {}: {:.2} > {:.1}",
                            i + 1,
                            j + 1,
                            max_tau[k],
                            lim
                        )
                    })
                })
                .collect();
            if !over.is_empty() {
                warnings.push(format!(
                    "max |tau| exceeds the reference torque limits [N m] ({}); set controller.torque_saturation to clamp",
                    over.join("; ")
                ));
            }
        }
        Ok(Some(SimResult {
            format: RESULT_FORMAT.to_string(),
            name: sim.name.clone(),
            description: sim.description.clone(),
            arms: sim.arms.to_vec(),
            summary: Summary {
                final_state,
                prediction: sim.prediction.clone().and_then(|p| p.ok()),
                max_lyapunov_increase: self.max_v_increase,
                max_constraint_drift: Drift {
                    position: self.maxima.max_drift[0],
                    orientation: self.maxima.max_drift[1],
                },
                max_abs_torque: max_tau.as_slice()[..nt].to_vec(),
                wall_time_s: self.clock.elapsed_s(),
                steps: sim.steps,
                energy,
                saturated_steps,
            },
            series: std::mem::take(&mut self.series),
            warnings,
        }))
    }
}

/// What every step adds to a run's record, over the scalar `T` (one run; a batch keeps
/// one per lane): the norms of the step's constraint drift (position, orientation), their
/// maxima so far, and each joint's largest |tau| so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StepMaxima<T: Real = f64> {
    last_drift: [T; 2],
    max_drift: [T; 2],
    max_tau: ChainVec<T>,
}

impl<T: Real> Default for StepMaxima<T> {
    fn default() -> Self {
        Self {
            last_drift: [T::zero(); 2],
            max_drift: [T::zero(); 2],
            max_tau: ChainVec::zeroed(),
        }
    }
}

impl<T: Real> StepMaxima<T> {
    /// Adds a step's torques `tau` (of `nt` joints) and drift.
    #[inline]
    pub(crate) fn update(&mut self, nt: usize, tau: &ChainVec<T>, drift: &Vec6<T>) {
        // nalgebra's `norm` of a 3-vector, in its order of operations (the same bits in
        // every lane as one run's `norm`).
        let norm = |a: T, b: T, c: T| (T::zero() + (a * a + b * b + c * c)).sqrt();
        self.last_drift = [
            norm(drift[0], drift[1], drift[2]),
            norm(drift[3], drift[4], drift[5]),
        ];
        for i in 0..2 {
            self.max_drift[i] = self.max_drift[i].max(self.last_drift[i]);
        }
        for k in 0..nt.min(MAX_CHAIN_DOFS) {
            self.max_tau[k] = self.max_tau[k].max(tau[k].abs());
        }
    }

    /// Lane `k` as one run's.
    pub(crate) fn lane(&self, k: usize) -> StepMaxima {
        StepMaxima {
            last_drift: self.last_drift.map(|v| v.lane(k)),
            max_drift: self.max_drift.map(|v| v.lane(k)),
            max_tau: lane_of(&self.max_tau, k),
        }
    }

    /// Lane `k` starts anew (a new run in it); the other lanes keep their values.
    pub(crate) fn reset_lane(&mut self, k: usize) {
        let (mask, zero) = (1 << k, T::zero());
        let reset = |v: &mut T| *v = T::select(mask, zero, *v);
        self.last_drift
            .iter_mut()
            .chain(&mut self.max_drift)
            .for_each(reset);
        self.max_tau.iter_mut().for_each(reset);
    }
}

impl StepMaxima {
    fn last_drift(&self) -> Drift {
        Drift {
            position: self.last_drift[0],
            orientation: self.last_drift[1],
        }
    }
}

/// Watches the joints against their position limits (reported, never enforced): the
/// first time each joint leaves its range, and how far it went.
pub(crate) struct JointLimitWatch {
    /// Per stacked joint: (time it first left, largest excursion beyond the range, limit).
    left: Vec<Option<(f64, f64, [f64; 2])>>,
    limits: Vec<Option<[f64; 2]>>,
}

impl JointLimitWatch {
    pub(crate) fn new(model: &ChainModel) -> Self {
        let limits: Vec<Option<[f64; 2]>> = (0..2)
            .flat_map(|i| (0..model.arms[i].n).map(move |j| model.arms[i].joints[j].limits))
            .collect();
        Self {
            left: vec![None; limits.len()],
            limits,
        }
    }

    /// The lanes (bit k: lane k) in which some joint is outside its range: those that
    /// [`Self::check`] can find an excursion in (`(lo - q).max(q - hi) > 0` implies `q <
    /// lo` or `q > hi`; a NaN is in neither).
    pub(crate) fn outside<T: Real>(&self, q: &ChainVec<T>) -> u32 {
        let mut lanes = 0;
        for (k, lim) in self.limits.iter().enumerate() {
            if let Some([lo, hi]) = *lim {
                lanes |= T::splat(lo).above(q[k]) | q[k].above(T::splat(hi));
            }
        }
        lanes
    }

    #[inline]
    fn check(&mut self, q: &ChainVec, t: f64) {
        for (k, lim) in self.limits.iter().enumerate() {
            let Some([lo, hi]) = *lim else { continue };
            let beyond = (lo - q[k]).max(q[k] - hi);
            if beyond > 0.0 {
                let entry = self.left[k].get_or_insert((t, 0.0, [lo, hi]));
                entry.1 = entry.1.max(beyond);
            }
        }
    }

    fn warnings(&self, model: &ChainModel) -> Vec<String> {
        let n1 = model.arms[0].n;
        self.left
            .iter()
            .enumerate()
            .filter_map(|(k, l)| {
                let (t, beyond, [lo, hi]) = (*l)?;
                let (i, j) = if k < n1 { (0, k) } else { (1, k - n1) };
                Some(format!(
                    "arm {} joint {:?} left its range [{lo}, {hi}] at t = {t:.3} s, by up to {beyond:.4} (limits are reported, not enforced)",
                    i + 1,
                    model.arms[i].joint_names[j]
                ))
            })
            .collect()
    }
}

/// Parses, compiles and runs a scenario given as JSON text.
pub fn run_json(json: &str, observer: &mut dyn Observer) -> Result<SimResult, RunError> {
    let scenario = coopsim_api::parse_scenario(json).map_err(RunError::Invalid)?;
    let sim = Simulation::new(&scenario).map_err(RunError::Invalid)?;
    sim.run(observer).map_err(RunError::Simulation)
}

/// Either bad input or a failed simulation.
#[derive(Debug, Clone, PartialEq)]
pub enum RunError {
    Invalid(ValidationErrors),
    Simulation(SimError),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Invalid(e) => write!(f, "invalid scenario:\n{e}"),
            RunError::Simulation(e) => write!(f, "simulation failed: {e}"),
        }
    }
}

impl std::error::Error for RunError {}
