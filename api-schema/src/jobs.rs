//! Wire types of the job service: job submissions (a run, a preset with overrides, a
//! sweep), job views, sweep results and the one error shape (RFC 9457 problem details).

use crate::FieldError;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;

/// Version tag of the sweep result format.
pub const SWEEP_FORMAT: &str = "coopsim-sweep-v1";

/// The body of `POST /v1/jobs`: exactly one of `scenario`, `preset` or `sweep`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct JobRequest {
    /// A full v1 scenario to run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<crate::Scenario>))]
    pub scenario: Option<Value>,
    /// The name of a built-in preset to run (see `GET /v1/presets`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// With `preset`: values to set in the preset's scenario, keyed by JSON pointer
    /// (RFC 6901), e.g. `{"/controller/sigma/0": 0.5, "/sim/duration": 20}`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overrides: Option<BTreeMap<String, Value>>,
    /// A parameter sweep (grid or Monte Carlo) over a base scenario.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepSpec>,
    /// A free label shown in job listings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
}

/// The JSON pointers into a scenario that a request may name (a sweep's grid axis or
/// perturbation, a preset's override), as an ECMA-262 regular expression (the dialect of
/// OpenAPI's `pattern`): one or more RFC 6901 reference tokens, each non-empty, with `~`
/// only in the escapes `~0` and `~1`. No field of a scenario has an empty name, so `"/"`
/// (the root's empty key), `"/sim/"` and `"/sim//dt"` never name one and the server
/// refuses them (422); the schema says so instead of admitting every string that starts
/// with `/`. That the pointer exists in the base scenario stays a 422 of its own.
pub const SCENARIO_POINTER_PATTERN: &str = "^(/([^/~]|~[01])+)+$";

/// The base scenario of a sweep: `{"scenario": ...}` or `{"preset": NAME, "overrides": {...}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SweepBase {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<crate::Scenario>))]
    pub scenario: Option<Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overrides: Option<BTreeMap<String, Value>>,
}

/// A sweep: a base scenario and either a grid (cartesian product of the axes) or a
/// seeded Monte Carlo over perturbations. Every run is a full simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    pub base: SweepBase,
    /// Grid axes; the runs are the cartesian product, the last axis varying fastest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<Vec<GridAxis>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub monte_carlo: Option<MonteCarloSpec>,
}

/// One grid axis: a JSON pointer into the scenario and the values it takes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct GridAxis {
    /// JSON pointer into the scenario, e.g. `/controller/sigma/0`.
    pub path: String,
    /// The values (any JSON: numbers, strings such as `"sampled"`, arrays).
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<Object>))]
    pub values: Vec<Value>,
}

/// A seeded Monte Carlo sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    /// Number of runs.
    pub samples: u32,
    /// Seed of the generator (SplitMix64 + Box-Muller): the same seed gives the same runs.
    pub seed: u64,
    pub perturbations: Vec<Perturbation>,
}

/// How a drawn number is applied to the base value at `path`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum PerturbationMode {
    /// value = draw
    Set,
    /// value = base + draw
    Add,
    /// value = base * draw
    Scale,
}

/// The distribution of a perturbation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Distribution {
    /// Uniform on [`low`, `high`].
    Uniform,
    /// Normal with `mean` and standard deviation `std`.
    Normal,
}

/// One perturbed number of the scenario, e.g.
/// `{"path": "/object/mass", "mode": "add", "distribution": "normal", "mean": 0, "std": 0.1}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Perturbation {
    /// JSON pointer to a number of the scenario, e.g. `/object/mass`.
    pub path: String,
    pub mode: PerturbationMode,
    pub distribution: Distribution,
    /// Uniform: lower bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub low: Option<f64>,
    /// Uniform: upper bound (>= low).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high: Option<f64>,
    /// Normal: mean.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    /// Normal: standard deviation (>= 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std: Option<f64>,
}

/// What a job does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum JobKind {
    Run,
    Sweep,
    /// A teaching lab run for a class: every student's variant and answers (the
    /// instructor sheet).
    Class,
}

impl JobKind {
    pub fn as_str(self) -> &'static str {
        match self {
            JobKind::Run => "run",
            JobKind::Sweep => "sweep",
            JobKind::Class => "class",
        }
    }
    pub fn parse(s: &str) -> Option<JobKind> {
        [JobKind::Run, JobKind::Sweep, JobKind::Class]
            .into_iter()
            .find(|k| k.as_str() == s)
    }
}

/// The life of a job: `queued -> running -> succeeded | failed | cancelled`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub const ALL: [JobStatus; 5] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }
    pub fn parse(s: &str) -> Option<JobStatus> {
        JobStatus::ALL.into_iter().find(|x| x.as_str() == s)
    }
    /// Whether the job has ended (it will not change any more).
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

