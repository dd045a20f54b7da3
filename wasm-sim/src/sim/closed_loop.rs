//! One evaluation of the closed-loop system: plant (8), (9), (12) under the controller,
//! including the internal-force loop (55)-(56) and optional torque saturation.

use crate::control::controller::{ControlContext, Controller, Stage};
use crate::control::laws::{ControlAction, ControllerState, TaskSpaceLaw};
use crate::dynamics::chain::{
    ChainAccel, ChainData, ChainModel, SingularChain, update_dynamics, update_kkt, update_positions,
};
use crate::dynamics::spatial::*;
use nalgebra::Vector3;
use std::fmt;

/// Integrated state: joint positions and velocities, plus the energy integrals
/// `[int qd^T tau, int qd^T K_d qd, int qd^T F qd]` [J]; over the scalar `T` (one run,
/// or one per lane).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State<T = f64> {
    /// Joint positions, stacked `[q_1; q_2]` [rad, m].
    pub q: ChainVec<T>,
    /// Joint velocities, stacked.
    pub qd: ChainVec<T>,
    pub energy: Vector3<T>,
}

impl<T: Real> State<T> {
    /// The batch state whose lane `k` is `states[k]`.
    pub fn gather(states: &[&State]) -> Self {
        State {
            q: T::gather(|k| states[k].q),
            qd: T::gather(|k| states[k].qd),
            energy: T::gather(|k| states[k].energy),
        }
    }

    /// The lanes with a non-finite joint position or velocity (bit k: lane k), as
    /// [`crate::sim::simulation::check_finite`] would find lane by lane.
    pub fn nonfinite_lanes(&self) -> u32 {
        let mut finite = all_lanes::<T>();
        for i in 0..MAX_CHAIN_DOFS {
            finite &= self.q[i].finite() & self.qd[i].finite();
        }
        all_lanes::<T>() & !finite
    }

    /// Lane `k`.
    pub fn lane(&self, k: usize) -> State {
        State {
            q: lane_of(&self.q, k),
            qd: lane_of(&self.qd, k),
            energy: lane_of(&self.energy, k),
        }
    }
}

/// Everything one evaluation produces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation<T: Real = f64> {
    pub accel: ChainAccel<T>,
    /// Applied joint torques [N m, N], stacked.
    pub tau: ChainVec<T>,
    pub action: ControlAction<T>,
    /// Internal wrench V^+ h [N, N m].
    pub h_int: Vec6<T>,
    /// The lanes in which at least one torque was clamped (bit k: lane k; bit 0 for one
    /// run).
    pub saturated: u32,
    /// The rates of the state's energy integrals, `[qd^T tau, qd^T K_d qd, qd^T F qd]`
    /// [W]. (The state's other rates are its own `qd` and `accel.qdd`.)
    pub power: Vector3<T>,
}

impl<T: Real> Default for Evaluation<T> {
    fn default() -> Self {
        Self {
            accel: ChainAccel::default(),
            tau: ChainVec::zeroed(),
            action: ControlAction::default(),
            h_int: Vec6::zeroed(),
            saturated: 0,
            power: Vector3::zeroed(),
        }
    }
}

impl<T: Real> Evaluation<T> {
    /// Lane `k` as one run's evaluation.
    pub fn lane(&self, k: usize) -> Evaluation {
        Evaluation {
            accel: ChainAccel {
                qdd: lane_of(&self.accel.qdd, k),
                vo_dot: lane_of(&self.accel.vo_dot, k),
                h: lane_of(&self.accel.h, k),
            },
            tau: lane_of(&self.tau, k),
            action: self.action.lane(k),
            h_int: lane_of(&self.h_int, k),
            saturated: (self.saturated >> k) & 1,
            power: lane_of(&self.power, k),
        }
    }
}

/// A run-time failure of the simulation (as opposed to bad input).
#[derive(Debug, Clone, PartialEq)]
pub enum SimError {
    /// The closed chain's dynamics are singular; `what` names the cause.
    Singular { t: f64, what: String },
    /// The state became non-finite or left any meaningful range: `t` is the last time at
    /// which it was finite, `what` the quantity that failed first.
    Diverged { t: f64, what: String },
    /// The observer asked to stop.
    Cancelled { t: f64 },
    /// The control law failed (a user's law raised, or returned torques of the wrong shape
    /// or not finite) at the evaluation of time `t`.
    Law { t: f64, what: String },
}

