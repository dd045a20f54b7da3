//! Teaching labs on the server and the command line: the class sheet (every student's
//! variant and answers: the result of a `class` job, as JSON, as CSV in the columns of
//! [`labs::sheet_columns`] and as a summary plot), and reading a sheet and students'
//! progress files back for grading (`coopsim lab grade`). The instructor token that
//! guards the answers is [`crate::auth`]'s.
//!
//! The variants and answers are [`coopsim_sim::labs`]'s, so the server, the CLI and the
//! browser page give a student id the same variant and the same answers.

use coopsim_api::{
    AnswerSpec, AnswerValue, JobStatus, LAB_PROGRESS_FORMAT, Lab, LabAnswers, LabGrade,
    LabProgress, LabVariant, VariantValue,
};
use coopsim_sim::labs::{self, AnswerError};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use utoipa::ToSchema;

// The instructor token lives in [`crate::auth`]; named here too, where the lab routes'
// users first look for it.
pub use crate::auth::InstructorToken;

// ---------------------------------------------------------------------------------------
// Wire types of the lab routes

/// A lab in the list of `GET /v1/labs`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LabInfo {
    pub id: String,
    pub title: String,
    /// Expected time for a student [min], `[low, high]`.
    pub minutes: [u32; 2],
    pub goals: Vec<String>,
    /// The paper's equation numbers the lab covers.
    pub equations: Vec<String>,
    /// Number of steps.
    pub steps: u32,
    /// Number of questions.
    pub questions: u32,
}

impl LabInfo {
    pub fn of(lab: &Lab) -> LabInfo {
        LabInfo {
            id: lab.id.clone(),
            title: lab.title.clone(),
            minutes: lab.minutes,
            goals: lab.goals.clone(),
            equations: lab.equations.clone(),
            steps: lab.steps.len() as u32,
            questions: lab.questions.len() as u32,
        }
    }
}

/// `GET /v1/labs/{id}/variants/{seed}`: the variant (its parameters and the scenario of
/// every step) and, for the instructor only, its answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LabVariantView {
    pub variant: LabVariant,
    /// The computed answers (only with the instructor token).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub answers: Option<LabAnswers>,
}

/// The body of `POST /v1/labs/{id}/class`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LabClassRequest {
    /// The students' ids, as they type them in the page (blanks around are ignored, as
    /// in the page); each gives its variant.
    pub students: Vec<String>,
    /// A free label shown in job listings.
    #[serde(default)]
    pub label: Option<String>,
}

/// Version tag of a class sheet.
pub const LAB_CLASS_FORMAT: &str = "coopsim-lab-class-v1";

/// A question of a class sheet: its id (the sheet's column) and unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ClassQuestion {
    pub id: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    /// `number`, or `choice` (`A`/`B`).
    pub kind: String,
}

/// One student of a class sheet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LabClassRow {
    /// Position in the request's list (from 0).
    pub index: u32,
    pub student: String,
    pub seed: u64,
    /// The variant's parameters, in the lab's order.
    pub values: Vec<VariantValue>,
    /// `succeeded`, or `failed` (a step of this variant did not run; see `error`).
    pub status: JobStatus,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The answers by question id (empty when failed).
    pub answers: BTreeMap<String, AnswerValue>,
}

/// The result of a class job (`coopsim-lab-class-v1`): the instructor sheet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LabClassSheet {
    /// Always `coopsim-lab-class-v1`.
    pub format: String,
    pub lab: String,
    pub title: String,
    /// The CSV sheet's columns (`student`, `seed`, the variant's parameters, the
    /// questions).
    pub columns: Vec<String>,
    pub questions: Vec<ClassQuestion>,
    pub students: u32,
    pub succeeded: u32,
    pub failed: u32,
    /// One row per student, in the request's order.
    pub rows: Vec<LabClassRow>,
    pub wall_time_s: f64,
}

