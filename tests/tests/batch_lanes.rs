//! The dynamics over lanes (`Lanes<L>`, one run per lane) equal the scalar dynamics of
//! each lane's run bit for bit: kinematics, Jacobians, mass matrices, bias and gravity
//! terms, `Jdot qd`, drift, and the KKT solve's accelerations and contact wrenches, for
//! the PUMA pair, two Pandas and a Panda with a UR5, at lane widths 2, 4 and 8. A lane
//! whose factorisation fails reports its scalar run's error and leaves the others exact.
//!
//! Bits are compared through `{:?}`, which prints an `f64` with the shortest digits that
//! read back to the same bits (and keeps the sign of zero), so equal text is equal bits.

use coopsim_sim::Simulation;
use coopsim_sim::dynamics::chain::*;
use coopsim_sim::dynamics::spatial::*;
use coopsim_tests::*;

/// Lane `k`'s state: the moving state, perturbed (different in every lane, and off the
/// grasp constraint, so that drift and its stabilisation differ too).
fn lane_state(q: &ChainVec, qd: &ChainVec, dofs: usize, rng: &mut TestRng) -> [ChainVec; 3] {
    let mut out = [*q, *qd, ChainVec::zeros()];
    for j in 0..dofs {
        out[0][j] += 0.05 * rng.uniform(-1.0, 1.0);
        out[1][j] += 0.3 * rng.uniform(-1.0, 1.0);
        out[2][j] = 20.0 * rng.uniform(-1.0, 1.0);
    }
    out
}

fn text<T: std::fmt::Debug>(x: &T) -> String {
    format!("{x:?}")
}

/// Asserts lane `k` of `lanes` has the bits of `scalar` (everything but the factor).
fn assert_same_data(lanes: &ChainData, scalar: &ChainData, what: &str) {
    let fields: [(&str, String, String); 11] = [
        ("kin", text(&lanes.kin), text(&scalar.kin)),
        ("object", text(&lanes.object), text(&scalar.object)),
        ("grasp", text(&lanes.grasp), text(&scalar.grasp)),
        ("drift", text(&lanes.drift), text(&scalar.drift)),
        ("v_ee", text(&lanes.v_ee), text(&scalar.v_ee)),
        ("v_o", text(&lanes.v_o), text(&scalar.v_o)),
        (
            "drift_rate",
            text(&lanes.drift_rate),
            text(&scalar.drift_rate),
        ),
        ("mass", text(&lanes.mass), text(&scalar.mass)),
        ("bias", text(&lanes.bias), text(&scalar.bias)),
        (
            "gravity_torque",
            text(&lanes.gravity_torque),
            text(&scalar.gravity_torque),
        ),
        ("jdot_qd", text(&lanes.jdot_qd), text(&scalar.jdot_qd)),
    ];
    for (field, a, b) in fields {
        assert_eq!(a, b, "{what}: {field} differs from the scalar run");
    }
}

fn lanes_of<const L: usize>(v: &[ChainVec; L]) -> ChainVec<Lanes<L>> {
    ChainVec::from_fn(|r, _| Lanes(std::array::from_fn(|k| v[k][r])))
}

fn check_lanes<const L: usize>(name: &str, seed: u64) {
    let (sim, q, qd) = moving_state(name, 150);
    let model = &sim.model;
    let mut rng = TestRng::new(seed);
    let states: [[ChainVec; 3]; L] =
        std::array::from_fn(|_| lane_state(&q, &qd, model.dofs(), &mut rng));
    let (qs, qds, taus) = (
        lanes_of(&states.map(|s| s[0])),
        lanes_of(&states.map(|s| s[1])),
        lanes_of(&states.map(|s| s[2])),
    );
    let mut data = ChainData::<Lanes<L>>::default();
    update_positions(model, &qs, &mut data);
    update_dynamics(model, &qds, &mut data);
    update_kkt(model, &qds, &mut data).unwrap();
    let accel = data.kkt.solve(&data, &taus);
    for (k, [q, qd, tau]) in states.iter().enumerate() {
        let what = format!("{name}, lane {k} of {L}");
        let mut scalar = ChainData::default();
        update_positions(model, q, &mut scalar);
        update_dynamics(model, qd, &mut scalar);
        update_kkt(model, qd, &mut scalar).unwrap();
        assert_same_data(&data.lane(k), &scalar, &what);
        let expected = scalar.kkt.solve(&scalar, tau);
        let got = ChainAccel {
            qdd: lane_of(&accel.qdd, k),
            vo_dot: lane_of(&accel.vo_dot, k),
            h: lane_of(&accel.h, k),
        };
        assert_eq!(text(&got), text(&expected), "{what}: the KKT solve differs");
        // The lanes really differ (a test of equal lanes would prove little).
        if k > 0 {
            assert_ne!(lane_of(&accel.h, k), lane_of(&accel.h, 0), "{what}");
        }
    }
}

