//! Scenario format v1: the input of one closed-chain regulation run.
//!
//! The fields are exactly those of the reference format (see the project README);
//! the few optional extensions (`controller.torque_saturation`, `force_feedback.sensor`,
//! `sim.stabilization`) default to the behaviour of the reference simulator.

use crate::ValidationErrors;
use crate::error::Collector;
use serde::de::{self, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

/// A quaternion `{w, x, y, z}` (Hamilton convention, `w` the scalar part). Only the
/// object form is accepted: a bare 4-array has no agreed component order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Quat {
    pub w: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl<'de> Deserialize<'de> for Quat {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Wxyz {
            w: f64,
            x: f64,
            y: f64,
            z: f64,
        }
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Quat;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a quaternion object {\"w\", \"x\", \"y\", \"z\"} (not an array)")
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Quat, A::Error> {
                let q = Wxyz::deserialize(de::value::MapAccessDeserializer::new(map))?;
                Ok(Quat {
                    w: q.w,
                    x: q.x,
                    y: q.y,
                    z: q.z,
                })
            }
        }
        d.deserialize_map(V)
    }
}

impl Quat {
    pub const IDENTITY: Quat = Quat {
        w: 1.0,
        x: 0.0,
        y: 0.0,
        z: 0.0,
    };
    pub fn norm(&self) -> f64 {
        (self.w * self.w + self.x * self.x + self.y * self.y + self.z * self.z).sqrt()
    }
    pub fn as_array(&self) -> [f64; 4] {
        [self.w, self.x, self.y, self.z]
    }
}

/// Largest accepted deviation of a quaternion's norm from 1. Inputs within it are
/// normalised; this admits values printed with 7 or more significant digits, while a
/// clearly non-unit quaternion (a typo, a missing component) is rejected.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-6;

/// A rigid pose: position [m] and orientation (unit quaternion) of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation: Quat,
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        position: [0.0; 3],
        orientation: Quat::IDENTITY,
    };
}

/// The whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The two arms; arm 1 first.
    pub arms: [ArmSpec; 2],
    pub object: ObjectSpec,
    pub controller: ControllerSpec,
    pub setpoint: SetpointSpec,
    pub sim: SimSpec,
}

/// One arm: its kinematic/dynamic model, where it stands and where its tool is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ArmSpec {
    /// `"puma560"` or an inline robot shaped like `puma560.json`.
    pub model: ArmModelSpec,
    /// Pose of DH frame 0 in the world.
    pub base: Pose,
    /// Pose of the tool frame (the paper's end effector) in DH frame 6 (flange).
    pub tool: Pose,
    /// Initial joint positions [rad].
    pub q0: [f64; 6],
    /// Initial joint velocities [rad/s].
    pub qd0: [f64; 6],
    /// Diagonal viscous joint friction F [N m s/rad].
    pub friction: [f64; 6],
}

/// A built-in robot name or an inline robot description.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), serde(untagged))]
pub enum ArmModelSpec {
    Builtin(String),
    Inline(Box<RobotSpec>),
}

impl Serialize for ArmModelSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            ArmModelSpec::Builtin(name) => s.serialize_str(name),
            ArmModelSpec::Inline(robot) => robot.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for ArmModelSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ArmModelSpec;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a built-in robot name (\"puma560\") or an inline robot object")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Self::Value, E> {
                Ok(ArmModelSpec::Builtin(v.to_string()))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Self::Value, A::Error> {
                let robot = RobotSpec::deserialize(de::value::MapAccessDeserializer::new(map))?;
                Ok(ArmModelSpec::Inline(Box::new(robot)))
            }
        }
        d.deserialize_any(V)
    }
}

/// A serial revolute chain in standard DH convention with link inertial parameters
/// (the shape of `puma560.json`; documentation-only keys of that file are ignored).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub joints: Vec<JointSpec>,
    pub links: Vec<LinkSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limits_reference: Option<TorqueLimits>,
}

