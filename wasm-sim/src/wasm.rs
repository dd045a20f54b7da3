//! The browser binding (wasm32 only): the same v1 JSON in and out as the CLI and the
//! server. JavaScript sees `presets()`, `validate(json)`, `run(json, progress)`,
//! `robots()`, `inspect_urdf(text)` and `urdf_chain(...)` (the built-in robots, a URDF's
//! link tree for the base/tip pickers, and the joints of the chain picked from it),
//! `ResultView` (plots on a canvas, with a time cursor) and `Skeleton` (joint points and
//! tool frames of any two chains, for the 3D view, and the initial configuration used).
//! Nothing here panics on what JavaScript passes in: bad input is an error value.

use crate::dynamics::arm::{ArmKinematics, body_frames, forward_kinematics};
use crate::dynamics::chain::{ChainData, update_positions};
use crate::dynamics::spatial::{Frame, jvec, positive_scalar};
use crate::labs;
use crate::model::builtin;
use crate::model::urdf::{ChainError, ChainSpec, UrdfRobot};
use crate::plot::{PlotKind, draw_run, draw_sweep};
use crate::{Simulation, presets};
use coopsim_api::{AnswerValue, Lab, SimResult, SweepResult, Verdict};
use plotters::coord::Shift;
use plotters::prelude::{
    BLACK, DrawingArea, DrawingBackend, IntoDrawingArea, IntoFont, SVGBackend, WHITE,
};
use plotters_canvas::CanvasBackend;
use std::sync::OnceLock;
use wasm_bindgen::prelude::*;
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement};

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
        let m = &self.sim.model;
        for (i, kin) in self.kinematics(q).iter().enumerate() {
            let (o, n) = (m.offset(i), m.arms[i].n);
            let frames = body_frames(&m.arms[i], &jvec(q.get(o..o + n).unwrap_or(&[])));
            for f in frames[..=n].iter().chain(std::iter::once(&kin.tool)) {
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

// ---------- teaching labs ----------

/// The shipped labs (`labs::LAB_FILES`) with their JSON text, parsed once per module
/// instance. Plain serde here, not `labs::parse`: the shipped labs are validated by the
/// tests (tests/tests/labs.rs), and the browser's module stays smaller without the
/// field-path parser and the validation's compiles of every step.
fn shipped_labs() -> &'static [(Lab, &'static str)] {
    static LABS: OnceLock<Vec<(Lab, &'static str)>> = OnceLock::new();
    LABS.get_or_init(|| {
        labs::LAB_FILES
            .iter()
            .filter_map(|t| Some((serde_json::from_str(t).ok()?, *t)))
            .collect()
    })
}

fn find_lab(id: &str) -> Result<&'static (Lab, &'static str), JsError> {
    shipped_labs()
        .iter()
        .find(|(l, _)| l.id == id)
        .ok_or_else(|| js_err(format!("no lab {id:?}")))
}

/// A seed as JavaScript passes it: decimal text (a u64 does not fit a JS number).
fn parse_seed(seed: &str) -> Result<u64, JsError> {
    seed.trim().parse::<u64>().map_err(|_| {
        js_err(format!(
            "a seed is a whole number from 0 to {}, got {seed:?}",
            u64::MAX
        ))
    })
}

/// `value` (a serialized variant or answers) with its `seed` as decimal text.
fn seed_as_text(value: serde_json::Value, seed: u64) -> String {
    let mut value = value;
    if let Some(o) = value.as_object_mut() {
        o.insert("seed".into(), serde_json::Value::String(seed.to_string()));
    }
    value.to_string()
}

/// The shipped labs, in teaching order, as JSON: `[{id, title, minutes, equations,
/// steps, questions}]` (`steps` and `questions` are counts).
#[wasm_bindgen]
pub fn labs_list() -> String {
    let list: Vec<serde_json::Value> = shipped_labs()
        .iter()
        .map(|(l, _)| {
            serde_json::json!({
                "id": l.id, "title": l.title, "minutes": l.minutes, "equations": l.equations,
                "steps": l.steps.len(), "questions": l.questions.len(),
            })
        })
        .collect();
    serde_json::to_string(&list).unwrap_or_else(|_| "[]".into())
}

/// One lab (format `coopsim-lab-v1`) as JSON: the shipped file's text.
#[wasm_bindgen]
pub fn lab_json(id: &str) -> Result<String, JsError> {
    Ok(find_lab(id)?.1.to_string())
}

/// The seed of a student id (FNV-1a of the trimmed id), as decimal text.
#[wasm_bindgen]
pub fn lab_seed(student: &str) -> String {
    labs::seed_of(student).to_string()
}