impl SimError {
    /// The error for a failed factorisation, naming the arm, joint and body at fault.
    pub fn singular(model: &ChainModel, cause: SingularChain, t: f64) -> Self {
        let what = match cause {
            SingularChain::MassMatrix { arm, joint } => {
                let a = &model.arms[arm];
                format!(
                    "the mass matrix of arm {} ({}) is not positive definite at joint {:?}: the bodies it moves, from {} on, have no mass or no inertia about its axis",
                    arm + 1,
                    a.name,
                    a.joint_names.get(joint).map_or("?", String::as_str),
                    a.body_name(joint)
                )
            }
            SingularChain::Constraint => "the closed-chain constraint system is singular (both arms lost rank in a common direction): contact wrenches undetermined".to_string(),
        };
        SimError::Singular { t, what }
    }
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SimError::Singular { t, what } => write!(f, "at t = {t:.6} s {what}"),
            SimError::Diverged { t, what } => {
                write!(
                    f,
                    "diverged after t = {t:.6} s (the last finite state): {what}"
                )
            }
            SimError::Cancelled { t } => write!(f, "cancelled at t = {t:.6} s"),
            SimError::Law { t, what } => {
                write!(f, "the control law failed at t = {t:.6} s: {what}")
            }
        }
    }
}

impl std::error::Error for SimError {}

/// Evaluates the closed loop at state `x` (time `t` for error messages), leaving all
/// stage outputs in `data`.
pub fn evaluate(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw,
    cstate: &ControllerState,
    x: &State,
    t: f64,
    data: &mut ChainData,
) -> Result<Evaluation, SimError> {
    let mut out = Evaluation::default();
    evaluate_into(model, ctrl, cstate, x, t, data, &mut out)?;
    Ok(out)
}

/// [`evaluate`] written into `out` (the hot path: the integrator's stages and the
/// benchmarks reuse one `Evaluation`, so the result is never copied). On an error `out`
/// holds partial results.
pub fn evaluate_into(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw,
    cstate: &ControllerState,
    x: &State,
    t: f64,
    data: &mut ChainData,
    out: &mut Evaluation,
) -> Result<(), SimError> {
    evaluate_with_into(
        model,
        ctrl,
        &mut &*ctrl,
        cstate,
        x,
        t,
        Stage::START,
        data,
        out,
    )
}

/// [`evaluate_into`] under the law `law` (any [`Controller`]) at the integrator's stage
/// `stage` of the step from time `t` (the law's time is `t + stage.offset`; messages name
/// `t`). `ctrl` is the scenario's law: its set-points give the errors every law sees, and
/// its torque limits clamp every law's torques.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_with_into<L: Controller + ?Sized>(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw,
    law: &mut L,
    cstate: &ControllerState,
    x: &State,
    t: f64,
    stage: Stage,
    data: &mut ChainData,
    out: &mut Evaluation,
) -> Result<(), SimError> {
    let mut first = None;
    evaluate_lanes_into(
        model,
        ctrl,
        law,
        cstate,
        x,
        t,
        stage,
        data,
        out,
        &mut |_, e| {
            first.get_or_insert(e);
        },
    );
    first.map_or(Ok(()), Err)
}

