//! The HTTP API (versioned under `/v1`), documented by the OpenAPI 3.1 document that
//! utoipa generates from these handlers and the `coopsim-api` types.

use crate::jobs::{ControlError, JobSpec, Limits, Manager, Submission, SubmitError, freeze_sweep};
use crate::problem::{ApiError, JsonBody};
use crate::store::JobRecord;
use crate::time::rfc3339;
use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use coopsim_api::{
    FieldError, Job, JobKind, JobLinks, JobList, JobRequest, JobStatus, PresetDetail, PresetInfo,
    Problem, Progress, SimResult, SweepResult, ValidationErrors,
};
use coopsim_sim::plot::{PlotKind, draw_run, draw_sweep};
use coopsim_sim::{presets, sweep};
use std::collections::HashMap;
use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Shared state of the handlers.
#[derive(Clone)]
pub struct AppState {
    pub manager: Arc<Manager>,
}

type ApiResult<T> = Result<T, ApiError>;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "coopsim job service",
        description = "Long regulation runs and parameter sweeps of two robot arms rigidly holding one object, under the task-space scheme of Caccavale, Chiacchio & Chiaverini (Automatica 2000). Scenarios and results are the same JSON as the coopsim CLI and the browser page. Every error is an RFC 9457 problem (application/problem+json); validation errors name the field as a JSON pointer into the request body.",
        license(name = "MIT OR Apache-2.0")
    ),
    tags(
        (name = "jobs", description = "Submit, follow, fetch and control jobs"),
        (name = "catalogue", description = "Presets and the scenario schema"),
        (name = "operations", description = "Health and metrics")
    )
)]
struct ApiDoc;

/// The router of all documented routes, with its OpenAPI document.
pub fn router() -> (axum::Router<AppState>, utoipa::openapi::OpenApi) {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(create_job, list_jobs))
        .routes(routes!(get_job, delete_job))
        .routes(routes!(get_result))
        .routes(routes!(get_series_csv))
        .routes(routes!(get_plot))
        .routes(routes!(cancel_job))
        .routes(routes!(job_events))
        .routes(routes!(list_presets))
        .routes(routes!(get_preset))
        .routes(routes!(scenario_schema))
        .routes(routes!(healthz))
        .routes(routes!(metrics))
        .split_for_parts()
}

fn links(id: u64) -> JobLinks {
    let base = format!("/v1/jobs/{id}");
    JobLinks {
        result: format!("{base}/result"),
        series_csv: format!("{base}/series.csv"),
        events: format!("{base}/events"),
        cancel: format!("{base}/cancel"),
        self_: base,
    }
}

fn job_view(m: &Manager, rec: JobRecord) -> Job {
    let progress = if rec.status.is_terminal() {
        rec.progress
    } else {
        m.live_progress(rec.id)
            .map(|rx| *rx.borrow())
            .unwrap_or(rec.progress)
    };
    Job {
        id: rec.id,
        kind: rec.kind,
        status: rec.status,
        label: rec.label,
        name: rec.name,
        created_at: rfc3339(rec.created_ms),
        started_at: rec.started_ms.map(rfc3339),
        finished_at: rec.finished_ms.map(rfc3339),
        progress,
        attempts: rec.attempts,
        error: rec.error,
        links: links(rec.id),
    }
}

fn parse_id(s: &str) -> ApiResult<u64> {
    s.parse::<u64>()
        .ok()
        .filter(|&i| i > 0 && i <= i64::MAX as u64)
        .ok_or_else(|| {
            ApiError::bad_parameter(
                "{id}",
                format!("{s:?} is not a job id (a positive integer)"),
            )
        })
}

/// One job by id. A primary-key lookup takes microseconds, so it runs inline on the
/// executor: handing it to the blocking pool cost more than the query (and showed in
/// the p99 latency of `GET /v1/jobs/{id}` with every worker busy).
async fn load(m: &Arc<Manager>, id: u64) -> ApiResult<JobRecord> {
    m.store
        .get(id)?
        .ok_or_else(|| ApiError::not_found(format!("no job {id}")))
}

