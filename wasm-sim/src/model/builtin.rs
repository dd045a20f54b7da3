//! Built-in robots: the PUMA 560 (DH, Corke's parameters) and two URDF arms shipped
//! verbatim with their licenses (`robots/`): the Franka Emika Panda and the Universal
//! Robots UR5, from example-robot-data 6.0.0.

use crate::model::urdf::UrdfRobot;
use coopsim_api::RobotSpec;
use serde::Deserialize;
use std::sync::OnceLock;

/// The built-in PUMA 560 (roboticstoolbox-python 1.5, `robots/puma560.json`).
pub const PUMA560_JSON: &str = include_str!("robots/puma560.json");
/// Franka Emika Panda, `panda_description/urdf/panda.urdf` (Apache-2.0, `robots/panda.LICENSE`).
pub const PANDA_URDF: &str = include_str!("robots/panda.urdf");
/// Universal Robots UR5, `ur_description/urdf/ur5_robot.urdf` (BSD, `robots/ur5.LICENSE`).
pub const UR5_URDF: &str = include_str!("robots/ur5_robot.urdf");
/// The license texts that ship with the URDF files.
pub const PANDA_LICENSE: &str = include_str!("robots/panda.LICENSE");
pub const UR5_LICENSE: &str = include_str!("robots/ur5.LICENSE");

/// The built-in PUMA 560 description (parsed once).
pub fn puma560_spec() -> RobotSpec {
    static SPEC: OnceLock<RobotSpec> = OnceLock::new();
    SPEC.get_or_init(|| {
        // The embedded file is part of the build and parsed by every test.
        // Through a JSON value: the same deserializer as inline robots in a scenario.
        serde_json::from_str::<serde_json::Value>(PUMA560_JSON)
            .and_then(RobotSpec::deserialize)
            .expect("embedded puma560.json is valid")
    })
    .clone()
}

/// A built-in URDF robot with its default chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuiltinUrdf {
    pub name: &'static str,
    pub urdf: &'static str,
    /// The license file's name in `robots/` (the text: [`PANDA_LICENSE`], [`UR5_LICENSE`]).
    pub license_file: &'static str,
    pub base_link: &'static str,
    pub tip_link: &'static str,
    pub locked_joints: &'static [(&'static str, f64)],
    /// A configuration away from singularities and joint limits: the default start of the
    /// inverse kinematics.
    pub ready: &'static [f64],
}

/// Panda: `panda_link0` -> `panda_hand`, 7 joints, the fingers locked 3 cm open; `ready`
/// is Franka's "ready" pose.
pub const PANDA: BuiltinUrdf = BuiltinUrdf {
    name: "panda",
    urdf: PANDA_URDF,
    license_file: "panda.LICENSE",
    base_link: "panda_link0",
    tip_link: "panda_hand",
    locked_joints: &[("panda_finger_joint1", 0.03), ("panda_finger_joint2", 0.03)],
    ready: &[
        0.0,
        -std::f64::consts::FRAC_PI_4,
        0.0,
        -3.0 * std::f64::consts::FRAC_PI_4,
        0.0,
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::FRAC_PI_4,
    ],
};

/// UR5: `base_link` -> `tool0` (z axis = approach), 6 joints; `ready` has the elbow up and
/// the tool pointing down.
pub const UR5: BuiltinUrdf = BuiltinUrdf {
    name: "ur5",
    urdf: UR5_URDF,
    license_file: "ur5.LICENSE",
    base_link: "base_link",
    tip_link: "tool0",
    locked_joints: &[],
    ready: &[
        0.0,
        -std::f64::consts::FRAC_PI_2,
        std::f64::consts::FRAC_PI_2,
        -std::f64::consts::FRAC_PI_2,
        -std::f64::consts::FRAC_PI_2,
        0.0,
    ],
};

/// The PUMA 560's default inverse-kinematics start (elbow up, wrist bent): roboticstoolbox's
/// nominal `qn`.
pub const PUMA560_READY: [f64; 6] = [
    0.0,
    std::f64::consts::FRAC_PI_4,
    -std::f64::consts::PI,
    0.0,
    std::f64::consts::FRAC_PI_4,
    0.0,
];

impl BuiltinUrdf {
    /// The parsed document (parsed once per process).
    pub fn robot(&self) -> &'static UrdfRobot {
        static PANDA_ROBOT: OnceLock<UrdfRobot> = OnceLock::new();
        static UR5_ROBOT: OnceLock<UrdfRobot> = OnceLock::new();
        let cell = if self.name == PANDA.name {
            &PANDA_ROBOT
        } else {
            &UR5_ROBOT
        };
        // The embedded documents are part of the build and parsed by every test.
        cell.get_or_init(|| UrdfRobot::parse(self.urdf).expect("embedded URDF is valid"))
    }
}

/// The built-in URDF robot of that name.
pub fn urdf_robot(name: &str) -> Option<BuiltinUrdf> {
    [PANDA, UR5].into_iter().find(|b| b.name == name)
}
