//! Shared helpers of the workspace tests: fixture loading and named tolerances.

use std::path::PathBuf;

/// Path of a file in `tests/fixtures` (copies of `shared/reference`, with their source notes).
pub fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

pub fn fixture_json(name: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(fixture_path(name))
        .unwrap_or_else(|e| panic!("cannot read fixture {name}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("fixture {name} is not JSON: {e}"))
}

pub fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .flat_map(|x| match x {
            serde_json::Value::Array(_) => f64s(x),
            _ => vec![x.as_f64().expect("number")],
        })
        .collect()
}

/// Asserts `|a - b| <= abs_tol + rel_tol |b|` elementwise, with a message naming the quantity.
#[track_caller]
pub fn assert_close(what: &str, actual: &[f64], expected: &[f64], abs_tol: f64, rel_tol: f64) {
    assert_eq!(actual.len(), expected.len(), "{what}: length");
    let mut worst = (0.0f64, 0usize);
    for (i, (a, b)) in actual.iter().zip(expected).enumerate() {
        let err = (a - b).abs();
        let tol = abs_tol + rel_tol * b.abs();
        assert!(
            err <= tol,
            "{what}[{i}]: got {a:e}, expected {b:e}, |diff| = {err:e} > tol {tol:e}\n actual   = {actual:?}\n expected = {expected:?}"
        );
        if err > worst.0 {
            worst = (err, i);
        }
    }
}

/// A deterministic pseudo-random stream for property tests (SplitMix64).
pub struct TestRng(u64);

impl TestRng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64)
    }
    pub fn vec3(&mut self, r: f64) -> coopsim_sim::dynamics::spatial::Vec3 {
        coopsim_sim::dynamics::spatial::Vec3::new(
            self.uniform(-r, r),
            self.uniform(-r, r),
            self.uniform(-r, r),
        )
    }
    /// A random unit quaternion (any sign).
    pub fn quat(&mut self) -> coopsim_sim::dynamics::spatial::Quat {
        loop {
            let q = coopsim_sim::dynamics::spatial::Quat::new(
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
            );
            let n = q.norm();
            if n > 0.1 && n < 1.0 {
                return q / n;
            }
        }
    }
}

/// Runs a scenario to completion.
pub fn run(s: &coopsim_api::Scenario) -> coopsim_api::SimResult {
    coopsim_sim::Simulation::new(s)
        .expect("scenario compiles")
        .run(&mut coopsim_sim::NoObserver)
        .expect("scenario runs")
}

/// The scenario of a built-in preset.
pub fn preset(name: &str) -> coopsim_api::Scenario {
    coopsim_sim::presets::preset(name)
        .expect("preset exists")
        .scenario
}

/// A state in the transient of a preset: moving, with a drift of the order of 1e-12.
pub fn moving_state(
    name: &str,
    steps: usize,
) -> (
    coopsim_sim::Simulation,
    coopsim_sim::dynamics::spatial::ChainVec,
    coopsim_sim::dynamics::spatial::ChainVec,
) {
    let sim = coopsim_sim::Simulation::new(&preset(name)).expect("preset compiles");
    let (q, qd) = moving_state_of(&sim, steps);
    (sim, q, qd)
}

/// [`moving_state`] of a compiled simulation: its state after `steps` steps.
pub fn moving_state_of(
    sim: &coopsim_sim::Simulation,
    steps: usize,
) -> (
    coopsim_sim::dynamics::spatial::ChainVec,
    coopsim_sim::dynamics::spatial::ChainVec,
) {
    let mut data = coopsim_sim::dynamics::chain::ChainData::default();
    let mut cstate = sim.initial_controller_state(&mut data);
    let mut x = sim.x0;
    for n in 0..steps {
        let t = n as f64 * sim.dt;
        let eval = sim
            .evaluate_at(&x, &mut cstate, t, &mut data)
            .expect("preset evaluates");
        x = sim
            .step(&x, &eval, &cstate, t, &mut data)
            .expect("preset steps");
    }
    (x.q, x.qd)
}

/// The KKT equations of the closed chain checked with explicit matrices.
pub mod kkt {
    use super::assert_close;
    use coopsim_sim::dynamics::chain::*;
    use coopsim_sim::dynamics::spatial::*;
    use nalgebra::{DMatrix, DVector};

