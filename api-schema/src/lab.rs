//! Teaching labs, format `coopsim-lab-v1`: a guided exercise on the paper's scheme as data.
//!
//! A lab has learning goals, the paper's equations it covers, a short theory text, a base
//! scenario (a preset with overrides), a variant rule (which parameters vary with the
//! student's seed, and in which range), steps (text and the scenario edits each step asks
//! for) and questions whose answers the project computes from the student's variant: a
//! quantity of a step's simulation at the end or at a time, its extreme over the run, the
//! paper's predicted steady state, or a comparison of two steps. Math in texts is TeX
//! between `$...$` (inline) or `$$...$$` (display).

use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;

/// Version tag of the lab format.
pub const LAB_FORMAT: &str = "coopsim-lab-v1";

/// A teaching lab.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Lab {
    /// Always [`LAB_FORMAT`].
    pub format: String,
    /// Short identifier, e.g. `inconsistent-setpoints` (letters, digits, `-`).
    pub id: String,
    pub title: String,
    /// Expected time for a student [min], `[low, high]`.
    pub minutes: [u32; 2],
    pub goals: Vec<String>,
    /// The paper's equation numbers the lab covers, e.g. `["26", "33", "37"]`.
    pub equations: Vec<String>,
    /// What to read before starting (TeX math between `$`).
    pub theory: String,
    /// The scenario every step starts from (before the variant and the steps' edits).
    pub base: LabBase,
    /// The parameters that vary from student to student.
    pub variant: Vec<VariantParam>,
    pub steps: Vec<LabStep>,
    pub questions: Vec<LabQuestion>,
    /// The figure to hand in.
    pub figure: LabFigure,
}

/// A preset with overrides (JSON pointer to value).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct LabBase {
    pub preset: String,
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub overrides: BTreeMap<String, Value>,
}

/// A parameter that varies with the student's seed: uniform in `[low, high]`, rounded to
/// `decimals` decimal places (so that the value a student reads is the value simulated).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct VariantParam {
    /// JSON pointer into the scenario, e.g. `/object/mass`.
    pub path: String,
    /// What it is, for the handout, e.g. `object mass`.
    pub name: String,
    /// Unit shown with the value, e.g. `kg`.
    pub unit: String,
    pub low: f64,
    pub high: f64,
    pub decimals: u32,
}

/// One step: what to do, and the scenario edits it asks for (applied on top of the
/// previous step's scenario, or of the variant's base when `reset` is true).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct LabStep {
    pub title: String,
    pub text: String,
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub edits: BTreeMap<String, Value>,
    #[serde(default)]
    pub reset: bool,
}

/// A question and how its answer is computed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct LabQuestion {
    /// Short identifier, unique in the lab, e.g. `q1`.
    pub id: String,
    pub text: String,
    pub answer: AnswerSpec,
    /// How close a numeric answer must be (choice answers are exact).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<Tolerance>,
    /// Unit of a numeric answer, e.g. `N`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    /// The page reveals the answer after this many wrong tries (never when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reveal_after: Option<u32>,
}

/// How an answer follows from the variant's simulations. Steps are numbered from 1;
/// `quantity` is a JSON pointer into the result (`/summary/final/h_int/2`,
/// `/summary/prediction/h_int/0`) or, for `at`/`max`/`min`, into one sample of the series
/// (`/h_int/2`, `/abs_pos_err_norm`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum AnswerSpec {
    /// A number of the result of step `step` (final state, prediction, summary).
    Result { step: usize, quantity: String },
    /// A series quantity at time `t` [s] (the sample at or just before it).
    At {
        step: usize,
        t: f64,
        quantity: String,
    },
    /// The largest value of a series quantity over the run.
    Max { step: usize, quantity: String },
    /// The smallest value of a series quantity over the run.
    Min { step: usize, quantity: String },
    /// Which of two steps has the larger value of a result quantity: `"A"` (step `a`) or
    /// `"B"` (step `b`); `magnitude` compares absolute values.
    Compare {
        a: usize,
        b: usize,
        quantity: String,
        #[serde(default)]
        magnitude: bool,
    },
}

/// Acceptance band of a numeric answer: `|x - answer| <= abs + rel |answer|`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    #[serde(default)]
    pub rel: f64,
    #[serde(default)]
    pub abs: f64,
    /// Why this band (e.g. "1 %: a hand calculation with three digits").
    pub reason: String,
}

/// The figure to hand in: a plot of one step's run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct LabFigure {
    pub step: usize,
    /// `abs-errors`, `rel-errors`, `internal-forces` or `lyapunov`.
    pub plot: String,
    pub caption: String,
}

/// A student's variant: the seed, the values drawn, and each step's scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LabVariant {
    pub lab: String,
    /// The student id it was derived from (when given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub student: Option<String>,
    pub seed: u64,
    /// The varied parameters with their values, in the lab's order.
    pub values: Vec<VariantValue>,
    /// The scenario of each step (step 1 first).
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<crate::Scenario>))]
    pub steps: Vec<Value>,
}

/// One varied parameter's value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct VariantValue {
    pub path: String,
    pub name: String,
    pub unit: String,
    pub value: f64,
}

/// A computed answer: a number, or a choice (`"A"`/`"B"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(untagged)]
pub enum AnswerValue {
    Number(f64),
    Choice(String),
}

/// The answers of one variant, keyed by question id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LabAnswers {
    pub lab: String,
    pub seed: u64,
    pub answers: BTreeMap<String, AnswerValue>,
}

/// The verdict on a student's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Right,
    Wrong,
    /// Not a number where a number is expected (or an unknown choice).
    Unreadable,
}

/// Parses a lab from JSON text; errors name the field (JSON pointer).
pub fn parse_lab(text: &str) -> Result<Lab, crate::ValidationErrors> {
    use crate::{FieldError, ValidationErrors};
    let value: Value = serde_json::from_str(text).map_err(|e| {
        ValidationErrors::one(FieldError::new(
            "",
            format!("the lab is not valid JSON: {e}"),
        ))
    })?;
    serde_path_to_error::deserialize(value)
        .map_err(|e| ValidationErrors::one(crate::error::field_error_from(e)))
}

/// Version tag of a student's exported progress file.
pub const LAB_PROGRESS_FORMAT: &str = "coopsim-lab-progress-v1";

/// What a student hands in: their answers as typed (the page exports it as JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct LabProgress {
    /// Always [`LAB_PROGRESS_FORMAT`].
    pub format: String,
    pub lab: String,
    pub student: String,
    pub seed: u64,
    /// Answers as typed, by question id.
    #[serde(default)]
    pub answers: BTreeMap<String, String>,
    /// Checks made per question.
    #[serde(default)]
    pub tries: BTreeMap<String, u32>,
    /// Steps the student ran (1-based).
    #[serde(default)]
    pub steps_done: Vec<usize>,
    /// When the file was written (RFC 3339, as the browser gives it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub saved_at: Option<String>,
}

/// A student's grade: a verdict per question and the count of right answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LabGrade {
    pub student: String,
    /// By question id: the verdict (`unanswered` when the file has no answer).
    pub verdicts: BTreeMap<String, String>,
    pub right: u32,
    pub questions: u32,
}
