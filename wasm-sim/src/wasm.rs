//! The browser binding (wasm32 only): the same v1 JSON in and out as the CLI and the
//! server. JavaScript sees `presets()`, `validate(json)`, `run(json, progress)`,
//! `robots()`, `inspect_urdf(text)` and `urdf_chain(...)` (the built-in robots, a URDF's
//! link tree for the base/tip pickers, and the joints of the chain picked from it),
//! `ResultView` (plots on a canvas, with a time cursor) and `Skeleton` (joint points and
//! tool frames of any two chains, for the 3D view, and the initial configuration used).
//! Nothing here panics on what JavaScript passes in: bad input is an error value.

use crate::dynamics::arm::{ArmKinematics, forward_kinematics};
use crate::dynamics::chain::{ChainData, update_positions};
use crate::dynamics::spatial::{Frame, jvec, positive_scalar};
use crate::model::builtin;
use crate::model::urdf::{ChainError, ChainSpec, UrdfRobot};
use crate::plot::{PlotKind, draw_run, draw_sweep};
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
    serde_json::to_string(&list).unwrap_or_else(|_| "[]".into())
}

/// The built-in robots as JSON: `[{name, kind, n, base_link, tip_link, joints, license}]`
/// (`kind` is `dh` or `urdf`; `license` is where the page serves the URDF's license text,
/// copied there by `scripts/build-web.sh`, so the module does not carry it).
#[wasm_bindgen]
pub fn robots() -> String {
    let mut out = vec![serde_json::json!({
        "name": "puma560", "kind": "dh", "n": 6, "title": "PUMA 560 (DH, Corke's parameters)",
    })];
    for (b, title) in [
        (builtin::PANDA, "Franka Emika Panda (URDF, 7 joints)"),
        (builtin::UR5, "Universal Robots UR5 (URDF, 6 joints)"),
    ] {
        out.push(serde_json::json!({
            "name": b.name, "kind": "urdf", "n": b.ready.len(), "title": title,
            "base_link": b.base_link, "tip_link": b.tip_link,
            "locked_joints": b.locked_joints.iter().map(|(k, v)| (k.to_string(), *v)).collect::<std::collections::BTreeMap<_, _>>(),
            "ready": b.ready, "license": format!("pkg/licenses/{}", b.license_file),
        }));
    }
    serde_json::to_string(&out).unwrap_or_else(|_| "[]".into())
}

/// Reads a URDF document for the page's pickers: `{name, roots, links: [{name, parent}],
/// joints: [{name, type, parent, child, limits}]}`, or `{error, line, column}` for a
/// malformed document (`line` and `column` are 1-based, null when the problem has no
/// single place).
#[wasm_bindgen]
pub fn inspect_urdf(text: &str) -> String {
    let value = match UrdfRobot::parse(text) {
        Err(e) => {
            let (line, column) = error_position(text, &e).unzip();
            serde_json::json!({ "error": e, "line": line, "column": column })
        }
        Ok(r) => {
            let links: Vec<serde_json::Value> = r
                .tree()
                .into_iter()
                .map(|(link, parent)| serde_json::json!({"name": link, "parent": parent}))
                .collect();
            let joints: Vec<serde_json::Value> = r
                .joints
                .iter()
                .map(|j| serde_json::json!({"name": j.name, "type": j.kind.name(), "parent": j.parent, "child": j.child, "limits": j.limits}))
                .collect();
            serde_json::json!({"name": r.name, "roots": r.roots(), "links": links, "joints": joints})
        }
    };
    value.to_string()
}

/// Where a URDF error is: the XML parser's position when the document is not well-formed
/// XML, otherwise the first "line L, column C" (or "line L") the message names.
fn error_position(text: &str, message: &str) -> Option<(u32, u32)> {
    let opts = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..roxmltree::ParsingOptions::default()
    };
    if let Err(e) = roxmltree::Document::parse_with_options(text, opts) {
        let p = e.pos();
        return Some((p.row, p.col));
    }
    let number = |s: &str| -> Option<u32> {
        let digits: String = s.chars().take_while(char::is_ascii_digit).collect();
        digits.parse().ok()
    };
    let at = message.find("line ")?;
    let rest = &message[at + 5..];
    let line = number(rest)?;
    let column = rest
        .find(", column ")
        .and_then(|c| number(&rest[c + 9..]))
        .unwrap_or(1);
    Some((line, column))
}

