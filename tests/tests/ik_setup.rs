//! Setting up the closed chain from the object's pose: inverse kinematics on SE(3) for any
//! arm (PUMA 560, Panda, UR5), redundancy resolved toward the seed, clear errors for
//! unreachable, singular and joint-limit solutions.

use coopsim_sim::Simulation;
use coopsim_sim::dynamics::arm::{ArmKinematics, forward_kinematics};
use coopsim_sim::dynamics::chain::{ChainData, update_positions};
use coopsim_sim::dynamics::spatial::*;
use coopsim_sim::model::ik;
use coopsim_tests::*;
use serde_json::json;

/// The solver's own stopping tolerance is 1e-12 m / rad; a solution is checked against
/// the target with a margin for the forward kinematics' rounding.
const POSE_TOL: f64 = 2e-12;

fn pose_error(model: &coopsim_sim::model::ArmModel, q: &JVec, target: &Frame) -> (f64, f64) {
    let mut kin = ArmKinematics::default();
    forward_kinematics(model, q, &mut kin);
    let e = ik::pose_error(&kin.tool, target);
    (lin(&e).norm(), ang(&e).norm())
}

/// Random configurations inside the joint ranges (30 % in from each limit).
fn random_q(rng: &mut TestRng, model: &coopsim_sim::model::ArmModel) -> JVec {
    let mut q = JVec::zeros();
    for j in 0..model.n {
        let [lo, hi] = model.joints[j].limits.unwrap_or([-3.0, 3.0]);
        let m = 0.3 * (hi - lo);
        q[j] = rng.uniform(lo + m, hi - m);
    }
    q
}

#[test]
fn ik_reaches_random_poses_of_every_builtin_arm() {
    let mut rng = TestRng::new(7);
    for name in ["inconsistent_pd", "panda_pair", "panda_ur5"] {
        let sim = Simulation::new(&preset(name)).unwrap();
        for arm in &sim.model.arms {
            let mut solved = 0;
            for _ in 0..20 {
                let q_star = random_q(&mut rng, arm);
                let mut kin = ArmKinematics::default();
                forward_kinematics(arm, &q_star, &mut kin);
                if ik::singularity_measure(arm, &kin) < 1e-2 {
                    continue;
                }
                // A seed 0.15 rad away in every joint.
                let seed = q_star + JVec::from_fn(|j, _| if j < arm.n { 0.15 } else { 0.0 });
                let q = match ik::solve(arm, &kin.tool, &seed) {
                    Ok(q) => q,
                    // Near a limit after the perturbation is a legitimate refusal.
                    Err(ik::IkFailure::JointLimit { .. }) => continue,
                    Err(e) => panic!("{name} {}: {e:?} for q* = {q_star:?}", arm.name),
                };
                let (dp, dr) = pose_error(arm, &q, &kin.tool);
                assert!(
                    dp < POSE_TOL && dr < POSE_TOL,
                    "{}: {dp:e} m {dr:e} rad",
                    arm.name
                );
                if arm.n == 6 {
                    // A 6-joint arm from a nearby seed returns to the same configuration.
                    let d = (q - q_star).amax();
                    assert!(d < 1e-9, "{}: |q - q*| = {d:e}", arm.name);
                }
                solved += 1;
            }
            assert!(solved >= 10, "{}: only {solved} poses tried", arm.name);
        }
    }
}

#[test]
fn redundancy_is_resolved_toward_the_seed() {
    let sim = Simulation::new(&preset("panda_pair")).unwrap();
    let arm = &sim.model.arms[0];
    let q_star = jvec(&[0.2, -0.5, 0.1, -2.0, 0.1, 1.6, 0.5]);
    let mut kin = ArmKinematics::default();
    forward_kinematics(arm, &q_star, &mut kin);
    for seed in [
        jvec(&[0.6, -0.3, -0.4, -1.8, 0.0, 1.4, 0.3]),
        jvec(&[-0.3, -0.6, 0.5, -2.2, 0.2, 1.9, 0.9]),
    ] {
        let q = ik::solve(arm, &kin.tool, &seed).unwrap();
        let (dp, dr) = pose_error(arm, &q, &kin.tool);
        assert!(dp < POSE_TOL && dr < POSE_TOL, "{dp:e} {dr:e}");
        // At the solution, (seed - q) has no component along the self-motion: it is the
        // point of the self-motion manifold nearest the seed (to first order).
        let mut k = ArmKinematics::default();
        forward_kinematics(arm, &q, &mut k);
        let j = nalgebra::DMatrix::from_fn(6, 7, |r, c| k.jacobian[(r, c)]);
        let d = nalgebra::DVector::from_fn(7, |r, _| seed[r] - q[r]);
        let jjt = &j * j.transpose();
        let along = &d - j.transpose() * jjt.lu().solve(&(&j * &d)).unwrap();
        assert!(
            along.amax() < 1e-8 * d.amax().max(1.0),
            "null-space part of seed - q: {:e}",
            along.amax()
        );
    }
}

