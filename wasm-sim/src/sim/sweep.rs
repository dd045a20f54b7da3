//! Job requests resolved to scenarios: a preset with JSON-pointer overrides, and
//! parameter sweeps (grid or seeded Monte Carlo) expanded to runs; the sweep table
//! (one row per run) and its aggregates. Pure functions, shared by the server, the CLI
//! and the browser.
//!
//! Error fields are JSON pointers into the request body (`prefix` is where the base
//! sits in it, e.g. `""` for a job, `/sweep/base` for a sweep's base).

use crate::sim::presets;
use crate::sim::rng::Rng;
use crate::sim::simulation::Simulation;
use coopsim_api::error::escape_token;
use coopsim_api::{
    Aggregate, FieldError, GridAxis, MonteCarloSpec, PerturbationMode, Scenario, SimResult,
    SweepResult, SweepRow, SweepRunSummary, SweepSpec, ValidationErrors,
};
use serde_json::Value;
use std::collections::BTreeMap;

fn err(field: impl Into<String>, problem: impl Into<String>) -> ValidationErrors {
    ValidationErrors::one(FieldError::new(field, problem))
}

fn check_pointer(pointer: &str) -> Result<(), String> {
    if pointer.starts_with('/') {
        Ok(())
    } else {
        Err(format!(
            "{pointer:?} is not a JSON pointer into the scenario (it must start with '/', e.g. \"/controller/sigma/0\")"
        ))
    }
}

/// Sets the value at `pointer` in `doc`. The parent must exist; the last token may
/// name a new key of an object (so optional fields can be added) but not a new array
/// element.
pub fn set_pointer(doc: &mut Value, pointer: &str, value: Value) -> Result<(), String> {
    check_pointer(pointer)?;
    let (parent_ptr, last) = pointer.rsplit_once('/').expect("starts with '/'");
    let last = last.replace("~1", "/").replace("~0", "~");
    let parent = doc
        .pointer_mut(parent_ptr)
        .ok_or_else(|| format!("the scenario has no field {parent_ptr}"))?;
    match parent {
        Value::Object(map) => {
            map.insert(last, value);
            Ok(())
        }
        Value::Array(items) => {
            let len = items.len();
            let slot = last
                .parse::<usize>()
                .ok()
                .and_then(|i| items.get_mut(i))
                .ok_or_else(|| {
                    format!("{parent_ptr} is an array of {len}: {last:?} is not an index in it")
                })?;
            *slot = value;
            Ok(())
        }
        _ => Err(format!(
            "{parent_ptr} is not an object or an array, so it has no field {last:?}"
        )),
    }
}

/// Re-homes scenario validation errors to the request field they came from: under an
/// override key when the error lies below it, else under `origin` (`.../scenario` for an
/// inline scenario; for a preset, the problem names the scenario field).
fn rehome(
    e: ValidationErrors,
    prefix: &str,
    inline: bool,
    overrides: &BTreeMap<String, Value>,
) -> ValidationErrors {
    ValidationErrors(
        e.0.into_iter()
            .map(|f| {
                // The override the error lies at or below, or else one inside the
                // field the error names (the value set there made the field invalid).
                let at_or_below = overrides
                    .keys()
                    .filter(|k| f.field == **k || f.field.starts_with(&format!("{k}/")))
                    .max_by_key(|k| k.len());
                let inside = || {
                    overrides
                        .keys()
                        .find(|k| !f.field.is_empty() && k.starts_with(&format!("{}/", f.field)))
                };
                if let Some(key) = at_or_below.or_else(inside) {
                    let inner = if f.field == *key {
                        f.problem
                    } else {
                        format!("{}: {}", f.field, f.problem)
                    };
                    FieldError::new(format!("{prefix}/overrides/{}", escape_token(key)), inner)
                } else if inline {
                    FieldError::new(format!("{prefix}/scenario{}", f.field), f.problem)
                } else {
                    let problem = if f.field.is_empty() {
                        f.problem
                    } else {
                        format!("scenario field {}: {}", f.field, f.problem)
                    };
                    let field = if overrides.is_empty() {
                        format!("{prefix}/preset")
                    } else {
                        format!("{prefix}/overrides")
                    };
                    FieldError::new(field, problem)
                }
            })
            .collect(),
    )
}

/// A scenario resolved from a request, as JSON (for further pointer edits) and typed.
#[derive(Debug, Clone)]
pub struct Resolved {
    pub value: Value,
    pub scenario: Scenario,
}

