//! Every claim of SPEC §8 (and §7), each against a closed form or an independent
//! computation. Simulated steady states are taken at the end of 8 s runs (RK4, 1 ms).

use coopsim_api::{
    ForceFeedbackMode, ForceFeedbackSpec, Integrator, PredictionMethod, QuaternionBranch,
};
use coopsim_sim::Simulation;
use coopsim_sim::analysis::equilibrium::{closed_form, numerical};
use coopsim_tests::*;

/// The 8 s runs settle to within about 2e-10 N of the steady state (the reference run
/// shows the same residual transient, e.g. -1.60000000016 for -1.6).
const STEADY_H_TOL: f64 = 1e-6;
/// End-effector errors at the end of an 8 s run against the steady state [m, rad].
const STEADY_E_TOL: f64 = 1e-9;
/// Agreement between the closed form and Newton's method in the virtual-stick case.
const PREDICTION_AGREEMENT: f64 = 1e-10;
/// RK4's global error in the energy balance of an 8 s run at dt = 1 ms, relative to the
/// energy dissipated (measured 1.2e-7; it drops 17x when dt is halved, see
/// `energy_balance_error_is_integration_error`).
const RK4_ENERGY_TOL: f64 = 1e-6;

fn flat(e: &[[f64; 6]; 2]) -> Vec<f64> {
    e.iter().flatten().copied().collect()
}

fn assert_steady_state_matches_prediction(name: &str, r: &coopsim_api::SimResult) {
    let p = r.summary.prediction.as_ref().expect("prediction");
    let f = &r.summary.final_state;
    assert_close(
        &format!("{name} h_int vs prediction"),
        &f.h_int,
        &p.h_int,
        STEADY_H_TOL,
        0.0,
    );
    assert_close(
        &format!("{name} e vs prediction"),
        &flat(&f.ee_errors),
        &flat(&p.ee_errors),
        STEADY_E_TOL,
        0.0,
    );
}

#[test]
fn partial_sigma_scales_each_internal_component_26() {
    let r = run(&preset("partial_sigma"));
    assert_steady_state_matches_prediction("partial_sigma", &r);
    let full = run(&preset("inconsistent_pd"));
    let (hp, hf) = (r.summary.final_state.h_int, full.summary.final_state.h_int);
    for k in 0..3 {
        assert!(
            hp[k].abs() < STEADY_H_TOL,
            "force component {k} must vanish: {}",
            hp[k]
        );
        assert!(
            (hp[k + 3] - hf[k + 3]).abs() < STEADY_H_TOL,
            "moment {k} as under (20)"
        );
    }
}

#[test]
fn force_feedback_with_sigma_reaches_58() {
    // Sigma = I, K_f = diag(1, 2, 3, 0.5, 1, 4): h_int,ss = h_int,d + (I + K_f)^-1 V^+ K_p e_ss.
    let mut s = preset("inconsistent_pd");
    let kf = [1.0, 2.0, 3.0, 0.5, 1.0, 4.0];
    let h_d = [10.0, -2.0, 1.0, 0.1, 0.0, -0.2];
    s.controller.force_feedback = Some(ForceFeedbackSpec {
        kf,
        h_int_d: h_d,
        mode: ForceFeedbackMode::Algebraic,
        sensor: None,
    });
    let r = run(&s);
    assert_steady_state_matches_prediction("ff sigma=I", &r);
    let base = run(&preset("inconsistent_pd")).summary.final_state.h_int;
    let expected: Vec<f64> = (0..6).map(|k| h_d[k] + base[k] / (1.0 + kf[k])).collect();
    assert_close(
        "(58) from the law-(20) squeeze",
        &r.summary.final_state.h_int,
        &expected,
        STEADY_H_TOL,
        0.0,
    );
}