// ---------------------------------------------------------------------------------------
// Computing a class

/// The student ids of a class request, trimmed: `Err((index, problem))` for the first
/// one that is blank, too long, has control characters, or repeats an earlier one.
pub fn check_students(students: &[String]) -> Result<Vec<String>, (Option<usize>, String)> {
    if students.is_empty() {
        return Err((None, "give at least one student id".into()));
    }
    let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
    let mut out = Vec::with_capacity(students.len());
    for (i, s) in students.iter().enumerate() {
        let t = coopsim_sim::labs::student_id(s);
        if t.is_empty() {
            return Err((Some(i), "a student id is not blank".into()));
        }
        if s.chars().count() > STUDENT_MAX {
            return Err((
                Some(i),
                format!("a student id has at most {STUDENT_MAX} characters"),
            ));
        }
        if t.chars().any(char::is_control) {
            return Err((Some(i), "a student id has no control characters".into()));
        }
        if let Some(j) = seen.insert(t, i) {
            return Err((
                Some(i),
                format!(
                    "{t:?} is also /students/{j} (ids are compared without the blanks around them)"
                ),
            ));
        }
        out.push(t.to_string());
    }
    Ok(out)
}

/// Longest student id [characters].
pub const STUDENT_MAX: usize = 200;

/// What running a variant's answers costs: integration steps, simulated time, and the
/// largest recorded sample count of one step's run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VariantCost {
    pub steps: u64,
    pub duration: f64,
    pub max_samples: u64,
}

/// The cost of the steps the answers of `variant` need.
pub fn variant_cost(lab: &Lab, variant: &LabVariant) -> Result<VariantCost, String> {
    let mut cost = VariantCost::default();
    for step in labs::steps_needed(lab) {
        let s = variant
            .steps
            .get(step.wrapping_sub(1))
            .ok_or_else(|| format!("the lab has no step {step}"))?;
        let sc =
            coopsim_api::scenario_from_value(s.clone()).map_err(|e| format!("step {step}: {e}"))?;
        cost.steps = cost.steps.saturating_add(sc.sim.steps());
        cost.duration += sc.sim.duration;
        cost.max_samples = cost.max_samples.max(sc.sim.samples());
    }
    Ok(cost)
}

/// A student's variant and answers, as [`labs::answers`] computes them (step by step,
/// the same runs): `on_time(t)` gets the simulated time done so far over all the
/// student's steps and returns false to stop.
pub fn student_answers(
    lab: &Lab,
    student: &str,
    on_time: &mut dyn FnMut(f64) -> bool,
) -> Result<(LabVariant, LabAnswers), AnswerError> {
    let variant = labs::variant(lab, labs::seed_of(student), Some(student))
        .map_err(|e| AnswerError(e.to_string()))?;
    let mut results = BTreeMap::new();
    let mut offset = 0.0;
    for step in labs::steps_needed(lab) {
        let mut last = 0.0;
        let r = labs::run_step(&variant, step, &mut |t: f64, d: f64| {
            last = d;
            on_time(offset + t)
        })?;
        offset += last;
        results.insert(step, r);
    }
    let mut answers = BTreeMap::new();
    for q in &lab.questions {
        answers.insert(q.id.clone(), labs::answer(q, &results)?);
    }
    let answers = LabAnswers {
        lab: lab.id.clone(),
        seed: variant.seed,
        answers,
    };
    Ok((variant, answers))
}

/// The questions of a lab as a sheet lists them.
pub fn class_questions(lab: &Lab) -> Vec<ClassQuestion> {
    lab.questions
        .iter()
        .map(|q| ClassQuestion {
            id: q.id.clone(),
            unit: q.unit.clone(),
            kind: if matches!(q.answer, AnswerSpec::Compare { .. }) {
                "choice"
            } else {
                "number"
            }
            .into(),
        })
        .collect()
}

