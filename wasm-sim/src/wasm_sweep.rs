//! The browser's sweep module (wasm32 with the `sweep-module` feature): `run_sweep`, a
//! sweep run in the browser through the batch path. It is a module of its own, which the
//! page's worker loads when it first runs a sweep, because the batch lanes are a second
//! copy of the dynamics (+87 KB compressed) that the page's module (`src/wasm.rs`) does
//! not carry: every visitor downloads that one, few run sweeps in the browser.

use wasm_bindgen::prelude::*;

fn js_err(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

/// Runs a sweep here, as `coopsim sweep` and the job service do: `sweep_json` is the
/// body of a sweep job (`{"sweep": …}`) or its `sweep` object, of at most `max_runs`
/// runs. Runs that share their model advance together in SIMD lanes (the batch path,
/// [`crate::sim::batch::BATCH_LANES`] lanes of simd128), each row equal to its run
/// alone; `lanes` 1 runs every run alone instead (for comparison). Returns the table
/// (`coopsim-sweep-v1`), or an error: `{"problems": [{field, problem}]}` as JSON text
/// for a sweep that does not plan. `progress(done, total)` is called after each run.
#[wasm_bindgen]
pub fn run_sweep(
    sweep_json: &str,
    max_runs: usize,
    lanes: usize,
    progress: &js_sys::Function,
) -> Result<String, JsError> {
    let mut doc: serde_json::Value = serde_json::from_str(sweep_json).map_err(js_err)?;
    let doc = match doc.get_mut("sweep") {
        Some(inner) => inner.take(),
        None => doc,
    };
    let problems =
        |p: Vec<coopsim_api::FieldError>| js_err(serde_json::json!({ "problems": p }).to_string());
    let spec: coopsim_api::SweepSpec = serde_json::from_value(doc)
        .map_err(|e| problems(vec![coopsim_api::FieldError::new("/sweep", e.to_string())]))?;
    let plan = crate::sweep::plan_sweep(&spec, max_runs, crate::sweep::Check::Submission)
        .map_err(|e| problems(e.0))?;
    let total = JsValue::from_f64(plan.len() as f64);
    let lanes = if lanes == 1 {
        1
    } else {
        crate::sim::batch::BATCH_LANES
    };
    let result = crate::sweep::run_plan(&plan, lanes, 1, &|done| {
        let _ = progress.call2(&JsValue::NULL, &JsValue::from_f64(done as f64), &total);
    });
    serde_json::to_string(&result).map_err(js_err)
}