/// What a job is doing: waiting for a worker, resolving a sweep to its runs,
/// simulating, or ended. Ordered as a job goes through them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum JobPhase {
    #[default]
    Queued,
    /// A sweep is expanded to its runs (and finished runs of an interrupted attempt
    /// are read back).
    Resolving,
    Running,
    Done,
}

/// Progress of a job.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Progress {
    /// What the job is doing (absent in progress stored before phases: `queued`).
    #[serde(default)]
    pub phase: JobPhase,
    /// Fraction done, in [0, 1].
    pub fraction: f64,
    /// Simulated time reached [s] (summed over the runs of a sweep).
    pub simulated_time: f64,
    /// Simulated time of the whole job [s] (summed over the runs of a sweep).
    pub simulated_duration: f64,
    /// Runs finished (1 for a finished single run).
    pub runs_done: u32,
    pub runs_total: u32,
}

/// Why a job failed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct JobError {
    /// `simulation_error` (diverged, singular, bad geometry found at run time) or
    /// `internal_error` (a bug: a caught panic).
    pub code: String,
    pub message: String,
}

/// A job as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Job {
    pub id: u64,
    pub kind: JobKind,
    pub status: JobStatus,
    pub label: Option<String>,
    /// The scenario's (or the sweep base's) name.
    pub name: Option<String>,
    /// RFC 3339 UTC timestamps.
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub progress: Progress,
    /// How many times the job was started (more than 1 after a restart re-ran it).
    pub attempts: u32,
    pub error: Option<JobError>,
    /// Links to the job's resources.
    pub links: JobLinks,
}

/// Where to find a job's resources.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct JobLinks {
    #[serde(rename = "self")]
    pub self_: String,
    pub result: String,
    pub series_csv: String,
    pub events: String,
    pub cancel: String,
}

/// A page of jobs, newest first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct JobList {
    pub jobs: Vec<Job>,
    /// Jobs matching the filter in all.
    pub total: u64,
    pub limit: u32,
    pub offset: u64,
}

/// The summary quantities of one run of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SweepRunSummary {
    /// Final internal wrench V^+ h [N, N m].
    pub h_int: [f64; 6],
    /// Final end-effector errors [e_1, e_2] of (21).
    pub ee_errors: [[f64; 6]; 2],
    pub abs_pos_err_norm: f64,
    pub abs_ori_err_angle: f64,
    pub rel_pos_err_norm: f64,
    pub rel_ori_err_angle: f64,
    /// Final Lyapunov function [J].
    pub lyapunov: f64,
    /// The predicted steady internal wrench (null when no prediction applies).
    pub prediction_h_int: Option<[f64; 6]>,
    pub prediction_ee_errors: Option<[[f64; 6]; 2]>,
    /// Largest |tau| over joints and steps [N m].
    pub max_abs_torque: f64,
    /// Largest constraint drift [m], [rad].
    pub max_position_drift: f64,
    pub max_orientation_drift: f64,
    pub max_lyapunov_increase: f64,
    pub warnings: Vec<String>,
}

/// One row of a sweep result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SweepRow {
    /// Run index (grid order, or Monte Carlo draw order).
    pub index: u32,
    /// The values at the sweep's parameters, in the order of `parameters`.
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<Object>))]
    pub values: Vec<Value>,
    /// `succeeded` or `failed`.
    pub status: JobStatus,
    /// Why the run failed.
    pub error: Option<String>,
    pub summary: Option<SweepRunSummary>,
}

/// Statistics of one scalar over the succeeded runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Aggregate {
    pub min: f64,
    pub max: f64,
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

/// The result of a sweep: one row per run plus aggregates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SweepResult {
    /// Always [`SWEEP_FORMAT`].
    pub format: String,
    pub name: Option<String>,
    /// The JSON pointers that vary.
    pub parameters: Vec<String>,
    pub runs: u32,
    pub succeeded: u32,
    pub failed: u32,
    pub rows: Vec<SweepRow>,
    /// Min/max/mean/std over the succeeded runs of each scalar summary quantity
    /// (`abs_pos_err_norm`, ..., `h_int_0` .. `h_int_5`, `max_abs_torque`, ...).
    pub aggregates: BTreeMap<String, Aggregate>,
    /// Wall-clock time of the whole sweep [s].
    pub wall_time_s: f64,
}

/// A preset as listed by the API.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PresetInfo {
    pub name: String,
    pub title: String,
    /// What it shows and which equations.
    pub description: String,
    /// Simulated duration [s].
    pub duration: f64,
}

/// A preset with its full scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PresetDetail {
    #[serde(flatten)]
    pub info: PresetInfo,
    pub scenario: crate::Scenario,
}

/// The one error shape of the API (RFC 9457 problem details, `application/problem+json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Problem {
    /// A URI reference naming the problem type, e.g. `/problems/validation`.
    #[serde(rename = "type")]
    pub type_: String,
    pub title: String,
    /// The HTTP status code.
    pub status: u16,
    pub detail: String,
    /// Per-field problems of a validation error (field = JSON pointer into the request body).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<FieldError>,
}
