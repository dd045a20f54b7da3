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
    SimSpec, SweepResult, SweepRow, SweepRunSummary, SweepSpec, ValidationErrors,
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

/// Sets the value at `pointer` in `doc` (RFC 6901, resolved by serde_json's
/// [`Value::pointer_mut`]): an existing value is replaced; a missing last token may name
/// a new key of an existing object (so optional fields can be added), never a new array
/// element. Array indices are RFC 6901's: `"1"`, not `"01"` or `"+1"`.
pub fn set_pointer(doc: &mut Value, pointer: &str, value: Value) -> Result<(), String> {
    check_pointer(pointer)?;
    if let Some(slot) = doc.pointer_mut(pointer) {
        *slot = value;
        return Ok(());
    }
    let (parent_ptr, last) = pointer.rsplit_once('/').unwrap_or(("", pointer));
    let parent = doc
        .pointer_mut(parent_ptr)
        .ok_or_else(|| format!("the scenario has no field {parent_ptr}"))?;
    match parent {
        Value::Object(map) => {
            // The one token serde_json does not decode for us: RFC 6901 section 4 order.
            map.insert(last.replace("~1", "/").replace("~0", "~"), value);
            Ok(())
        }
        Value::Array(items) => Err(format!(
            "{parent_ptr} is an array of {}: {last:?} is not an index in it",
            items.len()
        )),
        _ => Err(format!(
            "{parent_ptr} is not an object or an array, so it has no field {last:?}"
        )),
    }
}

/// The request field that sets `target` (a pointer into the scenario, e.g.
/// `/sim/record_dt`) of a base given at `prefix`: the inline scenario's field, the
/// override at or above it, or else the override that would set it (where the fix goes).
pub fn base_field(
    prefix: &str,
    inline: bool,
    overrides: Option<&BTreeMap<String, Value>>,
    target: &str,
) -> String {
    if inline {
        return format!("{prefix}/scenario{target}");
    }
    let key = overrides
        .into_iter()
        .flat_map(|o| o.keys())
        .filter(|k| contains(k, target))
        .max_by_key(|k| k.len())
        .map_or(target, String::as_str);
    format!("{prefix}/overrides/{}", escape_token(key))
}

/// Whether the value at pointer `outer` contains (or is) the value at `inner`.
fn contains(outer: &str, inner: &str) -> bool {
    inner == outer
        || inner
            .strip_prefix(outer)
            .is_some_and(|rest| rest.starts_with('/'))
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

/// How the runs of a sweep are laid out.
#[derive(Debug, Clone)]
enum Design {
    /// Cartesian product of the axes' values, the last axis fastest.
    Grid(Vec<Vec<Value>>),
    /// Monte Carlo: the drawn values of every run (drawn once, from the seed).
    Draws(Vec<Vec<Value>>),
}

/// A sweep planned to its runs. A run's scenario is built only when it is asked for
/// ([`SweepPlan::scenario`]), so a plan of thousands of runs holds one base document and
/// the parameter values, not thousands of scenarios; nothing here compiles a run.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    pub name: Option<String>,
    /// The resolved base scenario (preset and overrides applied), as JSON.
    pub base: Value,
    /// The swept JSON pointers (none contains another).
    pub parameters: Vec<String>,
    design: Design,
    /// The base's `/sim`, for the runs' step and sample counts without building them.
    base_sim: Option<Value>,
}

/// Steps and recorded samples of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunSize {
    pub steps: u64,
    pub samples: u64,
}

