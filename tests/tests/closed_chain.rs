//! The closed-chain dynamics (8), (9), (12): the KKT solve against explicit matrices,
//! the algebraic force loop, passive energy conservation, drift control, singular arms;
//! for the PUMA pair and for URDF arms (two Pandas, a Panda with a UR5).

use coopsim_api::{ControlLaw, StabilizationSpec};
use coopsim_sim::Simulation;
use coopsim_sim::dynamics::chain::*;
use coopsim_sim::dynamics::spatial::*;
use coopsim_tests::*;
use nalgebra::DVector;

/// Two solves with one factor differ by rounding of about cond * eps of the largest
/// acceleration, whatever its scale: the qdd of a shifted torque is compared within this
/// fraction of max |qdd| (on top of [`KKT_TOL`]). The general-grasp state reaches
/// 1.1e3 rad/s^2, where the largest measured difference is 1.1e-10 (1e-13 of max |qdd|,
/// about 475 ulp of it) with the 6 x 6 Schur complement and 4.7e-11 with the former
/// 12 x 12 one; 1e-12 leaves a factor 10 for other arms and states.
const SHIFT_REL_TOL: f64 = 1e-12;

/// Presets of every arm pair, with the steps into their transient.
const PAIRS: [(&str, usize); 4] = [
    ("inconsistent_pd", 50),
    ("general_grasp", 120),
    ("panda_pair", 80),
    ("panda_ur5", 80),
];

#[test]
fn kkt_solution_satisfies_every_block_equation() {
    for (name, steps) in PAIRS {
        let (sim, q, qd) = moving_state(name, steps);
        assert!(qd.norm() > 1e-3, "{name}: the state must be moving");
        let mut model = sim.model.clone();
        for arm in &mut model.arms {
            arm.friction = JVec::repeat(0.7);
        }
        let tau = ChainVec::from_fn(|i, _| {
            if i < model.dofs() {
                ((i * 7 % 5) as f64 - 2.0) * 3.0
            } else {
                0.0
            }
        });
        check_kkt(&model, &q, &qd, &tau);
    }
}

#[test]
fn internal_torques_shift_h_by_exactly_v_x_and_do_not_move_anything() {
    // The basis of the exact algebraic force loop and of "Sigma, K_f change only h_int",
    // for 6 + 6 joints and for a redundant 7 + 6 pair.
    for name in ["general_grasp", "panda_ur5"] {
        let (sim, q, qd) = moving_state(name, 80);
        let mut data = ChainData::default();
        update_positions(&sim.model, &q, &mut data);
        update_dynamics(&sim.model, &qd, &mut data);
        let f = ChainFactor::new(&sim.model, &qd, &data).unwrap();
        let tau = ChainVec::from_fn(|i, _| {
            if i < sim.model.dofs() {
                (i as f64 - 5.0) * 1.5
            } else {
                0.0
            }
        });
        let base = f.solve(&data, &tau);
        let qdd_tol = KKT_TOL + SHIFT_REL_TOL * base.qdd.amax();
        for k in 0..6 {
            let mut x = Vec6::zeros();
            x[k] = 3.0;
            let shifted = f.solve(&data, &(tau + data.j_t(&data.grasp.v(&x))));
            assert_close(
                &format!("{name}: qdd, x = e_{k}"),
                shifted.qdd.as_slice(),
                base.qdd.as_slice(),
                qdd_tol,
                0.0,
            );
            let dh = shifted.h - base.h;
            assert_close(
                &format!("{name}: h - h0 = V x, x = e_{k}"),
                dh.as_slice(),
                data.grasp.v(&x).as_slice(),
                KKT_TOL,
                0.0,
            );
        }
    }
}

/// A consistent joint velocity: arm 1 moves with qd1, arm 2 follows the object (least
/// squares for a redundant arm 2).
fn consistent_qd(sim: &Simulation, qd1: &[f64]) -> [Vec<f64>; 2] {
    let mut data = ChainData::default();
    update_positions(&sim.model, &sim.x0.q, &mut data);
    let j1 = arm_jacobian(&data, &sim.model, 0) * DVector::from_column_slice(qd1);
    let v_o = data
        .grasp
        .g_inv_t(0, &Vec6::from_column_slice(j1.as_slice()));
    let v2 = data.grasp.g_t(1, &v_o);
    let j2 = arm_jacobian(&data, &sim.model, 1);
    let jjt = &j2 * j2.transpose();
    let qd2 = j2.transpose()
        * jjt
            .lu()
            .solve(&DVector::from_column_slice(v2.as_slice()))
            .unwrap();
    [qd1.to_vec(), qd2.as_slice().to_vec()]
}