#[test]
fn every_lane_equals_its_scalar_run_puma_pair() {
    check_lanes::<2>("inconsistent_pd", 1);
    check_lanes::<4>("inconsistent_pd", 2);
    check_lanes::<8>("force_feedback", 3);
}

#[test]
fn every_lane_equals_its_scalar_run_panda_pair() {
    check_lanes::<4>("panda_pair", 4);
    check_lanes::<8>("panda_pair", 5);
}

#[test]
fn every_lane_equals_its_scalar_run_panda_ur5() {
    check_lanes::<2>("panda_ur5", 6);
    check_lanes::<4>("panda_ur5", 7);
}

/// Every lane of `data` but `failed` has no fault, and its KKT solve for its torque has
/// the bits of its scalar run's (`states[k] = [q, qd, tau]`).
fn assert_other_lanes_exact(
    model: &ChainModel,
    data: &ChainData<Lanes<4>>,
    taus: &ChainVec<Lanes<4>>,
    states: &[[ChainVec; 3]; 4],
    failed: usize,
    what: &str,
) {
    let accel = data.kkt.solve(data, taus);
    for (k, [q, qd, tau]) in states.iter().enumerate().filter(|(k, _)| *k != failed) {
        assert_eq!(data.kkt.fault(k), None);
        let mut scalar = ChainData::default();
        update_positions(model, q, &mut scalar);
        update_dynamics(model, qd, &mut scalar);
        update_kkt(model, qd, &mut scalar).unwrap();
        let expected = scalar.kkt.solve(&scalar, tau);
        assert_eq!(
            text(&lane_of(&accel.h, k)),
            text(&expected.h),
            "lane {k} beside {what}"
        );
    }
}

/// A lane with a non-finite state fails as its scalar run does (the mass matrix is not
/// positive definite at its first joint); the other lanes are untouched by it.
#[test]
fn a_failed_lane_reports_its_scalar_error_and_spares_the_others() {
    let (sim, q, qd) = moving_state("inconsistent_pd", 50);
    let model = &sim.model;
    let mut rng = TestRng::new(9);
    let mut states: [[ChainVec; 3]; 4] =
        std::array::from_fn(|_| lane_state(&q, &qd, model.dofs(), &mut rng));
    states[2][0][model.offset(1) + 1] = f64::NAN;
    let (qs, qds, taus) = (
        lanes_of(&states.map(|s| s[0])),
        lanes_of(&states.map(|s| s[1])),
        lanes_of(&states.map(|s| s[2])),
    );
    let mut data = ChainData::<Lanes<4>>::default();
    update_positions(model, &qs, &mut data);
    update_dynamics(model, &qds, &mut data);
    let err = update_kkt(model, &qds, &mut data).unwrap_err();
    assert_eq!(data.kkt.faults(), 1 << 2);
    let mut scalar = ChainData::default();
    update_positions(model, &states[2][0], &mut scalar);
    update_dynamics(model, &states[2][1], &mut scalar);
    let scalar_err = update_kkt(model, &states[2][1], &mut scalar).unwrap_err();
    assert_eq!(err, scalar_err);
    assert_eq!(data.kkt.fault(2), Some(scalar_err));
    assert!(
        matches!(scalar_err, SingularChain::MassMatrix { arm: 1, .. }),
        "{scalar_err:?}"
    );
    assert_other_lanes_exact(model, &data, &taus, &states, 2, "the failed lane");
}

/// Both arms' Jacobians made to lose rank in one common direction `y` of the grasp
/// wrenches (`J_c^T y = 0` with `J_c = [-G_2^T G_1^-T J_1, J_2]`: arm 2's columns
/// projected off `y`, arm 1's off `G_1^-1 G_2 y`): the 6 x 6 complement `J_c M'^-1 J_c^T`
/// has rank 5, and its last pivot, at rounding level, must fall below the Cholesky's
/// tolerance. `data` is the chain data of one run (`f64`).
fn lose_rank_in_common(data: &mut ChainData, y: &Vec6) {
    let u = data.grasp.g_inv(0, &data.grasp.g(1, y));
    for (i, d) in [(0, u), (1, *y)] {
        let d = d.normalize();
        let jac = &mut data.kin[i].jacobian;
        for c in 0..data.n[i] {
            let col = jac.column(c).into_owned();
            let off = col - d * d.dot(&col);
            jac.set_column(c, &off);
        }
    }
}