/// [`evaluate_into`] over the scalar `T`: one run, or one run per lane, each lane with
/// the bits of its own run. A lane that fails (a singular chain, non-finite results) is
/// reported through `fail(lane, error)` (in the order the scalar run meets them: its
/// first report is its run's error) and the other lanes go on unaffected. `t` is each
/// lane's time, for the messages; the law is evaluated at `t + stage.offset`.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_lanes_into<T: Real, L: Controller<T> + ?Sized>(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw<T>,
    law: &mut L,
    cstate: &ControllerState<T>,
    x: &State<T>,
    t: T,
    stage: Stage,
    data: &mut ChainData<T>,
    out: &mut Evaluation<T>,
    fail: &mut impl FnMut(usize, SimError),
) {
    update_positions(model, &x.q, data);
    update_dynamics(model, &x.qd, data);
    if update_kkt(model, &x.qd, data).is_err() {
        report_faults(data.kkt.faults(), fail, |k| {
            data.kkt
                .fault(k)
                .map(|cause| SimError::singular(model, cause, t.lane(k)))
        });
    }
    ctrl.measure_into(data, cstate, &mut out.action);
    let ctx = ControlContext {
        model,
        data,
        t: t + T::splat(stage.offset),
        stage,
        q: &x.q,
        qd: &x.qd,
        cstate,
        action: &out.action,
    };
    if let Err(e) = law.torques(&ctx, &mut out.accel, &mut out.tau) {
        report_faults(all_lanes::<T>(), fail, |k| {
            Some(SimError::Law {
                t: (t + T::splat(stage.offset)).lane(k),
                what: e.to_string(),
            })
        });
    }
    data.kkt.solve_into(data, &out.tau, &mut out.accel);
    out.saturated = 0;
    if let Some(limit) = &ctrl.saturation {
        let tau = &mut out.tau;
        for k in 0..model.dofs() {
            // Masked per lane: a lane within its limits keeps its torque (and, solved
            // again from the same torque, its bits).
            let over = tau[k].abs().above(limit[k]);
            if over != 0 {
                tau[k] = T::select(over, tau[k].clamp(-limit[k], limit[k]), tau[k]);
                out.saturated |= over;
            }
        }
        if out.saturated != 0 {
            data.kkt.solve_into(data, &out.tau, &mut out.accel);
        }
    }
    let (tau, accel) = (&out.tau, &out.accel);
    out.h_int = data.grasp.v_pinv(&accel.h);
    let qd = &x.qd;
    let nt = model.dofs();
    // F qd from each arm's friction diagonal, read in place (stacked and broadcast
    // anew, it was about 0.5 % of a batch's time).
    let mut friction_qd = ChainVec::<T>::zeroed();
    for (i, arm) in model.arms.iter().enumerate() {
        let offset = model.offset(i);
        for j in 0..arm.n.min(MAX_JOINTS) {
            friction_qd[offset + j] = T::splat(arm.friction[j]) * qd[offset + j];
        }
    }
    out.power = Vector3::new(
        dot_n(qd, tau, nt),
        law.damping()
            .map_or(T::zero(), |kd| dot_n(qd, &kd.component_mul(qd), nt)),
        dot_n(qd, &friction_qd, nt),
    );
    let finite = |v: &[T]| v.iter().fold(all_lanes::<T>(), |m, x| m & x.finite());
    let bad = all_lanes::<T>() & !(finite(accel.qdd.as_slice()) & finite(accel.h.as_slice()));
    if bad != 0 {
        let (tau_ok, h_ok) = (finite(tau.as_slice()), finite(accel.h.as_slice()));
        report_faults(bad, fail, |k| {
            let what = if tau_ok & (1 << k) == 0 {
                "the control torques are not finite"
            } else if h_ok & (1 << k) == 0 {
                "the contact wrenches are not finite"
            } else {
                "the joint accelerations are not finite"
            };
            Some(SimError::Diverged {
                t: t.lane(k),
                what: what.into(),
            })
        });
    }
}

/// `fail(k, error(k))` for each lane `k` in `lanes`.
#[cold]
fn report_faults(
    lanes: u32,
    fail: &mut impl FnMut(usize, SimError),
    error: impl Fn(usize) -> Option<SimError>,
) {
    for k in 0..MAX_LANES {
        if lanes & (1 << k) != 0
            && let Some(e) = error(k)
        {
            fail(k, e);
        }
    }
}

