//! Arms in standard Denavit-Hartenberg convention (the built-in PUMA 560 and inline DH
//! robots): joint j (0-based) moves about the z axis of DH frame j; link j is fixed to DH
//! frame j + 1, its inertial parameters given in that frame.

use super::{ArmModel, ArmSource, Body, Joint, JointType};
use crate::dynamics::spatial::*;
use coopsim_api::{FieldError, RobotSpec};

/// Builds an arm from a DH robot description with the given base and tool poses.
/// `field` is the JSON pointer of the robot, for error messages.
pub fn from_robot(
    robot: &RobotSpec,
    base: Frame,
    tool: Frame,
    field: &str,
) -> Result<ArmModel, FieldError> {
    let n = robot.joints.len();
    if !(coopsim_api::MIN_JOINTS..=MAX_JOINTS).contains(&n) {
        return Err(FieldError::new(
            format!("{field}/joints"),
            format!(
                "{n} joints: an arm needs at least {} (the scheme controls 6 task-space degrees of freedom) and at most {MAX_JOINTS} (the simulator's capacity)",
                coopsim_api::MIN_JOINTS
            ),
        ));
    }
    if robot.links.len() != n {
        return Err(FieldError::new(
            format!("{field}/links"),
            format!(
                "one link per joint expected: {n} joints but {} links",
                robot.links.len()
            ),
        ));
    }
    let mut joints = [Joint::default(); MAX_JOINTS];
    let mut bodies = [Body::default(); MAX_JOINTS];
    for j in 0..n {
        let s = &robot.joints[j];
        let kind = if s.joint_type == "prismatic" {
            JointType::Prismatic
        } else {
            JointType::Revolute
        };
        joints[j] = Joint {
            limits: s.qlim,
            ..Joint::dh(kind, s.a, s.d, s.alpha, s.offset)
        };
        let l = &robot.links[j];
        let i = &l.inertia_about_com;
        bodies[j] = Body {
            mass: l.mass,
            com: vec3(&l.com),
            inertia: Mat3::new(
                i[0][0], i[0][1], i[0][2], i[1][0], i[1][1], i[1][2], i[2][0], i[2][1], i[2][2],
            ),
        };
    }
    let torque_limits = robot
        .torque_limits_reference
        .as_ref()
        .filter(|t| t.values.len() == n)
        .map(|t| jvec(&t.values));
    Ok(ArmModel {
        name: robot
            .name
            .clone()
            .unwrap_or_else(|| "custom DH robot".to_string()),
        n,
        joints,
        bodies,
        joint_names: (1..=n).map(|j| format!("joint{j}")).collect(),
        base,
        tool,
        friction: JVec::zeros(),
        torque_limits,
        source: ArmSource::Dh,
    })
}