/// A lane whose chain loses rank in a direction common to both arms (the contact
/// wrenches undetermined) reports `SingularChain::Constraint`, as its scalar run does,
/// with the scalar run's message; the other lanes' solves keep their bits.
#[test]
fn a_lane_with_a_singular_constraint_reports_it_and_spares_the_others() {
    let (sim, q, qd) = moving_state("inconsistent_pd", 50);
    let model = &sim.model;
    let mut rng = TestRng::new(21);
    let states: [[ChainVec; 3]; 4] =
        std::array::from_fn(|_| lane_state(&q, &qd, model.dofs(), &mut rng));
    let (qs, qds, taus) = (
        lanes_of(&states.map(|s| s[0])),
        lanes_of(&states.map(|s| s[1])),
        lanes_of(&states.map(|s| s[2])),
    );
    // A direction mixing force and moment, so that the grasp matrices matter.
    let y = Vec6::new(0.3, -0.5, 0.8, 0.2, 0.1, -0.4);
    let bad = 1;
    let mut data = ChainData::<Lanes<4>>::default();
    update_positions(model, &qs, &mut data);
    update_dynamics(model, &qds, &mut data);
    let mut lane = data.lane(bad);
    lose_rank_in_common(&mut lane, &y);
    for i in 0..2 {
        for c in 0..lane.n[i] {
            for r in 0..6 {
                data.kin[i].jacobian[(r, c)].0[bad] = lane.kin[i].jacobian[(r, c)];
            }
        }
    }
    // The complement really has a null direction: J_c^T y = 0 to rounding.
    let jc_t_y = [
        jac_t_mul(
            &lane.kin[0].jacobian,
            &lane.grasp.g_inv(0, &lane.grasp.g(1, &y)),
            lane.n[0],
        ),
        jac_t_mul(&lane.kin[1].jacobian, &y, lane.n[1]),
    ];
    for v in &jc_t_y {
        assert!(v.norm() < 1e-14, "J_c^T y = {v:?}");
    }
    let err = update_kkt(model, &qds, &mut data).unwrap_err();
    assert_eq!(err, SingularChain::Constraint);
    assert_eq!(data.kkt.faults(), 1 << bad);
    assert_eq!(data.kkt.fault(bad), Some(SingularChain::Constraint));

    let mut scalar = ChainData::default();
    update_positions(model, &states[bad][0], &mut scalar);
    update_dynamics(model, &states[bad][1], &mut scalar);
    lose_rank_in_common(&mut scalar, &y);
    let scalar_err = update_kkt(model, &states[bad][1], &mut scalar).unwrap_err();
    assert_eq!(scalar_err, SingularChain::Constraint);
    let said =
        coopsim_sim::sim::closed_loop::SimError::singular(model, scalar_err, 0.25).to_string();
    assert!(
        said.contains("constraint system is singular") && said.contains("0.25"),
        "{said}"
    );

    assert_other_lanes_exact(
        model,
        &data,
        &taus,
        &states,
        bad,
        "the lane with the singular constraint",
    );
}

/// Whole trajectories: L runs of one model with different gains, set-points and initial
/// states, stepped together (`evaluate_lanes_into`, `step_lanes`), equal their scalar
/// runs (`Simulation::evaluate_at`, `Simulation::step`) in every state and every
/// evaluation, bit for bit, step after step: the control law with its per-lane
/// quaternion signs, the force loop (algebraic; sampled with per-lane noise), masked
/// torque saturation and the integrator.
mod trajectories {
    use super::*;
    use coopsim_sim::control::laws::{ControllerState, TaskSpaceLaw};
    use coopsim_sim::sim::closed_loop::{Evaluation, State, evaluate_lanes_into, step_lanes};

    /// `L` variants of a preset: gains, set-points and initial joint positions differ.
    fn variants<const L: usize>(name: &str, seed: u64) -> Vec<Simulation> {
        let mut rng = TestRng::new(seed);
        (0..L)
            .map(|_| {
                let mut sim = Simulation::new(&preset(name)).unwrap();
                let c = &mut sim.controller;
                c.kp *= 1.0 + 0.3 * rng.uniform(-1.0, 1.0);
                c.kd *= 1.0 + 0.3 * rng.uniform(-1.0, 1.0);
                for i in 0..2 {
                    for r in 0..3 {
                        c.setpoints.p_d[i][r] += 0.01 * rng.uniform(-1.0, 1.0);
                    }
                }
                for j in 0..sim.model.dofs() {
                    sim.x0.q[j] += 0.02 * rng.uniform(-1.0, 1.0);
                }
                sim
            })
            .collect()
    }