impl SweepPlan {
    /// Number of runs.
    pub fn len(&self) -> usize {
        match &self.design {
            Design::Grid(axes) => axes.iter().map(Vec::len).product(),
            Design::Draws(d) => d.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// For a grid, the index of run `run` on each axis (`None` for Monte Carlo).
    pub fn grid_index(&self, run: usize) -> Option<Vec<usize>> {
        let Design::Grid(axes) = &self.design else {
            return None;
        };
        let mut rest = run;
        let mut index = vec![0; axes.len()];
        for (k, axis) in axes.iter().enumerate().rev() {
            let n = axis.len().max(1);
            index[k] = rest % n;
            rest /= n;
        }
        Some(index)
    }

    /// The values of run `run` at the parameters (empty past the last run).
    pub fn values(&self, run: usize) -> Vec<Value> {
        match &self.design {
            Design::Grid(axes) => self
                .grid_index(run)
                .unwrap_or_default()
                .iter()
                .zip(axes)
                .filter_map(|(&k, axis)| axis.get(k).cloned())
                .collect(),
            Design::Draws(d) => d.get(run).cloned().unwrap_or_default(),
        }
    }

    /// The scenario document of run `run`.
    pub fn document(&self, run: usize) -> Result<Value, String> {
        let mut doc = self.base.clone();
        for (path, v) in self.parameters.iter().zip(self.values(run)) {
            set_pointer(&mut doc, path, v).map_err(|e| format!("{path}: {e}"))?;
        }
        Ok(doc)
    }

    /// The scenario of run `run`, structurally validated (compiling it is the run's
    /// first step, [`Simulation::new`]). An error says why this run cannot run.
    pub fn scenario(&self, run: usize) -> Result<Scenario, String> {
        let doc = self.document(run)?;
        coopsim_api::scenario_from_value(doc).map_err(|e| e.to_string())
    }

    /// The `sim` settings of run `run`, from the base's and the run's `/sim` values
    /// alone (cheap: no scenario is built). `None` when they are not valid settings.
    pub fn sim(&self, run: usize) -> Option<SimSpec> {
        let mut doc = serde_json::json!({ "sim": self.base_sim.clone()? });
        for (path, v) in self.parameters.iter().zip(self.values(run)) {
            if contains("/sim", path) {
                set_pointer(&mut doc, path, v).ok()?;
            }
        }
        let sim: SimSpec = serde_json::from_value(doc.get_mut("sim")?.take()).ok()?;
        let ok = |x: f64| x.is_finite() && x > 0.0;
        (ok(sim.dt) && ok(sim.duration) && ok(sim.record_dt) && sim.duration / sim.dt <= 1e12)
            .then_some(sim)
    }

    /// Whether a parameter changes `/sim` (else every run has the base's settings).
    fn sweeps_sim(&self) -> bool {
        self.parameters.iter().any(|p| contains("/sim", p))
    }

    /// Steps and samples of each run (`None`: its settings are invalid, it fails when
    /// it runs), computed once when no parameter touches `/sim`.
    pub fn sizes(&self) -> Vec<Option<RunSize>> {
        let size = |sim: SimSpec| RunSize {
            steps: sim.steps(),
            samples: sim.samples(),
        };
        if self.sweeps_sim() {
            (0..self.len()).map(|i| self.sim(i).map(size)).collect()
        } else {
            vec![self.sim(0).map(size); self.len()]
        }
    }

    /// Simulated time of each run [s] (0 for a run whose settings are invalid).
    pub fn durations(&self) -> Vec<f64> {
        if self.sweeps_sim() {
            (0..self.len())
                .map(|i| self.sim(i).map_or(0.0, |s| s.duration))
                .collect()
        } else {
            vec![self.sim(0).map_or(0.0, |s| s.duration); self.len()]
        }
    }

    /// Integration steps of all runs.
    pub fn total_steps(&self) -> u64 {
        self.sizes()
            .iter()
            .flatten()
            .fold(0u64, |a, s| a.saturating_add(s.steps))
    }

    /// Simulated time of all runs [s].
    pub fn simulated_duration(&self) -> f64 {
        self.durations().iter().sum()
    }

    /// The request field that sets `target` (e.g. `/sim/record_dt`) in run `run`: the
    /// grid value or the perturbation that sets it, else the base's field.
    pub fn field_of(&self, spec: &SweepSpec, run: usize, target: &str) -> String {
        if let Some(k) = self.parameters.iter().position(|p| contains(p, target)) {
            return match self.grid_index(run) {
                Some(index) => format!(
                    "/sweep/grid/{k}/values/{}",
                    index.get(k).copied().unwrap_or(0)
                ),
                None => format!("/sweep/monte_carlo/perturbations/{k}"),
            };
        }
        let b = &spec.base;
        base_field(
            "/sweep/base",
            b.scenario.is_some(),
            b.overrides.as_ref(),
            target,
        )
    }
}

/// How much of a sweep is checked when it is planned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Check {
    /// At submission: the base is resolved and compiled (once), and every grid value is
    /// checked alone against the base (structurally: no run is compiled).
    Submission,
    /// In the worker, for a sweep whose base was frozen at submission: the plan only.
    Stored,
}

/// Plans a sweep (at `/sweep` of the request) of at most `max_runs` runs. Runs are
/// compiled only when they run, each once; a combination of grid values that makes an
/// invalid scenario fails as its row, like an invalid Monte Carlo draw.
pub fn plan_sweep(
    spec: &SweepSpec,
    max_runs: usize,
    check: Check,
) -> Result<SweepPlan, ValidationErrors> {
    let b = &spec.base;
    let (name, base) = match (check, &b.scenario, &b.preset, &b.overrides) {
        (Check::Stored, Some(doc), None, None) => (
            doc.get("name").and_then(Value::as_str).map(str::to_string),
            doc.clone(),
        ),
        _ => {
            let r = resolve_base(
                b.scenario.as_ref(),
                b.preset.as_deref(),
                b.overrides.as_ref(),
                "/sweep/base",
            )?;
            (r.scenario.name, r.value)
        }
    };
    let (parameters, design) = match (&spec.grid, &spec.monte_carlo) {
        (Some(axes), None) => plan_grid(&base, axes, max_runs, check)?,
        (None, Some(mc)) => plan_monte_carlo(&base, mc, max_runs)?,
        _ => {
            return Err(err(
                "/sweep",
                "give exactly one of \"grid\" (a list of axes) or \"monte_carlo\"",
            ));
        }
    };
    Ok(SweepPlan {
        name,
        base_sim: base.get("sim").cloned(),
        base,
        parameters,
        design,
    })
}

/// Checks the swept paths: pointers into the base, each swept once, none inside another
/// (setting `/controller/force_feedback` to null leaves no `/controller/force_feedback/kf/0`
/// to set).
fn check_paths<'a>(
    base: &Value,
    paths: impl Iterator<Item = (String, &'a str)>,
) -> Result<Vec<String>, ValidationErrors> {
    let mut seen: Vec<(String, String)> = Vec::new();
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
        if let Some((other_field, _)) = seen.iter().find(|(_, p)| p == path) {
            return Err(err(
                field,
                format!("{path} is swept twice (also at {other_field})"),
            ));
        }
        if let Some((other_field, other)) = seen
            .iter()
            .find(|(_, p)| contains(p, path) || contains(path, p))
        {
            let (outer, inner) = if contains(other, path) {
                (other.as_str(), path)
            } else {
                (path, other.as_str())
            };
            return Err(err(
                field,
                format!(
                    "{path} overlaps {other} (swept at {other_field}): {inner} lies inside {outer}; sweep one of them, not both"
                ),
            ));
        }
        seen.push((field, path.to_string()));
    }
    Ok(seen.into_iter().map(|(_, p)| p).collect())
}