/// A student's variant of lab `id` (`coopsim_api::LabVariant` as JSON, its `seed` as
/// decimal text): from the student id when it is not blank, otherwise the seed `seed`
/// (decimal text; 0 is the reference variant). `steps[k]` is step k+1's scenario.
#[wasm_bindgen]
pub fn lab_variant(id: &str, student: &str, seed: &str) -> Result<String, JsError> {
    let lab = &find_lab(id)?.0;
    let student = Some(labs::student_id(student)).filter(|s| !s.is_empty());
    let seed = match student {
        Some(s) => labs::seed_of(s),
        None => parse_seed(seed)?,
    };
    let v = labs::variant(lab, seed, student).map_err(js_err)?;
    Ok(seed_as_text(
        serde_json::to_value(&v).map_err(js_err)?,
        seed,
    ))
}

/// The answers of the variant `seed` (decimal text) of lab `id`: runs the steps the
/// questions need. `progress(fraction, step)` is called about every 1 % of the whole
/// (`step` is the lab step running, from 1); return `false` to stop. Returns
/// `coopsim_api::LabAnswers` as JSON with its `seed` as decimal text. Slow (seconds):
/// call it in a Web Worker.
#[wasm_bindgen]
pub fn lab_answers(id: &str, seed: &str, progress: &js_sys::Function) -> Result<String, JsError> {
    let lab = &find_lab(id)?.0;
    let seed = parse_seed(seed)?;
    let v = labs::variant(lab, seed, None).map_err(js_err)?;
    let steps = labs::steps_needed(lab);
    let total = steps.len().max(1) as f64;
    let (mut k, mut last_t, mut next) = (0usize, f64::NEG_INFINITY, 0.0);
    // Each step's run reports t from 0 to its duration: t going back is the next step.
    let mut observer = |t: f64, d: f64| {
        if t < last_t {
            k += 1;
        }
        last_t = t;
        let within = if d > 0.0 {
            (t / d).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let f = ((k as f64 + within) / total).min(1.0);
        if f < next {
            return true;
        }
        next = f + 0.01;
        let step = steps.get(k).copied().unwrap_or(0) as f64;
        progress
            .call2(
                &JsValue::NULL,
                &JsValue::from_f64(f),
                &JsValue::from_f64(step),
            )
            .map(|r| r.as_bool() != Some(false))
            .unwrap_or(true)
    };
    let a = labs::answers(lab, &v, &mut observer).map_err(js_err)?;
    Ok(seed_as_text(
        serde_json::to_value(&a).map_err(js_err)?,
        seed,
    ))
}

/// The part of `lab_answers`' output that checking needs.
#[derive(serde::Deserialize)]
struct ComputedAnswers {
    answers: std::collections::BTreeMap<String, AnswerValue>,
}

/// A relative deviation rounded to one significant digit (0.0345 -> 0.03, -1.96 -> -2):
/// says how far off an answer is without handing the answer back.
fn one_digit(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let p = 10f64.powi(x.abs().log10().floor() as i32);
    (x / p).round() * p
}

/// Checks the answer `given` (as typed) to question `question` of lab `id` against
/// `answers_json` (the output of [`lab_answers`]): `{question, verdict, deviation,
/// wrong_tries, reveal_after, revealed, answer?}`. `verdict` is `right`, `wrong` or
/// `unreadable`; `deviation` is `(given - answer) / |answer|` rounded to one significant
/// digit (null for choices, unreadable input and an answer of 0); `wrong_tries` counts
/// this check with the `wrong_before` earlier wrong ones; `answer` is there only once
/// `wrong_tries` reaches the question's `reveal_after` (never when the lab gives none).
#[wasm_bindgen]
pub fn lab_check(
    id: &str,
    question: &str,
    answers_json: &str,
    given: &str,
    wrong_before: u32,
) -> Result<String, JsError> {
    let lab = &find_lab(id)?.0;
    let q = lab
        .questions
        .iter()
        .find(|q| q.id == question)
        .ok_or_else(|| js_err(format!("lab {id} has no question {question:?}")))?;
    let computed: ComputedAnswers = serde_json::from_str(answers_json).map_err(js_err)?;
    let answer = computed
        .answers
        .get(question)
        .ok_or_else(|| js_err(format!("no computed answer to {question:?}")))?;
    let (verdict, deviation) = labs::check(q, answer, given);
    let wrong = wrong_before.saturating_add(u32::from(verdict == Verdict::Wrong));
    let revealed = verdict != Verdict::Unreadable && q.reveal_after.is_some_and(|n| wrong >= n);
    let mut out = serde_json::json!({
        "question": q.id, "verdict": verdict, "deviation": deviation.map(one_digit),
        "wrong_tries": wrong, "reveal_after": q.reveal_after, "revealed": revealed,
    });
    if revealed && let Some(o) = out.as_object_mut() {
        o.insert(
            "answer".into(),
            serde_json::to_value(answer).map_err(js_err)?,
        );
    }
    Ok(out.to_string())
}

// ---------- figures for print (the labs' figure export) ----------

/// A figure for print: the plot `kind` of `result` above `caption` (wrapped to the
/// width; `\n` starts a new line), on white.
fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    result: &SimResult,
    kind: PlotKind,
    caption: &str,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (w, h) = root.dim_in_pixel();
    let size = (w / 56).clamp(11, 16);
    let font = ("sans-serif", size).into_font().color(&BLACK);
    let margin = size;
    let width = w.saturating_sub(2 * margin);
    let mut lines: Vec<String> = Vec::new();
    for paragraph in caption.lines() {
        let mut line = String::new();
        for word in paragraph.split_whitespace() {
            let candidate = if line.is_empty() {
                word.to_string()
            } else {
                format!("{line} {word}")
            };
            let fits = root
                .estimate_text_size(&candidate, &font)
                .map_or(true, |(tw, _)| tw <= width);
            if fits || line.is_empty() {
                line = candidate;
            } else {
                lines.push(std::mem::replace(&mut line, word.to_string()));
            }
        }
        lines.push(line);
    }
    let line_h = size + size / 3;
    let band = (lines.len() as u32 * line_h + margin).min(h / 2);
    let (plot, below) = root.split_vertically(h - band);
    for (i, l) in lines.iter().enumerate() {
        let y = (size / 3 + i as u32 * line_h) as i32;
        below
            .draw_text(l, &font, (margin as i32, y))
            .map_err(|e| e.to_string())?;
    }
    draw_run(&plot, result, kind, None)
}

