//! Result format of one simulation run. Every field is documented with its unit.
//!
//! Stacked vectors follow the paper: task-space 12-vectors are `[arm 1 (6); arm 2 (6)]`,
//! wrenches and twists are `[linear (3); angular (3)]` in world axes; `h_int` is V^+ h
//! (world-axis components at the object point). Joint-space vectors (`q`, `qd`, `tau`,
//! `max_abs_torque`) have n_1 + n_2 entries, arm 1 first (`arms[i].n` each).

use serde::{Deserialize, Serialize};

/// Version tag of the result format.
pub const RESULT_FORMAT: &str = "coopsim-result-v1";

/// The outcome of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SimResult {
    /// Always [`RESULT_FORMAT`].
    pub format: String,
    /// The scenario's `name` and `description`, echoed.
    pub name: Option<String>,
    pub description: Option<String>,
    /// The two arms as simulated: model, joints, and the initial configuration used.
    /// (Empty in results stored by versions before per-arm models.)
    #[serde(default)]
    pub arms: Vec<ArmReport>,
    pub summary: Summary,
    /// One entry per `record_dt`, from t = 0 to t = duration.
    pub series: Vec<Sample>,
    /// Things the user should know (unstable sampled force loop, saturated torques,
    /// physically inconsistent link inertias, ...).
    pub warnings: Vec<String>,
}

/// One arm as simulated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ArmReport {
    /// The robot: a built-in name, the DH robot's name, or the URDF robot's name.
    pub model: String,
    /// Number of joints (degrees of freedom) n of the arm.
    pub n: usize,
    /// Joint names, from the base (URDF names; `joint1`... for DH robots).
    pub joint_names: Vec<String>,
    /// Joint types, `revolute` or `prismatic`.
    pub joint_types: Vec<String>,
    /// Initial joint positions used [rad, m]: as given, or solved by inverse kinematics.
    pub q0: Vec<f64>,
    /// `given` (the scenario's q0) or `inverse_kinematics` (solved from `object.pose0`).
    pub q0_source: String,
}

/// Summary quantities of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Summary {
    /// State at t = duration.
    #[serde(rename = "final")]
    pub final_state: FinalState,
    /// The paper's predicted steady state (null when no prediction applies).
    pub prediction: Option<Prediction>,
    /// Largest increase of the Lyapunov function between consecutive recorded samples
    /// (0 when it never increases) [J].
    pub max_lyapunov_increase: f64,
    /// Largest closed-chain constraint violation over all steps.
    pub max_constraint_drift: Drift,
    /// Largest |tau_j| over all steps, per joint [N m, N], n_1 + n_2 values.
    pub max_abs_torque: Vec<f64>,
    /// Wall-clock time of the simulation [s] (the only non-deterministic field).
    pub wall_time_s: f64,
    /// Number of integration steps taken.
    pub steps: u64,
    /// Energy bookkeeping.
    pub energy: EnergyReport,
    /// Steps during which at least one joint torque was clamped to its limit.
    pub saturated_steps: u64,
}

/// The state at the end of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FinalState {
    /// Time [s].
    pub t: f64,
    /// Joint positions [rad, m], n_1 + n_2 values.
    pub q: Vec<f64>,
    /// Joint velocities [rad/s, m/s], n_1 + n_2 values.
    pub qd: Vec<f64>,
    /// [e_1, e_2] of eq. (21), base frame: [p_id - p_i (m); R_i eps~_i^i (-)].
    pub ee_errors: [[f64; 6]; 2],
    /// p_ad - p_a [m].
    pub abs_pos_err: [f64; 3],
    /// Angle of Q_ad * Q_a^-1, in [0, pi] [rad].
    pub abs_ori_err_angle: f64,
    /// p_rd - p_r [m].
    pub rel_pos_err: [f64; 3],
    /// Angle of Q_r^-1 * Q_rd, in [0, pi] [rad].
    pub rel_ori_err_angle: f64,
    /// Contact wrenches h = [h_1; h_2] that the arms apply on the object [N, N m].
    pub h: [f64; 12],
    /// Internal wrench V^+ h [N, N m].
    pub h_int: [f64; 6],
    /// Resultant wrench W h at the object point [N, N m].
    pub h_ext: [f64; 6],
    /// Lyapunov function V (44), or V_g (63) under imperfect gravity compensation [J].
    pub lyapunov: f64,
    /// Joint torques [N m, N], n_1 + n_2 values.
    pub tau: Vec<f64>,
}

/// How the prediction was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum PredictionMethod {
    /// Closed form (33), (37)-(38), (26)/(58): virtual sticks, perfect gravity compensation.
    ClosedFormVirtualStick,
    /// Newton's method on the closed-chain constraint plus (61c), then (62c).
    Numerical,
    /// Redundant arms, exact gravity compensation: Newton's method on the object pose for
    /// W K_p e = 0 (the task-space equilibrium), then (26)/(58). Task-space quantities only.
    NumericalTaskSpace,
}

/// The paper's steady state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Prediction {
    pub method: PredictionMethod,
    /// Predicted [e_1, e_2] (eq. 21) [m, -].
    pub ee_errors: [[f64; 6]; 2],
    /// Predicted internal wrench [N, N m].
    pub h_int: [f64; 6],
    /// Equilibrium joint positions [rad, m] (joint-space numerical method only: with a
    /// redundant arm the final configuration depends on the transient).
    pub q: Option<Vec<f64>>,
}

/// Closed-chain constraint violation: pose of tool 2 against the pose the rigid grasp
/// implies from arm 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Drift {
    /// Position error [m].
    pub position: f64,
    /// Orientation error angle [rad].
    pub orientation: f64,
}

/// Energy bookkeeping (the potential energy is relative to z = 0 of the world).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct EnergyReport {
    /// Kinetic + potential energy of arms and object at t = 0 [J].
    pub initial_total: f64,
    /// Kinetic + potential energy at the end [J].
    pub final_total: f64,
    /// Work done by the joint torques, integral of qd^T tau [J].
    pub actuator_work: f64,
    /// Energy dissipated by the derivative gain, integral of qd^T K_d qd [J].
    pub damping_dissipated: f64,
    /// Energy dissipated by viscous friction, integral of qd^T F qd [J].
    pub friction_dissipated: f64,
    /// Lyapunov function at t = 0 [J].
    pub lyapunov_initial: f64,
}

/// One recorded sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Sample {
    /// Time [s].
    pub t: f64,
    /// Joint positions [rad, m], n_1 + n_2 values.
    pub q: Vec<f64>,
    /// Internal wrench V^+ h [N, N m].
    pub h_int: [f64; 6],
    /// Resultant wrench W h [N, N m].
    pub h_ext: [f64; 6],
    /// |p_ad - p_a| [m].
    pub abs_pos_err_norm: f64,
    /// Angle of Q_ad * Q_a^-1 [rad].
    pub abs_ori_err_angle: f64,
    /// |p_rd - p_r| [m].
    pub rel_pos_err_norm: f64,
    /// Angle of Q_r^-1 * Q_rd [rad].
    pub rel_ori_err_angle: f64,
    /// Lyapunov function [J].
    pub lyapunov: f64,
    /// Constraint violation.
    pub constraint_drift: Drift,
    /// Joint torques [N m, N], n_1 + n_2 values.
    pub tau: Vec<f64>,
    /// Object pose in the world (for animation).
    pub object_position: [f64; 3],
    /// Object orientation quaternion [w, x, y, z].
    pub object_orientation: [f64; 4],
}