    /// Steps `sims` as scalar runs and as one batch for `steps` steps and compares.
    fn check<const L: usize>(sims: &[Simulation], steps: usize, what: &str) {
        let model = &sims[0].model;
        let dt = sims[0].dt;
        let integrator = sims[0].integrator;
        let sampled = |s: &Simulation| {
            s.controller
                .force_feedback
                .filter(|f| f.mode == coopsim_api::ForceFeedbackMode::Sampled)
        };
        // Scalar runs: the states and evaluations of every step.
        let scalar: Vec<Vec<(State, Evaluation)>> = sims
            .iter()
            .map(|sim| {
                let mut data = ChainData::default();
                let mut cstate = sim.initial_controller_state(&mut data);
                let mut x = sim.x0;
                let mut out = Vec::new();
                for n in 0..steps {
                    let t = n as f64 * dt;
                    let eval = sim.evaluate_at(&x, &mut cstate, t, &mut data).unwrap();
                    out.push((x, eval));
                    x = sim.step(&x, &eval, &cstate, t, &mut data).unwrap();
                    if let Some(ff) = sampled(sim) {
                        cstate.measure(&ff, &eval.h_int, dt, false);
                    }
                }
                out
            })
            .collect();
        // The batch.
        let ctrls: Vec<&TaskSpaceLaw> = sims.iter().map(|s| &s.controller).collect();
        let ctrl = TaskSpaceLaw::<Lanes<L>>::gather(&ctrls).unwrap();
        let states: Vec<ControllerState> = sims
            .iter()
            .map(|s| s.initial_controller_state(&mut ChainData::default()))
            .collect();
        let mut cstate = ControllerState::gather(&states.iter().collect::<Vec<_>>());
        let x0: Vec<&State> = sims.iter().map(|s| &s.x0).collect();
        let mut x = State::<Lanes<L>>::gather(&x0);
        let mut data = ChainData::<Lanes<L>>::default();
        let (mut eval, mut stage) = (Evaluation::default(), Evaluation::default());
        let mut fail = |k: usize, e| panic!("{what}: lane {k} failed: {e}");
        for n in 0..steps {
            let t = Lanes([n as f64 * dt; L]);
            evaluate_lanes_into(
                model,
                &ctrl,
                &mut &ctrl,
                &cstate,
                &x,
                t,
                coopsim_sim::control::controller::Stage::START,
                &mut data,
                &mut eval,
                &mut fail,
            );
            cstate.q_ref = eval.action.q;
            for (k, run) in scalar.iter().enumerate() {
                let (xs, es) = &run[n];
                let at = format!("{what}, lane {k} of {L}, step {n}");
                assert_eq!(text(&x.lane(k)), text(xs), "{at}: state");
                assert_eq!(text(&lane_of(&eval.tau, k)), text(&es.tau), "{at}: tau");
                assert_eq!(
                    text(&lane_of(&eval.accel.h, k)),
                    text(&es.accel.h),
                    "{at}: h"
                );
                assert_eq!(
                    text(&lane_of(&eval.power, k)),
                    text(&es.power),
                    "{at}: power"
                );
                assert_eq!(
                    eval.saturated & (1 << k) != 0,
                    es.saturated != 0,
                    "{at}: saturation"
                );
                assert_eq!(
                    text(&quat_lane(&eval.action.q_err[1], k)),
                    text(&es.action.q_err[1]),
                    "{at}: quaternion error"
                );
            }
            step_lanes(
                model, &ctrl, integrator, dt, &mut x, &eval, &cstate, t, &mut data, &mut stage,
                &mut fail,
            );
            if let Some(ff) = &ctrl.force_feedback
                && ff.mode == coopsim_api::ForceFeedbackMode::Sampled
            {
                cstate.measure(ff, &eval.h_int, dt, false);
            }
        }
    }

    #[test]
    fn puma_pair_pd_and_filtered() {
        check::<4>(
            &variants::<4>("inconsistent_pd", 11),
            300,
            "inconsistent_pd",
        );
        check::<2>(
            &variants::<2>("inconsistent_filtered", 12),
            200,
            "inconsistent_filtered",
        );
    }

    #[test]
    fn puma_pair_force_loops() {
        check::<4>(&variants::<4>("force_feedback", 13), 200, "force_feedback");
        // Sampled with sensor noise: each lane draws from its own generator.
        let mut sims = variants::<4>("force_feedback_sampled", 14);
        for (k, s) in sims.iter_mut().enumerate() {
            let ff = s.controller.force_feedback.as_mut().unwrap();
            ff.noise_std = Vec6::repeat(0.5 * k as f64);
            ff.seed = 7 + k as u64;
        }
        check::<4>(&sims, 200, "force_feedback_sampled with noise");
    }

