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
