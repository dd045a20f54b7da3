//! Teaching labs (format `coopsim-lab-v1`, [`coopsim_api::Lab`]): the six labs shipped in
//! `wasm-sim/labs/`, a student's variant derived from their id, and the answers computed
//! from the variant's simulations. The same code runs natively (server, CLI) and in the
//! browser, so a student id gives the same variant and the same answers everywhere.
//!
//! A variant: the seed is the FNV-1a hash of the student id (seed 0 is the reference
//! variant: the lab's base scenario unchanged); SplitMix64 seeded with it draws each
//! varied parameter uniformly in its range, rounded to its decimals. Step k's scenario is
//! the variant's base with the edits of steps 1..k applied in order (a step with `reset`
//! starts again from the variant's base).

use crate::sim::rng::Rng;
use crate::sweep;
use crate::{NoObserver, Observer, Simulation};
use coopsim_api::{
    AnswerSpec, AnswerValue, FieldError, LAB_FORMAT, Lab, LabAnswers, LabQuestion, LabVariant,
    ValidationErrors, VariantValue, Verdict,
};
use serde_json::Value;
use std::collections::BTreeMap;

/// The labs shipped with the project, in teaching order.
pub const LAB_FILES: [&str; 6] = [
    include_str!("../labs/1-task-space.json"),
    include_str!("../labs/2-inconsistent-setpoints.json"),
    include_str!("../labs/3-kinetostatic-filtering.json"),
    include_str!("../labs/4-internal-force-feedback.json"),
    include_str!("../labs/5-imperfect-gravity.json"),
    include_str!("../labs/6-quaternion-equilibria.json"),
];

fn err(field: impl Into<String>, problem: impl Into<String>) -> ValidationErrors {
    ValidationErrors::one(FieldError::new(field, problem))
}

/// Parses a lab and checks its structure (see [`validate`] for the full check).
pub fn parse(text: &str) -> Result<Lab, ValidationErrors> {
    let lab = coopsim_api::parse_lab(text)?;
    validate(&lab)?;
    Ok(lab)
}

/// The shipped labs (each parsed and validated by the tests).
pub fn labs() -> Vec<Lab> {
    LAB_FILES.iter().filter_map(|t| parse(t).ok()).collect()
}

/// The shipped lab with this id.
pub fn lab(id: &str) -> Option<Lab> {
    labs().into_iter().find(|l| l.id == id)
}

/// Checks a lab: format, ids, ranges, step numbers of the answers, and that every
/// step's scenario compiles for the reference variant and for two student variants.
pub fn validate(lab: &Lab) -> Result<(), ValidationErrors> {
    let mut errors = Vec::new();
    let mut push = |f: String, p: String| errors.push(FieldError::new(f, p));
    if lab.format != LAB_FORMAT {
        push(
            "/format".into(),
            format!("expected {LAB_FORMAT:?}, got {:?}", lab.format),
        );
    }
    if lab.id.is_empty()
        || !lab
            .id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-')
    {
        push(
            "/id".into(),
            "letters, digits and '-' only, not empty".into(),
        );
    }
    if lab.minutes[0] > lab.minutes[1] {
        push("/minutes".into(), "low above high".into());
    }
    for (i, v) in lab.variant.iter().enumerate() {
        if !(v.low.is_finite() && v.high.is_finite() && v.low <= v.high) {
            push(
                format!("/variant/{i}"),
                format!("the range [{}, {}] is not a finite interval", v.low, v.high),
            );
        }
        if v.decimals > 9 {
            push(format!("/variant/{i}/decimals"), "at most 9".into());
        }
    }
    let steps = lab.steps.len();
    if steps == 0 {
        push("/steps".into(), "a lab has at least one step".into());
    }
    let check_step = |s: usize| (1..=steps).contains(&s);
    let mut ids = std::collections::BTreeSet::new();
    for (i, q) in lab.questions.iter().enumerate() {
        if !ids.insert(q.id.clone()) {
            push(
                format!("/questions/{i}/id"),
                format!("{:?} is used twice", q.id),
            );
        }
        let refs: Vec<usize> = match &q.answer {
            AnswerSpec::Result { step, .. }
            | AnswerSpec::At { step, .. }
            | AnswerSpec::Max { step, .. }
            | AnswerSpec::Min { step, .. } => vec![*step],
            AnswerSpec::Compare { a, b, .. } => vec![*a, *b],
        };
        for s in refs {
            if !check_step(s) {
                push(
                    format!("/questions/{i}/answer"),
                    format!("step {s} does not exist (the lab has {steps} steps, from 1)"),
                );
            }
        }
        let numeric = !matches!(q.answer, AnswerSpec::Compare { .. });
        match (&q.tolerance, numeric) {
            (None, true) => push(
                format!("/questions/{i}/tolerance"),
                "a numeric answer needs a tolerance (with its reason)".into(),
            ),
            (Some(t), true) if !(t.rel >= 0.0 && t.abs >= 0.0) || t.reason.trim().is_empty() => {
                push(
                    format!("/questions/{i}/tolerance"),
                    "rel and abs must be >= 0, and the reason given".into(),
                )
            }
            _ => {}
        }
    }
    if !check_step(lab.figure.step) {
        push(
            "/figure/step".into(),
            format!("step {} does not exist", lab.figure.step),
        );
    }
    if !errors.is_empty() {
        return Err(ValidationErrors(errors));
    }
    for seed in [0, 1, 0xC0FFEE] {
        let v = variant(lab, seed, None)?;
        for (k, s) in v.steps.iter().enumerate() {
            let scenario = coopsim_api::scenario_from_value(s.clone())
                .map_err(|e| rehome(e, &format!("/steps/{k}")))?;
            Simulation::new(&scenario).map_err(|e| rehome(e, &format!("/steps/{k}")))?;
        }
    }
    Ok(())
}

