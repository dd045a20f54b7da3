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
    // Stretched straight up over arm 1's base: a singular configuration.
    let up = json!({"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0});
    let stretched = ik_error(
        json!({"position": [-0.62, 0.0, 1.19], "orientation": up}),
        None,
    );
    assert_eq!(stretched.field, "/object/pose0");
    assert!(
        stretched.problem.contains("singularity") || stretched.problem.contains("cannot reach"),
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
    // that very configuration: the solution stays there and is refused.
    let sim = Simulation::new(&preset("panda_pair")).unwrap();
    let arm = &sim.model.arms[0];
    let mut q_star = sim.model.part(&sim.x0.q, 0);
    q_star[3] = -0.08;
    let mut kin = ArmKinematics::default();
    forward_kinematics(arm, &q_star, &mut kin);
    match ik::solve(arm, &kin.tool, &q_star) {
        Err(ik::IkFailure::JointLimit { joint, q, limits }) => {
            assert_eq!(joint, 3);
            assert!(
                (q + 0.08).abs() < 1e-9 && limits[1] == -0.0698,
                "{q} {limits:?}"
            );
        }
        other => panic!("expected a joint-limit refusal, got {other:?}"),
    }
    let t = kin.tool;
    let qt = positive_scalar(t.quat());
    let e = ik_error(
        json!({"position": t.pos.as_slice(), "orientation": {"w": qt.w, "x": qt.i, "y": qt.j, "z": qt.k}}),
        Some(json!(q_star.as_slice()[..7])),
    );
    assert_eq!(e.field, "/object/pose0", "{e}");
    assert!(
        e.problem.contains("\"panda_joint4\" at -0.0800")
            && e.problem.contains("within 0.02 of its range"),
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