/// A sheet from its rows (sorted by index here).
pub fn class_sheet(lab: &Lab, mut rows: Vec<LabClassRow>, wall_time_s: f64) -> LabClassSheet {
    rows.sort_by_key(|r| r.index);
    let succeeded = rows
        .iter()
        .filter(|r| r.status == JobStatus::Succeeded)
        .count() as u32;
    let n = rows.len() as u32;
    LabClassSheet {
        format: LAB_CLASS_FORMAT.into(),
        lab: lab.id.clone(),
        title: lab.title.clone(),
        columns: labs::sheet_columns(lab),
        questions: class_questions(lab),
        students: n,
        succeeded,
        failed: n - succeeded,
        rows,
        wall_time_s,
    }
}

/// The sheet as CSV (RFC 4180): the columns of [`labs::sheet_columns`], one row per
/// student as [`labs::sheet_row`] writes it; a failed student's answers are empty.
pub fn sheet_csv(sheet: &LabClassSheet) -> Result<String, String> {
    let mut w = csv::Writer::from_writer(Vec::with_capacity(64 * (sheet.rows.len() + 1)));
    w.write_record(&sheet.columns).map_err(|e| e.to_string())?;
    for r in &sheet.rows {
        let variant = LabVariant {
            lab: sheet.lab.clone(),
            student: Some(r.student.clone()),
            seed: r.seed,
            values: r.values.clone(),
            steps: Vec::new(),
        };
        let cells = if r.status == JobStatus::Succeeded {
            let answers = LabAnswers {
                lab: sheet.lab.clone(),
                seed: r.seed,
                answers: r.answers.clone(),
            };
            labs::sheet_row(&r.student, &variant, &answers)
        } else {
            let empty = LabAnswers {
                lab: sheet.lab.clone(),
                seed: r.seed,
                answers: BTreeMap::new(),
            };
            let mut cells = labs::sheet_row(&r.student, &variant, &empty);
            cells.resize(sheet.columns.len(), String::new());
            cells
        };
        w.write_record(&cells).map_err(|e| e.to_string())?;
    }
    let bytes = w.into_inner().map_err(|e| e.to_string())?;
    String::from_utf8(bytes).map_err(|e| e.to_string())
}

// ---------------------------------------------------------------------------------------
// The summary plot