fn plan_grid(
    base: &Value,
    axes: &[GridAxis],
    max_runs: usize,
    check: Check,
) -> Result<(Vec<String>, Design), ValidationErrors> {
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
    if check == Check::Submission {
        // Each value alone must give a valid scenario: report it at the value's field.
        for (i, a) in axes.iter().enumerate() {
            for (j, v) in a.values.iter().enumerate() {
                let field = format!("/sweep/grid/{i}/values/{j}");
                let mut doc = base.clone();
                set_pointer(&mut doc, &a.path, v.clone()).map_err(|e| err(&field, e))?;
                coopsim_api::scenario_from_value(doc).map_err(|e| err(&field, e.to_string()))?;
            }
        }
    }
    Ok((
        parameters,
        Design::Grid(axes.iter().map(|a| a.values.clone()).collect()),
    ))
}

fn plan_monte_carlo(
    base: &Value,
    mc: &MonteCarloSpec,
    max_runs: usize,
) -> Result<(Vec<String>, Design), ValidationErrors> {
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
    let mut draws = Vec::with_capacity(mc.samples as usize);
    for _ in 0..mc.samples {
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
            values.push(serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number));
        }
        draws.push(values);
    }
    Ok((parameters, Design::Draws(draws)))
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

/// Runs every run of `plan` on this machine and tables them as the job service does:
/// `threads` threads (1: on the calling thread, as in the browser) take runs in index
/// order and run them through the batch path ([`crate::sim::batch`]) `lanes` at a time
/// (1, 2, 4 or 8; 1 runs each alone). Every row equals the row of the run alone.
/// `on_row(rows_done)` is called after each row.
pub fn run_plan(
    plan: &SweepPlan,
    lanes: usize,
    threads: usize,
    on_row: &(dyn Fn(usize) + Sync),
) -> SweepResult {
    run_plan_until(
        plan,
        lanes,
        threads,
        on_row,
        &std::sync::atomic::AtomicBool::new(false),
    )
}