fn one(field: impl Into<String>, problem: impl Into<String>) -> ApiError {
    ApiError::validation(ValidationErrors::one(FieldError::new(field, problem)))
}

const LABEL_MAX: usize = 200;

/// Resolves a request to what a worker runs (CPU work: called on a blocking thread).
fn resolve(req: JobRequest, limits: &Limits) -> ApiResult<Submission> {
    let (max_runs, max_steps) = (limits.max_sweep_runs, limits.max_job_steps);
    if let Some(l) = &req.label
        && l.chars().count() > LABEL_MAX
    {
        return Err(one("/label", format!("at most {LABEL_MAX} characters")));
    }
    if let Some(spec) = req.sweep {
        for (k, given) in [
            ("scenario", req.scenario.is_some()),
            ("preset", req.preset.is_some()),
            ("overrides", req.overrides.is_some()),
        ] {
            if given {
                return Err(one(
                    format!("/{k}"),
                    "a sweep carries its own base in /sweep/base: do not also give it at the top level",
                ));
            }
        }
        let plan = sweep::expand_sweep(&spec, max_runs).map_err(ApiError::validation)?;
        let steps = plan.total_steps();
        if steps > max_steps {
            return Err(one(
                "/sweep",
                format!(
                    "the sweep needs {steps} integration steps in all, more than the limit of {max_steps}: fewer runs, a shorter duration or a larger dt"
                ),
            ));
        }
        let duration = plan.simulated_duration();
        return Ok(Submission {
            name: plan.name,
            label: req.label,
            progress: Progress {
                simulated_duration: duration,
                runs_total: plan.runs.len() as u32,
                ..Progress::default()
            },
            spec: JobSpec::Sweep {
                sweep: freeze_sweep(spec, plan.base),
            },
        });
    }
    let inline = req.scenario.is_some();
    let r = sweep::resolve_base(
        req.scenario.as_ref(),
        req.preset.as_deref(),
        req.overrides.as_ref(),
        "",
    )
    .map_err(ApiError::validation)?;
    let steps = r.scenario.sim.steps();
    if steps > max_steps {
        let field = if inline {
            "/scenario/sim/duration"
        } else {
            "/preset"
        };
        return Err(one(
            field,
            format!(
                "the run needs {steps} integration steps, more than the limit of {max_steps}: a shorter duration or a larger dt"
            ),
        ));
    }
    Ok(Submission {
        name: r.scenario.name.clone(),
        label: req.label,
        progress: Progress {
            simulated_duration: r.scenario.sim.duration,
            runs_total: 1,
            ..Progress::default()
        },
        spec: JobSpec::Run {
            scenario: Box::new(r.scenario),
        },
    })
}

/// Submit a job: a scenario, a preset with overrides, or a sweep.
#[utoipa::path(
    post, path = "/v1/jobs", tag = "jobs",
    request_body(content = JobRequest, description = "Exactly one of `scenario`, `preset` (+ `overrides`) or `sweep`."),
    responses(
        (status = 202, description = "Queued; `Location` names the job", body = Job),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid request; `errors` names each field", body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "Queue full; see `Retry-After`", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Shutting down or storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn create_job(
    State(s): State<AppState>,
    JsonBody(req): JsonBody<JobRequest>,
) -> ApiResult<Response> {
    let m = s.manager.clone();
    if m.is_shutting_down() {
        return Err(ApiError::unavailable("the server is shutting down"));
    }
    let limits = m.limits.clone();
    let sub = tokio::task::spawn_blocking(move || resolve(req, &limits))
        .await
        .map_err(|e| {
            ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                "Internal error",
                e.to_string(),
            )
        })??;
    let rec = m.submit(sub).await.map_err(|e| match e {
        SubmitError::QueueFull { retry_after_s } => {
            let mut e = ApiError::new(
                StatusCode::TOO_MANY_REQUESTS,
                "queue-full",
                "The job queue is full",
                format!(
                    "{} jobs are waiting (the limit); retry in about {retry_after_s} s",
                    m.limits.queue_limit
                ),
            );
            e.retry_after = Some(retry_after_s);
            e
        }
        SubmitError::ShuttingDown => ApiError::unavailable("the server is shutting down"),
        SubmitError::Store(e) => e.into(),
    })?;
    let job = job_view(&m, rec);
    let mut r = (StatusCode::ACCEPTED, Json(&job)).into_response();
    r.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&job.links.self_).expect("ascii"),
    );
    Ok(r)
}