    #[test]
    fn torque_saturation_is_masked_per_lane() {
        // Lanes 1 and 3 saturate (tight limits), lanes 0 and 2 never do.
        let mut sims = variants::<4>("inconsistent_pd", 15);
        for (k, s) in sims.iter_mut().enumerate() {
            let limit = if k % 2 == 1 { 5.0 } else { 1e9 };
            s.controller.saturation = Some(ChainVec::repeat(limit));
        }
        let saturates = |s: &Simulation| {
            let mut data = ChainData::default();
            let mut cstate = s.initial_controller_state(&mut data);
            s.evaluate_at(&s.x0, &mut cstate, 0.0, &mut data)
                .unwrap()
                .saturated
                != 0
        };
        let pattern: Vec<bool> = sims.iter().map(saturates).collect();
        assert_eq!(pattern, [false, true, false, true]);
        check::<4>(&sims, 200, "saturation");
    }

    #[test]
    fn panda_pair_and_panda_ur5() {
        check::<4>(&variants::<4>("panda_pair", 16), 150, "panda_pair");
        check::<2>(&variants::<2>("panda_ur5", 17), 150, "panda_ur5");
    }

    /// Controllers of different structure cannot share a batch.
    #[test]
    fn different_laws_do_not_gather() {
        let a = Simulation::new(&preset("inconsistent_pd")).unwrap();
        let b = Simulation::new(&preset("force_feedback")).unwrap();
        assert!(TaskSpaceLaw::<Lanes<2>>::gather(&[&a.controller, &b.controller]).is_err());
        assert!(TaskSpaceLaw::<Lanes<2>>::gather(&[&a.controller]).is_err());
    }
}

/// Whole runs through the batch runner (`sim::batch::run_with_lanes`): every run's result
/// (series, summary, warnings; all but the wall time) or error equals its own
/// `Simulation::run`, with runs of different durations refilling lanes, a diverging
/// run, a cancelled run, and runs of another model in between (their own batch).
mod runner {
    use super::*;
    use coopsim_api::SimResult;
    use coopsim_sim::sim::batch::{batchable, run_with_lanes};
    use coopsim_sim::sim::closed_loop::SimError;

    fn without_wall_time(r: &Result<SimResult, SimError>) -> String {
        match r {
            Ok(r) => {
                let mut r = r.clone();
                r.summary.wall_time_s = 0.0;
                serde_json::to_string(&r).unwrap()
            }
            Err(e) => format!("error: {e:?}"),
        }
    }

    fn short(name: &str, duration: f64) -> coopsim_api::Scenario {
        let mut s = preset(name);
        s.sim.duration = duration;
        s
    }

    fn runs() -> Vec<Simulation> {
        let mut rng = TestRng::new(21);
        let mut out = Vec::new();
        for (k, name) in [
            "inconsistent_pd",
            "inconsistent_pd",
            "inconsistent_pd",
            "inconsistent_pd",
            "inconsistent_pd",
            "inconsistent_pd",
            "panda_pair",
            "inconsistent_pd",
            "inconsistent_pd",
            "inconsistent_pd",
        ]
        .into_iter()
        .enumerate()
        {
            let duration = 0.1 + 0.05 * (k % 4) as f64;
            let mut sim = Simulation::new(&short(name, duration)).unwrap();
            // A narrow range for arm 1's first joint (the model's, so every PUMA run has
            // it): runs that start outside it, leave it later or never, mixed in lanes.
            let q0 = sim.x0.q[0];
            sim.model.arms[0].joints[0].limits =
                Some([q0 - LIMIT_HALF_WIDTH, q0 + LIMIT_HALF_WIDTH]);
            sim.controller.kp *= 1.0 + 0.3 * rng.uniform(-1.0, 1.0);
            for j in 0..sim.model.dofs() {
                sim.x0.q[j] += 0.02 * rng.uniform(-1.0, 1.0);
            }
            if k == 4 {
                // Diverges: a stiffness far beyond what the time step can integrate.
                sim.controller.kp *= 1e7;
            }
            out.push(sim);
        }
        out
    }

    /// Half the width of the joint range of [`runs`] [rad]: three quarters of the
    /// starts' perturbation (up to 0.02 rad), so that some runs start outside the range,
    /// and some leave it later or never (3 of the 9 PUMA runs report it).
    const LIMIT_HALF_WIDTH: f64 = 0.015;

    fn check<const L: usize>() {
        let sims = runs();
        assert!(batchable(&sims[0], &sims[1]));
        assert!(!batchable(&sims[0], &sims[6]));
        // Run 2 is cancelled at its first progress call after 0.05 s.
        let cancel = |index: usize, t: f64| !(index == 2 && t > 0.05);
        let expected: Vec<String> = sims
            .iter()
            .enumerate()
            .map(|(i, s)| without_wall_time(&s.run(&mut |t, _d| cancel(i, t))))
            .collect();
        assert!(
            expected[4].starts_with("error: Diverged"),
            "{}",
            expected[4]
        );
        assert!(
            expected[2].starts_with("error: Cancelled"),
            "{}",
            expected[2]
        );
        // Joints leaving their range are reported per run (lanes found outside it all at
        // once, then checked one by one): some runs report it, some do not.
        let left = expected
            .iter()
            .filter(|e| e.contains("left its range"))
            .count();
        assert!((1..7).contains(&left), "{left} runs left the range");
        let mut got: Vec<Option<String>> = vec![None; sims.len()];
        run_with_lanes(
            L,
            &mut sims.into_iter().enumerate(),
            &mut |i, t, _d| cancel(i, t),
            &mut |i, r| {
                assert!(got[i].is_none(), "run {i} ended twice");
                got[i] = Some(without_wall_time(&r));
            },
        );
        for (i, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert_eq!(g.as_deref(), Some(e.as_str()), "run {i} with {L} lanes");
        }
    }

