//! Grasp algebra (SPEC §4) and cooperative task-space variables (1)-(7), (14)-(19).

use coopsim_sim::control::grasp::Grasp;
use coopsim_sim::control::taskspace::*;
use coopsim_sim::dynamics::spatial::*;
use coopsim_tests::*;

/// Products of O(1) matrices with 12 terms: a few ulps.
const ALGEBRA_TOL: f64 = 1e-14;

#[test]
fn five_grasp_identities_hold_for_general_virtual_sticks() {
    let mut rng = TestRng::new(1);
    for case in 0..50 {
        let r = if case == 0 { 0.0 } else { 0.5 };
        let g = Grasp::new(rng.vec3(r), rng.vec3(r)).matrices();
        let i6 = Mat6::identity();
        let checks: [(&str, Vec<f64>, Vec<f64>); 5] = [
            ("W V = 0", (g.w * g.v).as_slice().to_vec(), vec![0.0; 36]),
            (
                "W W^+ = I",
                (g.w * g.w_pinv).as_slice().to_vec(),
                i6.as_slice().to_vec(),
            ),
            (
                "V^+ V = I",
                (g.v_pinv * g.v).as_slice().to_vec(),
                i6.as_slice().to_vec(),
            ),
            (
                "V^+ W^+ = 0",
                (g.v_pinv * g.w_pinv).as_slice().to_vec(),
                vec![0.0; 36],
            ),
            (
                "W^+ W + V V^+ = I",
                (g.w_pinv * g.w + g.v * g.v_pinv).as_slice().to_vec(),
                Mat12::identity().as_slice().to_vec(),
            ),
        ];
        for (what, a, b) in checks {
            assert_close(&format!("case {case}: {what}"), &a, &b, ALGEBRA_TOL, 0.0);
        }
    }
}

#[test]
fn virtual_stick_case_reduces_to_the_symmetric_formulation() {
    let g = Grasp::new(Vec3::zeros(), Vec3::zeros()).matrices();
    let mut w = Mat6x12::zeros();
    let mut v = Mat12x6::zeros();
    for k in 0..6 {
        w[(k, k)] = 1.0;
        w[(k, 6 + k)] = 1.0;
        v[(k, k)] = 1.0;
        v[(6 + k, k)] = -1.0;
    }
    assert_eq!(g.w, w);
    assert_eq!(g.w_pinv, w.transpose() * 0.5);
    assert_eq!(g.v, v);
    assert_eq!(g.v_pinv, v.transpose() * 0.5);
}

#[test]
fn moore_penrose_pseudoinverse_squeezes_but_our_w_pinv_does_not() {
    // With r_i != 0 the Moore-Penrose inverse maps an external wrench to contact wrenches
    // with internal components (Walker et al. 1989); W^+ of SPEC §4 never does.
    let grasp = Grasp::new(Vec3::new(0.1, 0.0, 0.0), Vec3::new(-0.1, 0.05, 0.0));
    let g = grasp.matrices();
    let mp = (g.w * g.w.transpose()).try_inverse().unwrap();
    let mp = g.w.transpose() * mp;
    let squeeze = (g.v_pinv * mp).norm();
    assert!(
        squeeze > 1e-3,
        "Moore-Penrose should squeeze here, got {squeeze}"
    );
    assert!((g.v_pinv * g.w_pinv).norm() < ALGEBRA_TOL);
}

#[test]
fn matrix_free_products_equal_the_matrices() {
    let mut rng = TestRng::new(2);
    let grasp = Grasp::new(rng.vec3(0.3), rng.vec3(0.3));
    let g = grasp.matrices();
    let h = Vec12::from_fn(|_, _| rng.uniform(-5.0, 5.0));
    let x = Vec6::from_fn(|_, _| rng.uniform(-5.0, 5.0));
    let sigma = Vec6::from_fn(|_, _| rng.uniform(0.0, 1.0));
    assert_close(
        "W h",
        grasp.w(&h).as_slice(),
        (g.w * h).as_slice(),
        ALGEBRA_TOL * 10.0,
        0.0,
    );
    assert_close(
        "V^+ h",
        grasp.v_pinv(&h).as_slice(),
        (g.v_pinv * h).as_slice(),
        ALGEBRA_TOL * 10.0,
        0.0,
    );
    assert_close(
        "W^T x",
        grasp.w_t(&x).as_slice(),
        (g.w.transpose() * x).as_slice(),
        ALGEBRA_TOL * 10.0,
        0.0,
    );
    let filter = g.w_pinv * g.w + g.v * Mat6::from_diagonal(&sigma) * g.v_pinv;
    assert_close(
        "filter",
        grasp.filter(&sigma, &h).as_slice(),
        (filter * h).as_slice(),
        ALGEBRA_TOL * 10.0,
        0.0,
    );
    // Sigma = I reduces (24) to (20).
    assert_close(
        "Sigma = I",
        grasp.filter(&Vec6::repeat(1.0), &h).as_slice(),
        h.as_slice(),
        ALGEBRA_TOL * 10.0,
        0.0,
    );
}

