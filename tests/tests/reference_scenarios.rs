//! The reference scenarios (independent closed-chain simulator, RK4 at 1 ms) against their
//! expected final state and the paper's analytic prediction: four PUMA 560 pairs, two
//! Pandas, and a Panda with a UR5 (URDF arms, SPEC §9).

use coopsim_sim::{NoObserver, Simulation};
use coopsim_tests::*;

/// Internal wrenches: the agreement bound for the reference runs [N, N m].
const H_INT_TOL: f64 = 1e-6;
/// End-effector, absolute and relative errors [m, rad].
const ERROR_TOL: f64 = 1e-9;
/// Our prediction against the reference's prediction (printed with 12 digits).
const PREDICTION_TOL: f64 = 1e-8;

fn run_reference(name: &str) -> (coopsim_api::SimResult, serde_json::Value) {
    let fx = fixture_json(name);
    let scenario =
        coopsim_api::scenario_from_value(fx.clone()).expect("reference scenario is valid");
    let sim = Simulation::new(&scenario).expect("reference scenario compiles");
    let result = sim.run(&mut NoObserver).expect("reference scenario runs");
    (result, fx["expected"].clone())
}

fn check_reference(name: &str) {
    let (r, exp) = run_reference(name);
    let f = &r.summary.final_state;
    let ef = &exp["final"];
    let flat = |e: &[[f64; 6]; 2]| e.iter().flatten().copied().collect::<Vec<_>>();
    assert_close(
        &format!("{name} h_int"),
        &f.h_int,
        &f64s(&ef["h_int"]),
        H_INT_TOL,
        0.0,
    );
    assert_close(&format!("{name} h"), &f.h, &f64s(&ef["h"]), H_INT_TOL, 0.0);
    assert_close(
        &format!("{name} h_ext"),
        &f.h_ext,
        &f64s(&ef["h_ext"]),
        H_INT_TOL,
        0.0,
    );
    assert_close(
        &format!("{name} ee_errors"),
        &flat(&f.ee_errors),
        &f64s(&ef["ee_errors"]),
        ERROR_TOL,
        0.0,
    );
    assert_close(
        &format!("{name} abs_pos_err"),
        &f.abs_pos_err,
        &f64s(&ef["abs_pos_err"]),
        ERROR_TOL,
        0.0,
    );
    assert_close(
        &format!("{name} rel_pos_err"),
        &f.rel_pos_err,
        &f64s(&ef["rel_pos_err"]),
        ERROR_TOL,
        0.0,
    );
    assert_close(
        &format!("{name} abs_ori_err_angle"),
        &[f.abs_ori_err_angle],
        &[ef["abs_ori_err_angle"].as_f64().unwrap()],
        ERROR_TOL,
        0.0,
    );
    assert_close(
        &format!("{name} rel_ori_err_angle"),
        &[f.rel_ori_err_angle],
        &[ef["rel_ori_err_angle"].as_f64().unwrap()],
        ERROR_TOL,
        0.0,
    );
    assert_close(&format!("{name} q"), &f.q, &f64s(&ef["q"]), ERROR_TOL, 0.0);
    assert_close(
        &format!("{name} lyapunov"),
        &[f.lyapunov],
        &[ef["lyapunov"].as_f64().unwrap()],
        ERROR_TOL,
        0.0,
    );
    let p = r.summary.prediction.as_ref().expect("a prediction");
    let ep = &exp["prediction"];
    assert_close(
        &format!("{name} prediction ee_errors"),
        &flat(&p.ee_errors),
        &f64s(&ep["ee_errors"]),
        PREDICTION_TOL,
        0.0,
    );
    assert_close(
        &format!("{name} prediction h_int"),
        &p.h_int,
        &f64s(&ep["h_int"]),
        PREDICTION_TOL,
        0.0,
    );
}

#[test]
fn dev1_consistent_pd() {
    check_reference("dev1_consistent_pd.json");
}

#[test]
fn dev2_inconsistent_pd() {
    check_reference("dev2_inconsistent_pd.json");
}

#[test]
fn dev3_inconsistent_filtered() {
    check_reference("dev3_inconsistent_filtered.json");
}

#[test]
fn dev4_force_feedback() {
    check_reference("dev4_force_feedback.json");
}

#[test]
fn dev5_panda_pair() {
    check_reference("dev5_panda_pair.json");
}

#[test]
fn dev6_panda_ur5_inconsistent() {
    check_reference("dev6_panda_ur5_inconsistent.json");
}