    /// Runs that alternate between two models are grouped by model: at L = 2 the PUMA
    /// runs 0, 2 share a batch (run 4 joins when they end), then the Panda runs 1, 3 and
    /// 5; every result still equals its single run.
    #[test]
    fn runs_of_alternating_models_are_grouped_by_model() {
        let sims: Vec<Simulation> = (0..6)
            .map(|k| {
                let name = if k % 2 == 0 {
                    "inconsistent_pd"
                } else {
                    "panda_pair"
                };
                let mut sim = Simulation::new(&short(name, 0.1)).unwrap();
                sim.controller.kp *= 1.0 + 0.05 * k as f64;
                sim
            })
            .collect();
        let expected: Vec<String> = sims
            .iter()
            .map(|s| without_wall_time(&s.run(&mut |_, _| true)))
            .collect();
        let mut order = Vec::new();
        let mut got: Vec<Option<String>> = vec![None; sims.len()];
        run_with_lanes(
            2,
            &mut sims.into_iter().enumerate(),
            &mut |_, _, _| true,
            &mut |i, r| {
                order.push(i);
                got[i] = Some(without_wall_time(&r));
            },
        );
        assert_eq!(order, [0, 2, 4, 1, 3, 5]);
        for (i, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert_eq!(g.as_deref(), Some(e.as_str()), "run {i}");
        }
    }

    #[test]
    fn every_run_equals_its_single_run() {
        check::<4>();
        check::<2>();
        check::<8>();
        check::<1>();
    }
}

/// Rotations for the quaternion tests: random ones (every case of the conversion, mixed
/// across lanes), the identity, rotations by tiny angles (the rotation vector's `s <
/// 1e-300` cut and the trace case), by pi about each axis and near it (the three diagonal
/// cases), and by pi about (1, 1, 0), (0, 1, 1) and (1, 0, 1) / sqrt 2, whose ties on the
/// diagonal (`m00 = m11`, `m11 = m22`, `m00 = m22`) decide the case: a `>=` for a `>` in
/// any of the three comparisons changes their bits.
fn test_rotations(rng: &mut TestRng) -> Vec<Mat3> {
    let mut out: Vec<Mat3> = (0..4000).map(|_| quat_to_matrix(&rng.quat())).collect();
    out.push(Mat3::identity());
    out.push(Mat3::new(-1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0));
    out.push(Mat3::new(0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0, 0.0));
    for axis in [
        Vec3::x(),
        Vec3::y(),
        Vec3::z(),
        Vec3::new(1.0, 1.0, 0.0).normalize(),
    ] {
        for angle in [
            1e-310,
            1e-200,
            1e-12,
            0.3,
            2.0 * std::f64::consts::PI / 3.0,
            3.0,
        ] {
            out.push(axis_angle_matrix(&axis, angle));
        }
        out.push(axis_angle_matrix(&axis, std::f64::consts::PI));
        out.push(axis_angle_matrix(&axis, std::f64::consts::PI - 1e-9));
    }
    out
}