/// The class's answers at a glance, one panel per question: a numeric answer as one dot
/// per student (x: the student's place in the sheet), a choice as the count of `A` and
/// `B`. A teacher sees the spread the variants make, and an outlier (a variant that
/// behaves differently) stands out.
pub fn draw_class<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    sheet: &LabClassSheet,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (w, h) = root.dim_in_pixel();
    let size = (w.min(h * 2) / 45).clamp(10, 16);
    let title = format!(
        "{}: answers of {} students ({} failed)",
        sheet.title, sheet.students, sheet.failed
    );
    let body = root.titled(&title, ("sans-serif", size + 3)).map_err(e)?;
    let n = sheet.questions.len().max(1);
    let cols = (n as f64).sqrt().ceil() as usize;
    let rows = n.div_ceil(cols);
    let panels = body.split_evenly((rows, cols));
    let blue = RGBColor(31, 119, 180);
    let students = sheet.rows.len().max(1) as f64;
    for (q, area) in sheet.questions.iter().zip(panels.iter()) {
        let caption = match &q.unit {
            Some(u) if !u.is_empty() => format!("{} [{u}]", q.id),
            _ => q.id.clone(),
        };
        if q.kind == "choice" {
            let count = |c: &str| {
                sheet
                    .rows
                    .iter()
                    .filter(
                        |r| matches!(r.answers.get(&q.id), Some(AnswerValue::Choice(x)) if x == c),
                    )
                    .count() as f64
            };
            let (a, b) = (count("A"), count("B"));
            let mut chart = ChartBuilder::on(area)
                .caption(&caption, ("sans-serif", size))
                .margin(size / 2)
                .x_label_area_size(size * 2)
                .y_label_area_size(size * 3)
                .build_cartesian_2d(-0.5..1.5, 0.0..(a.max(b).max(1.0) * 1.1))
                .map_err(e)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(5)
                .x_label_formatter(&|x: &f64| match x.round() as i64 {
                    0 if x.abs() < 1e-6 => "A".into(),
                    1 if (x - 1.0).abs() < 1e-6 => "B".into(),
                    _ => String::new(),
                })
                .y_desc("students")
                .label_style(("sans-serif", size - 2))
                .draw()
                .map_err(e)?;
            chart
                .draw_series([(0.0, a), (1.0, b)].into_iter().map(|(x, v)| {
                    Rectangle::new([(x - 0.3, 0.0), (x + 0.3, v)], blue.mix(0.8).filled())
                }))
                .map_err(e)?;
        } else {
            let points: Vec<(f64, f64)> = sheet
                .rows
                .iter()
                .enumerate()
                .filter_map(|(i, r)| match r.answers.get(&q.id) {
                    Some(AnswerValue::Number(x)) if x.is_finite() => Some((i as f64 + 1.0, *x)),
                    _ => None,
                })
                .collect();
            let (lo, hi) = points
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                    (l.min(p.1), h.max(p.1))
                });
            let (lo, hi) = if !lo.is_finite() {
                (0.0, 1.0)
            } else if hi - lo <= 1e-9 * lo.abs().max(hi.abs()).max(1e-300) {
                let pad = (1e-3 * lo.abs()).max(1e-12);
                (lo - pad, hi + pad)
            } else {
                let pad = 0.08 * (hi - lo);
                (lo - pad, hi + pad)
            };
            let mut chart = ChartBuilder::on(area)
                .caption(&caption, ("sans-serif", size))
                .margin(size / 2)
                .x_label_area_size(size * 2)
                .y_label_area_size(size * 5)
                .build_cartesian_2d(0.5..(students + 0.5), lo..hi)
                .map_err(e)?;
            let step = (hi - lo) / 5.0;
            let decimals = (-step.log10().floor()).clamp(0.0, 9.0) as usize;
            let y_fmt = move |v: &f64| {
                if *v == 0.0 {
                    "0".to_string()
                } else if (1e-3..1e5).contains(&v.abs()) {
                    format!("{v:.decimals$}")
                } else {
                    format!("{v:.2e}")
                }
            };
            chart
                .configure_mesh()
                .x_desc("student")
                .x_labels(6)
                .y_labels(5)
                .x_label_formatter(&|x: &f64| format!("{}", x.round() as i64))
                .y_label_formatter(&y_fmt)
                .label_style(("sans-serif", size - 2))
                .axis_desc_style(("sans-serif", size - 2))
                .draw()
                .map_err(e)?;
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 3, blue.filled())))
                .map_err(e)?;
        }
    }
    root.present().map_err(e)
}

// ---------------------------------------------------------------------------------------
// Grading: the sheet and the progress files read back

