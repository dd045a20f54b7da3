//! The browser binding (wasm32 only): the same v1 JSON in and out as the CLI and the
//! server. JavaScript sees `presets()`, `validate(json)`, `run(json, progress)`,
//! `ResultView` (plots on a canvas, with a time cursor) and `Skeleton` (joint positions
//! for the 3D view).

use crate::plot::{PlotKind, draw_run, draw_sweep};
use crate::robot::{ArmKinematics, forward_kinematics};
use crate::spatial::Vec6;
use crate::{Simulation, presets};
use coopsim_api::{SimResult, SweepResult};
use plotters::prelude::IntoDrawingArea;
use plotters_canvas::CanvasBackend;
use wasm_bindgen::prelude::*;
use web_sys::HtmlCanvasElement;

fn js_err(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

/// The presets as JSON: `[{name, title, description, scenario}]`.
#[wasm_bindgen]
pub fn presets() -> String {
    let list: Vec<serde_json::Value> = presets::presets()
        .into_iter()
        .map(|p| {
            serde_json::json!({
                "name": p.name, "title": p.title, "description": p.description, "scenario": p.scenario
            })
        })
        .collect();
    serde_json::to_string(&list).expect("presets serialise")
}

/// Validates a scenario (structure and the compile-time checks: grasp residual, singular
/// start, ...). Returns `[]` or `[{field, problem}]` as JSON.
#[wasm_bindgen]
pub fn validate(scenario_json: &str) -> String {
    let errors = match coopsim_api::parse_scenario(scenario_json) {
        Err(e) => e.0,
        Ok(s) => match Simulation::new(&s) {
            Err(e) => e.0,
            Ok(_) => Vec::new(),
        },
    };
    serde_json::to_string(&errors).expect("errors serialise")
}

/// Runs a scenario and returns the result JSON (`coopsim-result-v1`).
/// `progress(t, duration)` is called about every 1 % of the run; return `false` to stop.
#[wasm_bindgen]
pub fn run(scenario_json: &str, progress: &js_sys::Function) -> Result<String, JsError> {
    let mut next = 0.0;
    let result = crate::run_json(scenario_json, &mut |t: f64, d: f64| {
        if t < next {
            return true;
        }
        next = t + d / 100.0;
        progress
            .call2(&JsValue::NULL, &JsValue::from_f64(t), &JsValue::from_f64(d))
            .map(|v| v.as_bool() != Some(false))
            .unwrap_or(true)
    });
    let result = result.map_err(js_err)?;
    serde_json::to_string(&result).map_err(js_err)
}

/// A parsed result, drawn as often as the cursor moves without re-parsing.
#[wasm_bindgen]
pub struct ResultView {
    result: SimResult,
}

#[wasm_bindgen]
impl ResultView {
    #[wasm_bindgen(constructor)]
    pub fn new(result_json: &str) -> Result<ResultView, JsError> {
        Ok(ResultView {
            result: serde_json::from_str(result_json).map_err(js_err)?,
        })
    }

    /// Draws `kind` (`abs-errors`, `rel-errors`, `internal-forces`, `lyapunov`) on the
    /// canvas, with a vertical cursor at time `cursor` when given.
    pub fn draw(
        &self,
        canvas: HtmlCanvasElement,
        kind: &str,
        cursor: Option<f64>,
    ) -> Result<(), JsError> {
        let kind = PlotKind::from_slug(kind).ok_or_else(|| js_err(format!("no plot {kind:?}")))?;
        let backend =
            CanvasBackend::with_canvas_object(canvas).ok_or_else(|| js_err("no 2D context"))?;
        draw_run(&backend.into_drawing_area(), &self.result, kind, cursor).map_err(js_err)
    }

    /// Number of recorded samples.
    pub fn samples(&self) -> usize {
        self.result.series.len()
    }

    /// Time of sample `i` [s].
    pub fn time(&self, i: usize) -> f64 {
        self.result.series.get(i).map_or(f64::NAN, |s| s.t)
    }

    /// `[q (12), object position (3), object orientation w, x, y, z (4)]` of sample `i`.
    pub fn state(&self, i: usize) -> Vec<f64> {
        let Some(s) = self.result.series.get(i) else {
            return Vec::new();
        };
        let mut out = s.q.to_vec();
        out.extend_from_slice(&s.object_position);
        out.extend_from_slice(&s.object_orientation);
        out
    }
}

/// Draws a sweep column against a swept parameter (`result_json`: `coopsim-sweep-v1`).
#[wasm_bindgen]
pub fn draw_sweep_plot(
    canvas: HtmlCanvasElement,
    result_json: &str,
    parameter: usize,
    quantity: &str,
) -> Result<(), JsError> {
    let r: SweepResult = serde_json::from_str(result_json).map_err(js_err)?;
    let backend =
        CanvasBackend::with_canvas_object(canvas).ok_or_else(|| js_err("no 2D context"))?;
    draw_sweep(&backend.into_drawing_area(), &r, parameter, quantity).map_err(js_err)
}

/// Joint positions of both arms for the 3D view.
#[wasm_bindgen]
pub struct Skeleton {
    sim: Simulation,
}

#[wasm_bindgen]
impl Skeleton {
    #[wasm_bindgen(constructor)]
    pub fn new(scenario_json: &str) -> Result<Skeleton, JsError> {
        let s = coopsim_api::parse_scenario(scenario_json).map_err(js_err)?;
        Ok(Skeleton {
            sim: Simulation::new(&s).map_err(js_err)?,
        })
    }

    /// For joint positions `q` (12): per arm the base, the six DH frame origins and the
    /// tool origin, world [m]: 2 x 8 points x 3 coordinates.
    pub fn points(&self, q: &[f64]) -> Vec<f64> {
        let mut out = Vec::with_capacity(48);
        for (i, arm) in self.sim.model.arms.iter().enumerate() {
            let qi = Vec6::from_fn(|k, _| q.get(6 * i + k).copied().unwrap_or(0.0));
            let mut kin = ArmKinematics::default();
            forward_kinematics(arm, &qi, &mut kin);
            for f in kin.frames.iter().chain(std::iter::once(&kin.tool)) {
                out.extend_from_slice(f.pos.as_slice());
            }
        }
        out
    }

    /// Half extents of a box drawn for the object [m]: from the grasp points.
    pub fn object_half_extents(&self) -> Vec<f64> {
        let g = &self.sim.model.grasps;
        let d = (g[0].pos - g[1].pos).abs();
        vec![
            (d[0] / 2.0).max(0.05),
            (d[1] / 2.0).max(0.05),
            (d[2] / 2.0).max(0.05),
        ]
    }
}