fn passive(
    name: &str,
    dt: f64,
    gravity: bool,
    qd1: &[f64],
    stabilization: Option<StabilizationSpec>,
) -> coopsim_api::SimResult {
    let mut s = preset(name);
    s.controller.law = ControlLaw::ZeroTorque;
    s.sim.duration = 1.0;
    s.sim.dt = dt;
    if !gravity {
        s.sim.gravity = Some([0.0; 3]);
    }
    s.sim.stabilization = stabilization;
    for arm in &mut s.arms {
        let n = arm.q0.as_ref().unwrap().len();
        arm.friction = Some(vec![0.0; n]);
    }
    let sim0 = Simulation::new(&s).unwrap();
    let qd = consistent_qd(&sim0, qd1);
    for i in 0..2 {
        s.arms[i].qd0 = Some(qd[i].clone());
    }
    run(&s)
}

/// RK4 at 1 ms over 1 s of passive motion: the relative energy error stays below this.
const PASSIVE_ENERGY_TOL: f64 = 1e-7;

#[test]
fn energy_is_conserved_with_zero_torque_and_no_friction() {
    let puma_fast = [0.3, -0.2, 0.25, 0.5, -0.4, 0.6];
    let puma_slow = [0.1, 0.1, -0.1, 0.2, 0.0, -0.3];
    let panda = [0.2, -0.1, 0.15, 0.3, -0.2, 0.4, 0.1];
    // The Panda + UR5 chain falls faster than the PUMAs (its energy error at 1 ms is 3e-7,
    // shrinking 15x per halving of dt: RK4's fourth order): it runs at 0.5 ms.
    for (name, dt, gravity, qd1) in [
        ("consistent", 0.001, false, &puma_fast[..]),
        ("consistent", 0.001, true, &[0.0; 6][..]),
        ("consistent", 0.001, true, &puma_slow[..]),
        ("panda_pair", 0.001, false, &panda[..]),
        ("panda_ur5", 0.0005, true, &panda[..]),
    ] {
        let r = passive(name, dt, gravity, qd1, None);
        let e = &r.summary.energy;
        let moved = r
            .series
            .iter()
            .map(|s| {
                let d: f64 =
                    s.q.iter()
                        .zip(&r.series[0].q)
                        .map(|(a, b)| (a - b).abs())
                        .sum();
                d
            })
            .fold(0.0, f64::max);
        assert!(
            moved > 0.05,
            "{name}: the passive chain must move (gravity {gravity}): {moved}"
        );
        // No law damps: the zero-torque law's K_d is not applied, so none is dissipated
        // (the report once integrated qd^T K_d qd for it all the same).
        assert_eq!(
            e.damping_dissipated, 0.0,
            "{name}: damping of a zero-torque run"
        );
        let scale = e.initial_total.abs().max(1.0);
        let rel = (e.final_total - e.initial_total).abs() / scale;
        assert!(
            rel < PASSIVE_ENERGY_TOL,
            "{name}, gravity {gravity}: energy {} -> {} (rel {rel:e})",
            e.initial_total,
            e.final_total
        );
        assert_eq!(e.actuator_work, 0.0);
    }
}