/// A shipped lab by id, or a lab file (format `coopsim-lab-v1`) by path.
pub fn lab_from_arg(arg: &str) -> Result<Lab, String> {
    if let Some(l) = labs::lab(arg) {
        return Ok(l);
    }
    let path = std::path::Path::new(arg);
    if !path.exists() {
        let ids: Vec<String> = labs::labs().into_iter().map(|l| l.id).collect();
        return Err(format!(
            "no lab {arg:?}: neither a shipped lab ({}) nor a file",
            ids.join(", ")
        ));
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    labs::parse(&text).map_err(|e| format!("{}: not a valid lab: {e}", path.display()))
}

/// One student of a sheet read back.
#[derive(Debug, Clone, PartialEq)]
pub struct SheetEntry {
    /// The line of the CSV file (1 is the header).
    pub line: u64,
    pub seed: u64,
    /// The answers the sheet gives (a failed student has none).
    pub answers: BTreeMap<String, AnswerValue>,
}

/// Reads an instructor sheet (CSV) of `lab`, checking every cell: the columns are the
/// lab's ([`labs::sheet_columns`]), every seed is the student's, every variant value is
/// the lab's for that seed (a sheet of another lab is refused), every answer reads as
/// its question's kind. Errors name the file, the line and the column.
pub fn read_sheet(
    lab: &Lab,
    name: &str,
    text: &str,
) -> Result<BTreeMap<String, SheetEntry>, String> {
    let mut rd = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(false)
        .from_reader(text.as_bytes());
    let csv_err = |e: csv::Error| match e.position() {
        Some(p) => format!("{name}: line {}: {e}", p.line()),
        None => format!("{name}: {e}"),
    };
    let header: Vec<String> = rd
        .headers()
        .map_err(csv_err)?
        .iter()
        .map(|h| h.trim_start_matches('\u{feff}').to_string())
        .collect();
    let want = labs::sheet_columns(lab);
    let missing: Vec<&String> = want.iter().filter(|c| !header.contains(c)).collect();
    if !missing.is_empty() {
        return Err(format!(
            "{name}: line 1: no column {} (is it a sheet of lab {:?}? its columns are {})",
            missing
                .iter()
                .map(|c| format!("{c:?}"))
                .collect::<Vec<_>>()
                .join(", "),
            lab.id,
            want.join(", ")
        ));
    }
    let col = |c: &str| header.iter().position(|h| h == c).unwrap_or(usize::MAX);
    let mut out: BTreeMap<String, SheetEntry> = BTreeMap::new();
    for record in rd.records() {
        let record = record.map_err(csv_err)?;
        let line = record.position().map_or(0, |p| p.line());
        let cell = |c: &str| record.get(col(c)).unwrap_or("").trim();
        let at = |c: &str, problem: String| format!("{name}: line {line}, column {c:?}: {problem}");
        let student = coopsim_sim::labs::student_id(cell("student")).to_string();
        if student.is_empty() {
            return Err(at("student", "empty".into()));
        }
        let seed: u64 = cell("seed").parse().map_err(|_| {
            at(
                "seed",
                format!("{:?} is not a seed (a whole number)", cell("seed")),
            )
        })?;
        if seed != labs::seed_of(&student) {
            return Err(at(
                "seed",
                format!(
                    "{seed} is not the seed of {student:?} ({}): the sheet was edited?",
                    labs::seed_of(&student)
                ),
            ));
        }
        let variant = labs::variant(lab, seed, Some(&student))
            .map_err(|e| at("seed", format!("no variant: {e}")))?;
        for (p, v) in lab.variant.iter().zip(&variant.values) {
            let c = format!("{} [{}]", p.name, p.unit);
            let given = cell(&c);
            let ok = given.parse::<f64>().is_ok_and(|g| g == v.value);
            if !ok {
                return Err(at(
                    &c,
                    format!(
                        "{given:?} is not this student's value of lab {:?} ({}): is the sheet for another lab?",
                        lab.id, v.value
                    ),
                ));
            }
        }
        let mut answers = BTreeMap::new();
        for q in &lab.questions {
            let given = cell(&q.id);
            if given.is_empty() {
                continue; // the student's variant failed on the server
            }
            let v = match q.answer {
                AnswerSpec::Compare { .. } => {
                    if given != "A" && given != "B" {
                        return Err(at(&q.id, format!("{given:?} is not A or B")));
                    }
                    AnswerValue::Choice(given.to_string())
                }
                _ => match given.parse::<f64>() {
                    Ok(x) if x.is_finite() => AnswerValue::Number(x),
                    _ => return Err(at(&q.id, format!("{given:?} is not a number"))),
                },
            };
            answers.insert(q.id.clone(), v);
        }
        if let Some(prev) = out.get(&student) {
            return Err(at(
                "student",
                format!("{student:?} is also on line {}", prev.line),
            ));
        }
        out.insert(
            student,
            SheetEntry {
                line,
                seed,
                answers,
            },
        );
    }
    Ok(out)
}

/// Reads a student's progress file (`coopsim-lab-progress-v1`). The seed may be a
/// number or decimal text (as the page's module hands seeds to JavaScript). Errors name
/// the file and the field (a JSON pointer), or the line and column of a syntax error.
pub fn read_progress(name: &str, text: &str) -> Result<LabProgress, String> {
    let mut value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
        format!(
            "{name}: line {} column {}: not JSON: {e}",
            e.line(),
            e.column()
        )
    })?;
    if let Some(seed) = value.get_mut("seed")
        && let Some(text) = seed.as_str()
    {
        let n: u64 = text.trim().parse().map_err(|_| {
            format!("{name}: /seed: {text:?} is not a seed (a whole number from 0 to 2^64 - 1)")
        })?;
        *seed = serde_json::Value::from(n);
    }
    let p: LabProgress = serde_path_to_error::deserialize(value).map_err(|e| {
        let field = coopsim_api::error::pointer_from_path(e.path());
        format!(
            "{name}: {}: {}",
            if field.is_empty() { "/" } else { &field },
            e.into_inner()
        )
    })?;
    if p.format != LAB_PROGRESS_FORMAT {
        return Err(format!(
            "{name}: /format: expected {LAB_PROGRESS_FORMAT:?}, got {:?}",
            p.format
        ));
    }
    if coopsim_sim::labs::student_id(&p.student).is_empty() {
        return Err(format!("{name}: /student: empty"));
    }
    Ok(p)
}