/// Standard DH joint: `T_{j-1,j} = Rz(q_j + offset) Tz(d) Tx(a) Rx(alpha)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct JointSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<u32>,
    #[serde(rename = "type", default = "revolute")]
    pub joint_type: String,
    pub a: f64,
    pub d: f64,
    pub alpha: f64,
    #[serde(default)]
    pub offset: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qlim: Option<[f64; 2]>,
}

fn revolute() -> String {
    "revolute".to_string()
}

/// Inertial parameters of link j (fixed to DH frame j).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LinkSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<u32>,
    /// Mass [kg].
    pub mass: f64,
    /// Centre of mass in DH frame j [m].
    pub com: [f64; 3],
    /// Inertia about the centre of mass, axes parallel to DH frame j [kg m^2].
    pub inertia_about_com: [[f64; 3]; 3],
}

/// Joint torque limits [N m], used for warnings and optional saturation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TorqueLimits {
    pub values: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// The held object; its frame origin is its centre of mass (the paper's object point).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Mass [kg].
    pub mass: f64,
    /// Inertia about the centre of mass, object axes [kg m^2].
    pub inertia: [[f64; 3]; 3],
    /// Pose of each arm's tool frame in the object frame (rigid grasp).
    pub grasps: [Pose; 2],
}

/// Which control law drives the joints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ControlLaw {
    /// Laws (20), (24), (55)-(56), (60) depending on sigma, force feedback and gravity compensation.
    TaskSpace,
    /// tau = 0: passive motion, for energy tests.
    ZeroTorque,
}

/// Controller parameters (the same gains for both arms).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    pub law: ControlLaw,
    /// Diagonal of K_pP [N/m].
    pub kp_pos: [f64; 3],
    /// k_pO [N m per unit of quaternion vector part].
    pub kp_ori: f64,
    /// Diagonal of K_d [N m s/rad]: 6 values used for both arms, or 12 (arm 1, then arm 2).
    pub kd: Vec<f64>,
    /// Diagonal of Sigma in (24), each in [0, 1]; all ones gives law (20).
    pub sigma: [f64; 6],
    /// Internal-force feedback (55)-(56); null for none.
    #[serde(default)]
    pub force_feedback: Option<ForceFeedbackSpec>,
    pub gravity_compensation: GravityCompensationSpec,
    /// Clamp each joint torque to the model's torque limits (extension; default false).
    #[serde(default, skip_serializing_if = "is_false")]
    pub torque_saturation: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// How the internal-force loop (55)-(56) is closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ForceFeedbackMode {
    /// Exact solution of the instantaneous (algebraic) loop under the rigid grasp.
    Algebraic,
    /// h_int measured one control period (= dt) earlier, with optional noise and low-pass.
    Sampled,
}

/// Internal-force feedback parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ForceFeedbackSpec {
    /// Diagonal of K_f (dimensionless).
    pub kf: [f64; 6],
    /// Desired internal wrench h_int,d [N, N m].
    pub h_int_d: [f64; 6],
    pub mode: ForceFeedbackMode,
    /// Sensor model for the sampled mode (extension; default: ideal sensor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<SensorSpec>,
}

/// Force sensor model of the sampled loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Standard deviation of the Gaussian noise on each h_int component [N, N m].
    #[serde(default)]
    pub noise_std: [f64; 6],
    /// Time constant of the first-order low-pass filter [s]; 0 for none.
    #[serde(default)]
    pub lowpass_time_constant: f64,
    /// Seed of the noise generator (runs are reproducible bit for bit).
    #[serde(default)]
    pub seed: u64,
}

/// Gravity compensation g_e (20) or its estimate g_e-hat (60).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct GravityCompensationSpec {
    pub enabled: bool,
    /// The controller's estimate of the object mass [kg].
    pub object_mass: f64,
    /// Factors applied to the 12 link masses in the controller's model (null = exact).
    #[serde(default)]
    pub link_mass_scale: Option<[f64; 12]>,
}

