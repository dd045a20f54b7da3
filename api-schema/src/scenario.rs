//! Scenario format v1: the input of one closed-chain regulation run.
//!
//! The fields are exactly those of the reference format (see the project README);
//! the few optional extensions (`controller.torque_saturation`, `force_feedback.sensor`,
//! `sim.stabilization`) default to the behaviour of the reference simulator.

use crate::ValidationErrors;
use crate::error::{Collector, escape_token};
use serde::de::{self, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

/// A quaternion `{w, x, y, z}` (Hamilton convention, `w` the scalar part). Only the
/// object form is accepted: a bare 4-array has no agreed component order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
// The hand-written Deserialize below refuses unknown fields; this tells the schema.
#[serde(deny_unknown_fields)]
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
    /// The two arms; arm 1 first. They may differ (a 7-joint Panda with a 6-joint UR5).
    pub arms: [ArmSpec; 2],
    pub object: ObjectSpec,
    pub controller: ControllerSpec,
    pub setpoint: SetpointSpec,
    pub sim: SimSpec,
}

/// One arm: its kinematic/dynamic model, where it stands and where its tool is.
///
/// Joint-space vectors have the arm's number of joints n (6 for the PUMA 560, 7 for the
/// Panda, whatever the URDF chain has). Give `q0`, or leave it out for every arm and give
/// `object.pose0`: the initial configuration is then solved by inverse kinematics (from
/// `q_seed`, toward which redundancy is resolved) so that the chain closes at t = 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ArmSpec {
    /// A built-in robot (`"puma560"`, `"panda"`, `"ur5"`), an inline DH robot shaped like
    /// `puma560.json`, or a URDF chain `{"urdf", "base_link", "tip_link", "locked_joints"}`.
    pub model: ArmModelSpec,
    /// Pose of the chain's base in the world: DH frame 0, or the URDF `base_link`.
    pub base: Pose,
    /// Pose of the tool frame (the paper's end effector) in the last DH frame (flange) or
    /// in the URDF `tip_link`.
    pub tool: Pose,
    /// Initial joint positions [rad, m for prismatic joints], n values; leave out for every
    /// arm when `object.pose0` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q0: Option<Vec<f64>>,
    /// Starting point of the inverse kinematics of `object.pose0` (n values; default: the
    /// robot's ready configuration, or the middle of its joint ranges).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_seed: Option<Vec<f64>>,
    /// Initial joint velocities [rad/s, m/s], n values (default: at rest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qd0: Option<Vec<f64>>,
    /// Diagonal viscous joint friction F [N m s/rad, N s/m], n values (default: the URDF
    /// `dynamics damping`, zero for DH robots).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<Vec<f64>>,
}

/// The arm model: a built-in robot name, an inline DH robot, or a chain of a URDF robot.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), serde(untagged))]
pub enum ArmModelSpec {
    /// `"puma560"` (DH), `"panda"` or `"ur5"` (URDF, with their default chains).
    Builtin(String),
    /// A serial chain in standard DH convention.
    Dh(Box<RobotSpec>),
    /// A chain cut out of a URDF robot description (SPEC section 9).
    Urdf(Box<UrdfModelSpec>),
}

impl ArmModelSpec {
    /// True for the built-in robot of that name (also when given as `{"builtin": name}`).
    pub fn is_builtin(&self, name: &str) -> bool {
        match self {
            ArmModelSpec::Builtin(n) => n == name,
            ArmModelSpec::Urdf(u) => u.builtin.as_deref() == Some(name) && u.is_plain_builtin(),
            ArmModelSpec::Dh(_) => false,
        }
    }
}

impl Serialize for ArmModelSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            ArmModelSpec::Builtin(name) => s.serialize_str(name),
            ArmModelSpec::Dh(robot) => robot.serialize(s),
            ArmModelSpec::Urdf(urdf) => urdf.serialize(s),
        }
    }
}

/// The keys that make a model object a URDF chain rather than a DH robot.
const URDF_KEYS: [&str; 6] = [
    "urdf",
    "urdf_file",
    "builtin",
    "base_link",
    "tip_link",
    "locked_joints",
];