const PAGE_MAX: u32 = 500;

/// List jobs, newest first.
#[utoipa::path(
    get, path = "/v1/jobs", tag = "jobs",
    params(
        ("status" = Option<JobStatus>, Query, description = "Only jobs with this status"),
        ("limit" = Option<u32>, Query, description = "Page size, 1..=500 (default 50)"),
        ("offset" = Option<u64>, Query, description = "Jobs to skip (default 0)"),
    ),
    responses(
        (status = 200, description = "A page of jobs", body = JobList),
        (status = 400, description = "Bad query parameter", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn list_jobs(
    State(s): State<AppState>,
    Query(q): Query<HashMap<String, String>>,
) -> ApiResult<Json<JobList>> {
    let mut status = None;
    let mut limit = 50u32;
    let mut offset = 0u64;
    for (k, v) in &q {
        match k.as_str() {
            "status" => {
                status = Some(JobStatus::parse(v).ok_or_else(|| {
                    ApiError::bad_parameter(
                        "?status",
                        format!(
                            "{v:?} is not one of queued, running, succeeded, failed, cancelled"
                        ),
                    )
                })?)
            }
            "limit" => {
                limit = v
                    .parse()
                    .ok()
                    .filter(|l| (1..=PAGE_MAX).contains(l))
                    .ok_or_else(|| {
                        ApiError::bad_parameter(
                            "?limit",
                            format!("must be an integer in [1, {PAGE_MAX}], got {v:?}"),
                        )
                    })?
            }
            "offset" => {
                offset = v.parse().ok().ok_or_else(|| {
                    ApiError::bad_parameter(
                        "?offset",
                        format!("must be a non-negative integer, got {v:?}"),
                    )
                })?
            }
            other => {
                return Err(ApiError::bad_parameter(
                    &format!("?{other}"),
                    "unknown query parameter (known: status, limit, offset)",
                ));
            }
        }
    }
    let (rows, total) = s
        .manager
        .with_store(move |store| store.list(status, limit, offset))
        .await?;
    Ok(Json(JobList {
        jobs: rows.into_iter().map(|r| job_view(&s.manager, r)).collect(),
        total,
        limit,
        offset,
    }))
}

/// A job's status, progress and timestamps.
#[utoipa::path(
    get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = u64, Path, description = "Job id")),
    responses(
        (status = 200, description = "The job", body = Job),
        (status = 400, description = "Bad id", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_job(State(s): State<AppState>, Path(id): Path<String>) -> ApiResult<Json<Job>> {
    let rec = load(&s.manager, parse_id(&id)?).await?;
    Ok(Json(job_view(&s.manager, rec)))
}

/// Delete a job and its result (a job that has not ended is cancelled first).
#[utoipa::path(
    delete, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = u64, Path, description = "Job id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn delete_job(State(s): State<AppState>, Path(id): Path<String>) -> ApiResult<StatusCode> {
    let id = parse_id(&id)?;
    s.manager.delete(id).await.map_err(control_error(id))?;
    Ok(StatusCode::NO_CONTENT)
}

fn control_error(id: u64) -> impl Fn(ControlError) -> ApiError {
    move |e| match e {
        ControlError::NotFound => ApiError::not_found(format!("no job {id}")),
        ControlError::Finished(s) => {
            ApiError::conflict(format!("job {id} has already ended ({})", s.as_str()))
        }
        ControlError::Store(e) => e.into(),
    }
}

/// Cancel a job: a queued job at once, a running one within 100 ms.
#[utoipa::path(
    post, path = "/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = u64, Path, description = "Job id")),
    responses(
        (status = 202, description = "Cancellation requested (or done); the job as it is now", body = Job),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has already ended", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn cancel_job(
    State(s): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<(StatusCode, Json<Job>)> {
    let id = parse_id(&id)?;
    let rec = s.manager.cancel(id).await.map_err(control_error(id))?;
    Ok((StatusCode::ACCEPTED, Json(job_view(&s.manager, rec))))
}

async fn finished_result(s: &AppState, id: u64) -> ApiResult<(JobRecord, String)> {
    let rec = load(&s.manager, id).await?;
    if rec.status != JobStatus::Succeeded {
        let why = match (&rec.status, &rec.error) {
            (JobStatus::Failed, Some(e)) => format!("job {id} failed ({}): {}", e.code, e.message),
            (st, _) => format!("job {id} is {}: no result yet", st.as_str()),
        };
        return Err(ApiError::conflict(why));
    }
    let text = s
        .manager
        .with_store(move |store| store.result(id))
        .await?
        .ok_or_else(|| ApiError::not_found(format!("job {id} has no stored result")))?;
    Ok((rec, text))
}

/// The result: a run's result (`coopsim-result-v1`, as `coopsim run` prints it) or a
/// sweep's table (`coopsim-sweep-v1`).
#[utoipa::path(
    get, path = "/v1/jobs/{id}/result", tag = "jobs",
    params(
        ("id" = u64, Path, description = "Job id"),
        ("series" = Option<bool>, Query, description = "Runs: `false` leaves out the time series"),
    ),
    responses(
        (status = 200, description = "The result", body = SimResult),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not finished, failed or cancelled", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_result(
    State(s): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
) -> ApiResult<Response> {
    let id = parse_id(&id)?;
    let mut series = true;
    for (k, v) in &q {
        match (k.as_str(), v.as_str()) {
            ("series", "true") => series = true,
            ("series", "false") => series = false,
            ("series", _) => {
                return Err(ApiError::bad_parameter(
                    "?series",
                    format!("must be true or false, got {v:?}"),
                ));
            }
            (other, _) => {
                return Err(ApiError::bad_parameter(
                    &format!("?{other}"),
                    "unknown query parameter (known: series)",
                ));
            }
        }
    }
    let (rec, mut text) = finished_result(&s, id).await?;
    if !series && rec.kind == JobKind::Run {
        let mut r: SimResult = serde_json::from_str(&text)
            .map_err(|e| ApiError::unavailable(format!("stored result unreadable: {e}")))?;
        r.series.clear();
        text = serde_json::to_string(&r).expect("a result serialises");
    }
    Ok(([(header::CONTENT_TYPE, "application/json")], text).into_response())
}

/// Shortest round-trip decimal (the same digits as the JSON result).
fn csv_f(v: f64) -> String {
    serde_json::to_string(&v).expect("a float serialises")
}

/// Column names of a joint-space series: `{prefix}{arm}_{joint}` (1-based) when the
/// result says each arm's n, else `{prefix}{k}` for results stored before per-arm models.
fn joint_columns(r: &SimResult, prefix: &str) -> Vec<String> {
    match r.arms.as_slice() {
        [a, b] => (0..a.n)
            .map(|j| format!("{prefix}1_{}", j + 1))
            .chain((0..b.n).map(|j| format!("{prefix}2_{}", j + 1)))
            .collect(),
        _ => {
            let n = r.series.first().map_or(0, |s| s.q.len());
            (1..=n).map(|k| format!("{prefix}{k}")).collect()
        }
    }
}

fn run_csv(r: &SimResult) -> String {
    let mut out = String::from("t");
    for c in joint_columns(r, "q") {
        out.push(',');
        out.push_str(&c);
    }
    for what in ["h_int", "h_ext"] {
        for c in ["fx", "fy", "fz", "mx", "my", "mz"] {
            out.push_str(&format!(",{what}_{c}"));
        }
    }
    out.push_str(",abs_pos_err_norm,abs_ori_err_angle,rel_pos_err_norm,rel_ori_err_angle,lyapunov,drift_position,drift_orientation");
    for c in joint_columns(r, "tau") {
        out.push(',');
        out.push_str(&c);
    }
    out.push('\n');
    for x in &r.series {
        let mut row = vec![csv_f(x.t)];
        row.extend(x.q.iter().map(|&v| csv_f(v)));
        row.extend(x.h_int.iter().map(|&v| csv_f(v)));
        row.extend(x.h_ext.iter().map(|&v| csv_f(v)));
        for v in [
            x.abs_pos_err_norm,
            x.abs_ori_err_angle,
            x.rel_pos_err_norm,
            x.rel_ori_err_angle,
            x.lyapunov,
            x.constraint_drift.position,
            x.constraint_drift.orientation,
        ] {
            row.push(csv_f(v));
        }
        row.extend(x.tau.iter().map(|&v| csv_f(v)));
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

fn csv_cell(v: &serde_json::Value) -> String {
    let s = match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s
    }
}

fn sweep_csv(r: &SweepResult) -> String {
    let columns = sweep::column_names(r);
    let mut head = vec!["index".to_string(), "status".to_string()];
    head.extend(
        r.parameters
            .iter()
            .map(|p| csv_cell(&serde_json::Value::String(p.clone()))),
    );
    head.extend(columns.iter().cloned());
    head.push("error".into());
    let mut out = head.join(",") + "\n";
    for row in &r.rows {
        let mut cells = vec![row.index.to_string(), row.status.as_str().to_string()];
        cells.extend(row.values.iter().map(csv_cell));
        let vals: HashMap<String, f64> = row
            .summary
            .as_ref()
            .map(|s| sweep::scalar_columns(s).into_iter().collect())
            .unwrap_or_default();
        cells.extend(
            columns
                .iter()
                .map(|c| vals.get(c).map(|&v| csv_f(v)).unwrap_or_default()),
        );
        cells.push(
            row.error
                .as_ref()
                .map(|e| csv_cell(&serde_json::Value::String(e.clone())))
                .unwrap_or_default(),
        );
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}

/// The time series of a run as CSV (one row per recorded sample), or a sweep's table.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/series.csv", tag = "jobs",
    params(("id" = u64, Path, description = "Job id")),
    responses(
        (status = 200, description = "CSV with a header row", body = String, content_type = "text/csv"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not finished", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_series_csv(State(s): State<AppState>, Path(id): Path<String>) -> ApiResult<Response> {
    let id = parse_id(&id)?;
    let (rec, text) = finished_result(&s, id).await?;
    let csv = tokio::task::spawn_blocking(move || -> Result<String, String> {
        Ok(match rec.kind {
            JobKind::Run => run_csv(&serde_json::from_str(&text).map_err(|e| e.to_string())?),
            JobKind::Sweep => sweep_csv(&serde_json::from_str(&text).map_err(|e| e.to_string())?),
        })
    })
    .await
    .map_err(|e| ApiError::unavailable(e.to_string()))?
    .map_err(|e| ApiError::unavailable(format!("stored result unreadable: {e}")))?;
    Ok((
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8".to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"job-{id}.csv\""),
            ),
        ],
        csv,
    )
        .into_response())
}

fn size_param(q: &HashMap<String, String>, name: &str, default: u32) -> ApiResult<u32> {
    match q.get(name) {
        None => Ok(default),
        Some(v) => v
            .parse()
            .ok()
            .filter(|x| (200..=4000).contains(x))
            .ok_or_else(|| {
                ApiError::bad_parameter(
                    &format!("?{name}"),
                    format!("must be an integer in [200, 4000], got {v:?}"),
                )
            }),
    }
}

/// A plot as SVG: for runs `abs-errors`, `rel-errors`, `internal-forces` or `lyapunov`;
/// for sweeps any summary column (e.g. `h_int_0.svg?parameter=0`) against a parameter.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/plots/{file}", tag = "jobs",
    params(
        ("id" = u64, Path, description = "Job id"),
        ("file" = String, Path, description = "`abs-errors.svg`, `rel-errors.svg`, `internal-forces.svg`, `lyapunov.svg`; for sweeps `<column>.svg`"),
        ("width" = Option<u32>, Query, description = "Pixels, 200..=4000 (default 800)"),
        ("height" = Option<u32>, Query, description = "Pixels, 200..=4000 (default 600)"),
        ("parameter" = Option<usize>, Query, description = "Sweeps: index of the swept parameter on the x axis (default 0)"),
    ),
    responses(
        (status = 200, description = "SVG image", body = String, content_type = "image/svg+xml"),
        (status = 404, description = "No such job or plot", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not finished", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_plot(
    State(s): State<AppState>,
    Path((id, file)): Path<(String, String)>,
    Query(q): Query<HashMap<String, String>>,
) -> ApiResult<Response> {
    let id = parse_id(&id)?;
    for k in q.keys() {
        if !["width", "height", "parameter"].contains(&k.as_str()) {
            return Err(ApiError::bad_parameter(
                &format!("?{k}"),
                "unknown query parameter (known: width, height, parameter)",
            ));
        }
    }
    let (w, h) = (
        size_param(&q, "width", 800)?,
        size_param(&q, "height", 600)?,
    );
    let name = file
        .strip_suffix(".svg")
        .ok_or_else(|| {
            ApiError::not_found(format!(
                "plots are SVG files: {file:?} does not end in .svg"
            ))
        })?
        .to_string();
    let (rec, text) = finished_result(&s, id).await?;
    let param = match q.get("parameter") {
        None => 0,
        Some(v) => v.parse::<usize>().map_err(|_| {
            ApiError::bad_parameter(
                "?parameter",
                format!("must be a non-negative integer, got {v:?}"),
            )
        })?,
    };
    let svg = tokio::task::spawn_blocking(move || -> ApiResult<String> {
        let mut svg = String::new();
        {
            let root = plotters::prelude::SVGBackend::with_string(&mut svg, (w, h));
            let area = plotters::prelude::IntoDrawingArea::into_drawing_area(root);
            match rec.kind {
                JobKind::Run => {
                    let kind = PlotKind::from_slug(&name).ok_or_else(|| {
                        ApiError::not_found(format!("no plot {name:?}; runs have abs-errors, rel-errors, internal-forces, lyapunov"))
                    })?;
                    let r: SimResult = serde_json::from_str(&text).map_err(|e| ApiError::unavailable(e.to_string()))?;
                    draw_run(&area, &r, kind, None).map_err(|e| ApiError::unavailable(format!("plotting failed: {e}")))?;
                }
                JobKind::Sweep => {
                    let r: SweepResult = serde_json::from_str(&text).map_err(|e| ApiError::unavailable(e.to_string()))?;
                    if param >= r.parameters.len() {
                        return Err(ApiError::bad_parameter("?parameter", format!("the sweep has {} parameters", r.parameters.len())));
                    }
                    let known = sweep::column_names(&r);
                    if !known.contains(&name) {
                        return Err(ApiError::not_found(format!("no sweep column {name:?}; known: {}", known.join(", "))));
                    }
                    draw_sweep(&area, &r, param, &name).map_err(|e| ApiError::unavailable(format!("plotting failed: {e}")))?;
                }
            }
        }
        Ok(svg)
    })
    .await
    .map_err(|e| ApiError::unavailable(e.to_string()))??;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

/// Server-Sent Events: `progress` events (data: Progress JSON) while the job runs, then
/// one `status` event (data: the Job) when it has ended.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(("id" = u64, Path, description = "Job id")),
    responses(
        (status = 200, description = "An event stream", body = String, content_type = "text/event-stream"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn job_events(
    State(s): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<Sse<impl futures_util::Stream<Item = Result<Event, Infallible>>>> {
    let id = parse_id(&id)?;
    let rec = load(&s.manager, id).await?;
    let m = s.manager.clone();
    let rx = if rec.status.is_terminal() {
        None
    } else {
        m.live_progress(id)
    };
    let first = job_view(&m, rec);
    enum Phase {
        Start(Box<Job>),
        Follow,
        Done,
    }
    let shutdown = m.shutdown_signal();
    let stream = futures_util::stream::unfold(
        (Phase::Start(Box::new(first)), rx, shutdown, m),
        move |(phase, mut rx, mut shutdown, m)| async move {
            let status_event = |job: &Job| {
                Event::default()
                    .event("status")
                    .json_data(job)
                    .expect("a job serialises")
            };
            match phase {
                Phase::Done => None,
                Phase::Start(job) => {
                    if job.status.is_terminal() || rx.is_none() {
                        let ev = status_event(&job);
                        return Some((Ok(ev), (Phase::Done, rx, shutdown, m)));
                    }
                    let ev = Event::default()
                        .event("progress")
                        .json_data(job.progress)
                        .expect("progress serialises");
                    Some((Ok(ev), (Phase::Follow, rx, shutdown, m)))
                }
                Phase::Follow => {
                    let r = rx.as_mut().expect("following a live job");
                    tokio::select! {
                        changed = r.changed() => {
                            if changed.is_ok() {
                                let p = *r.borrow_and_update();
                                let ev = Event::default().event("progress").json_data(p).expect("progress serialises");
                                Some((Ok(ev), (Phase::Follow, rx, shutdown, m)))
                            } else {
                                // The job ended: its final status is in the store.
                                let rec = m.with_store(move |store| store.get(id)).await.ok()??;
                                let job = job_view(&m, rec);
                                Some((Ok(status_event(&job)), (Phase::Done, None, shutdown, m)))
                            }
                        }
                        _ = shutdown.changed() => None,
                    }
                }
            }
        },
    );
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}

fn preset_info(p: &presets::Preset) -> PresetInfo {
    PresetInfo {
        name: p.name.into(),
        title: p.title.into(),
        description: p.description.into(),
        duration: p.scenario.sim.duration,
    }
}

/// The built-in presets, with what each shows and which equations.
#[utoipa::path(get, path = "/v1/presets", tag = "catalogue", responses((status = 200, description = "The presets", body = Vec<PresetInfo>)))]
async fn list_presets() -> Json<Vec<PresetInfo>> {
    Json(presets::presets().iter().map(preset_info).collect())
}

/// One preset with its full scenario (a starting point for your own).
#[utoipa::path(
    get, path = "/v1/presets/{name}", tag = "catalogue",
    params(("name" = String, Path, description = "Preset name")),
    responses(
        (status = 200, description = "The preset and its scenario", body = PresetDetail),
        (status = 404, description = "No such preset", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_preset(Path(name): Path<String>) -> ApiResult<Json<PresetDetail>> {
    let p = presets::preset(&name).ok_or_else(|| {
        ApiError::not_found(format!(
            "no preset {name:?}; available: {}",
            presets::preset_names().join(", ")
        ))
    })?;
    Ok(Json(PresetDetail {
        info: preset_info(&p),
        scenario: p.scenario,
    }))
}

/// The JSON Schema (2020-12) of scenario format v1.
pub fn scenario_json_schema() -> serde_json::Value {
    use utoipa::{PartialSchema, ToSchema};
    let mut deps = Vec::new();
    <coopsim_api::Scenario as ToSchema>::schemas(&mut deps);
    let mut defs = serde_json::Map::new();
    for (name, schema) in deps {
        defs.insert(
            name,
            serde_json::to_value(schema).expect("a schema serialises"),
        );
    }
    let mut root = serde_json::to_value(<coopsim_api::Scenario as PartialSchema>::schema())
        .expect("a schema serialises");
    fn rewrite(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                if let Some(serde_json::Value::String(r)) = map.get_mut("$ref")
                    && let Some(name) = r.strip_prefix("#/components/schemas/")
                {
                    *r = format!("#/$defs/{name}");
                }
                map.values_mut().for_each(rewrite);
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(rewrite),
            _ => {}
        }
    }
    let mut defs = serde_json::Value::Object(defs);
    rewrite(&mut root);
    rewrite(&mut defs);
    if let serde_json::Value::Object(map) = &mut root {
        map.insert(
            "$schema".into(),
            "https://json-schema.org/draft/2020-12/schema".into(),
        );
        map.insert("$id".into(), "/v1/schema/scenario".into());
        map.insert("title".into(), "coopsim scenario format v1".into());
        map.insert("$defs".into(), defs);
    }
    root
}

/// The JSON Schema of scenario format v1 (for editors and client generators).
#[utoipa::path(get, path = "/v1/schema/scenario", tag = "catalogue", responses((status = 200, description = "JSON Schema 2020-12", body = Object)))]
async fn scenario_schema() -> Response {
    let mut r = Json(scenario_json_schema()).into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/schema+json"),
    );
    r
}

/// Liveness and readiness: 200 when the store answers, 503 otherwise.
#[utoipa::path(get, path = "/healthz", tag = "operations", responses((status = 200, description = "Healthy", body = Object), (status = 503, description = "Unhealthy or shutting down", body = Problem, content_type = "application/problem+json")))]
async fn healthz(State(s): State<AppState>) -> ApiResult<Json<serde_json::Value>> {
    s.manager.with_store(|store| store.counts()).await?;
    if s.manager.is_shutting_down() {
        return Err(ApiError::unavailable("the server is shutting down"));
    }
    Ok(Json(
        serde_json::json!({"status": "ok", "queued": s.manager.queue_len(), "workers": s.manager.limits.workers}),
    ))
}

/// Prometheus metrics: jobs by status, simulated seconds, steps and steps per second.
#[utoipa::path(get, path = "/metrics", tag = "operations", responses((status = 200, description = "Prometheus text format 0.0.4", body = String, content_type = "text/plain")))]
async fn metrics(State(s): State<AppState>) -> ApiResult<Response> {
    let counts = s.manager.with_store(|store| store.counts()).await?;
    let m = &s.manager.metrics;
    let steps = m.steps_total.load(Ordering::Relaxed);
    let busy = m.busy_us_total.load(Ordering::Relaxed) as f64 * 1e-6;
    let mut out = String::new();
    out.push_str("# HELP coopsim_jobs Stored jobs by status.\n# TYPE coopsim_jobs gauge\n");
    for (st, n) in counts {
        out.push_str(&format!("coopsim_jobs{{status=\"{}\"}} {n}\n", st.as_str()));
    }
    let lines = [
        (
            "coopsim_queue_length",
            "gauge",
            "Jobs waiting for a worker.",
            s.manager.queue_len() as f64,
        ),
        (
            "coopsim_workers",
            "gauge",
            "Simulations that can run at once.",
            s.manager.limits.workers as f64,
        ),
        (
            "coopsim_runs_total",
            "counter",
            "Simulation runs completed since start.",
            m.runs_total.load(Ordering::Relaxed) as f64,
        ),
        (
            "coopsim_simulated_seconds_total",
            "counter",
            "Simulated time of completed runs since start.",
            m.simulated_us_total.load(Ordering::Relaxed) as f64 * 1e-6,
        ),
        (
            "coopsim_steps_total",
            "counter",
            "Integration steps of completed runs since start.",
            steps as f64,
        ),
        (
            "coopsim_busy_seconds_total",
            "counter",
            "Worker wall time spent simulating since start.",
            busy,
        ),
        (
            "coopsim_steps_per_second",
            "gauge",
            "Integration steps per second of worker time (one worker's throughput).",
            if busy > 0.0 { steps as f64 / busy } else { 0.0 },
        ),
    ];
    for (name, kind, help, v) in lines {
        out.push_str(&format!(
            "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {v}\n"
        ));
    }
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], out).into_response())
}

/// 404 for unknown API routes.
pub async fn api_not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::not_found(format!("no route {}", uri.path()))
}

/// 405 for a known route with another method.
pub async fn method_not_allowed(uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method-not-allowed",
        "Method not allowed",
        format!("{} does not accept this method", uri.path()),
    )
}