#[test]
fn constraint_drift_stays_bounded_and_projection_removes_it() {
    let qd1 = [0.3, -0.2, 0.25, 0.5, -0.4, 0.6];
    let plain = passive(
        "consistent",
        0.001,
        true,
        &qd1,
        Some(StabilizationSpec {
            baumgarte_rate: 0.0,
            projection: false,
        }),
    );
    let baum = passive("consistent", 0.001, true, &qd1, None);
    let proj = passive(
        "consistent",
        0.001,
        true,
        &qd1,
        Some(StabilizationSpec {
            baumgarte_rate: 0.0,
            projection: true,
        }),
    );
    let last = |r: &coopsim_api::SimResult| r.series.last().unwrap().constraint_drift;
    let (p, b) = (
        plain.summary.max_constraint_drift,
        baum.summary.max_constraint_drift,
    );
    // Fast passive motion (about 1 rad/s): RK4 at 1 ms lets the grasp drift by ~1e-7 over
    // 1 s; Baumgarte (omega = 20/s) keeps it several times smaller; projection to 1e-16.
    assert!(
        p.position < PASSIVE_DRIFT_BOUND && p.orientation < PASSIVE_DRIFT_BOUND,
        "{p:?}"
    );
    assert!(
        b.position < p.position / 2.0 && b.orientation < p.orientation / 2.0,
        "{b:?} vs {p:?}"
    );
    assert!(
        last(&proj).position < 1e-13 && last(&proj).orientation < 1e-13,
        "{:?}",
        last(&proj)
    );
}

/// Upper bound of the grasp drift in 1 s of fast passive motion without stabilisation
/// (measured 1.7e-7 m, 6.5e-7 rad).
const PASSIVE_DRIFT_BOUND: f64 = 1e-6;

#[test]
fn controlled_runs_keep_the_drift_at_the_initial_rounding_level() {
    // The reference q0 (12 digits) violates the grasp by ~1e-11; Baumgarte holds it there.
    for name in [
        "inconsistent_pd",
        "general_grasp",
        "unstable_equilibrium",
        "panda_pair",
        "panda_ur5",
    ] {
        let d = run(&preset(name)).summary.max_constraint_drift;
        assert!(d.position < 1e-10 && d.orientation < 1e-10, "{name}: {d:?}");
    }
}

#[test]
fn the_chain_solve_stays_valid_at_a_single_arm_singularity() {
    // Arm 1 at a wrist singularity (q5 = 0: joint axes 4 and 6 align); the KKT solve
    // must not need J^-1.
    let (sim, mut q, qd) = moving_state("inconsistent_pd", 10);
    q[4] = 0.0;
    let mut data = ChainData::default();
    update_positions(&sim.model, &q, &mut data);
    let sv = data.kin[0].jacobian.singular_values();
    assert!(
        sv.min() < 1e-12 * sv.max(),
        "arm 1 must be singular: {sv:?}"
    );
    check_kkt(&sim.model, &q, &qd, &ChainVec::from_element(1.0));
}

/// Regression (hardening issue, item 15): a failed projection returned silently.
#[test]
fn a_failed_projection_is_reported() {
    let (sim, mut q, mut qd) = moving_state("inconsistent_pd", 5);
    let mut model = sim.model.clone();
    // Arm 2 without any mass: its M, and so the projection, is singular.
    for b in &mut model.arms[1].bodies {
        b.mass = 0.0;
        b.inertia = Mat3::zeros();
    }
    q[8] += 1e-3;
    let mut data = ChainData::default();
    assert_eq!(
        project(&model, &mut q, &mut qd, &mut data),
        Err(ProjectionFailed)
    );
    // And with the real model it succeeds, removing the drift.
    let (sim, mut q, mut qd) = moving_state("inconsistent_pd", 5);
    q[8] += 1e-3;
    assert_eq!(project(&sim.model, &mut q, &mut qd, &mut data), Ok(()));
    assert!(data.drift.norm() < 1e-12, "{:?}", data.drift);
}

/// Issue 9, item 15: a diverging run ends with the last time at which the state was
/// finite (not `t: NaN`) and names the quantity that failed first. The sampled force
/// loop with K_f > I (preset `force_feedback_sampled_unstable`) diverges within 60 s.
#[test]
fn a_diverging_run_reports_its_last_finite_time_and_the_quantity() {
    let mut s = coopsim_tests::preset("force_feedback_sampled_unstable");
    s.sim.duration = 60.0;
    let sim = coopsim_sim::Simulation::new(&s).unwrap();
    match sim.run(&mut coopsim_sim::NoObserver) {
        Err(coopsim_sim::sim::closed_loop::SimError::Diverged { t, what }) => {
            assert!(t.is_finite() && t > 0.0 && t < 60.0, "t = {t}");
            assert!(
                // e.g. "the contact wrenches are not finite"
                what.starts_with("the ") && what.contains("finite"),
                "the quantity is not named: {what:?}"
            );
        }
        other => panic!("expected a divergence, got {other:?}"),
    }
}
