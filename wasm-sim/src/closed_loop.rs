//! One evaluation of the closed-loop system: plant (8), (9), (12) under the controller,
//! including the internal-force loop (55)-(56) and optional torque saturation.

use crate::chain::{
    ChainAccel, ChainData, ChainFactor, ChainModel, update_dynamics, update_positions,
};
use crate::control::{ControlAction, Controller, ControllerState};
use crate::spatial::*;
use coopsim_api::ForceFeedbackMode;
use nalgebra::Vector3;
use std::fmt;

/// Integrated state: joint positions and velocities, plus the energy integrals
/// `[int qd^T tau, int qd^T K_d qd, int qd^T F qd]` [J].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub q: Vec12,
    pub qd: Vec12,
    pub energy: Vector3<f64>,
}

/// Time derivative of [`State`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derivative {
    pub qd: Vec12,
    pub qdd: Vec12,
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
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    pub accel: ChainAccel,
    /// Applied joint torques [N m].
    pub tau: Vec12,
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
    /// The closed chain's constraint system is singular.
    Singular { t: f64 },
    /// The state became non-finite or left any meaningful range.
    Diverged { t: f64, what: String },
    /// The observer asked to stop.
    Cancelled { t: f64 },
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SimError::Singular { t } => write!(
                f,
                "at t = {t:.6} s the closed-chain constraint system is singular (both arms lost rank in a common direction): contact wrenches undetermined"
            ),
            SimError::Diverged { t, what } => write!(f, "diverged at t = {t:.6} s: {what}"),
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
    update_positions(model, &x.q, data);
    update_dynamics(model, &x.qd, data);
    let factor = ChainFactor::new(model, &x.qd, data).map_err(|_| SimError::Singular { t })?;
    let action = ctrl.action(model, data, &x.qd, cstate);
    let mut tau = action.tau;
    let mut accel = factor.solve(data, &tau);
    if let Some(ff) = &ctrl.force_feedback {
        // h_int,c (56) with h_int the current (algebraic) or last sampled measurement.
        let h_c = match ff.mode {
            ForceFeedbackMode::Algebraic => {
                // h is affine in tau and J^T V x shifts h by exactly V x (W V = 0, V^+ V = I),
                // so the loop h_int = h_int0 + h_int,c(h_int) has the exact solution
                // h_int = h_int,d + (I + K_f)^-1 h_int0; then h_int,c follows from (56).
                let h_int0 = data.grasp.v_pinv(&accel.h);
                let h_int = ff.h_int_d + h_int0.component_div(&ff.kf.add_scalar(1.0));
                ff.h_int_d + ff.kf.component_mul(&(ff.h_int_d - h_int))
            }
            ForceFeedbackMode::Sampled => {
                ff.h_int_d + ff.kf.component_mul(&(ff.h_int_d - cstate.h_int_meas))
            }
        };
        tau += data.j_t(&data.grasp.v(&h_c));
        accel = factor.solve(data, &tau);
    }
    let mut saturated = false;
    if let Some(limit) = &ctrl.saturation {
        for k in 0..12 {
            if tau[k].abs() > limit[k] {
                tau[k] = tau[k].clamp(-limit[k], limit[k]);
                saturated = true;
            }
        }
        if saturated {
            accel = factor.solve(data, &tau);
        }
    }
    let h_int = data.grasp.v_pinv(&accel.h);
    let friction = stack(&model.arms[0].friction, &model.arms[1].friction);
    let qd = &x.qd;
    let power = Vector3::new(
        qd.dot(&tau),
        qd.dot(&ctrl.kd.component_mul(qd)),
        qd.dot(&friction.component_mul(qd)),
    );
    if !accel.qdd.iter().all(|v| v.is_finite()) || !accel.h.iter().all(|v| v.is_finite()) {
        return Err(SimError::Diverged {
            t,
            what: "non-finite joint accelerations or contact wrenches".into(),
        });
    }
    Ok(Evaluation {
        accel,
        tau,
        action,
        h_int,
        saturated,
        derivative: Derivative {
            qd: *qd,
            qdd: accel.qdd,
            power,
        },
    })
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