#[test]
fn the_ik_preset_closes_the_chain_and_reports_the_solution() {
    let s = preset("panda_pair_ik");
    assert!(s.object.pose0.is_some() && s.arms.iter().all(|a| a.q0.is_none()));
    let sim = Simulation::new(&s).unwrap();
    let mut data = ChainData::default();
    update_positions(&sim.model, &sim.x0.q, &mut data);
    assert!(
        lin(&data.drift).norm() < 1e-11 && ang(&data.drift).norm() < 1e-11,
        "drift {:?}",
        data.drift
    );
    // The object starts where pose0 puts it.
    let p0 = s.object.pose0.unwrap();
    assert_close(
        "object position",
        data.object.pos.as_slice(),
        &p0.position,
        1e-11,
        0.0,
    );
    let mut short = s.clone();
    short.sim.duration = 0.05;
    let r = run(&short);
    for (i, a) in r.arms.iter().enumerate() {
        assert_eq!(a.q0_source, "inverse_kinematics");
        assert_eq!(a.q0.len(), 7);
        assert_eq!(a.q0, sim.x0.q.as_slice()[7 * i..7 * i + 7]);
        assert_eq!(a.q0, r.series[0].q[7 * i..7 * i + 7]);
    }
}

#[test]
fn a_puma_scenario_set_up_from_its_object_pose_recovers_its_q0() {
    // The consistent preset's object pose, and its q0 perturbed as the seed: IK returns
    // the preset's configuration (which closes the chain to its 12-digit rounding).
    let s = preset("consistent");
    let sim = Simulation::new(&s).unwrap();
    let mut data = ChainData::default();
    update_positions(&sim.model, &sim.x0.q, &mut data);
    let q = positive_scalar(data.object.quat());
    let mut v = serde_json::to_value(&s).unwrap();
    v["object"]["pose0"] = json!({
        "position": data.object.pos.as_slice(),
        "orientation": {"w": q.w, "x": q.i, "y": q.j, "z": q.k},
    });
    for i in 0..2 {
        let q0: Vec<f64> = serde_json::from_value(v["arms"][i]["q0"].take()).unwrap();
        let seed: Vec<f64> = q0.iter().map(|x| x + 0.05).collect();
        v["arms"][i].as_object_mut().unwrap().remove("q0");
        v["arms"][i]["q_seed"] = json!(seed);
    }
    let s2: coopsim_api::Scenario = serde_json::from_value(v).unwrap();
    let sim2 = Simulation::new(&s2).unwrap();
    // Arm 1 is solved to the exact object pose of arm 1's q0; arm 2 to the grasp (which
    // the printed q0 meets to about 1e-11).
    assert_close(
        "arm 1 q0",
        &sim2.x0.q.as_slice()[..6],
        &sim.x0.q.as_slice()[..6],
        1e-10,
        0.0,
    );
    assert_close(
        "arm 2 q0",
        &sim2.x0.q.as_slice()[6..12],
        &sim.x0.q.as_slice()[6..12],
        1e-8,
        0.0,
    );
}

fn ik_error(pose: serde_json::Value, seed: Option<serde_json::Value>) -> coopsim_api::FieldError {
    let mut v = serde_json::to_value(preset("panda_pair_ik")).unwrap();
    v["object"]["pose0"] = pose;
    if let Some(seed) = seed {
        v["arms"][0]["q_seed"] = seed;
    }
    let s: coopsim_api::Scenario = serde_json::from_value(v).unwrap();
    Simulation::new(&s).unwrap_err().first().clone()
}