/// Cooperative set-points (14)-(19).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SetpointSpec {
    /// Desired absolute position [m].
    pub p_ad: [f64; 3],
    /// Desired absolute orientation.
    pub q_ad: Quat,
    /// Desired relative position p_2 - p_1 [m], world axes.
    pub p_rd: [f64; 3],
    /// Desired relative orientation, in frame 1d.
    pub q_rd: Quat,
}

/// Time integration scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Classical fourth-order Runge-Kutta (the reference).
    Rk4,
    /// Heun's method (explicit trapezoidal), second order, 2 evaluations per step.
    Heun,
    /// Semi-implicit (symplectic) Euler, first order, 1 evaluation per step.
    SemiImplicitEuler,
}

/// Initial sign of the end-effector quaternions (SPEC §6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum QuaternionBranch {
    /// eta~_i >= 0 at t = 0.
    Shortest,
    /// eta~_i <= 0 at t = 0 (near the unstable {-1, 0} equilibrium).
    Antipodal,
}

/// Constraint stabilisation of the closed chain (extension).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct StabilizationSpec {
    /// Baumgarte rate omega [1/s]: c'' + 2 omega c' + omega^2 c = 0; 0 disables.
    #[serde(default = "default_baumgarte_rate")]
    pub baumgarte_rate: f64,
    /// Project positions and velocities back onto the constraint after every step.
    #[serde(default)]
    pub projection: bool,
}

fn default_baumgarte_rate() -> f64 {
    StabilizationSpec::DEFAULT.baumgarte_rate
}

impl StabilizationSpec {
    pub const DEFAULT: StabilizationSpec = StabilizationSpec {
        baumgarte_rate: 20.0,
        projection: false,
    };
}

