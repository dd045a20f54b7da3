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
    (sim, x.q, x.qd)
}