/// Resolves `{"scenario"}` or `{"preset", "overrides"}` to a validated, compilable scenario.
pub fn resolve_base(
    scenario: Option<&Value>,
    preset: Option<&str>,
    overrides: Option<&BTreeMap<String, Value>>,
    prefix: &str,
) -> Result<Resolved, ValidationErrors> {
    let empty = BTreeMap::new();
    let overrides = overrides.unwrap_or(&empty);
    let mut value = match (scenario, preset) {
        (Some(_), Some(_)) => {
            return Err(err(
                prefix.to_string(),
                "give either \"scenario\" or \"preset\", not both",
            ));
        }
        (None, None) => {
            return Err(err(
                prefix.to_string(),
                "give one of \"scenario\" (a v1 scenario) or \"preset\" (a preset name)",
            ));
        }
        (Some(s), None) => s.clone(),
        (None, Some(name)) => {
            let p = presets::preset(name).ok_or_else(|| {
                err(
                    format!("{prefix}/preset"),
                    format!(
                        "unknown preset {name:?}; available: {}",
                        presets::preset_names().join(", ")
                    ),
                )
            })?;
            serde_json::to_value(&p.scenario).expect("a scenario serialises")
        }
    };
    for (key, v) in overrides {
        set_pointer(&mut value, key, v.clone())
            .map_err(|p| err(format!("{prefix}/overrides/{}", escape_token(key)), p))?;
    }
    let inline = scenario.is_some();
    let scenario = coopsim_api::scenario_from_value(value.clone())
        .map_err(|e| rehome(e, prefix, inline, overrides))?;
    Simulation::new(&scenario).map_err(|e| rehome(e, prefix, inline, overrides))?;
    Ok(Resolved { value, scenario })
}

/// One run of a sweep: the values at the parameters and the scenario (or why the drawn
/// scenario is invalid; only Monte Carlo draws can be, grids are checked up front).
#[derive(Debug, Clone)]
pub struct SweepRun {
    pub values: Vec<Value>,
    pub scenario: Result<Scenario, String>,
}

/// A sweep expanded to its runs.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    pub name: Option<String>,
    /// The resolved base scenario (preset and overrides applied), as JSON.
    pub base: Value,
    pub parameters: Vec<String>,
    pub runs: Vec<SweepRun>,
}

impl SweepPlan {
    /// Integration steps of all valid runs.
    pub fn total_steps(&self) -> u64 {
        self.runs
            .iter()
            .filter_map(|r| r.scenario.as_ref().ok())
            .map(|s| s.sim.steps())
            .sum()
    }

    /// Simulated time of all valid runs [s].
    pub fn simulated_duration(&self) -> f64 {
        self.runs
            .iter()
            .filter_map(|r| r.scenario.as_ref().ok())
            .map(|s| s.sim.duration)
            .sum()
    }
}

/// Expands a sweep (at `/sweep` of the request) to at most `max_runs` runs.
pub fn expand_sweep(spec: &SweepSpec, max_runs: usize) -> Result<SweepPlan, ValidationErrors> {
    let b = &spec.base;
    let base = resolve_base(
        b.scenario.as_ref(),
        b.preset.as_deref(),
        b.overrides.as_ref(),
        "/sweep/base",
    )?;
    let (parameters, runs) = match (&spec.grid, &spec.monte_carlo) {
        (Some(axes), None) => expand_grid(&base.value, axes, max_runs)?,
        (None, Some(mc)) => expand_monte_carlo(&base.value, mc, max_runs)?,
        _ => {
            return Err(err(
                "/sweep",
                "give exactly one of \"grid\" (a list of axes) or \"monte_carlo\"",
            ));
        }
    };
    Ok(SweepPlan {
        name: base.scenario.name,
        base: base.value,
        parameters,
        runs,
    })
}

fn check_paths<'a>(
    base: &Value,
    paths: impl Iterator<Item = (String, &'a str)>,
) -> Result<Vec<String>, ValidationErrors> {
    let mut seen: Vec<String> = Vec::new();
    for (field, path) in paths {
        check_pointer(path).map_err(|p| err(field.clone(), p))?;
        if base.pointer(path).is_none() {
            return Err(err(
                field,
                format!(
                    "the base scenario has no field {path} (to sweep an optional field, set it in the base first)"
                ),
            ));
        }
        if seen.iter().any(|s| s == path) {
            return Err(err(field, format!("{path} is swept twice")));
        }
        seen.push(path.to_string());
    }
    Ok(seen)
}

type Expanded = (Vec<String>, Vec<SweepRun>);