/// `lane_quat`, over `f64` and over 2, 4 and 8 lanes, has the bits of nalgebra's quaternion
/// operations (`matrix_to_quat`, the Hamilton product, conjugate, dot, the sign choices,
/// `rotation_vector`) on each lane, for every case of the rotation-to-quaternion
/// conversion, the lanes taking one case or several.
#[test]
fn lane_quaternions_have_the_bits_of_nalgebra_on_every_lane() {
    use coopsim_sim::dynamics::spatial::lane_quat;
    let mut rng = TestRng::new(41);
    let mut rots = test_rotations(&mut rng);
    // Batches of one case each: sorted by the case the scalar conversion takes.
    let case = |m: &Mat3| {
        let tr = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
        if tr > 0.0 {
            0
        } else if m[(0, 0)] > m[(1, 1)] && m[(0, 0)] > m[(2, 2)] {
            1
        } else if m[(1, 1)] > m[(2, 2)] {
            2
        } else {
            3
        }
    };
    let mut sorted = rots.clone();
    sorted.sort_by_key(case);
    let counts: Vec<usize> = (0..4)
        .map(|c| rots.iter().filter(|m| case(m) == c).count())
        .collect();
    assert!(
        counts.iter().all(|&n| n >= 8),
        "every case is tested: {counts:?}"
    );
    rots.extend(sorted);
    let refs: Vec<Quat> = (0..rots.len()).map(|_| rng.quat()).collect();
    check_lane_quats::<2>(&rots, &refs);
    check_lane_quats::<4>(&rots, &refs);
    check_lane_quats::<8>(&rots, &refs);
    // One run: the generic code over f64 (its conversion is nalgebra's own, by a branch).
    for (m, r) in rots.iter().zip(&refs) {
        let q = matrix_to_quat(m);
        let scalar = [
            (
                "rotation_vector",
                text(&lane_quat::rotation_vector(&q)),
                text(&rotation_vector(&q)),
            ),
            (
                "same_hemisphere",
                text(&lane_quat::same_hemisphere(&q, r)),
                text(&same_hemisphere(q, r)),
            ),
            (
                "mul, conjugate",
                text(&lane_quat::mul(r, &lane_quat::conjugate(&q))),
                text(&(r * q.conjugate())),
            ),
        ];
        for (what, a, b) in &scalar {
            assert_eq!(a, b, "{what} of {m:?} (one run)");
        }
    }
}

/// Distance in ulps of two finite doubles of the same sign.
fn ulps(a: f64, b: f64) -> u64 {
    a.to_bits().abs_diff(b.to_bits())
}

/// `quat_half_angle` is `s / w` below `2^-27` and the platform's `atan2` above: within
/// 1 ulp of `atan2` on unit quaternions (w = sqrt(1 - s^2)) and on any positive pair
/// whose ratio is that small; `atan2` itself above the threshold and at the special
/// values (w of +-0, s of 0, NaN).
#[test]
fn the_quaternion_half_angle_is_within_an_ulp_of_atan2() {
    // fdlibm's (and glibc's) bound for `atan2` is 1 ulp; `s / w` is within 2/3 ulp of
    // the exact angle below 2^-27 (the one rounding, and `t^3/3` at most 1/6 ulp).
    const ATAN2_ULPS: u64 = 1;
    let mut rng = TestRng::new(43);
    let mut worst = 0;
    for i in 0..200_000 {
        // log-uniform ratios from 2^-1000 up to just past the threshold
        let t = 2f64.powf(rng.uniform(-1000.0, -26.5));
        let (s, w) = if i % 2 == 0 {
            (t, (1.0 - t * t).sqrt())
        } else {
            let w = rng.uniform(0.25, 4.0);
            (t * w, w)
        };
        let (ours, libm) = (quat_half_angle(s, w), s.atan2(w));
        if s / w < HALF_ANGLE_RATIO_MAX {
            assert_eq!(ours, s / w, "s {s:e}, w {w}");
            worst = worst.max(ulps(ours, libm));
        } else {
            assert_eq!(
                ours.to_bits(),
                libm.to_bits(),
                "s {s:e}, w {w}: atan2 above 2^-27"
            );
        }
    }
    assert!(worst <= ATAN2_ULPS, "{worst} ulps from atan2");
    // Special values: as atan2.
    for (s, w) in [
        (0.0, 1.0),
        (0.5, 0.0),
        (0.5, -0.0),
        (0.0, 0.0),
        (f64::NAN, 1.0),
        (1e-20, f64::NAN),
        (1.0, f64::INFINITY),
        (f64::INFINITY, 1.0),
    ] {
        let (ours, libm) = (quat_half_angle(s, w), s.atan2(w));
        assert!(
            ours.to_bits() == libm.to_bits() || (ours.is_nan() && libm.is_nan()),
            "({s}, {w}): {ours} against atan2's {libm}"
        );
    }
}

