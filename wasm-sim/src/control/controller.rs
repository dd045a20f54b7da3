//! The one control-law interface: every law that drives the closed chain, the paper's
//! regulators ([`crate::control::laws::TaskSpaceLaw`]: (20), (24), (55)-(56), (60)) and a
//! user's own (the Python binding's callbacks), computes the joint torques through
//! [`Controller`] at each evaluation of the closed loop
//! ([`crate::sim::closed_loop::evaluate_lanes_into`]).
//!
//! The evaluation first brings the chain up to date at the state (kinematics, dynamics,
//! the KKT factorisation of (8), (9), (12)) and measures the task-space errors (21) of the
//! scenario's set-points; the law then sees all of it in a [`ControlContext`] and writes
//! the torques. What follows the law is the plant's, whatever the law: the torque limits
//! (`controller.torque_saturation`), the solve for the accelerations and contact wrenches
//! with the final torques, and the record.
//!
//! A law is evaluated wherever the integrator evaluates the closed loop (RK4: four times
//! a step, at the step's start, twice at its middle and at its end, each time at that
//! stage's state and time), as the paper's continuous-time laws are. [`ZeroOrderHold`]
//! makes any law a digital controller instead: evaluated at the start of every control
//! period, its torques held for every stage until the next.

use crate::control::laws::{ControlAction, ControllerState};
use crate::dynamics::chain::{ChainAccel, ChainData, ChainModel};
use crate::dynamics::spatial::*;
use std::fmt;

/// Which evaluation of an integrator step this is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stage {
    /// 0 at the step's start (the integrator's k1, the state that is recorded); 1, 2, ...
    /// for the integrator's later stages (RK4: 1, 2 at the middle, 3 at the end).
    pub index: u8,
    /// The stage's time past the step's start [s] (RK4: 0, dt/2, dt/2, dt).
    pub offset: f64,
}

impl Stage {
    /// The step's start.
    pub const START: Stage = Stage {
        index: 0,
        offset: 0.0,
    };
}

/// What a law sees at one evaluation: the time, the state, and the closed chain's
/// quantities at that state, all computed before the law runs. Over the scalar `T` (one
/// run, or one per lane of a batch).
///
/// # Fields and units
/// Stacked joint-space vectors are `[arm 1; arm 2]` with the first n_1 + n_2 entries
/// used ([`ChainModel::dofs`]); task-space 12-vectors `[arm 1; arm 2]`, each `[linear;
/// angular]` in world axes.
pub struct ControlContext<'a, T: Real = f64> {
    pub model: &'a ChainModel,
    /// Kinematics, Jacobians, grasp matrices, mass matrices, bias and gravity torques and
    /// the factored KKT system at the state ([`ChainData`]).
    pub data: &'a ChainData<T>,
    /// The evaluation's time [s] (the step's start plus the stage's offset).
    pub t: T,
    pub stage: Stage,
    /// Joint positions [rad, m].
    pub q: &'a ChainVec<T>,
    /// Joint velocities [rad/s, m/s].
    pub qd: &'a ChainVec<T>,
    /// The task-space state of the scenario's law: quaternion sign references, the sampled
    /// force measurement (55)-(56).
    pub cstate: &'a ControllerState<T>,
    /// Signed Q_i and the errors (21) w.r.t. the scenario's set-points.
    pub action: &'a ControlAction<T>,
}

impl<T: Real> ControlContext<'_, T> {
    /// The joint accelerations, object acceleration and all 12 contact wrenches that the
    /// torques `tau` give at this state (the KKT system (8), (9), (12), already factored):
    /// h(tau) for a law that closes a loop on the contact wrenches.
    pub fn solve_into(&self, tau: &ChainVec<T>, out: &mut ChainAccel<T>) {
        self.data.kkt.solve_into(self.data, tau, out);
    }
}

/// A law's failure: ends the run with [`crate::sim::closed_loop::SimError::Law`] at the
/// evaluation's time.
#[derive(Debug, Clone, PartialEq)]
pub struct LawError(pub String);

impl fmt::Display for LawError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// A control law of the closed chain: the joint torques at one evaluation.
pub trait Controller<T: Real = f64> {
    /// Writes the joint torques [N m, N] (stacked, the first n_1 + n_2 entries; the
    /// entries past them must stay zero) for the state in `ctx` into `tau`. `scratch` is
    /// free for [`ControlContext::solve_into`]; its contents afterwards are not used.
    fn torques(
        &mut self,
        ctx: &ControlContext<'_, T>,
        scratch: &mut ChainAccel<T>,
        tau: &mut ChainVec<T>,
    ) -> Result<(), LawError>;

    /// The law's joint damping K_d (diagonal, stacked), if it has one: the energy report's
    /// `damping_dissipated` integrates `qd^T K_d qd`; without one it stays 0.
    fn damping(&self) -> Option<&ChainVec<T>> {
        None
    }
}

impl<T: Real, C: Controller<T> + ?Sized> Controller<T> for Box<C> {
    fn torques(
        &mut self,
        ctx: &ControlContext<'_, T>,
        scratch: &mut ChainAccel<T>,
        tau: &mut ChainVec<T>,
    ) -> Result<(), LawError> {
        (**self).torques(ctx, scratch, tau)
    }

    fn damping(&self) -> Option<&ChainVec<T>> {
        (**self).damping()
    }
}

/// A law sampled every `period` with zero-order hold (a digital controller): evaluated at
/// the start of the step at t = 0, period, 2 period, ... (the period is a multiple of the
/// integrator's step), its torques then held for every stage of every step until the
/// next sample. Under RK4 the plant still sees piecewise-constant torques exactly, so the
/// integration error stays that of the continuous plant.
pub struct ZeroOrderHold<C> {
    pub law: C,
    /// Control period [s].
    pub period: f64,
    /// Half the integrator's step [s]: the tolerance for "on a sample instant".
    half_dt: f64,
    samples: u64,
    held: ChainVec,
}

impl<C> ZeroOrderHold<C> {
    /// `law` sampled every `period` [s] on a simulation of step `dt` [s].
    pub fn new(law: C, period: f64, dt: f64) -> Self {
        Self {
            law,
            period,
            half_dt: dt / 2.0,
            samples: 0,
            held: ChainVec::zeros(),
        }
    }
}

impl<C: Controller> Controller for ZeroOrderHold<C> {
    fn torques(
        &mut self,
        ctx: &ControlContext<'_>,
        scratch: &mut ChainAccel,
        tau: &mut ChainVec,
    ) -> Result<(), LawError> {
        let next = self.samples as f64 * self.period;
        if ctx.stage.index == 0 && ctx.t >= next - self.half_dt {
            self.law.torques(ctx, scratch, &mut self.held)?;
            // The next sample instant counts periods from t = 0 (no drift from adding).
            self.samples = ((ctx.t + self.half_dt) / self.period).floor() as u64 + 1;
        }
        *tau = self.held;
        Ok(())
    }

    fn damping(&self) -> Option<&ChainVec> {
        self.law.damping()
    }
}