/// [`run_plan`] that stops when `cancel` becomes true: no run starts after that, the runs
/// under way end as cancelled at their next observation (within
/// [`crate::sim::simulation::OBSERVE_EVERY`] steps), and the table holds the rows that
/// ended (a caller that cancels usually drops it).
pub fn run_plan_until(
    plan: &SweepPlan,
    lanes: usize,
    threads: usize,
    on_row: &(dyn Fn(usize) + Sync),
    cancel: &std::sync::atomic::AtomicBool,
) -> SweepResult {
    use std::sync::atomic::Ordering;
    let clock = crate::sim::clock::Clock::start();
    let total = plan.len();
    let next = std::sync::atomic::AtomicUsize::new(0);
    // The rows so far, and how many there are (counted as they come: counted by a scan
    // of the rows at each one, a sweep's bookkeeping grew with the square of its runs).
    let rows: std::sync::Mutex<(Vec<Option<SweepRow>>, usize)> =
        std::sync::Mutex::new((vec![None; total], 0));
    let put = |index: usize, outcome: Result<SweepRunSummary, String>| {
        let row = row(plan, index as u32, outcome);
        let done = {
            let mut g = rows
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            let (rows, done) = &mut *g;
            if let Some(slot) = rows.get_mut(index) {
                *done += usize::from(slot.is_none());
                *slot = Some(row);
            }
            *done
        };
        on_row(done);
    };
    let worker = || {
        // Compiled runs in index order; a run that does not compile is its row at once.
        let mut runs = std::iter::from_fn(|| {
            loop {
                let index = next.fetch_add(1, Ordering::Relaxed);
                if index >= total || cancel.load(Ordering::Relaxed) {
                    return None;
                }
                match plan
                    .scenario(index)
                    .and_then(|s| Simulation::new(&s).map_err(|e| e.to_string()))
                {
                    Ok(sim) => return Some((index, sim)),
                    Err(e) => put(
                        index,
                        Err(format!("simulation_error: invalid scenario: {e}")),
                    ),
                }
            }
        });
        let done = &mut |index: usize, r: Result<SimResult, crate::sim::closed_loop::SimError>| {
            put(
                index,
                r.map(|r| summarize(&r))
                    .map_err(|e| format!("simulation_error: {e}")),
            )
        };
        let progress = &mut |_: usize, _: f64, _: f64| !cancel.load(Ordering::Relaxed);
        crate::sim::batch::run_with_lanes(lanes, &mut runs, progress, done);
    };
    if threads <= 1 {
        worker();
    } else {
        std::thread::scope(|s| {
            for _ in 0..threads {
                s.spawn(worker);
            }
        });
    }
    let rows: Vec<SweepRow> = rows
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .0
        .into_iter()
        .flatten()
        .collect();
    table(plan, rows, clock.elapsed_s())
}

/// Run `index`'s row: its swept values and its summary, or why it failed
/// (`"code: message"`).
pub fn row(plan: &SweepPlan, index: u32, outcome: Result<SweepRunSummary, String>) -> SweepRow {
    let (status, error, summary) = match outcome {
        Ok(s) => (coopsim_api::JobStatus::Succeeded, None, Some(s)),
        Err(e) => (coopsim_api::JobStatus::Failed, Some(e), None),
    };
    SweepRow {
        index,
        values: plan.values(index as usize),
        status,
        error,
        summary,
    }
}

/// The sweep's table from its rows (every run's, in index order) and its wall time.
pub fn table(plan: &SweepPlan, rows: Vec<SweepRow>, wall_time_s: f64) -> SweepResult {
    let succeeded = rows
        .iter()
        .filter(|r| r.status == coopsim_api::JobStatus::Succeeded)
        .count() as u32;
    SweepResult {
        format: coopsim_api::SWEEP_FORMAT.into(),
        name: plan.name.clone(),
        parameters: plan.parameters.clone(),
        runs: rows.len() as u32,
        succeeded,
        failed: rows.len() as u32 - succeeded,
        aggregates: aggregates(&rows),
        rows,
        wall_time_s,
    }
}