fn expand_grid(
    base: &Value,
    axes: &[GridAxis],
    max_runs: usize,
) -> Result<Expanded, ValidationErrors> {
    if axes.is_empty() {
        return Err(err(
            "/sweep/grid",
            "give at least one axis {\"path\", \"values\"}",
        ));
    }
    let parameters = check_paths(
        base,
        axes.iter()
            .enumerate()
            .map(|(i, a)| (format!("/sweep/grid/{i}/path"), a.path.as_str())),
    )?;
    let mut total: usize = 1;
    for (i, a) in axes.iter().enumerate() {
        if a.values.is_empty() {
            return Err(err(
                format!("/sweep/grid/{i}/values"),
                "give at least one value",
            ));
        }
        total = total.saturating_mul(a.values.len());
    }
    if total > max_runs {
        return Err(err(
            "/sweep/grid",
            format!("the grid has {total} runs, more than the limit of {max_runs}"),
        ));
    }
    // Each value alone must give a valid scenario: report it at the value's field.
    for (i, a) in axes.iter().enumerate() {
        for (j, v) in a.values.iter().enumerate() {
            let mut doc = base.clone();
            set_pointer(&mut doc, &a.path, v.clone()).expect("checked path");
            if let Err(e) = compile(doc) {
                return Err(err(format!("/sweep/grid/{i}/values/{j}"), e));
            }
        }
    }
    let mut runs = Vec::with_capacity(total);
    let mut index = vec![0usize; axes.len()];
    for _ in 0..total {
        let mut doc = base.clone();
        let values: Vec<Value> = axes
            .iter()
            .zip(&index)
            .map(|(a, &k)| a.values[k].clone())
            .collect();
        for (a, v) in axes.iter().zip(&values) {
            set_pointer(&mut doc, &a.path, v.clone()).expect("checked path");
        }
        // Combinations can still clash (e.g. dt with duration): that is the user's grid.
        let scenario = compile(doc);
        if let Err(e) = &scenario {
            let at = values
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(", ");
            return Err(err(
                "/sweep/grid",
                format!("the run at ({at}) is invalid: {e}"),
            ));
        }
        runs.push(SweepRun { values, scenario });
        for k in (0..axes.len()).rev() {
            index[k] += 1;
            if index[k] < axes[k].values.len() {
                break;
            }
            index[k] = 0;
        }
    }
    Ok((parameters, runs))
}

fn compile(doc: Value) -> Result<Scenario, String> {
    let s = coopsim_api::scenario_from_value(doc).map_err(|e| e.to_string())?;
    Simulation::new(&s).map_err(|e| e.to_string())?;
    Ok(s)
}

fn expand_monte_carlo(
    base: &Value,
    mc: &MonteCarloSpec,
    max_runs: usize,
) -> Result<Expanded, ValidationErrors> {
    let at = "/sweep/monte_carlo";
    if mc.samples == 0 || mc.samples as usize > max_runs {
        return Err(err(
            format!("{at}/samples"),
            format!("must lie in [1, {max_runs}], got {}", mc.samples),
        ));
    }
    if mc.perturbations.is_empty() {
        return Err(err(
            format!("{at}/perturbations"),
            "give at least one perturbation",
        ));
    }
    let parameters = check_paths(
        base,
        mc.perturbations
            .iter()
            .enumerate()
            .map(|(i, p)| (format!("{at}/perturbations/{i}/path"), p.path.as_str())),
    )?;
    let mut bases = Vec::new();
    for (i, p) in mc.perturbations.iter().enumerate() {
        let f = format!("{at}/perturbations/{i}");
        let b = base.pointer(&p.path).and_then(Value::as_f64);
        if p.mode != PerturbationMode::Set && b.is_none() {
            return Err(err(
                format!("{f}/path"),
                format!("{} is not a number in the base scenario", p.path),
            ));
        }
        bases.push(b.unwrap_or(0.0));
        let need = |name: &str, v: Option<f64>| -> Result<f64, ValidationErrors> {
            match v {
                Some(x) if x.is_finite() => Ok(x),
                Some(x) => Err(err(
                    format!("{f}/{name}"),
                    format!("must be finite, got {x}"),
                )),
                None => Err(err(
                    format!("{f}/{name}"),
                    format!("required for a {:?} distribution", p.distribution).to_lowercase(),
                )),
            }
        };
        match p.distribution {
            coopsim_api::Distribution::Uniform => {
                let (lo, hi) = (need("low", p.low)?, need("high", p.high)?);
                if hi < lo {
                    return Err(err(
                        format!("{f}/high"),
                        format!("must be >= low ({lo}), got {hi}"),
                    ));
                }
            }
            coopsim_api::Distribution::Normal => {
                need("mean", p.mean)?;
                let s = need("std", p.std)?;
                if s < 0.0 {
                    return Err(err(format!("{f}/std"), format!("must be >= 0, got {s}")));
                }
            }
        }
    }
    let mut rng = Rng::new(mc.seed);
    let mut runs = Vec::with_capacity(mc.samples as usize);
    for _ in 0..mc.samples {
        let mut doc = base.clone();
        let mut values = Vec::with_capacity(mc.perturbations.len());
        for (p, &b) in mc.perturbations.iter().zip(&bases) {
            let draw = match p.distribution {
                coopsim_api::Distribution::Uniform => {
                    let (lo, hi) = (p.low.unwrap_or(0.0), p.high.unwrap_or(0.0));
                    lo + (hi - lo) * rng.uniform()
                }
                coopsim_api::Distribution::Normal => {
                    p.mean.unwrap_or(0.0) + p.std.unwrap_or(0.0) * rng.normal()
                }
            };
            let x = match p.mode {
                PerturbationMode::Set => draw,
                PerturbationMode::Add => b + draw,
                PerturbationMode::Scale => b * draw,
            };
            let v = serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number);
            set_pointer(&mut doc, &p.path, v.clone()).expect("checked path");
            values.push(v);
        }
        let scenario = compile(doc).map_err(|e| format!("invalid drawn scenario: {e}"));
        runs.push(SweepRun { values, scenario });
    }
    Ok((parameters, runs))
}

