//! One evaluation of the closed-loop system: plant (8), (9), (12) under the controller,
//! including the internal-force loop (55)-(56) and optional torque saturation.

use crate::control::laws::{ControlAction, Controller, ControllerState};
use crate::dynamics::chain::{
    ChainAccel, ChainData, ChainModel, SingularChain, update_dynamics, update_kkt, update_positions,
};
use crate::dynamics::spatial::*;
use coopsim_api::ForceFeedbackMode;
use nalgebra::Vector3;
use std::fmt;

/// Integrated state: joint positions and velocities, plus the energy integrals
/// `[int qd^T tau, int qd^T K_d qd, int qd^T F qd]` [J].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Joint positions, stacked `[q_1; q_2]` [rad, m].
    pub q: ChainVec,
    /// Joint velocities, stacked.
    pub qd: ChainVec,
    pub energy: Vector3<f64>,
}

/// Time derivative of [`State`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Derivative {
    pub qd: ChainVec,
    pub qdd: ChainVec,
    pub power: Vector3<f64>,
}

impl State {
    /// `self + h * d`.
    #[inline]
    pub fn advanced(&self, d: &Derivative, h: f64) -> State {
        State {
            q: self.q + d.qd * h,
            qd: self.qd + d.qdd * h,
            energy: self.energy + d.power * h,
        }
    }
}

/// Everything one evaluation produces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Evaluation {
    pub accel: ChainAccel,
    /// Applied joint torques [N m, N], stacked.
    pub tau: ChainVec,
    pub action: ControlAction,
    /// Internal wrench V^+ h [N, N m].
    pub h_int: Vec6,
    /// True when at least one torque was clamped.
    pub saturated: bool,
    pub derivative: Derivative,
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
        }
    }
}

impl std::error::Error for SimError {}

/// Evaluates the closed loop at state `x` (time `t` for error messages), leaving all
/// stage outputs in `data`.
pub fn evaluate(
    model: &ChainModel,
    ctrl: &Controller,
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
    ctrl: &Controller,
    cstate: &ControllerState,
    x: &State,
    t: f64,
    data: &mut ChainData,
    out: &mut Evaluation,
) -> Result<(), SimError> {
    update_positions(model, &x.q, data);
    update_dynamics(model, &x.qd, data);
    update_kkt(model, &x.qd, data).map_err(|e| SimError::singular(model, e, t))?;
    ctrl.action_into(model, data, &x.qd, cstate, &mut out.action);
    out.tau = out.action.tau;
    data.kkt.solve_into(data, &out.tau, &mut out.accel);
    if let Some(ff) = &ctrl.force_feedback {
        // h_int,c (56) with h_int the current (algebraic) or last sampled measurement.
        let h_c = match ff.mode {
            ForceFeedbackMode::Algebraic => {
                // h is affine in tau and J^T V x shifts h by exactly V x (W V = 0, V^+ V = I),
                // so the loop h_int = h_int0 + h_int,c(h_int) has the exact solution
                // h_int = h_int,d + (I + K_f)^-1 h_int0; then h_int,c follows from (56).
                let h_int0 = data.grasp.v_pinv(&out.accel.h);
                let h_int = ff.h_int_d + h_int0.component_div(&ff.kf.add_scalar(1.0));
                ff.h_int_d + ff.kf.component_mul(&(ff.h_int_d - h_int))
            }
            ForceFeedbackMode::Sampled => {
                ff.h_int_d + ff.kf.component_mul(&(ff.h_int_d - cstate.h_int_meas))
            }
        };
        out.tau += data.j_t(&data.grasp.v(&h_c));
        data.kkt.solve_into(data, &out.tau, &mut out.accel);
    }
    out.saturated = false;
    if let Some(limit) = &ctrl.saturation {
        let tau = &mut out.tau;
        for k in 0..model.dofs() {
            if tau[k].abs() > limit[k] {
                tau[k] = tau[k].clamp(-limit[k], limit[k]);
                out.saturated = true;
            }
        }
        if out.saturated {
            data.kkt.solve_into(data, &out.tau, &mut out.accel);
        }
    }
    let (tau, accel) = (&out.tau, &out.accel);
    out.h_int = data.grasp.v_pinv(&accel.h);
    let friction = model.friction();
    let qd = &x.qd;
    let nt = model.dofs();
    out.derivative.power = Vector3::new(
        dot_n(qd, tau, nt),
        dot_n(qd, &ctrl.kd.component_mul(qd), nt),
        dot_n(qd, &friction.component_mul(qd), nt),
    );
    if !accel.qdd.iter().all(|v| v.is_finite()) || !accel.h.iter().all(|v| v.is_finite()) {
        let what = if !tau.iter().all(|v| v.is_finite()) {
            "the control torques are not finite"
        } else if !accel.h.iter().all(|v| v.is_finite()) {
            "the contact wrenches are not finite"
        } else {
            "the joint accelerations are not finite"
        };
        return Err(SimError::Diverged {
            t,
            what: what.into(),
        });
    }
    out.derivative.qd = *qd;
    out.derivative.qdd = accel.qdd;
    Ok(())
}

/// One step of a fixed-step integrator from `x` with `k1 = f(x)` already evaluated.
pub fn integrate_step(
    integrator: coopsim_api::Integrator,
    x: &State,
    k1: &Derivative,
    dt: f64,
    mut f: impl FnMut(&State) -> Result<Derivative, SimError>,
) -> Result<State, SimError> {
    use coopsim_api::Integrator::*;
    Ok(match integrator {
        Rk4 => {
            let k2 = f(&x.advanced(k1, dt / 2.0))?;
            let k3 = f(&x.advanced(&k2, dt / 2.0))?;
            let k4 = f(&x.advanced(&k3, dt))?;
            State {
                q: x.q + (k1.qd + (k2.qd + k3.qd) * 2.0 + k4.qd) * (dt / 6.0),
                qd: x.qd + (k1.qdd + (k2.qdd + k3.qdd) * 2.0 + k4.qdd) * (dt / 6.0),
                energy: x.energy + (k1.power + (k2.power + k3.power) * 2.0 + k4.power) * (dt / 6.0),
            }
        }
        Heun => {
            let k2 = f(&x.advanced(k1, dt))?;
            State {
                q: x.q + (k1.qd + k2.qd) * (dt / 2.0),
                qd: x.qd + (k1.qdd + k2.qdd) * (dt / 2.0),
                energy: x.energy + (k1.power + k2.power) * (dt / 2.0),
            }
        }
        SemiImplicitEuler => {
            let qd = x.qd + k1.qdd * dt;
            State {
                q: x.q + qd * dt,
                qd,
                energy: x.energy + k1.power * dt,
            }
        }
    })
}