impl Default for StabilizationSpec {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Simulation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SimSpec {
    /// Integration step [s].
    pub dt: f64,
    /// Simulated time [s].
    pub duration: f64,
    pub integrator: Integrator,
    /// Sampling period of `series` [s] (a multiple of dt).
    pub record_dt: f64,
    pub quaternion_branch: QuaternionBranch,
    /// Gravity acceleration [m/s^2]; default (0, 0, -9.81).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stabilization: Option<StabilizationSpec>,
}

/// Bounds of the simulation settings.
pub mod limits {
    /// Smallest integration step [s].
    pub const DT_MIN: f64 = 1e-6;
    /// Largest integration step [s]: the PD loops at the gains of interest need dt well below this.
    pub const DT_MAX: f64 = 0.01;
    /// Longest simulated duration [s].
    pub const DURATION_MAX: f64 = 3600.0;
    /// Most integration steps of one run.
    pub const STEPS_MAX: f64 = 1e8;
    /// Most recorded samples of one run.
    pub const SAMPLES_MAX: f64 = 1e6;
    /// Relative tolerance for "duration (record_dt) is a multiple of dt".
    pub const MULTIPLE_TOLERANCE: f64 = 1e-9;
}

/// Default gravity of the world frame [m/s^2].
pub const DEFAULT_GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

impl SimSpec {
    pub fn gravity(&self) -> [f64; 3] {
        self.gravity.unwrap_or(DEFAULT_GRAVITY)
    }
    pub fn stabilization(&self) -> StabilizationSpec {
        self.stabilization.unwrap_or_default()
    }
    /// Number of steps (valid after [`Scenario::validate`]).
    pub fn steps(&self) -> u64 {
        (self.duration / self.dt).round() as u64
    }
    /// Steps between recorded samples (valid after [`Scenario::validate`]).
    pub fn record_every(&self) -> u64 {
        ((self.record_dt / self.dt).round() as u64).max(1)
    }
}

impl ControllerSpec {
    /// K_d diagonal of arm `i` (0 or 1).
    pub fn kd_arm(&self, i: usize) -> [f64; 6] {
        let mut out = [0.0; 6];
        let src = if self.kd.len() == 12 {
            &self.kd[6 * i..6 * i + 6]
        } else {
            &self.kd[..6]
        };
        out.copy_from_slice(src);
        out
    }
}

fn check_quat(c: &mut Collector, field: &str, q: &Quat) {
    if !c.finite(field, &q.as_array()) {
        return;
    }
    let n = q.norm();
    if n < 1e-12 {
        c.push(
            field,
            "zero quaternion: give a unit quaternion {w, x, y, z}",
        );
    } else if (n - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        c.push(
            field,
            format!(
                "not a unit quaternion: norm is {n}, expected 1 within {QUATERNION_NORM_TOLERANCE}"
            ),
        );
    }
}

fn check_pose(c: &mut Collector, field: &str, p: &Pose) {
    c.finite(&format!("{field}/position"), &p.position);
    check_quat(c, &format!("{field}/orientation"), &p.orientation);
}

/// Checks that a 3x3 matrix is finite, symmetric and positive (semi-)definite.
fn check_inertia(c: &mut Collector, field: &str, m: &[[f64; 3]; 3], strict: bool) {
    let flat: Vec<f64> = m.iter().flatten().copied().collect();
    if !c.finite(field, &flat) {
        return;
    }
    let scale = flat.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
    for i in 0..3 {
        for j in 0..i {
            if (m[i][j] - m[j][i]).abs() > 1e-12 * scale {
                c.push(
                    format!("{field}/{i}/{j}"),
                    format!(
                        "inertia must be symmetric: [{i}][{j}] = {} but [{j}][{i}] = {}",
                        m[i][j], m[j][i]
                    ),
                );
                return;
            }
        }
    }
    // Sylvester's criterion on leading minors (strict) or all principal minors (semi).
    let d1 = [m[0][0], m[1][1], m[2][2]];
    let d2 = [
        m[0][0] * m[1][1] - m[0][1] * m[1][0],
        m[0][0] * m[2][2] - m[0][2] * m[2][0],
        m[1][1] * m[2][2] - m[1][2] * m[2][1],
    ];
    let d3 = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let tol = 1e-12 * scale;
    let ok = if strict {
        d1[0] > 0.0 && d2[0] > 0.0 && d3 > 0.0
    } else {
        d1.iter().all(|v| *v >= -tol)
            && d2.iter().all(|v| *v >= -tol * scale)
            && d3 >= -tol * scale * scale
    };
    if !ok {
        let what = if strict {
            "positive definite"
        } else {
            "positive semi-definite"
        };
        c.push(
            field,
            format!("inertia must be symmetric {what}, got {m:?}"),
        );
    }
}

/// Checks an inline robot description.
pub(crate) fn check_robot(c: &mut Collector, field: &str, r: &RobotSpec) {
    if r.joints.len() != 6 {
        c.push(
            format!("{field}/joints"),
            format!(
                "exactly 6 joints are supported (the scheme needs a square Jacobian), got {}",
                r.joints.len()
            ),
        );
    }
    if r.links.len() != r.joints.len() {
        c.push(
            format!("{field}/links"),
            format!(
                "one link per joint expected: {} joints but {} links",
                r.joints.len(),
                r.links.len()
            ),
        );
    }
    for (j, joint) in r.joints.iter().enumerate() {
        let f = format!("{field}/joints/{j}");
        if joint.joint_type != "revolute" {
            c.push(
                format!("{f}/type"),
                format!(
                    "only \"revolute\" joints are supported, got {:?}",
                    joint.joint_type
                ),
            );
        }
        c.finite(&format!("{f}/a"), &[joint.a]);
        c.finite(&format!("{f}/d"), &[joint.d]);
        c.finite(&format!("{f}/alpha"), &[joint.alpha]);
        c.finite(&format!("{f}/offset"), &[joint.offset]);
        if let Some(q) = joint.qlim
            && c.finite(&format!("{f}/qlim"), &q)
            && q[0] > q[1]
        {
            c.push(format!("{f}/qlim"), "lower limit above upper limit");
        }
    }
    for (j, link) in r.links.iter().enumerate() {
        let f = format!("{field}/links/{j}");
        c.at_least(&format!("{f}/mass"), &[link.mass], 0.0, false);
        c.finite(&format!("{f}/com"), &link.com);
        check_inertia(
            c,
            &format!("{f}/inertia_about_com"),
            &link.inertia_about_com,
            false,
        );
    }
    if let Some(t) = &r.torque_limits_reference {
        if t.values.len() != r.joints.len() {
            c.push(
                format!("{field}/torque_limits_reference/values"),
                format!("one limit per joint expected, got {}", t.values.len()),
            );
        } else {
            c.at_least(
                &format!("{field}/torque_limits_reference/values"),
                &t.values,
                0.0,
                true,
            );
        }
    }
}

impl Scenario {
    /// Structural validation: lengths, finiteness, signs, ranges, unit quaternions,
    /// positive-definite inertias. Geometric checks (grasp residual, singular Jacobian
    /// at the start) need the kinematics and are done when the simulation model is built.
    pub fn validate(&self) -> Result<(), ValidationErrors> {
        let mut c = Collector::default();
        for (i, arm) in self.arms.iter().enumerate() {
            let f = format!("/arms/{i}");
            match &arm.model {
                ArmModelSpec::Builtin(name) => {
                    if name != "puma560" {
                        c.push(
                            format!("{f}/model"),
                            format!("unknown built-in robot {name:?}; built-in robots: \"puma560\" (or give an inline robot object)"),
                        );
                    }
                }
                ArmModelSpec::Inline(robot) => check_robot(&mut c, &format!("{f}/model"), robot),
            }
            check_pose(&mut c, &format!("{f}/base"), &arm.base);
            check_pose(&mut c, &format!("{f}/tool"), &arm.tool);
            c.finite(&format!("{f}/q0"), &arm.q0);
            c.finite(&format!("{f}/qd0"), &arm.qd0);
            c.at_least(&format!("{f}/friction"), &arm.friction, 0.0, false);
        }
        let o = &self.object;
        c.at_least("/object/mass", &[o.mass], 0.0, true);
        check_inertia(&mut c, "/object/inertia", &o.inertia, true);
        for (i, g) in o.grasps.iter().enumerate() {
            check_pose(&mut c, &format!("/object/grasps/{i}"), g);
        }
        let k = &self.controller;
        c.at_least("/controller/kp_pos", &k.kp_pos, 0.0, true);
        c.at_least("/controller/kp_ori", &[k.kp_ori], 0.0, true);
        if k.kd.len() != 6 && k.kd.len() != 12 {
            c.push(
                "/controller/kd",
                format!(
                    "6 values (both arms) or 12 (arm 1 then arm 2) expected, got {}",
                    k.kd.len()
                ),
            );
        } else {
            c.at_least("/controller/kd", &k.kd, 0.0, false);
        }
        if c.finite("/controller/sigma", &k.sigma) {
            for (i, s) in k.sigma.iter().enumerate() {
                if !(0.0..=1.0).contains(s) {
                    c.push(
                        format!("/controller/sigma/{i}"),
                        format!("must lie in [0, 1], got {s}"),
                    );
                }
            }
        }
        if let Some(ff) = &k.force_feedback {
            c.at_least("/controller/force_feedback/kf", &ff.kf, 0.0, false);
            c.finite("/controller/force_feedback/h_int_d", &ff.h_int_d);
            if let Some(s) = &ff.sensor {
                c.at_least(
                    "/controller/force_feedback/sensor/noise_std",
                    &s.noise_std,
                    0.0,
                    false,
                );
                c.at_least(
                    "/controller/force_feedback/sensor/lowpass_time_constant",
                    &[s.lowpass_time_constant],
                    0.0,
                    false,
                );
            }
        }
        let g = &k.gravity_compensation;
        c.at_least(
            "/controller/gravity_compensation/object_mass",
            &[g.object_mass],
            0.0,
            false,
        );
        if let Some(s) = &g.link_mass_scale {
            c.at_least(
                "/controller/gravity_compensation/link_mass_scale",
                s,
                0.0,
                false,
            );
        }
        let sp = &self.setpoint;
        c.finite("/setpoint/p_ad", &sp.p_ad);
        c.finite("/setpoint/p_rd", &sp.p_rd);
        check_quat(&mut c, "/setpoint/q_ad", &sp.q_ad);
        check_quat(&mut c, "/setpoint/q_rd", &sp.q_rd);
        self.validate_sim(&mut c);
        c.finish()
    }