/// The rotation vector of quaternions of tiny angles (the drift's), of ordinary angles, and
/// both in one batch, has on every lane the bits of the scalar `rotation_vector`: the lanes'
/// `s / w` in SIMD when all are small, lane by lane otherwise.
#[test]
fn rotation_vectors_of_small_and_large_angles_have_the_scalar_bits_in_lanes() {
    use coopsim_sim::dynamics::spatial::lane_quat;
    let mut rng = TestRng::new(47);
    let quat_of = |rng: &mut TestRng, angle: f64| {
        let v = rng.vec3(1.0).normalize() * (angle / 2.0).sin();
        Quat::new((angle / 2.0).cos(), v.x, v.y, v.z)
    };
    let mut small = 0;
    for batch in 0..400 {
        // Each batch of 4: all tiny, all ordinary, or mixed; some with w of -0 or w < 0.
        let qs: [Quat; 4] = std::array::from_fn(|k| {
            let tiny = match batch % 3 {
                0 => true,
                1 => false,
                _ => k % 2 == 0,
            };
            let angle = if tiny {
                2f64.powf(rng.uniform(-60.0, -25.5))
            } else {
                rng.uniform(0.0, 2.0 * std::f64::consts::PI)
            };
            let q = quat_of(&mut rng, angle);
            if batch % 7 == 0 && k == 3 { -q } else { q }
        });
        let ql = quat_gather::<Lanes<4>>(|k| qs[k]);
        let v = lane_quat::rotation_vector(&ql);
        for (k, q) in qs.iter().enumerate() {
            let scalar = rotation_vector(q);
            assert_eq!(text(&lane_of(&v, k)), text(&scalar), "lane {k} of {qs:?}");
            assert_eq!(
                text(&lane_quat::rotation_vector(q)),
                text(&scalar),
                "one run: {q:?}"
            );
            small += usize::from(scalar.norm() < 2.0 * HALF_ANGLE_RATIO_MAX);
        }
    }
    assert!(
        small > 400,
        "the small-angle path is exercised ({small} lanes)"
    );
    // A quaternion with w = -0 (a rotation by pi): pi times its axis, as atan2 gives.
    let q = Quat::new(-0.0, 0.0, 0.0, 1.0);
    let ql = quat_gather::<Lanes<4>>(|_| q);
    assert_eq!(
        text(&lane_of(&lane_quat::rotation_vector(&ql), 0)),
        text(&rotation_vector(&q))
    );
    assert!((rotation_vector(&q).z - std::f64::consts::PI).abs() < 1e-15);
}

/// `lane_quat` over `L` lanes against nalgebra on each lane, `rots` taken `L` at a time.
fn check_lane_quats<const L: usize>(rots: &[Mat3], refs: &[Quat]) {
    use coopsim_sim::dynamics::spatial::lane_quat;
    for (chunk, refs) in rots.chunks_exact(L).zip(refs.chunks_exact(L)) {
        let ml = Mat3::<Lanes<L>>::from_fn(|r, c| Lanes(std::array::from_fn(|k| chunk[k][(r, c)])));
        let rl = quat_gather::<Lanes<L>>(|k| refs[k]);
        let ql = lane_quat::from_rotation(&ml);
        let el = lane_quat::mul(&rl, &lane_quat::conjugate(&ql));
        for k in 0..L {
            let (m, r) = (&chunk[k], &refs[k]);
            let q = matrix_to_quat(m);
            let e = r * q.conjugate();
            let lanes = [
                ("from_rotation", text(&quat_lane(&ql, k)), text(&q)),
                ("mul, conjugate", text(&quat_lane(&el, k)), text(&e)),
                ("dot", text(&lane_quat::dot(&ql, &rl).0[k]), text(&q.dot(r))),
                (
                    "positive_scalar",
                    text(&quat_lane(&lane_quat::positive_scalar(&el), k)),
                    text(&positive_scalar(e)),
                ),
                (
                    "same_hemisphere",
                    text(&quat_lane(&lane_quat::same_hemisphere(&ql, &rl), k)),
                    text(&same_hemisphere(q, r)),
                ),
                (
                    "rotation_vector",
                    text(&lane_of(&lane_quat::rotation_vector(&ql), k)),
                    text(&rotation_vector(&q)),
                ),
            ];
            for (what, a, b) in &lanes {
                assert_eq!(a, b, "{what} of {m:?} (lane {k} of {L})");
            }
        }
    }
}

/// A sweep reports each finished row once, counted as the rows come (`run_plan`'s
/// `on_row(done)`): with two threads and four lanes the counts are 1..=runs, each once.
#[test]
fn a_sweep_counts_each_row_once() {
    let spec: coopsim_api::SweepSpec = serde_json::from_value(serde_json::json!({
        "base": {"preset": "inconsistent_pd", "overrides": {"/sim/duration": 0.02}},
        "monte_carlo": {"samples": 11, "seed": 3, "perturbations": [
            {"path": "/controller/kp_ori", "mode": "scale", "distribution": "uniform", "low": 0.9, "high": 1.1}
        ]}
    }))
    .unwrap();
    let plan =
        coopsim_sim::sweep::plan_sweep(&spec, 100, coopsim_sim::sweep::Check::Submission).unwrap();
    let counts = std::sync::Mutex::new(Vec::new());
    let result = coopsim_sim::sweep::run_plan(&plan, 4, 2, &|done| {
        counts.lock().unwrap().push(done);
    });
    assert_eq!(result.rows.len(), 11);
    let mut counts = counts.into_inner().unwrap();
    counts.sort_unstable();
    assert_eq!(counts, (1..=11).collect::<Vec<_>>());
}