impl<'de> Deserialize<'de> for ArmModelSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ArmModelSpec;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "a built-in robot name (\"puma560\", \"panda\", \"ur5\"), an inline DH robot object {\"joints\", \"links\"} or a URDF chain {\"urdf\", \"base_link\", \"tip_link\"}",
                )
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Self::Value, E> {
                Ok(ArmModelSpec::Builtin(v.to_string()))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                // Buffer the entries, then decide by the keys which shape this is: the
                // error messages then list the fields of the shape the user meant.
                let mut entries = serde_json::Map::new();
                while let Some((k, v)) = map.next_entry::<String, serde_json::Value>()? {
                    entries.insert(k, v);
                }
                let is_urdf = entries.keys().any(|k| URDF_KEYS.contains(&k.as_str()));
                let value = serde_json::Value::Object(entries);
                // The inner deserializer's path goes into the message, for
                // `error::field_error_from` to put it back into the field's pointer.
                let inner = |e: serde_path_to_error::Error<serde_json::Error>| {
                    let path = crate::error::pointer_from_path(e.path());
                    de::Error::custom(crate::error::message_with_inner_path(
                        &path,
                        &e.into_inner().to_string(),
                    ))
                };
                if is_urdf {
                    serde_path_to_error::deserialize::<_, UrdfModelSpec>(value)
                        .map(|u| ArmModelSpec::Urdf(Box::new(u)))
                        .map_err(inner)
                } else {
                    serde_path_to_error::deserialize::<_, RobotSpec>(value)
                        .map(|r| ArmModelSpec::Dh(Box::new(r)))
                        .map_err(inner)
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// A chain cut out of a URDF robot description (SPEC section 9): the joints on the path
/// from `base_link` down to `tip_link` are the arm's joints (fixed joints merge links);
/// every other joint below the first chain joint is locked at its `locked_joints` value
/// (0 when absent) and the links it carries are merged into the chain.
///
/// Give exactly one of `urdf` (the document), `urdf_file` (command line only) or
/// `builtin` (a built-in URDF robot, whose default chain the other fields override).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct UrdfModelSpec {
    /// The whole URDF document, `<robot ...> ... </robot>`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf: Option<String>,
    /// Path of a URDF file, relative to the scenario file. Only the command line reads
    /// files; the server answers 422.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf_file: Option<String>,
    /// A built-in URDF robot (`"panda"`, `"ur5"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub builtin: Option<String>,
    /// First link of the chain (default: the root link of the URDF tree).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_link: Option<String>,
    /// Last link of the chain; the tool frame is given in it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_link: Option<String>,
    /// Joints held at a fixed position [rad, m] (joints below the chain that are not named
    /// are locked at 0; a chain joint named here adds no degree of freedom).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub locked_joints: Option<std::collections::BTreeMap<String, f64>>,
}

impl UrdfModelSpec {
    /// True when only `builtin` is set (the built-in robot with its defaults).
    pub fn is_plain_builtin(&self) -> bool {
        self.urdf.is_none()
            && self.urdf_file.is_none()
            && self.base_link.is_none()
            && self.tip_link.is_none()
            && self.locked_joints.is_none()
    }
}

/// A serial chain in standard DH convention with link inertial parameters (the shape of
/// `puma560.json`), n >= 6 joints. Unknown keys are refused (a typo such as `"mas"` must
/// not pass silently); the documentation keys of `puma560.json` are accepted and ignored.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub joints: Vec<JointSpec>,
    pub links: Vec<LinkSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limits_reference: Option<TorqueLimits>,
    /// Documentation only (where the parameters come from); not used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// Documentation only; not used (all quantities are SI).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub units: Option<String>,
    /// Documentation only; not used (the convention is standard DH, as above).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub convention: Option<String>,
    /// Documentation only; not used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link_inertial_convention: Option<String>,
    /// Documentation only; not used (gravity is `sim.gravity`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<[f64; 3]>,
    /// Documentation only; not used (motor inertia and Coulomb friction are not modelled).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub not_used_motor_and_friction_terms: Option<serde_json::Value>,
    /// Documentation only; not used (a nominal configuration of the source toolbox).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qn_rtb_nominal: Option<Vec<f64>>,
}