/// A graded progress file, with what the teacher should know about it.
#[derive(Debug, Clone, PartialEq)]
pub struct Graded {
    pub file: String,
    pub seed: u64,
    pub grade: LabGrade,
    pub warnings: Vec<String>,
}

/// Grades one progress file against the sheet.
pub fn grade_progress(
    lab: &Lab,
    sheet: &BTreeMap<String, SheetEntry>,
    file: &str,
    progress: &LabProgress,
) -> Result<Graded, String> {
    if progress.lab != lab.id {
        return Err(format!(
            "{file}: /lab: the file is for lab {:?}, not {:?}",
            progress.lab, lab.id
        ));
    }
    let student = coopsim_sim::labs::student_id(&progress.student);
    let entry = sheet
        .get(student)
        .ok_or_else(|| format!("{file}: /student: {student:?} is not on the sheet"))?;
    let mut warnings = Vec::new();
    if progress.seed != entry.seed {
        warnings.push(format!(
            "{file}: worked on seed {} but {student:?}'s variant is seed {}: graded against the sheet's",
            progress.seed, entry.seed
        ));
    }
    for id in progress.answers.keys() {
        if !lab.questions.iter().any(|q| q.id == *id) {
            warnings.push(format!(
                "{file}: /answers/{id}: the lab has no question {id:?} (ignored)"
            ));
        }
    }
    let mut p = progress.clone();
    p.student = student.to_string();
    let grade = labs::grade(lab, &entry.answers, &p);
    Ok(Graded {
        file: file.to_string(),
        seed: entry.seed,
        grade,
        warnings,
    })
}