/// The summary quantities of a run for the sweep table.
pub fn summarize(r: &SimResult) -> SweepRunSummary {
    let f = &r.summary.final_state;
    let norm3 = |v: &[f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    SweepRunSummary {
        h_int: f.h_int,
        ee_errors: f.ee_errors,
        abs_pos_err_norm: norm3(&f.abs_pos_err),
        abs_ori_err_angle: f.abs_ori_err_angle,
        rel_pos_err_norm: norm3(&f.rel_pos_err),
        rel_ori_err_angle: f.rel_ori_err_angle,
        lyapunov: f.lyapunov,
        prediction_h_int: r.summary.prediction.as_ref().map(|p| p.h_int),
        prediction_ee_errors: r.summary.prediction.as_ref().map(|p| p.ee_errors),
        max_abs_torque: r.summary.max_abs_torque.iter().fold(0.0, |a, &b| a.max(b)),
        max_position_drift: r.summary.max_constraint_drift.position,
        max_orientation_drift: r.summary.max_constraint_drift.orientation,
        max_lyapunov_increase: r.summary.max_lyapunov_increase,
        warnings: r.warnings.clone(),
    }
}

/// The names of the scalar columns of a sweep's table (empty when no run succeeded).
pub fn column_names(r: &SweepResult) -> Vec<String> {
    r.rows
        .iter()
        .find_map(|row| row.summary.as_ref())
        .map(|s| scalar_columns(s).into_iter().map(|c| c.0).collect())
        .unwrap_or_default()
}

/// The scalar columns of the sweep table, by name.
pub fn scalar_columns(s: &SweepRunSummary) -> Vec<(String, f64)> {
    let mut out = vec![
        ("abs_pos_err_norm".to_string(), s.abs_pos_err_norm),
        ("abs_ori_err_angle".to_string(), s.abs_ori_err_angle),
        ("rel_pos_err_norm".to_string(), s.rel_pos_err_norm),
        ("rel_ori_err_angle".to_string(), s.rel_ori_err_angle),
        ("lyapunov".to_string(), s.lyapunov),
        ("max_abs_torque".to_string(), s.max_abs_torque),
        ("max_position_drift".to_string(), s.max_position_drift),
        ("max_orientation_drift".to_string(), s.max_orientation_drift),
    ];
    for k in 0..6 {
        out.push((format!("h_int_{k}"), s.h_int[k]));
    }
    if let Some(p) = &s.prediction_h_int {
        for k in 0..6 {
            out.push((format!("prediction_h_int_{k}"), p[k]));
        }
    }
    out
}

/// Min, max, mean and population standard deviation of each scalar column over the
/// succeeded rows (two-pass for accuracy).
pub fn aggregates(rows: &[SweepRow]) -> BTreeMap<String, Aggregate> {
    let mut columns: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for s in rows.iter().filter_map(|r| r.summary.as_ref()) {
        for (name, v) in scalar_columns(s) {
            columns.entry(name).or_default().push(v);
        }
    }
    columns
        .into_iter()
        .map(|(name, v)| {
            let n = v.len() as f64;
            let mean = v.iter().sum::<f64>() / n;
            let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
            let agg = Aggregate {
                min: v.iter().cloned().fold(f64::INFINITY, f64::min),
                max: v.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
                mean,
                std: var.sqrt(),
            };
            (name, agg)
        })
        .collect()
}
