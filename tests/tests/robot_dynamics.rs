//! Arm algorithms against Pinocchio 4.1 at 16 states per robot (8 with identity base and
//! tool, 8 with offsets; cross-checked by the fixtures' authors against roboticstoolbox or
//! an independent Newton-Euler code): the PUMA 560 (DH), the Panda (URDF, 7 joints,
//! fingers locked and merged) and the UR5 (URDF, base_link -> tool0).

use coopsim_sim::dynamics::arm::*;
use coopsim_sim::dynamics::spatial::*;
use coopsim_sim::model::urdf::{ChainSpec, UrdfRobot};
use coopsim_sim::model::{ArmModel, builtin, dh};
use coopsim_tests::*;
use std::collections::BTreeMap;

/// Half a unit in the 12th significant digit: the fixtures print every number (inputs
/// included) with 12 significant digits, so each value carries this rounding.
fn half_ulp12(x: f64) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    0.5 * 10f64.powi(x.abs().log10().floor() as i32 - 11)
}

/// Floating-point slack of our own evaluation (a few hundred flops on O(1) values).
const EVAL_SLACK: f64 = 1e-13;

/// Compares `f(x)` with the fixture, `x = [q; qd; qdd]`. The tolerance of each component
/// is the first-order effect of the fixture's input rounding (sensitivities by central
/// differences of `f`), plus the rounding of the printed output, plus `EVAL_SLACK`.
/// Where the inputs are exact this reduces to about 1e-12 relative.
#[track_caller]
fn check(what: &str, x: &[f64], expected: &[f64], f: &dyn Fn(&[f64]) -> Vec<f64>) {
    let y = f(x);
    assert_eq!(y.len(), expected.len(), "{what}: length");
    let mut tol: Vec<f64> = expected
        .iter()
        .map(|e| 2.0 * half_ulp12(*e) + EVAL_SLACK)
        .collect();
    for k in 0..x.len() {
        let dx = half_ulp12(x[k]);
        if dx == 0.0 {
            continue;
        }
        let h = 1e-6 * x[k].abs().max(1.0);
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[k] += h;
        xm[k] -= h;
        let (yp, ym) = (f(&xp), f(&xm));
        for i in 0..y.len() {
            tol[i] += ((yp[i] - ym[i]) / (2.0 * h)).abs() * dx * 1.5;
        }
    }
    for i in 0..y.len() {
        let err = (y[i] - expected[i]).abs();
        assert!(
            err <= tol[i],
            "{what}[{i}]: got {:e}, expected {:e}, |diff| = {err:e} > tol {:e}",
            y[i],
            expected[i],
            tol[i]
        );
    }
}

fn pose(v: &serde_json::Value) -> Frame {
    let p = f64s(&v["p"]);
    let q = f64s(&v["q"]);
    Frame::from_quat(
        &Quat::new(q[0], q[1], q[2], q[3]).normalize(),
        Vec3::new(p[0], p[1], p[2]),
    )
}

/// The arm of one fixture case: the built-in DH table, or the fixture's URDF chain (the
/// built-in copy of the same file).
fn model(fixture: &serde_json::Value, case: &serde_json::Value) -> ArmModel {
    let (base, tool) = (pose(&case["base"]), pose(&case["tool"]));
    let chain = &fixture["chain"];
    if chain.is_null() {
        return dh::from_robot(&builtin::puma560_spec(), base, tool, "").unwrap();
    }
    let text = match chain["urdf"].as_str().unwrap() {
        "urdf/panda.urdf" => builtin::PANDA_URDF,
        "urdf/ur5_robot.urdf" => builtin::UR5_URDF,
        other => panic!("unknown fixture URDF {other}"),
    };
    let locked: BTreeMap<String, f64> =
        serde_json::from_value(chain["locked_joints"].clone()).unwrap();
    let arm = UrdfRobot::parse(text)
        .unwrap()
        .chain(
            &ChainSpec {
                base_link: chain["base_link"].as_str(),
                tip_link: chain["tip_link"].as_str().unwrap(),
                locked_joints: &locked,
            },
            base,
            tool,
        )
        .unwrap();
    let names: Vec<String> = serde_json::from_value(chain["joints"].clone()).unwrap();
    assert_eq!(arm.model.joint_names, names, "chain joints");
    let damping = f64s(&chain["urdf_damping"]);
    assert_eq!(
        &arm.damping.as_slice()[..arm.model.n],
        &damping[..],
        "URDF damping"
    );
    let limits = f64s(&chain["joint_limits"]);
    for j in 0..arm.model.n {
        let l = arm.model.joints[j].limits.unwrap();
        assert_close("joint limits", &l, &limits[2 * j..2 * j + 2], 1e-11, 0.0);
    }
    let effort = f64s(&chain["effort_limits"]);
    assert_eq!(
        &arm.model.torque_limits.unwrap().as_slice()[..arm.model.n],
        &effort[..],
        "effort limits"
    );
    arm.model
}