    fn validate_sim(&self, c: &mut Collector) {
        use limits::*;
        let s = &self.sim;
        if !c.finite("/sim/dt", &[s.dt]) || !c.finite("/sim/duration", &[s.duration]) {
            return;
        }
        if !(DT_MIN..=DT_MAX).contains(&s.dt) {
            c.push(
                "/sim/dt",
                format!("must lie in [{DT_MIN}, {DT_MAX}] s, got {}", s.dt),
            );
            return;
        }
        if !(s.duration > 0.0 && s.duration <= DURATION_MAX) {
            c.push(
                "/sim/duration",
                format!("must lie in (0, {DURATION_MAX}] s, got {}", s.duration),
            );
            return;
        }
        let n = s.duration / s.dt;
        if n > STEPS_MAX {
            c.push(
                "/sim/duration",
                format!(
                    "duration / dt = {n:.0} steps exceeds the limit of {STEPS_MAX:.0}: use a larger dt or a shorter duration"
                ),
            );
            return;
        }
        if (n - n.round()).abs() > MULTIPLE_TOLERANCE * n.max(1.0) || n.round() < 1.0 {
            c.push(
                "/sim/duration",
                format!(
                    "must be a whole multiple of dt = {} s, got {} s",
                    s.dt, s.duration
                ),
            );
        }
        if !c.finite("/sim/record_dt", &[s.record_dt]) {
            return;
        }
        if s.record_dt < s.dt * (1.0 - MULTIPLE_TOLERANCE) || s.record_dt > s.duration {
            c.push(
                "/sim/record_dt",
                format!(
                    "must lie in [dt, duration] = [{}, {}] s, got {}",
                    s.dt, s.duration, s.record_dt
                ),
            );
        } else {
            let m = s.record_dt / s.dt;
            if (m - m.round()).abs() > MULTIPLE_TOLERANCE * m {
                c.push(
                    "/sim/record_dt",
                    format!(
                        "must be a whole multiple of dt = {} s, got {} s",
                        s.dt, s.record_dt
                    ),
                );
            } else if s.duration / s.record_dt > SAMPLES_MAX {
                c.push(
                    "/sim/record_dt",
                    format!("more than {SAMPLES_MAX:.0} samples: use a larger record_dt"),
                );
            }
        }
        if let Some(g) = &s.gravity {
            c.finite("/sim/gravity", g);
        }
        if let Some(st) = &s.stabilization {
            c.at_least(
                "/sim/stabilization/baumgarte_rate",
                &[st.baumgarte_rate],
                0.0,
                false,
            );
            if st.baumgarte_rate * s.dt > 0.5 {
                c.push(
                    "/sim/stabilization/baumgarte_rate",
                    format!(
                        "rate * dt = {} > 0.5 makes the stabilisation itself unstable",
                        st.baumgarte_rate * s.dt
                    ),
                );
            }
        }
    }
}