#[test]
fn unreachable_singular_and_limit_solutions_are_clear_errors() {
    let id = json!({"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0});
    // 3 m above the table: out of reach of both Pandas.
    let e = ik_error(
        json!({"position": [0.0, 0.0, 3.0], "orientation": id}),
        None,
    );
    assert_eq!(e.field, "/object/pose0");
    assert!(e.problem.contains("cannot reach its grasp"), "{e}");
    assert!(e.problem.contains(" m and "), "{e}");
    // Stretched straight up over arm 1's base, near the straight-elbow singularity
    // (joint 4 at 0, outside its range [-3.0718, -0.0698]): with the limits bounding the
    // solve no start reaches it inside the ranges, and a singular configuration outside
    // them is no candidate, so the error is this one and no other.
    let up = json!({"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0});
    let stretched = ik_error(
        json!({"position": [-0.62, 0.0, 1.19], "orientation": up}),
        None,
    );
    assert_eq!(stretched.field, "/object/pose0");
    assert!(
        stretched.problem.starts_with(
            "arm 1 cannot reach its grasp of the object at object.pose0 inside its joint ranges"
        ),
        "{stretched}"
    );
    // A PUMA pose with the wrist straight (q5 = 0: axes 4 and 6 align) is a singularity.
    let puma = Simulation::new(&preset("consistent")).unwrap();
    let mut q_sing = puma.model.part(&puma.x0.q, 0);
    q_sing[4] = 0.0;
    let mut kin = ArmKinematics::default();
    forward_kinematics(&puma.model.arms[0], &q_sing, &mut kin);
    match ik::solve(&puma.model.arms[0], &kin.tool, &q_sing) {
        Err(ik::IkFailure::Singular { measure }) => assert!(measure < 1e-6, "{measure}"),
        other => panic!("expected a singular refusal, got {other:?}"),
    }
    // A pose reached with joint 4 at -0.08, 0.01 from its upper limit -0.0698, solved from
    // that very configuration: before the limits were part of the solve, the solution
    // stayed there and was refused; now another configuration of the same pose, every
    // joint IK_LIMIT_MARGIN inside its range, is found.
    let sim = Simulation::new(&preset("panda_pair")).unwrap();
    let arm = &sim.model.arms[0];
    let mut q_star = sim.model.part(&sim.x0.q, 0);
    q_star[3] = -0.08;
    let mut kin = ArmKinematics::default();
    forward_kinematics(arm, &q_star, &mut kin);
    let q = ik::solve(arm, &kin.tool, &q_star).unwrap();
    let (dp, dr) = pose_error(arm, &q, &kin.tool);
    assert!(dp < POSE_TOL && dr < POSE_TOL, "{dp:e} m {dr:e} rad");
    assert_inside_ranges(arm, &q);
    assert!(q[3] <= -0.0698 - ik::IK_LIMIT_MARGIN, "{q:?}");
    // A pose that only a shoulder pan outside its range reaches (the PR2-like arm's wrist
    // point behind it): the error names the worst joint of the best such configuration.
    let s = pr2_scenario(0.7, 0.0);
    let pr2 = Simulation::new(&s).unwrap();
    let target = pr2_pan_out_of_range_target();
    match ik::solve(
        &pr2.model.arms[0],
        &target,
        &ik::mid_range(&pr2.model.arms[0]),
    ) {
        Err(ik::IkFailure::JointLimit { joint, q, limits }) => {
            let [lo, hi] = limits;
            assert!(
                q < lo + ik::IK_LIMIT_MARGIN || q > hi - ik::IK_LIMIT_MARGIN,
                "joint {joint} at {q} is inside {limits:?}"
            );
        }
        other => panic!("expected a joint-limit refusal, got {other:?}"),
    }
    let mut v = serde_json::to_value(&s).unwrap();
    let qt = positive_scalar(target.quat());
    v["object"]["grasps"][0] = json!({"position": [0.0, 0.0, 0.0], "orientation": id});
    v["object"]["pose0"] = json!({
        "position": target.pos.as_slice(),
        "orientation": {"w": qt.w, "x": qt.i, "y": qt.j, "z": qt.k},
    });
    let e = Simulation::new(&serde_json::from_value(v).unwrap())
        .unwrap_err()
        .first()
        .clone();
    assert_eq!(e.field, "/object/pose0", "{e}");
    assert!(
        e.problem
            .starts_with("no configuration inside the joint ranges reaches the grasp of arm 1")
            && e.problem.contains("outside its range")
            && e.problem.contains("less a margin of 0.02"),
        "{e}"
    );
    // A seed of the wrong length names the field.
    let e = ik_error(
        json!({"position": [0.0, 0.0, 0.4], "orientation": id}),
        Some(json!([0.0, 1.0])),
    );
    assert_eq!(e.field, "/arms/0/q_seed");
    assert!(e.problem.contains("7 values expected"), "{e}");
}

#[test]
fn q0_and_pose0_are_exclusive() {
    let mut v = serde_json::to_value(preset("panda_pair_ik")).unwrap();
    v["arms"][0]["q0"] = json!(vec![0.0; 7]);
    let e = coopsim_api::scenario_from_value(v).unwrap_err();
    assert_eq!(e.first().field, "/arms/0/q0");
    assert!(e.first().problem.contains("leave q0 out"));
    let mut v = serde_json::to_value(preset("panda_pair")).unwrap();
    v["arms"][1]["q_seed"] = json!(vec![0.0; 7]);
    let e = coopsim_api::scenario_from_value(v).unwrap_err();
    assert_eq!(e.first().field, "/arms/1/q_seed");
}

/// Two PR2-like arms from one URDF (`tests/fixtures/pr2_like_arms.urdf`, both chains from
/// `torso_lift_link`), holding a bar `ahead` m in front of the torso at height `z`, the
/// grasps 0.15 m either side of its middle, both grippers pointing forward (tool x = the
/// world's x). The default seeds (no q_seed): the middle of each joint's range.
fn pr2_scenario(ahead: f64, z: f64) -> coopsim_api::Scenario {
    let urdf = std::fs::read_to_string(fixture_path("pr2_like_arms.urdf")).unwrap();
    let mut v = serde_json::to_value(preset("panda_pair_ik")).unwrap();
    let id = json!({"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0});
    for (i, side) in ["l", "r"].iter().enumerate() {
        let arm = &mut v["arms"][i];
        arm["model"] = json!({
            "urdf": urdf,
            "base_link": "torso_lift_link",
            "tip_link": format!("{side}_gripper_tool_frame"),
        });
        arm["base"] = json!({"position": [0.0, 0.0, 1.0], "orientation": id});
        arm["tool"] = json!({"position": [0.0, 0.0, 0.0], "orientation": id});
        arm.as_object_mut().unwrap().remove("q_seed");
    }
    v["object"]["grasps"] = json!([
        {"position": [0.0, 0.15, 0.0], "orientation": id},
        {"position": [0.0, -0.15, 0.0], "orientation": id},
    ]);
    v["object"]["pose0"] = json!({"position": [ahead, 0.0, 1.0 + z], "orientation": id});
    serde_json::from_value(v).unwrap()
}

/// Every joint with limits at least [`ik::IK_LIMIT_MARGIN`] inside them.
#[track_caller]
fn assert_inside_ranges(arm: &coopsim_sim::model::ArmModel, q: &JVec) {
    for j in 0..arm.n {
        if let Some([lo, hi]) = arm.joints[j].limits {
            assert!(
                q[j] >= lo + ik::IK_LIMIT_MARGIN && q[j] <= hi - ik::IK_LIMIT_MARGIN,
                "{} at {} outside [{lo}, {hi}] less the margin",
                arm.joint_names[j],
                q[j]
            );
        }
    }
}

/// A tool pose of the PR2-like left arm that no shoulder pan inside its range reaches:
/// the wrist point W (0.18 m behind the tool along its x axis) 0.78 m from the pan axis at
/// azimuth -2.35 rad, at shoulder height, the tool pointing 0.8 rad below the horizontal.
/// The shoulder (0.1 m out along the pan direction phi) reaches at most 0.4 + 0.321 m, so
/// |W - S(phi)|^2 = 0.78^2 + 0.1^2 - 2 (0.078) cos(-2.35 - phi) <= 0.721^2 needs
/// |phi + 2.35| < 0.886 (mod 2 pi), and the pan range [-0.7146, 2.2854] is at least
/// 1.63 rad away on both sides; phi = -2.35 reaches it (|W - S| = 0.68 m).
fn pr2_pan_out_of_range_target() -> Frame {
    let theta: f64 = -2.35;
    let down: f64 = 0.8;
    let rot = Mat3::new(
        theta.cos(),
        -theta.sin(),
        0.0,
        theta.sin(),
        theta.cos(),
        0.0,
        0.0,
        0.0,
        1.0,
    ) * Mat3::new(
        down.cos(),
        0.0,
        down.sin(),
        0.0,
        1.0,
        0.0,
        -down.sin(),
        0.0,
        down.cos(),
    );
    // The torso (the chains' base) at (0, 0, 1), the pan axis at y = 0.188.
    let w = Vec3::new(0.78 * theta.cos(), 0.188 + 0.78 * theta.sin(), 1.0);
    Frame::new(rot, w + rot * Vec3::x() * 0.18)
}

/// The issue-25 set-up: from the default seeds (the middle of each range) the unbounded
/// solver ended every time at a wrist flex of +0.7..+1.4 rad, outside [-2.094, 0], and the
/// set-up failed, although the same grasp is reached inside the ranges (forearm roll + pi,
/// wrist flex negated, wrist roll + pi).
#[test]
fn pr2_like_arms_grasping_a_bar_ahead_solve_inside_their_joint_ranges() {
    for ahead in [0.6, 0.7, 0.85] {
        for z in [0.0, -0.1] {
            let s = pr2_scenario(ahead, z);
            let sim = match Simulation::new(&s) {
                Ok(sim) => sim,
                Err(e) => panic!("bar {ahead} m ahead, {z} m: {e}"),
            };
            let mut data = ChainData::default();
            update_positions(&sim.model, &sim.x0.q, &mut data);
            assert!(
                lin(&data.drift).norm() < 1e-11 && ang(&data.drift).norm() < 1e-11,
                "drift {:?}",
                data.drift
            );
            for (i, arm) in sim.model.arms.iter().enumerate() {
                let q = sim.model.part(&sim.x0.q, i);
                assert_inside_ranges(arm, &q);
                // Continuous joints within pi of the seed (0).
                for j in [2, 4, 6] {
                    assert!(q[j].abs() <= std::f64::consts::PI, "{q:?}");
                }
            }
        }
    }
}

/// Poses of random configurations inside the ranges, solved from a start far away (the
/// middle of every range pushed to 0.95 of the way to a limit, alternating): every
/// solution reaches the pose with every joint inside its range less the margin, for the
/// built-in arms (PUMA 560: one-sided-free ranges; Panda: the one-sided elbow and
/// [-3.07, -0.07] joint 4; UR5: +-2 pi).
#[test]
fn solutions_from_far_starts_stay_inside_the_ranges_of_every_builtin_arm() {
    let mut rng = TestRng::new(11);
    for name in ["inconsistent_pd", "panda_pair", "panda_ur5"] {
        let sim = Simulation::new(&preset(name)).unwrap();
        for arm in &sim.model.arms {
            let mut seed = ik::mid_range(arm);
            for j in 0..arm.n {
                if let Some([lo, hi]) = arm.joints[j].limits {
                    seed[j] = if j % 2 == 0 { lo } else { hi } * 0.95 + 0.05 * seed[j];
                }
            }
            let mut solved = 0;
            let mut tried = 0;
            while tried < 12 {
                let q_star = random_q(&mut rng, arm);
                let mut kin = ArmKinematics::default();
                forward_kinematics(arm, &q_star, &mut kin);
                if ik::singularity_measure(arm, &kin) < 1e-2 {
                    continue;
                }
                tried += 1;
                if let Ok(q) = ik::solve(arm, &kin.tool, &seed) {
                    let (dp, dr) = pose_error(arm, &q, &kin.tool);
                    assert!(
                        dp < POSE_TOL && dr < POSE_TOL,
                        "{}: {dp:e} m {dr:e} rad",
                        arm.name
                    );
                    assert_inside_ranges(arm, &q);
                    solved += 1;
                }
            }
            // Every pose has a solution inside the ranges (q*); the starts find most.
            assert!(solved >= 10, "{}: {solved} of {tried} solved", arm.name);
        }
    }
}