fn row_major(m: &[f64], rows: usize, cols: usize, stride: usize) -> Vec<f64> {
    // nalgebra is column-major with `stride` rows per column.
    let mut out = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        for c in 0..cols {
            out.push(m[c * stride + r]);
        }
    }
    out
}

const G: Vec3 = Vec3::new(0.0, 0.0, -9.81);

fn check_fixture(name: &str, robot: &str) {
    let fx = fixture_json(name);
    let cases = fx["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 16, "{name}: cases");
    for (i, c) in cases.iter().enumerate() {
        let m = model(&fx, c);
        let n = m.n;
        let mut x = f64s(&c["q"]);
        x.extend(f64s(&c["qd"]));
        x.extend(f64s(&c["qdd"]));
        assert_eq!(x.len(), 3 * n);
        let split = |x: &[f64]| (jvec(&x[..n]), jvec(&x[n..2 * n]), jvec(&x[2 * n..]));
        let kin_at = |x: &[f64]| {
            let mut kin = ArmKinematics::default();
            forward_kinematics(&m, &split(x).0, &mut kin);
            kin
        };
        let tag = |s: &str| format!("{robot} case {i} {s}");
        check(
            &tag("tool_position"),
            &x,
            &f64s(&c["tool_position"]),
            &|x| kin_at(x).tool.pos.as_slice().to_vec(),
        );
        check(
            &tag("tool_rotation"),
            &x,
            &f64s(&c["tool_rotation"]),
            &|x| kin_at(x).tool.rot.transpose().as_slice().to_vec(),
        );
        check(&tag("jacobian"), &x, &f64s(&c["jacobian"]), &|x| {
            row_major(kin_at(x).jacobian.as_slice(), 6, n, 6)
        });
        check(&tag("jdot_qd"), &x, &f64s(&c["jdot_qd"]), &|x| {
            let (_, qd, _) = split(x);
            rnea(&m, &kin_at(x), &qd, &JVec::zeros(), &Vec3::zeros())
                .1
                .as_slice()
                .to_vec()
        });
        check(&tag("mass_matrix"), &x, &f64s(&c["mass_matrix"]), &|x| {
            row_major(mass_matrix(&m, &kin_at(x)).as_slice(), n, n, MAX_JOINTS)
        });
        let ones = JVec::repeat(1.0);
        check(
            &tag("gravity_torque"),
            &x,
            &f64s(&c["gravity_torque"]),
            &|x| gravity_torque(&m, &kin_at(x), &G, &ones).as_slice()[..n].to_vec(),
        );
        check(
            &tag("coriolis_torque"),
            &x,
            &f64s(&c["coriolis_torque"]),
            &|x| {
                let (_, qd, _) = split(x);
                rnea(&m, &kin_at(x), &qd, &JVec::zeros(), &Vec3::zeros())
                    .0
                    .as_slice()[..n]
                    .to_vec()
            },
        );
        check(&tag("rnea_torque"), &x, &f64s(&c["rnea_torque"]), &|x| {
            let (_, qd, qdd) = split(x);
            rnea(&m, &kin_at(x), &qd, &qdd, &G).0.as_slice()[..n].to_vec()
        });
        // Two algorithms, one identity: RNEA = M qdd + C qd + g (no fixture rounding here).
        let kin = kin_at(&x);
        let (_, qd, qdd) = split(&x);
        let mm = mass_matrix(&m, &kin);
        let cqd = rnea(&m, &kin, &qd, &JVec::zeros(), &Vec3::zeros()).0;
        let g = gravity_torque(&m, &kin, &G, &ones);
        let tau = rnea(&m, &kin, &qd, &qdd, &G).0;
        assert_close(
            &tag("M qdd + C qd + g"),
            (mm * qdd + cqd + g).as_slice(),
            tau.as_slice(),
            EVAL_SLACK,
            1e-13,
        );
        // M is symmetric positive definite (on its n x n block).
        let block = mm.view((0, 0), (n, n)).into_owned();
        assert!(
            block.cholesky().is_some(),
            "{}",
            tag("M not positive definite")
        );
    }
}

#[test]
fn puma560_sixteen_states_match_pinocchio() {
    check_fixture("puma560_dynamics.json", "puma560");
}

#[test]
fn panda_sixteen_states_match_pinocchio() {
    check_fixture("panda_dynamics.json", "panda");
}

#[test]
fn ur5_sixteen_states_match_pinocchio() {
    check_fixture("ur5_dynamics.json", "ur5");
}

/// Round-off allowed between two orders of the same few dozen flops on O(1) values.
const REORDER_SLACK: f64 = 1e-15;

/// `Joint::advance` (a DH joint as two column rotations of the previous frame, issue 11)
/// is the composition with `Joint::transform` it stands for, and `rotate_symmetric` is
/// `R I R^T`, to round-off: on the PUMA's six DH joints at several angles, from a rotated
/// and offset previous frame.
#[test]
fn dh_advance_and_symmetric_rotation_equal_their_general_forms() {
    let arm = dh::from_robot(
        &builtin::puma560_spec(),
        Frame::IDENTITY,
        Frame::IDENTITY,
        "",
    )
    .unwrap();
    let prev = Frame {
        rot: *nalgebra::Rotation3::from_euler_angles(0.3, -1.1, 2.0).matrix(),
        pos: Vec3::new(0.2, -0.4, 0.9),
    };
    for j in 0..arm.n {
        for q in [-2.5, -0.3, 0.0, 0.7, 3.1] {
            let joint = &arm.joints[j];
            let (fast, general) = (joint.advance(&prev, q), prev.compose(&joint.transform(q)));
            assert!(
                (fast.rot - general.rot).amax() <= REORDER_SLACK,
                "joint {j} at {q}: R"
            );
            assert!(
                (fast.pos - general.pos).amax() <= REORDER_SLACK,
                "joint {j} at {q}: p"
            );
            let i = arm.bodies[j].inertia;
            let r = fast.rot;
            let scale = i.amax();
            assert!(
                (rotate_symmetric(&r, &i) - r * i * r.transpose()).amax() <= REORDER_SLACK * scale,
                "body {j}: R I R^T"
            );
        }
    }
}

/// The body frames drawn by the page (`body_frames`, one joint at a time) are the frames
/// the kinematics steps through without keeping them: at each of the fixtures' 16 states
/// of the PUMA, the Panda and the UR5, every joint's axis and point are the z axis and
/// origin of the frame before it (DH) or of its own body frame (AxisZ), and the last
/// frame composed with the tool is the tool frame, to the last bit (the same operations
/// on the same numbers; the sines and cosines of all joints at once have the bits of
/// each joint's).
#[test]
fn body_frames_are_the_frames_of_the_kinematics() {
    use coopsim_sim::model::JointGeometry;
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for name in [
        "puma560_dynamics.json",
        "panda_dynamics.json",
        "ur5_dynamics.json",
    ] {
        let fx = fixture_json(name);
        for (i, c) in fx["cases"].as_array().unwrap().iter().enumerate() {
            let m = model(&fx, c);
            let q = jvec(&f64s(&c["q"]));
            let mut kin = ArmKinematics::default();
            forward_kinematics(&m, &q, &mut kin);
            let frames = body_frames(&m, &q);
            assert_eq!(
                bits(frames[0].pos.as_slice()),
                bits(m.base.pos.as_slice()),
                "{name} case {i}: base"
            );
            for j in 0..m.n {
                let f = match m.joints[j].geometry {
                    JointGeometry::Dh { .. } => &frames[j],
                    JointGeometry::AxisZ { .. } => &frames[j + 1],
                };
                let at = format!("{name} case {i} joint {j}");
                assert_eq!(
                    bits(kin.axis[j].as_slice()),
                    bits(f.rot.column(2).into_owned().as_slice()),
                    "{at}: axis"
                );
                assert_eq!(
                    bits(kin.point[j].as_slice()),
                    bits(f.pos.as_slice()),
                    "{at}: point"
                );
            }
            let tool = frames[m.n].compose(&m.tool);
            assert_eq!(
                bits(kin.tool.pos.as_slice()),
                bits(tool.pos.as_slice()),
                "{name} case {i}: tool position"
            );
            assert_eq!(
                bits(kin.tool.rot.as_slice()),
                bits(tool.rot.as_slice()),
                "{name} case {i}: tool rotation"
            );
        }
    }
}