#[test]
fn sampled_force_loop_reaches_h_int_d_when_stable() {
    let mut s = preset("force_feedback");
    if let Some(ff) = s.controller.force_feedback.as_mut() {
        ff.mode = ForceFeedbackMode::Sampled;
        ff.kf = [0.5; 6];
    }
    let r = run(&s);
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    assert_close(
        "sampled h_int",
        &r.summary.final_state.h_int,
        &[10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        STEADY_H_TOL,
        0.0,
    );
}

#[test]
fn unstable_sampled_loop_is_warned_about_and_grows() {
    let r = run(&preset("force_feedback_sampled_unstable"));
    assert!(
        r.warnings.iter().any(|w| w.contains("unstable")),
        "{:?}",
        r.warnings
    );
    let early = r.series[10].h_int[0] - 10.0;
    let late = r.summary.final_state.h_int[0] - 10.0;
    assert!(
        late.abs() > 1e3 * early.abs().max(1e-3),
        "growth expected: {early} -> {late}"
    );
    // ... while the motion is that of the stable loop (a rigid grasp ignores J^T V x).
    let mut stable = preset("force_feedback_sampled_unstable");
    stable.controller.force_feedback = None;
    let rs = run(&stable);
    assert_close(
        "motion unaffected",
        &r.summary.final_state.q,
        &rs.summary.final_state.q,
        1e-9,
        0.0,
    );
}

#[test]
fn sensor_noise_is_reproducible_per_seed() {
    let s = preset("force_feedback_sampled");
    let (a, b) = (run(&s), run(&s));
    assert_eq!(
        a.series, b.series,
        "same seed must give the same run bit for bit"
    );
    let mut s2 = s.clone();
    if let Some(ff) = s2.controller.force_feedback.as_mut() {
        ff.sensor.as_mut().unwrap().seed = 8;
    }
    let c = run(&s2);
    assert_ne!(a.summary.final_state.h_int, c.summary.final_state.h_int);
    assert_close(
        "noise never moves the arms",
        &a.summary.final_state.q,
        &c.summary.final_state.q,
        1e-9,
        0.0,
    );
    // The noisy loop still settles around h_int,d (noise 0.2 N filtered at 5 ms).
    assert!((a.summary.final_state.h_int[0] - 10.0).abs() < 0.5);
}

#[test]
fn object_mass_error_sags_by_the_closed_form_with_no_internal_force() {
    let s = preset("object_mass_error");
    let (m, m_hat) = (s.object.mass, s.controller.gravity_compensation.object_mass);
    let g0 = 9.81;
    let r = run(&s);
    let f = &r.summary.final_state;
    for i in 0..2 {
        for k in 0..3 {
            let expected = if k == 2 {
                0.5 * (m - m_hat) * g0 / s.controller.kp_pos[2]
            } else {
                0.0
            };
            assert!(
                (f.ee_errors[i][k] - expected).abs() < STEADY_E_TOL,
                "p~_{i}[{k}] = {} vs {expected}",
                f.ee_errors[i][k]
            );
        }
    }
    assert_close("h_int = 0", &f.h_int, &[0.0; 6], STEADY_H_TOL, 0.0);
    assert_steady_state_matches_prediction("object_mass_error", &r);
}

#[test]
fn link_mass_errors_follow_61c_62c() {
    let r = run(&preset("link_mass_error"));
    let p = r.summary.prediction.as_ref().unwrap();
    assert_eq!(p.method, PredictionMethod::Numerical);
    assert!(
        p.h_int.iter().any(|v| v.abs() > 0.1),
        "link errors must create internal forces: {:?}",
        p.h_int
    );
    assert_steady_state_matches_prediction("link_mass_error", &r);
    assert_close(
        "q vs prediction",
        &r.summary.final_state.q,
        p.q.as_ref().unwrap(),
        STEADY_E_TOL,
        0.0,
    );
}

#[test]
fn general_grasp_reaches_absolute_position_not_orientation() {
    let r = run(&preset("general_grasp"));
    let f = &r.summary.final_state;
    assert_close(
        "abs position reached",
        &f.abs_pos_err,
        &[0.0; 3],
        STEADY_E_TOL,
        0.0,
    );
    assert!(
        f.abs_ori_err_angle > 1e-3,
        "absolute orientation must not be reached: {}",
        f.abs_ori_err_angle
    );
    assert_steady_state_matches_prediction("general_grasp", &r);
}

#[test]
fn closed_form_and_newton_agree_in_the_virtual_stick_case() {
    for name in [
        "inconsistent_pd",
        "inconsistent_filtered",
        "partial_sigma",
        "force_feedback",
        "consistent",
    ] {
        let sim = Simulation::new(&preset(name)).unwrap();
        let cf = closed_form(&sim.controller, &sim.setpoints);
        let q12 = nalgebra::SVector::<f64, 12>::from_fn(|k, _| sim.x0.q[k]);
        let nm = numerical(&sim.model, &sim.controller, &q12).unwrap();
        assert_close(
            &format!("{name} e"),
            &flat(&nm.ee_errors),
            &flat(&cf.ee_errors),
            PREDICTION_AGREEMENT,
            0.0,
        );
        assert_close(
            &format!("{name} h_int"),
            &nm.h_int,
            &cf.h_int,
            PREDICTION_AGREEMENT * 1e3,
            0.0,
        );
    }
}

#[test]
fn sigma_kf_and_h_int_d_change_only_the_internal_wrench() {
    let runs: Vec<_> = [
        "inconsistent_pd",
        "inconsistent_filtered",
        "partial_sigma",
        "force_feedback",
    ]
    .iter()
    .map(|n| run(&preset(n)))
    .collect();
    for r in &runs[1..] {
        for (a, b) in r.series.iter().zip(&runs[0].series) {
            assert_close(&format!("q at t = {}", a.t), &a.q, &b.q, 1e-11, 0.0);
        }
    }
}

#[test]
fn lyapunov_is_non_increasing_and_its_decrease_is_the_damping_dissipation() {
    for name in [
        "consistent",
        "inconsistent_pd",
        "partial_sigma",
        "force_feedback",
        "object_mass_error",
        "link_mass_error",
        "general_grasp",
    ] {
        let r = run(&preset(name));
        assert!(
            r.summary.max_lyapunov_increase < 1e-10,
            "{name}: V increased by {}",
            r.summary.max_lyapunov_increase
        );
        let e = &r.summary.energy;
        let decrease = e.lyapunov_initial - r.summary.final_state.lyapunov;
        let dissipated = e.damping_dissipated + e.friction_dissipated;
        assert!(
            (decrease - dissipated).abs() < RK4_ENERGY_TOL * dissipated.max(1.0),
            "{name}: V decreased by {decrease}, dissipated {dissipated}"
        );
    }
}

#[test]
fn energy_balance_with_friction() {
    let mut s = preset("inconsistent_pd");
    for arm in &mut s.arms {
        arm.friction = Some(vec![2.0, 2.0, 1.0, 0.1, 0.1, 0.05]);
    }
    let r = run(&s);
    let e = &r.summary.energy;
    assert!(e.friction_dissipated > 0.01);
    let balance = e.initial_total + e.actuator_work - e.friction_dissipated - e.final_total;
    assert!(
        balance.abs() < RK4_ENERGY_TOL,
        "energy balance off by {balance} J"
    );
    let decrease = e.lyapunov_initial - r.summary.final_state.lyapunov;
    assert!((decrease - e.damping_dissipated - e.friction_dissipated).abs() < RK4_ENERGY_TOL);
}

#[test]
fn energy_balance_error_is_integration_error() {
    // The balance residual shrinks at fourth order with dt: it is RK4's error, not a
    // modelling error (a missing power term would not shrink).
    let residual = |dt: f64| {
        let mut s = preset("consistent");
        s.sim.dt = dt;
        let r = run(&s);
        let e = &r.summary.energy;
        e.lyapunov_initial - r.summary.final_state.lyapunov - e.damping_dissipated
    };
    let (a, b) = (residual(0.001), residual(0.0005));
    assert!(a.abs() < RK4_ENERGY_TOL, "{a}");
    assert!(
        a.abs() / b.abs() > 10.0,
        "residual {a} -> {b} on halving dt: not fourth order"
    );
}

#[test]
fn escape_from_the_unstable_equilibrium() {
    let s = preset("unstable_equilibrium");
    let kpo = s.controller.kp_ori;
    let r = run(&s);
    let v0 = r.series[0].lyapunov;
    // Near {-1, 0}: V just below V_ss = 8 k_pO (53)-(54). With eta~_i = -cos(0.025):
    // V = 2 k_pO sum (1 - eta~_i) = 4 k_pO (1 + cos 0.025).
    let expected = 4.0 * kpo * (1.0 + (0.025f64).cos());
    assert!(
        (v0 - expected).abs() < 1e-9 * kpo,
        "V(0) = {v0}, expected {expected}"
    );
    assert!(v0 < 8.0 * kpo);
    assert!(
        r.summary.max_lyapunov_increase < 1e-10,
        "V must decrease all the way (tracked signs keep tau continuous)"
    );
    let f = &r.summary.final_state;
    assert!(
        f.lyapunov < 1e-6,
        "must reach the stable equilibrium, V = {}",
        f.lyapunov
    );
    assert_close("errors vanish", &flat(&f.ee_errors), &[0.0; 12], 1e-6, 0.0);
    // The same start on the shortest branch never goes near 8 k_pO.
    let mut short = s.clone();
    short.sim.quaternion_branch = QuaternionBranch::Shortest;
    let rs = Simulation::new(&short)
        .unwrap()
        .run(&mut coopsim_sim::NoObserver)
        .unwrap();
    assert!(rs.series[0].lyapunov < 0.1 * kpo);
}

#[test]
fn rk4_is_fourth_order_and_the_cheaper_schemes_have_their_orders() {
    // Transient of the inconsistent preset over 0.2 s; reference at dt = 0.125 ms.
    let final_q = |dt: f64, integrator: Integrator| {
        let mut s = preset("inconsistent_pd");
        s.sim.duration = 0.2;
        s.sim.record_dt = 0.2;
        s.sim.dt = dt;
        s.sim.integrator = integrator;
        nalgebra::SVector::<f64, 12>::from_column_slice(&run(&s).summary.final_state.q)
    };
    let reference = final_q(0.000125, Integrator::Rk4);
    for (integrator, order, dts) in [
        (Integrator::Rk4, 4.0, [0.004, 0.002]),
        (Integrator::Heun, 2.0, [0.001, 0.0005]),
        (Integrator::SemiImplicitEuler, 1.0, [0.001, 0.0005]),
    ] {
        let e1 = (final_q(dts[0], integrator) - reference).norm();
        let e2 = (final_q(dts[1], integrator) - reference).norm();
        let ratio = e1 / e2;
        let expected = 2f64.powf(order);
        assert!(
            ratio > expected * 0.75 && ratio < expected * 1.25,
            "{integrator:?}: halving dt cut the error by {ratio:.2}, expected about {expected}"
        );
    }
}

/// A redundant pair (Panda + UR5) with virtual sticks r_i != 0 and inconsistent
/// set-points: no closed form; the task-space Newton prediction (SPEC §9: task-space
/// quantities only) against the simulated steady state.
#[test]
fn redundant_general_grasp_matches_the_task_space_prediction() {
    let mut s = preset("panda_ur5");
    const STICK: f64 = 0.08;
    for (i, arm) in s.arms.iter_mut().enumerate() {
        let q = &arm.tool.orientation;
        let r = coopsim_sim::dynamics::spatial::quat_to_matrix(
            &coopsim_sim::dynamics::spatial::Quat::new(q.w, q.x, q.y, q.z),
        );
        let g = r.transpose() * coopsim_sim::dynamics::spatial::Vec3::new(0.0, 0.0, -STICK);
        arm.tool.position[2] -= STICK;
        s.object.grasps[i].position = [g.x, g.y, g.z];
    }
    // The consistent relative position for these sticks, plus the preset's inconsistency.
    let sim = Simulation::new(&s).unwrap();
    let (g0, g1) = (sim.model.grasps[0].pos, sim.model.grasps[1].pos);
    let q_ad = s.setpoint.q_ad;
    let r_ad = coopsim_sim::dynamics::spatial::quat_to_matrix(
        &coopsim_sim::dynamics::spatial::Quat::new(q_ad.w, q_ad.x, q_ad.y, q_ad.z),
    );
    let consistent = r_ad * (g1 - g0);
    for k in 0..3 {
        s.setpoint.p_rd[k] += consistent[k];
    }
    s.sim.duration = 12.0;
    s.sim.record_dt = 0.1;
    let r = run(&s);
    let p = r.summary.prediction.as_ref().expect("a prediction");
    assert_eq!(p.method, PredictionMethod::NumericalTaskSpace);
    assert!(
        p.q.is_none(),
        "a redundant arm's joint configuration is not predicted"
    );
    let f = &r.summary.final_state;
    assert_close(
        "e vs task-space prediction",
        &flat(&f.ee_errors),
        &flat(&p.ee_errors),
        STEADY_E_TOL,
        0.0,
    );
    assert_close(
        "h_int vs task-space prediction",
        &f.h_int,
        &p.h_int,
        STEADY_H_TOL,
        0.0,
    );
    assert!(
        p.h_int.iter().any(|v| v.abs() > 1.0),
        "the inconsistency must squeeze the object: {:?}",
        p.h_int
    );
}

/// Regression (hardening issue, item 13): joint limits were read and ignored. Leaving them
/// is reported (never enforced), with the joint, the time and how far.
#[test]
fn leaving_a_joint_range_is_reported_with_joint_and_time() {
    // The escape from {-1, 0} turns the PUMA wrists by almost a full turn.
    let r = run(&preset("unstable_equilibrium"));
    let w: Vec<&String> = r
        .warnings
        .iter()
        .filter(|w| w.contains("left its range"))
        .collect();
    assert_eq!(w.len(), 2, "{:?}", r.warnings);
    assert!(
        w[0].starts_with(
            "arm 1 joint \"joint6\" left its range [-4.642575810304916, 4.642575810304916] at t = "
        ),
        "{}",
        w[0]
    );
    // A run that stays inside has none.
    assert!(
        !run(&preset("inconsistent_pd"))
            .warnings
            .iter()
            .any(|w| w.contains("range")),
    );
}

/// Hardening issue, item 14: at theta_rd = pi (eta_rd = 0) Q_rd and -Q_rd are the same
/// rotation but give different set-points (the half rotation of (18) turns either way).
/// The branch is the one given: the vector part's sign is kept, and both set-points are
/// consistent with Q_rd (Q_2d = Q_1d * Q_rd, up to sign).
#[test]
fn q_rd_at_pi_keeps_the_given_sign() {
    use coopsim_sim::control::taskspace::CooperativeSetpoints;
    use coopsim_sim::dynamics::spatial::*;
    let q_ad = Quat::new(1.0, 0.0, 0.0, 0.0);
    let plus = CooperativeSetpoints::new(
        Vec3::zeros(),
        q_ad,
        Vec3::zeros(),
        Quat::new(0.0, 0.0, 0.0, 1.0),
    );
    let minus = CooperativeSetpoints::new(
        Vec3::zeros(),
        q_ad,
        Vec3::zeros(),
        Quat::new(0.0, 0.0, 0.0, -1.0),
    );
    assert_eq!(plus.q_rd.k, 1.0);
    assert_eq!(minus.q_rd.k, -1.0);
    let (a, b) = (plus.end_effectors(), minus.end_effectors());
    // Q_1d is a quarter turn about -z for +Q_rd and about +z for -Q_rd.
    let s = std::f64::consts::FRAC_1_SQRT_2;
    assert_close("Q_1d(+)", &[a.q_d[0].w, a.q_d[0].k], &[s, -s], 1e-15, 0.0);
    assert_close("Q_1d(-)", &[b.q_d[0].w, b.q_d[0].k], &[s, s], 1e-15, 0.0);
    for e in [a, b] {
        let rel = positive_scalar(e.q_d[0].conjugate() * e.q_d[1]);
        assert!(
            (rel.k.abs() - 1.0).abs() < 1e-15 && rel.w.abs() < 1e-15,
            "{rel:?}"
        );
    }
}