#[wasm_bindgen]
impl ResultView {
    /// Draws the figure `kind` with `caption` below it on `canvas` (cleared to white), at
    /// `scale` device pixels per figure pixel (0.25 to 16): the figure is laid out for
    /// `canvas.width / scale` x `canvas.height / scale` pixels (the size of
    /// [`ResultView::figure_svg`]'s document) and drawn through the context's transform,
    /// so a print-resolution PNG keeps the proportions of text and lines (plotters
    /// measures everything in the backend's pixels).
    pub fn figure(
        &self,
        canvas: HtmlCanvasElement,
        kind: &str,
        caption: &str,
        scale: f64,
    ) -> Result<(), JsError> {
        let kind = PlotKind::from_slug(kind).ok_or_else(|| js_err(format!("no plot {kind:?}")))?;
        if !(scale.is_finite() && (0.25..=16.0).contains(&scale)) {
            return Err(js_err(format!(
                "a figure's scale lies in [0.25, 16], got {scale}"
            )));
        }
        let logical = (
            (f64::from(canvas.width()) / scale).floor() as u32,
            (f64::from(canvas.height()) / scale).floor() as u32,
        );
        if logical.0 < 100 || logical.1 < 100 {
            return Err(js_err(format!(
                "a figure needs at least 100 x 100 figure pixels, got {} x {}",
                logical.0, logical.1
            )));
        }
        let context: CanvasRenderingContext2d = canvas
            .get_context("2d")
            .ok()
            .flatten()
            .and_then(|c| c.dyn_into().ok())
            .ok_or_else(|| js_err("no 2D context"))?;
        let transform = |s: f64| {
            context
                .set_transform(s, 0.0, 0.0, s, 0.0, 0.0)
                .map_err(|_| js_err("the canvas refused its transform"))
        };
        transform(scale)?;
        let backend =
            CanvasBackend::with_canvas_object(canvas).ok_or_else(|| js_err("no 2D context"))?;
        let root = backend.into_drawing_area();
        let drawn = draw_figure(&root.shrink((0, 0), logical), &self.result, kind, caption);
        transform(1.0)?;
        drawn.map_err(js_err)
    }

    /// The figure `kind` with `caption` below it as an SVG document of `width` x
    /// `height` (each 100 to 4000).
    pub fn figure_svg(
        &self,
        kind: &str,
        width: u32,
        height: u32,
        caption: &str,
    ) -> Result<String, JsError> {
        let kind = PlotKind::from_slug(kind).ok_or_else(|| js_err(format!("no plot {kind:?}")))?;
        let size = (width.clamp(100, 4000), height.clamp(100, 4000));
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
            draw_figure(&root, &self.result, kind, caption).map_err(js_err)?;
            root.present().map_err(js_err)?;
        }
        Ok(svg)
    }
}