/// One step of a fixed-step integrator, in place: `x` becomes the next state. `k1` is
/// the evaluation at `x`; `f(xs, at, stage)` evaluates at a stage state `xs` (the
/// integrator's stage `at`) into `stage`.
///
/// A stage's rates are read where they are: `qd` is its state's, `qdd` its
/// evaluation's `accel.qdd` and the energy rates its `power`. Each entry takes the
/// operations of the textbook formulas, in their order (RK4: `x + (k1 + (k2 + k3) 2 +
/// k4) dt/6`); no stage state or rate is copied or returned by value (at four lanes each
/// is 1.3 KB: those copies and the vector temporaries were about 5 % of a batch's time).
///
/// `dofs` is the chain's n_1 + n_2: the loops take [`chain_entries`] of them (lanes the
/// chain's, one run all; the entries past the chain's are zero and their rates too, so
/// they stay zero either way). For lanes the padding was 40 % of the PUMA pair's work in
/// these loops.
pub fn integrate_step<T: Real, E>(
    integrator: coopsim_api::Integrator,
    dofs: usize,
    x: &mut State<T>,
    k1: &Evaluation<T>,
    dt: f64,
    stage: &mut Evaluation<T>,
    mut f: impl FnMut(&State<T>, Stage, &mut Evaluation<T>) -> Result<(), E>,
) -> Result<(), E> {
    use coopsim_api::Integrator::*;
    let n = chain_entries::<T>(dofs);
    let two = T::splat(2.0);
    // `xs = x + h k`, k the rates of the stage at `xs` itself (its qd, `e.accel.qdd`,
    // `e.power`): each entry's qd is read before it is overwritten.
    let advance = |xs: &mut State<T>, x: &State<T>, e: &Evaluation<T>, h: f64| {
        let h = T::splat(h);
        for i in 0..n {
            xs.q[i] = x.q[i] + xs.qd[i] * h;
            xs.qd[i] = x.qd[i] + e.accel.qdd[i] * h;
        }
        for i in 0..3 {
            xs.energy[i] = x.energy[i] + e.power[i] * h;
        }
    };
    match integrator {
        Rk4 => {
            let at = |index, offset| Stage { index, offset };
            // x + h k1 (k1's qd is x's).
            let mut xs = *x;
            advance(&mut xs, x, k1, dt / 2.0);
            f(&xs, at(1, dt / 2.0), stage)?;
            // k2, then k2 + k3.
            let (mut qd23, mut qdd23, mut power23) = (xs.qd, stage.accel.qdd, stage.power);
            advance(&mut xs, x, stage, dt / 2.0);
            f(&xs, at(2, dt / 2.0), stage)?;
            for i in 0..n {
                qd23[i] += xs.qd[i];
                qdd23[i] += stage.accel.qdd[i];
            }
            for i in 0..3 {
                power23[i] += stage.power[i];
            }
            advance(&mut xs, x, stage, dt);
            f(&xs, at(3, dt), stage)?;
            let w = T::splat(dt / 6.0);
            for i in 0..n {
                x.q[i] += (x.qd[i] + qd23[i] * two + xs.qd[i]) * w;
                x.qd[i] += (k1.accel.qdd[i] + qdd23[i] * two + stage.accel.qdd[i]) * w;
            }
            for i in 0..3 {
                x.energy[i] += (k1.power[i] + power23[i] * two + stage.power[i]) * w;
            }
        }
        Heun => {
            let mut xs = *x;
            advance(&mut xs, x, k1, dt);
            f(
                &xs,
                Stage {
                    index: 1,
                    offset: dt,
                },
                stage,
            )?;
            let w = T::splat(dt / 2.0);
            for i in 0..n {
                x.q[i] += (x.qd[i] + xs.qd[i]) * w;
                x.qd[i] += (k1.accel.qdd[i] + stage.accel.qdd[i]) * w;
            }
            for i in 0..3 {
                x.energy[i] += (k1.power[i] + stage.power[i]) * w;
            }
        }
        SemiImplicitEuler => {
            let dt = T::splat(dt);
            for i in 0..n {
                let qd = x.qd[i] + k1.accel.qdd[i] * dt;
                x.q[i] += qd * dt;
                x.qd[i] = qd;
            }
            for i in 0..3 {
                x.energy[i] += k1.power[i] * dt;
            }
        }
    }
    Ok(())
}

/// One integrator step of a batch (one run per lane), in place: `x` becomes the next
/// state; its evaluation `eval` is the step's `k1`: the lanes' counterpart of [`crate::Simulation::step`] (without the
/// projection, which batches do not use). Failures are reported per lane through
/// `fail`, as in [`evaluate_lanes_into`]; `t` is each lane's time.
#[allow(clippy::too_many_arguments)]
pub fn step_lanes<T: Real>(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw<T>,
    integrator: coopsim_api::Integrator,
    dt: f64,
    x: &mut State<T>,
    eval: &Evaluation<T>,
    cstate: &ControllerState<T>,
    t: T,
    data: &mut ChainData<T>,
    stage: &mut Evaluation<T>,
    fail: &mut impl FnMut(usize, SimError),
) {
    let mut law = ctrl;
    let step = integrate_step(
        integrator,
        model.dofs(),
        x,
        eval,
        dt,
        stage,
        |xs, at, stage| {
            evaluate_lanes_into(model, ctrl, &mut law, cstate, xs, t, at, data, stage, fail);
            Ok::<_, std::convert::Infallible>(())
        },
    );
    let Ok(()) = step;
}