/// Scenario errors of a step, re-homed under the step.
fn rehome(e: ValidationErrors, at: &str) -> ValidationErrors {
    ValidationErrors(
        e.0.into_iter()
            .map(|f| {
                FieldError::new(
                    at,
                    format!("the step's scenario: {}: {}", f.field, f.problem),
                )
            })
            .collect(),
    )
}

/// A student id without what surrounds it: the characters JavaScript's `String.trim`
/// removes (Unicode white space and line terminators, and U+FEFF, the byte-order mark a
/// class list saved as "UTF-8 with BOM" starts with), so that the page, the server and
/// the CLI give one id, and one seed, for the same text. Rust's `str::trim` keeps U+FEFF
/// and removes U+0085, which JavaScript keeps.
pub fn student_id(text: &str) -> &str {
    text.trim_matches(|c: char| c == '\u{feff}' || (c.is_whitespace() && c != '\u{85}'))
}

/// The seed of a student id: FNV-1a (64 bit) of [`student_id`] of the text, never 0 (0
/// is the reference variant).
pub fn seed_of(student: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in student_id(student).bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    if h == 0 { 1 } else { h }
}

/// `x` rounded to `decimals` decimal places (as the decimal a student reads).
fn round_to(x: f64, decimals: u32) -> f64 {
    let text = format!("{x:.prec$}", prec = decimals as usize);
    text.parse().unwrap_or(x)
}

/// The variant of `seed` (0: the reference variant, the base scenario unchanged).
pub fn variant(
    lab: &Lab,
    seed: u64,
    student: Option<&str>,
) -> Result<LabVariant, ValidationErrors> {
    let base = sweep::resolve_base(
        None,
        Some(&lab.base.preset),
        Some(&lab.base.overrides),
        "/base",
    )?;
    let mut doc = base.value;
    let mut rng = Rng::new(seed);
    let mut values = Vec::with_capacity(lab.variant.len());
    for (i, p) in lab.variant.iter().enumerate() {
        let value = if seed == 0 {
            doc.pointer(&p.path)
                .and_then(Value::as_f64)
                .ok_or_else(|| {
                    err(
                        format!("/variant/{i}/path"),
                        format!("{} is not a number of the base scenario", p.path),
                    )
                })?
        } else {
            round_to(p.low + (p.high - p.low) * rng.uniform(), p.decimals)
        };
        sweep::set_pointer(&mut doc, &p.path, Value::from(value))
            .map_err(|m| err(format!("/variant/{i}/path"), m))?;
        values.push(VariantValue {
            path: p.path.clone(),
            name: p.name.clone(),
            unit: p.unit.clone(),
            value,
        });
    }
    let mut steps = Vec::with_capacity(lab.steps.len());
    let mut current = doc.clone();
    for (k, step) in lab.steps.iter().enumerate() {
        if step.reset {
            current = doc.clone();
        }
        for (path, v) in &step.edits {
            sweep::set_pointer(&mut current, path, v.clone()).map_err(|m| {
                err(
                    format!(
                        "/steps/{k}/edits/{}",
                        coopsim_api::error::escape_token(path)
                    ),
                    m,
                )
            })?;
        }
        steps.push(current.clone());
    }
    Ok(LabVariant {
        lab: lab.id.clone(),
        student: student.map(|s| student_id(s).to_string()),
        seed,
        values,
        steps,
    })
}

/// Why the answers could not be computed.
#[derive(Debug, Clone, PartialEq)]
pub struct AnswerError(pub String);

impl std::fmt::Display for AnswerError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for AnswerError {}