/// Standard DH joint: `T_{j-1,j} = Rz(q_j + offset) Tz(d) Tx(a) Rx(alpha)` (revolute) or
/// `Rz(offset) Tz(q_j + d) Tx(a) Rx(alpha)` (prismatic).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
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
    /// Initial pose of the object in the world. When given, the arms give no `q0`: their
    /// initial configurations are solved by inverse kinematics so that both tool frames
    /// sit at their grasps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose0: Option<Pose>,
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
    /// Diagonal of K_d [N m s/rad]: n_1 + n_2 values (arm 1, then arm 2), or n values used
    /// for both arms when they have the same number of joints n.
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
    /// Factors applied to the masses of the moving bodies in the controller's model, one
    /// per joint (a URDF body includes the links merged into it), n_1 + n_2 values, arm 1
    /// first (null = exact).
    #[serde(default)]
    pub link_mass_scale: Option<Vec<f64>>,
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
    /// Recorded samples of the run: one every `record_every` steps from t = 0, plus the
    /// final time when it is not on that grid (valid after [`Scenario::validate`]).
    pub fn samples(&self) -> u64 {
        let (steps, every) = (self.steps(), self.record_every());
        steps / every + 1 + u64::from(!steps.is_multiple_of(every))
    }
}

impl ControllerSpec {
    /// K_d diagonal of arm `i` (0 or 1) for arms of `n` joints, `None` when `kd` has
    /// neither n_1 + n_2 values nor (for equal arms) n.
    pub fn kd_arm(&self, i: usize, n: [usize; 2]) -> Option<&[f64]> {
        if self.kd.len() == n[0] + n[1] {
            let start = if i == 0 { 0 } else { n[0] };
            self.kd.get(start..start + n[i])
        } else if n[0] == n[1] && self.kd.len() == n[0] {
            Some(&self.kd[..])
        } else {
            None
        }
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

/// The fewest joints an arm may have: the scheme needs 6 task-space degrees of freedom
/// per arm (a square or wide Jacobian).
pub const MIN_JOINTS: usize = 6;

/// Built-in robots: the PUMA 560 (DH) and the URDF robots shipped with the project.
pub const BUILTIN_ROBOTS: [&str; 3] = ["puma560", "panda", "ur5"];

/// Largest URDF document accepted inside a scenario [bytes] (a Panda description is
/// 15 KB; a URDF that inlines meshes or many robots stays far below this).
pub const MAX_URDF_BYTES: usize = 2 << 20;

/// Checks an inline DH robot description.
pub(crate) fn check_robot(c: &mut Collector, field: &str, r: &RobotSpec) {
    if r.joints.len() < MIN_JOINTS {
        c.push(
            format!("{field}/joints"),
            format!(
                "at least {MIN_JOINTS} joints are needed (the scheme controls 6 task-space degrees of freedom per arm), got {}",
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
        if joint.joint_type != "revolute" && joint.joint_type != "prismatic" {
            c.push(
                format!("{f}/type"),
                format!(
                    "a DH joint is \"revolute\" or \"prismatic\", got {:?}",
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

/// Checks the shape of a URDF chain (the document itself is read when the model is built).
fn check_urdf(c: &mut Collector, field: &str, u: &UrdfModelSpec) {
    let given: Vec<&str> = [
        ("urdf", u.urdf.is_some()),
        ("urdf_file", u.urdf_file.is_some()),
        ("builtin", u.builtin.is_some()),
    ]
    .into_iter()
    .filter_map(|(k, set)| set.then_some(k))
    .collect();
    if given.len() != 1 {
        c.push(
            field,
            format!(
                "give exactly one of \"urdf\" (the URDF document), \"urdf_file\" (a file, command line only) or \"builtin\" (\"panda\", \"ur5\"), got {}",
                if given.is_empty() {
                    "none".to_string()
                } else {
                    given.join(" and ")
                }
            ),
        );
    }
    if let Some(name) = &u.builtin
        && !BUILTIN_ROBOTS[1..].contains(&name.as_str())
    {
        c.push(
            format!("{field}/builtin"),
            format!(
                "unknown built-in URDF robot {name:?}; built-in URDF robots: \"panda\", \"ur5\""
            ),
        );
    }
    if let Some(text) = &u.urdf
        && text.len() > MAX_URDF_BYTES
    {
        c.push(
            format!("{field}/urdf"),
            format!(
                "the URDF document has {} bytes, more than the {MAX_URDF_BYTES} accepted",
                text.len()
            ),
        );
    }
    if u.builtin.is_none() && u.tip_link.is_none() && given.len() == 1 {
        c.push(
            format!("{field}/tip_link"),
            "name the last link of the chain (the tool frame is given in it)",
        );
    }
    if let Some(locked) = &u.locked_joints {
        for (name, v) in locked {
            c.finite(
                &format!("{field}/locked_joints/{}", escape_token(name)),
                &[*v],
            );
        }
    }
}

impl Scenario {
    /// Structural validation: finiteness, signs, ranges, unit quaternions,
    /// positive-definite inertias, the shape of each arm model. Per-arm lengths, URDF
    /// contents and geometric checks (grasp residual, singular Jacobian at the start) need
    /// the arm models and are done when the simulation model is built.
    pub fn validate(&self) -> Result<(), ValidationErrors> {
        let mut c = Collector::default();
        let pose0 = self.object.pose0.is_some();
        for (i, arm) in self.arms.iter().enumerate() {
            let f = format!("/arms/{i}");
            match &arm.model {
                ArmModelSpec::Builtin(name) => {
                    if !BUILTIN_ROBOTS.contains(&name.as_str()) {
                        c.push(
                            format!("{f}/model"),
                            format!("unknown built-in robot {name:?}; built-in robots: \"puma560\", \"panda\", \"ur5\" (or give an inline DH robot or a URDF chain)"),
                        );
                    }
                }
                ArmModelSpec::Dh(robot) => check_robot(&mut c, &format!("{f}/model"), robot),
                ArmModelSpec::Urdf(urdf) => check_urdf(&mut c, &format!("{f}/model"), urdf),
            }
            check_pose(&mut c, &format!("{f}/base"), &arm.base);
            check_pose(&mut c, &format!("{f}/tool"), &arm.tool);
            match (&arm.q0, pose0) {
                (Some(q0), false) => {
                    c.finite(&format!("{f}/q0"), q0);
                }
                (None, false) => c.push(
                    format!("{f}/q0"),
                    "give the initial joint positions q0, or the object's initial pose object.pose0 (the arms' q0 are then solved by inverse kinematics)",
                ),
                (Some(_), true) => c.push(
                    format!("{f}/q0"),
                    "object.pose0 is given, so q0 is solved by inverse kinematics: leave q0 out (q_seed sets where the solver starts)",
                ),
                (None, true) => {}
            }
            if let Some(seed) = &arm.q_seed {
                if pose0 {
                    c.finite(&format!("{f}/q_seed"), seed);
                } else {
                    c.push(
                        format!("{f}/q_seed"),
                        "q_seed is the start of the inverse kinematics of object.pose0: give object.pose0 (and no q0), or leave q_seed out",
                    );
                }
            }
            if let Some(qd0) = &arm.qd0 {
                c.finite(&format!("{f}/qd0"), qd0);
            }
            if let Some(friction) = &arm.friction {
                c.at_least(&format!("{f}/friction"), friction, 0.0, false);
            }
        }
        if let Some(p) = &self.object.pose0 {
            check_pose(&mut c, "/object/pose0", p);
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
        if k.kd.is_empty() {
            c.push(
                "/controller/kd",
                "n_1 + n_2 values (arm 1 then arm 2), or n values for two arms of n joints, expected, got none",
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