    /// Residual of the KKT equations for O(10) N wrenches and O(10) rad/s^2 accelerations.
    pub const KKT_TOL: f64 = 1e-10;

    /// Arm `i`'s Jacobian (6 x n_i) as a dense matrix.
    pub fn arm_jacobian(data: &ChainData, model: &ChainModel, i: usize) -> DMatrix<f64> {
        let n = model.arms[i].n;
        DMatrix::from_fn(6, n, |r, c| data.kin[i].jacobian[(r, c)])
    }

    /// Arm `i`'s mass matrix (n_i x n_i) as a dense matrix.
    pub fn arm_mass(data: &ChainData, model: &ChainModel, i: usize) -> DMatrix<f64> {
        let n = model.arms[i].n;
        DMatrix::from_fn(n, n, |r, c| data.mass[i][(r, c)])
    }

    pub fn arm_part_of(model: &ChainModel, v: &ChainVec, i: usize) -> DVector<f64> {
        let (o, n) = (model.offset(i), model.arms[i].n);
        DVector::from_column_slice(&v.as_slice()[o..o + n])
    }

    /// Checks the three block rows of the KKT system (8), (9), (12) at state `(q, qd)` under
    /// torques `tau` with explicitly built matrices, independently of how the solver eliminates
    /// them.
    pub fn check_kkt(model: &ChainModel, q: &ChainVec, qd: &ChainVec, tau: &ChainVec) {
        let mut data = ChainData::default();
        update_positions(model, q, &mut data);
        update_dynamics(model, qd, &mut data);
        let acc = ChainFactor::new(model, qd, &data)
            .unwrap()
            .solve(&data, tau);
        let g = data.grasp.matrices();
        let [h1, h2] = halves(&acc.h);
        // (8): M qdd + C qd + F qd + g = tau - J^T h.
        for (i, h) in [h1, h2].into_iter().enumerate() {
            let n = model.arms[i].n;
            let qdd = arm_part_of(model, &acc.qdd, i);
            let qdi = arm_part_of(model, qd, i);
            let bias = DVector::from_column_slice(&data.bias[i].as_slice()[..n]);
            let friction = DVector::from_column_slice(&model.arms[i].friction.as_slice()[..n]);
            let lhs = arm_mass(&data, model, i) * &qdd + bias + friction.component_mul(&qdi);
            let h = DVector::from_column_slice(h.as_slice());
            let rhs = arm_part_of(model, tau, i) - arm_jacobian(&data, model, i).transpose() * h;
            assert_close(
                &format!("(8) arm {}", i + 1),
                lhs.as_slice(),
                rhs.as_slice(),
                KKT_TOL,
                1e-12,
            );
        }
        // (9): M_o vo' + C_o v_o + g_o = W h.
        let r = data.object.rot;
        let iw = r * model.object.inertia * r.transpose();
        let w = ang(&data.v_o);
        let lhs = vec6(
            &(model.object.mass * lin(&acc.vo_dot) - model.object.mass * model.gravity),
            &(iw * ang(&acc.vo_dot) + w.cross(&(iw * w))),
        );
        assert_close(
            "(9)",
            lhs.as_slice(),
            (g.w * acc.h).as_slice(),
            KKT_TOL,
            1e-12,
        );
        // (12) differentiated: J qdd + Jdot qd = W^T vo' + [w x (w x r_i); 0] (+ stabilisation).
        let rate = model.stabilization.baumgarte_rate;
        for i in 0..2 {
            let a = arm_jacobian(&data, model, i) * arm_part_of(model, &acc.qdd, i);
            let a_tool = Vec6::from_column_slice(a.as_slice()) + data.jdot_qd[i];
            let mut a_rigid = data.grasp.g_t(i, &acc.vo_dot)
                + vec6(&w.cross(&w.cross(&data.grasp.r[i])), &Vec3::zeros());
            if i == 1 {
                a_rigid -= data.drift_rate * (2.0 * rate) + data.drift * (rate * rate);
            }
            assert_close(
                &format!("(12)'' arm {}", i + 1),
                a_tool.as_slice(),
                a_rigid.as_slice(),
                KKT_TOL,
                1e-12,
            );
        }
    }
}

pub use kkt::*;