/// The steps whose simulations the answers need, in order.
pub fn steps_needed(lab: &Lab) -> Vec<usize> {
    let mut out: Vec<usize> = lab
        .questions
        .iter()
        .flat_map(|q| match &q.answer {
            AnswerSpec::Result { step, .. }
            | AnswerSpec::At { step, .. }
            | AnswerSpec::Max { step, .. }
            | AnswerSpec::Min { step, .. } => vec![*step],
            AnswerSpec::Compare { a, b, .. } => vec![*a, *b],
        })
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

/// Runs step `step` (from 1) of a variant and returns its result as JSON.
pub fn run_step(
    variant: &LabVariant,
    step: usize,
    observer: &mut dyn Observer,
) -> Result<Value, AnswerError> {
    let s = variant
        .steps
        .get(step.wrapping_sub(1))
        .ok_or_else(|| AnswerError(format!("the lab has no step {step}")))?;
    let scenario = coopsim_api::scenario_from_value(s.clone())
        .map_err(|e| AnswerError(format!("step {step}: {e}")))?;
    let sim = Simulation::new(&scenario).map_err(|e| AnswerError(format!("step {step}: {e}")))?;
    let result = sim
        .run(observer)
        .map_err(|e| AnswerError(format!("step {step}: {e}")))?;
    serde_json::to_value(&result).map_err(|e| AnswerError(format!("step {step}: {e}")))
}

fn number(v: &Value, pointer: &str, what: &str) -> Result<f64, AnswerError> {
    v.pointer(pointer)
        .and_then(Value::as_f64)
        .ok_or_else(|| AnswerError(format!("{what}: {pointer} is not a number of the result")))
}

fn series(result: &Value) -> &[Value] {
    result
        .get("series")
        .and_then(Value::as_array)
        .map_or(&[], Vec::as_slice)
}

/// The answer to one question from the results of the steps (`results[k]` is step k+1's).
pub fn answer(
    q: &LabQuestion,
    results: &BTreeMap<usize, Value>,
) -> Result<AnswerValue, AnswerError> {
    let get = |step: usize| {
        results
            .get(&step)
            .ok_or_else(|| AnswerError(format!("question {}: step {step} was not run", q.id)))
    };
    let what = format!("question {}", q.id);
    Ok(match &q.answer {
        AnswerSpec::Result { step, quantity } => {
            AnswerValue::Number(number(get(*step)?, quantity, &what)?)
        }
        AnswerSpec::At { step, t, quantity } => {
            let s = series(get(*step)?);
            let sample = s
                .iter()
                .take_while(|x| x["t"].as_f64().is_some_and(|ts| ts <= t + 1e-9))
                .last()
                .ok_or_else(|| AnswerError(format!("{what}: no sample at t = {t}")))?;
            AnswerValue::Number(number(sample, quantity, &what)?)
        }
        AnswerSpec::Max { step, quantity } | AnswerSpec::Min { step, quantity } => {
            let max = matches!(q.answer, AnswerSpec::Max { .. });
            let mut best: Option<f64> = None;
            for x in series(get(*step)?) {
                let v = number(x, quantity, &what)?;
                best = Some(match best {
                    None => v,
                    Some(b) if max => b.max(v),
                    Some(b) => b.min(v),
                });
            }
            AnswerValue::Number(best.ok_or_else(|| AnswerError(format!("{what}: empty series")))?)
        }
        AnswerSpec::Compare {
            a,
            b,
            quantity,
            magnitude,
        } => {
            let (mut x, mut y) = (
                number(get(*a)?, quantity, &what)?,
                number(get(*b)?, quantity, &what)?,
            );
            if *magnitude {
                (x, y) = (x.abs(), y.abs());
            }
            AnswerValue::Choice(if x >= y { "A" } else { "B" }.into())
        }
    })
}

/// Every answer of a variant: runs the steps the questions need (reporting progress to
/// `observer`, which may cancel).
pub fn answers(
    lab: &Lab,
    variant: &LabVariant,
    observer: &mut dyn Observer,
) -> Result<LabAnswers, AnswerError> {
    let mut results = BTreeMap::new();
    for step in steps_needed(lab) {
        results.insert(step, run_step(variant, step, observer)?);
    }
    let mut out = BTreeMap::new();
    for q in &lab.questions {
        out.insert(q.id.clone(), answer(q, &results)?);
    }
    Ok(LabAnswers {
        lab: lab.id.clone(),
        seed: variant.seed,
        answers: out,
    })
}

/// The answers of a student (by id) or of a seed, without progress reports.
pub fn answers_of(lab: &Lab, seed: u64) -> Result<(LabVariant, LabAnswers), AnswerError> {
    let v = variant(lab, seed, None).map_err(|e| AnswerError(e.to_string()))?;
    let a = answers(lab, &v, &mut NoObserver)?;
    Ok((v, a))
}

/// Checks a student's answer (`given`, as typed) against the computed one: the verdict,
/// and for numbers the signed relative deviation `(given - answer) / |answer|` (the page
/// says how far off without revealing the answer).
pub fn check(q: &LabQuestion, computed: &AnswerValue, given: &str) -> (Verdict, Option<f64>) {
    match computed {
        AnswerValue::Choice(c) => {
            let g = given.trim().to_ascii_uppercase();
            if g != "A" && g != "B" {
                (Verdict::Unreadable, None)
            } else if g == *c {
                (Verdict::Right, None)
            } else {
                (Verdict::Wrong, None)
            }
        }
        AnswerValue::Number(x) => {
            let Ok(g) = given.trim().replace(',', ".").parse::<f64>() else {
                return (Verdict::Unreadable, None);
            };
            if !g.is_finite() {
                return (Verdict::Unreadable, None);
            }
            let (rel, abs) = q.tolerance.as_ref().map_or((0.0, 0.0), |t| (t.rel, t.abs));
            let ok = (g - x).abs() <= abs + rel * x.abs();
            let off = if x.abs() > 0.0 {
                Some((g - x) / x.abs())
            } else {
                None
            };
            (if ok { Verdict::Right } else { Verdict::Wrong }, off)
        }
    }
}

/// Grades a student's progress file against the answers of their variant (from the
/// instructor sheet, or computed): one verdict per question of the lab.
pub fn grade(
    lab: &Lab,
    expected: &BTreeMap<String, AnswerValue>,
    progress: &coopsim_api::LabProgress,
) -> coopsim_api::LabGrade {
    let mut verdicts = BTreeMap::new();
    let mut right = 0;
    for q in &lab.questions {
        let v = match (progress.answers.get(&q.id), expected.get(&q.id)) {
            (None, _) => "unanswered",
            (Some(_), None) => "no answer on the sheet",
            (Some(given), Some(answer)) => match check(q, answer, given).0 {
                Verdict::Right => {
                    right += 1;
                    "right"
                }
                Verdict::Wrong => "wrong",
                Verdict::Unreadable => "unreadable",
            },
        };
        verdicts.insert(q.id.clone(), v.to_string());
    }
    coopsim_api::LabGrade {
        student: progress.student.clone(),
        verdicts,
        right,
        questions: lab.questions.len() as u32,
    }
}

/// The column names of an instructor sheet: student, seed, the variant's parameters (by
/// name), then one column per question, in the order of the question ids (the order in
/// which [`sheet_row`] writes the answers, so a lab whose ids do not sort as they are
/// listed, e.g. `q10` after `q9`, still gets each answer under its own column).
pub fn sheet_columns(lab: &Lab) -> Vec<String> {
    let mut cols = vec!["student".to_string(), "seed".to_string()];
    cols.extend(
        lab.variant
            .iter()
            .map(|p| format!("{} [{}]", p.name, p.unit)),
    );
    let mut ids: Vec<String> = lab.questions.iter().map(|q| q.id.clone()).collect();
    ids.sort();
    cols.extend(ids);
    cols
}

/// One row of an instructor sheet, in the order of [`sheet_columns`].
pub fn sheet_row(student: &str, variant: &LabVariant, answers: &LabAnswers) -> Vec<String> {
    let mut row = vec![student.to_string(), variant.seed.to_string()];
    row.extend(variant.values.iter().map(|v| format_number(v.value)));
    row.extend(answers.answers.values().map(|a| match a {
        AnswerValue::Number(x) => format_number(*x),
        AnswerValue::Choice(c) => c.clone(),
    }));
    row
}

/// The shortest decimal that reads back as `x` (the JSON digits).
fn format_number(x: f64) -> String {
    serde_json::to_string(&x).unwrap_or_else(|_| x.to_string())
}

/// Reads the answers of one sheet row (the inverse of [`sheet_row`] for the question
/// columns): numbers, or `A`/`B` choices.
pub fn answers_from_row(
    lab: &Lab,
    header: &[String],
    row: &[String],
) -> BTreeMap<String, AnswerValue> {
    let mut out = BTreeMap::new();
    for q in &lab.questions {
        let Some(i) = header.iter().position(|h| *h == q.id) else {
            continue;
        };
        let Some(cell) = row.get(i) else { continue };
        let v = match &q.answer {
            AnswerSpec::Compare { .. } => AnswerValue::Choice(cell.trim().to_string()),
            _ => match cell.trim().parse::<f64>() {
                Ok(x) => AnswerValue::Number(x),
                Err(_) => continue,
            },
        };
        out.insert(q.id.clone(), v);
    }
    out
}