/// The chain `base_link` -> `tip_link` of a URDF document with `locked_joints` (a JSON
/// object `{name: value}`, or empty), as the simulator builds it: `{name, n, joint_names,
/// joint_types, damping, warnings}`, or `{error, field}` where `field` is the model key
/// the problem belongs to (`urdf`, `base_link`, `tip_link`, `locked_joints/<name>`). An
/// empty `base_link` means the URDF's root link.
#[wasm_bindgen]
pub fn urdf_chain(text: &str, base_link: &str, tip_link: &str, locked_joints: &str) -> String {
    let failure = |field: &str, error: String| serde_json::json!({"error": error, "field": field});
    let locked: std::collections::BTreeMap<String, f64> = if locked_joints.trim().is_empty() {
        Default::default()
    } else {
        match serde_json::from_str(locked_joints) {
            Ok(map) => map,
            Err(e) => {
                return failure(
                    "locked_joints",
                    format!("locked joints: expected {{\"joint name\": value, ...}}: {e}"),
                )
                .to_string();
            }
        }
    };
    let robot = match UrdfRobot::parse(text) {
        Ok(r) => r,
        Err(e) => return failure("urdf", e).to_string(),
    };
    let spec = ChainSpec {
        base_link: Some(base_link).filter(|b| !b.is_empty()),
        tip_link,
        locked_joints: &locked,
    };
    let value = match robot.chain(&spec, Frame::IDENTITY, Frame::IDENTITY) {
        Ok(arm) => {
            let m = &arm.model;
            serde_json::json!({
                "name": robot.name,
                "n": m.n,
                "joint_names": m.joint_names,
                "joint_types": m.joints[..m.n].iter().map(|j| j.kind.as_str()).collect::<Vec<_>>(),
                "damping": arm.damping.as_slice()[..m.n].to_vec(),
                "warnings": arm.warnings,
            })
        }
        Err(e) => {
            let (field, message) = match e {
                ChainError::Document(m) => ("urdf".to_string(), m),
                ChainError::BaseLink(m) => ("base_link".to_string(), m),
                ChainError::TipLink(m) => ("tip_link".to_string(), m),
                ChainError::LockedJoint(j, m) => (format!("locked_joints/{j}"), m),
            };
            failure(&field, message)
        }
    };
    value.to_string()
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
    serde_json::to_string(&errors).unwrap_or_else(|_| "[]".into())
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

    /// `[q (n_1 + n_2), object position (3), object orientation w, x, y, z (4)]` of
    /// sample `i`.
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

    /// Joints of each arm, `[n_1, n_2]`.
    pub fn dofs(&self) -> Vec<usize> {
        self.sim.model.n().to_vec()
    }

    /// The initial configuration `[q_1; q_2]` (given, or solved by inverse kinematics).
    pub fn q0(&self) -> Vec<f64> {
        self.sim.x0.q.as_slice()[..self.sim.model.dofs()].to_vec()
    }

    /// The two arms as compiled, JSON `[{model, n, joint_names, joint_types, q0,
    /// q0_source}]` (the `arms` of a result): the initial configuration with joint names,
    /// and whether it was given or solved by inverse kinematics.
    pub fn arms(&self) -> String {
        serde_json::to_string(&self.sim.arms).unwrap_or_else(|_| "[]".into())
    }

    /// The object's pose at t = 0, `[x, y, z, w, qx, qy, qz]` (world, quaternion with
    /// w >= 0): where `object.pose0` would put it.
    pub fn object_pose(&self) -> Vec<f64> {
        let mut data = ChainData::default();
        update_positions(&self.sim.model, &self.sim.x0.q, &mut data);
        let (p, q) = (data.object.pos, positive_scalar(data.object.quat()));
        vec![p.x, p.y, p.z, q.w, q.i, q.j, q.k]
    }

    /// For joint positions `q` (n_1 + n_2): per arm its base, the origin of every body
    /// frame and the tool origin, world [m]: `(n_i + 2) x 3` numbers per arm, arm 1 first.
    pub fn points(&self, q: &[f64]) -> Vec<f64> {
        let mut out = Vec::new();
        for (i, kin) in self.kinematics(q).iter().enumerate() {
            let n = self.sim.model.arms[i].n;
            for f in kin.frames[..=n].iter().chain(std::iter::once(&kin.tool)) {
                out.extend_from_slice(f.pos.as_slice());
            }
        }
        out
    }

    /// The two tool frames at `q`: per arm the origin and the unit x, y, z axes, world:
    /// 12 numbers per arm.
    pub fn tools(&self, q: &[f64]) -> Vec<f64> {
        let mut out = Vec::new();
        for kin in self.kinematics(q) {
            let t: Frame = kin.tool;
            out.extend_from_slice(t.pos.as_slice());
            for c in 0..3 {
                out.extend_from_slice(t.rot.column(c).as_slice());
            }
        }
        out
    }

    fn kinematics(&self, q: &[f64]) -> [ArmKinematics; 2] {
        let m = &self.sim.model;
        std::array::from_fn(|i| {
            let (o, n) = (m.offset(i), m.arms[i].n);
            let qi = jvec(q.get(o..o + n).unwrap_or(&[]));
            let mut kin = ArmKinematics::default();
            forward_kinematics(&m.arms[i], &qi, &mut kin);
            kin
        })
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