/// The grade table: one line per student (verdict per question, score).
pub fn grade_table(lab: &Lab, graded: &[Graded]) -> String {
    let short = |v: &str| match v {
        "right" => "right",
        "wrong" => "wrong",
        "unreadable" => "unread",
        "unanswered" => "-",
        _ => "n/a",
    };
    let width = graded
        .iter()
        .map(|g| g.grade.student.chars().count())
        .max()
        .unwrap_or(0)
        .max("student".len());
    let qw = lab
        .questions
        .iter()
        .map(|q| q.id.chars().count())
        .max()
        .unwrap_or(0)
        .max(6);
    let mut out = format!("{:<width$}", "student");
    for q in &lab.questions {
        out.push_str(&format!("  {:<qw$}", q.id));
    }
    out.push_str("  score\n");
    for g in graded {
        out.push_str(&format!("{:<width$}", g.grade.student));
        for q in &lab.questions {
            let v = g.grade.verdicts.get(&q.id).map_or("-", |v| short(v));
            out.push_str(&format!("  {v:<qw$}"));
        }
        out.push_str(&format!("  {}/{}\n", g.grade.right, g.grade.questions));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_class_plot_has_a_panel_per_question() {
        let lab = labs::lab("quaternion-equilibria").unwrap();
        let rows = (0..3)
            .map(|i| LabClassRow {
                index: i,
                student: format!("s{i}"),
                seed: 1,
                values: Vec::new(),
                status: JobStatus::Succeeded,
                error: None,
                answers: [
                    ("q1".to_string(), AnswerValue::Number(300.0 + f64::from(i))),
                    ("q2".to_string(), AnswerValue::Number(1e-25)),
                    ("q3".to_string(), AnswerValue::Number(0.0)),
                    ("q4".to_string(), AnswerValue::Choice("A".into())),
                ]
                .into_iter()
                .collect(),
            })
            .collect();
        let sheet = class_sheet(&lab, rows, 0.0);
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (900, 700)).into_drawing_area();
            draw_class(&root, &sheet).unwrap();
        }
        std::fs::write(std::env::temp_dir().join("coopsim-class.svg"), &svg).unwrap();
        for q in ["q1 [J]", "q2 [J]", "q3 [J]", "q4"] {
            assert!(svg.contains(&format!("\n{q}\n")), "{q}");
        }
        assert!(svg.contains("3 students"));
    }

    /// Question ids that do not sort as listed (`q10` before `q9` as text) still get
    /// their answers under their own columns, and the sheet reads back.
    #[test]
    fn sheet_columns_follow_the_answers_whatever_the_ids() {
        let mut lab = labs::lab("quaternion-equilibria").unwrap();
        for (q, id) in lab.questions.iter_mut().zip(["q9", "q10", "q8", "q1"]) {
            q.id = id.into();
        }
        let answers: BTreeMap<String, AnswerValue> = [
            ("q9", AnswerValue::Number(9.0)),
            ("q10", AnswerValue::Number(10.0)),
            ("q8", AnswerValue::Number(8.0)),
            ("q1", AnswerValue::Choice("B".into())),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let v = labs::variant(&lab, labs::seed_of("ada"), Some("ada")).unwrap();
        let row = LabClassRow {
            index: 0,
            student: "ada".into(),
            seed: v.seed,
            values: v.values,
            status: JobStatus::Succeeded,
            error: None,
            answers: answers.clone(),
        };
        let csv = sheet_csv(&class_sheet(&lab, vec![row], 0.0)).unwrap();
        let back = read_sheet(&lab, "s.csv", &csv).unwrap();
        assert_eq!(back["ada"].answers, answers, "{csv}");
    }

    #[test]
    fn student_ids_are_trimmed_and_unique() {
        let ids = |v: &[&str]| check_students(&v.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        assert_eq!(ids(&[" ada ", "bob"]).unwrap(), vec!["ada", "bob"]);
        assert_eq!(ids(&["ada", " ada"]).unwrap_err().0, Some(1));
        assert_eq!(ids(&["ada", "  "]).unwrap_err().0, Some(1));
        assert_eq!(ids(&["a\nb"]).unwrap_err().0, Some(0));
        assert_eq!(ids(&[]).unwrap_err().0, None);
        // A list saved with a byte-order mark: its first id is the same id (and seed).
        assert_eq!(ids(&["\u{feff}ada", "bob"]).unwrap(), vec!["ada", "bob"]);
        assert_eq!(ids(&["\u{feff}ada", "ada"]).unwrap_err().0, Some(1));
    }
}