#[test]
fn setpoint_mapping_round_trips_through_the_cooperative_variables() {
    // (14)-(19) followed by (1)-(7) gives back the cooperative set-points, for any
    // relative rotation below pi.
    let mut rng = TestRng::new(3);
    for case in 0..200 {
        let q_rd = positive_scalar(rng.quat());
        if q_rd.w < 1e-3 {
            continue;
        }
        let sp = CooperativeSetpoints::new(rng.vec3(1.0), rng.quat(), rng.vec3(0.5), q_rd);
        let ee = sp.end_effectors();
        let c = cooperative(&ee.p_d[0], &ee.q_d[0], &ee.p_d[1], &ee.q_d[1]).unwrap();
        let tag = |s: &str| format!("case {case} {s}");
        assert_close(
            &tag("p_a"),
            c.p_a.as_slice(),
            sp.p_ad.as_slice(),
            1e-14,
            0.0,
        );
        assert_close(
            &tag("p_r"),
            c.p_r.as_slice(),
            sp.p_rd.as_slice(),
            1e-14,
            0.0,
        );
        assert!(abs_ori_err_angle(&sp.q_ad, &c.q_a) < 1e-7, "{}", tag("Q_a"));
        assert!(rel_ori_err_angle(&c.q_r, &sp.q_rd) < 1e-7, "{}", tag("Q_r"));
        // Q_k is the half rotation: Q_a relates to Q_1 and Q_2 symmetrically.
        let half1 = quat_angle(&(ee.q_d[0].conjugate() * c.q_a));
        let half2 = quat_angle(&(c.q_a.conjugate() * ee.q_d[1]));
        assert!((half1 - half2).abs() < 1e-7, "{}", tag("Q_a halfway"));
    }
}

#[test]
fn relative_rotation_of_pi_is_an_error_not_garbage() {
    let q1 = Quat::identity();
    let q2 = Quat::new(0.0, 0.0, 0.0, 1.0); // pi about z
    let err = cooperative(&Vec3::zeros(), &q1, &Vec3::x(), &q2).unwrap_err();
    assert!((err.relative_angle - std::f64::consts::PI).abs() < 1e-12);
    assert!(err.to_string().contains("undefined"));
    // Just below pi it is defined, and Q_a lies halfway.
    let theta = std::f64::consts::PI - 1e-6;
    let q2 = Quat::new((theta / 2.0).cos(), 0.0, 0.0, (theta / 2.0).sin());
    let c = cooperative(&Vec3::zeros(), &q1, &Vec3::x(), &q2).unwrap();
    assert!((quat_angle(&c.q_a) - theta / 2.0).abs() < 1e-9);
    // Every output in closed form: Q_a = Q_1 Q_k turns by theta/2 about z (4), p_a is the
    // midpoint (1), p_r = p_2 - p_1 (5), Q_r = Q_2 (7, eta_r > 0). The square root near pi
    // (eta_r = 5e-7) keeps about 1e-10 of Q_k.
    const NEAR_PI: f64 = 1e-9;
    assert_close(
        "Q_a",
        &[c.q_a.w, c.q_a.i, c.q_a.j, c.q_a.k],
        &[(theta / 4.0).cos(), 0.0, 0.0, (theta / 4.0).sin()],
        NEAR_PI,
        0.0,
    );
    assert_close("p_a", c.p_a.as_slice(), &[0.5, 0.0, 0.0], 1e-15, 0.0);
    assert_close("p_r", c.p_r.as_slice(), &[1.0, 0.0, 0.0], 1e-15, 0.0);
    assert_close(
        "Q_r",
        &[c.q_r.w, c.q_r.i, c.q_r.j, c.q_r.k],
        &[q2.w, q2.i, q2.j, q2.k],
        1e-15,
        0.0,
    );
}

#[test]
fn error_angles_are_in_zero_pi_and_sign_invariant() {
    let mut rng = TestRng::new(4);
    for _ in 0..100 {
        let (a, b) = (rng.quat(), rng.quat());
        let e = abs_ori_err_angle(&a, &b);
        assert!((0.0..=std::f64::consts::PI).contains(&e));
        assert_eq!(e, abs_ori_err_angle(&-a, &b));
        assert_eq!(e, abs_ori_err_angle(&a, &-b));
        let r = rel_ori_err_angle(&a, &b);
        assert!((0.0..=std::f64::consts::PI).contains(&r));
    }
}

#[test]
fn ee_error_orientation_is_the_base_frame_error_vector() {
    // R_i eps~_i^i (paper, (21)) equals the vector part of Q_id * Q_i^-1 (A.3).
    let mut rng = TestRng::new(5);
    for _ in 0..100 {
        let (qd, q) = (rng.quat(), rng.quat());
        let (e, q_err) = ee_error(&Vec3::zeros(), &qd, &Vec3::zeros(), &q);
        let local = q.conjugate() * qd; // Q~_i^i = Q_i^-1 * Q_id
        let rotated = quat_to_matrix(&q) * local.imag();
        assert_close(
            "R_i eps~_i^i",
            &[e[3], e[4], e[5]],
            rotated.as_slice(),
            1e-14,
            0.0,
        );
        assert!((q_err.w - local.w).abs() < 1e-14);
    }
}
