//! The browser binding, run in Chromium by wasm-bindgen-test:
//! `CHROMEDRIVER=/usr/bin/chromedriver cargo test -p coopsim-sim --target wasm32-unknown-unknown`.
#![cfg(target_arch = "wasm32")]

use coopsim_sim::wasm;
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

/// The agreement bounds for the reference runs: internal wrenches [N, N m] and
/// errors [m, rad].
const H_INT_TOL: f64 = 1e-6;
const ERROR_TOL: f64 = 1e-9;

fn numbers(v: &serde_json::Value) -> Vec<f64> {
    match v {
        serde_json::Value::Array(a) => a.iter().flat_map(numbers).collect(),
        x => vec![x.as_f64().unwrap()],
    }
}

fn close(what: &str, got: &serde_json::Value, want: &serde_json::Value, tol: f64) {
    let (g, w) = (numbers(got), numbers(want));
    assert_eq!(g.len(), w.len(), "{what}");
    for (a, b) in g.iter().zip(&w) {
        assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (tolerance {tol})");
    }
}

#[wasm_bindgen_test]
fn reference_scenario_reproduced_in_the_browser() {
    let fixture: serde_json::Value = serde_json::from_str(include_str!(
        "../../tests/fixtures/dev2_inconsistent_pd.json"
    ))
    .unwrap();
    let progress = js_sys::Function::new_no_args("return true;");
    let text = wasm::run(&fixture["scenario"].to_string(), &progress).unwrap();
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    let (got, want) = (&r["summary"]["final"], &fixture["expected"]["final"]);
    close("h_int", &got["h_int"], &want["h_int"], H_INT_TOL);
    close(
        "ee_errors",
        &got["ee_errors"],
        &want["ee_errors"],
        ERROR_TOL,
    );
    close(
        "abs_pos_err",
        &got["abs_pos_err"],
        &want["abs_pos_err"],
        ERROR_TOL,
    );
    close(
        "rel_pos_err",
        &got["rel_pos_err"],
        &want["rel_pos_err"],
        ERROR_TOL,
    );
    close("q", &got["q"], &want["q"], ERROR_TOL);
    // The result view reads the same series.
    let view = wasm::ResultView::new(&text).unwrap();
    assert_eq!(view.samples(), r["series"].as_array().unwrap().len());
    assert_eq!(view.state(0).len(), 19);
}

#[wasm_bindgen_test]
fn progress_callback_can_cancel() {
    let mut s: serde_json::Value = serde_json::from_str(&wasm::presets()).unwrap();
    let scenario = s[0]["scenario"].take().to_string();
    // Returning false from the progress callback stops the run with an error...
    let stop = js_sys::Function::new_with_args("t, d", "return t < 0.5 * d;");
    assert!(wasm::run(&scenario, &stop).is_err());
    // ...and returning true lets it finish.
    let go = js_sys::Function::new_no_args("return true;");
    assert!(wasm::run(&scenario, &go).is_ok());
}

#[wasm_bindgen_test]
fn validate_names_the_field() {
    let mut s: serde_json::Value = serde_json::from_str(&wasm::presets()).unwrap();
    let mut scenario = s[0]["scenario"].take();
    assert_eq!(wasm::validate(&scenario.to_string()), "[]");
    scenario["controller"]["sigma"][2] = serde_json::json!(2.0);
    let errors: serde_json::Value =
        serde_json::from_str(&wasm::validate(&scenario.to_string())).unwrap();
    assert_eq!(errors[0]["field"], "/controller/sigma/2");
    assert!(errors[0]["problem"].as_str().unwrap().contains("[0, 1]"));
}
