//! The HTTP API (versioned under `/v1`), documented by the OpenAPI 3.1 document that
//! utoipa generates from these handlers and the `coopsim-api` types, refined with what
//! the types cannot say ([`openapi`]: `oneOf` request shapes, real ranges, links).

mod labs;
mod openapi;

use crate::jobs::{ControlError, JobSpec, Limits, Manager, Submission, SubmitError, freeze_sweep};
use crate::problem::{ApiError, ApiQuery, InRange, JsonBody};
use crate::store::JobRecord;
use crate::time::rfc3339;
use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use coopsim_api::{
    FieldError, Job, JobKind, JobLinks, JobList, JobRequest, JobStatus, PresetDetail, PresetInfo,
    Problem, Progress, SimResult, SweepResult, ValidationErrors,
};
use coopsim_sim::plot::{PlotKind, draw_run, draw_sweep};
use coopsim_sim::{presets, sweep};
use serde::Deserialize;
use std::collections::HashMap;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;
use utoipa::{IntoParams, OpenApi, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Shared state of the handlers.
#[derive(Clone)]
pub struct AppState {
    pub manager: Arc<Manager>,
    /// The instructor token: answers of the teaching labs only with it ([`labs`]).
    pub instructor: Option<Arc<crate::labs::InstructorToken>>,
}

type ApiResult<T> = Result<T, ApiError>;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "coopsim job service",
        description = "Long regulation runs and parameter sweeps of two robot arms rigidly holding one object, under the task-space scheme of Caccavale, Chiacchio & Chiaverini (Automatica 2000). Scenarios and results are the same JSON as the coopsim CLI and the browser page. Every error is an RFC 9457 problem (application/problem+json); validation errors name the field as a JSON pointer into the request body. Requests that change jobs must send JSON bodies (Content-Type: application/json) and, from a browser, come from this server's own page or an origin allowed with --cors-origin (else 403).",
        license(name = "MIT OR Apache-2.0")
    ),
    components(schemas(SweepResult, crate::labs::LabClassSheet)),
    tags(
        (name = "jobs", description = "Submit, follow, fetch and control jobs"),
        (name = "catalogue", description = "Presets and the scenario schema"),
        (name = "labs", description = "Teaching labs: the labs, students' variants, the class sheet (answers with the instructor token)"),
        (name = "operations", description = "Health and metrics")
    )
)]
struct ApiDoc;

/// The router of all documented routes, with its OpenAPI document (as served at
/// `/openapi.json`; ranges that depend on the limits are taken from `limits`).
pub fn router(limits: &Limits) -> (axum::Router<AppState>, serde_json::Value) {
    let (router, doc) = OpenApiRouter::with_openapi(ApiDoc::openapi())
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
        .routes(routes!(labs::list_labs))
        .routes(routes!(labs::get_lab))
        .routes(routes!(labs::get_variant))
        .routes(routes!(labs::lab_schema))
        .routes(routes!(labs::create_class))
        .routes(routes!(healthz))
        .routes(routes!(metrics))
        .split_for_parts();
    labs::shipped();
    let router = router.layer(axum::middleware::map_response(www_authenticate));
    let mut doc = serde_json::to_value(doc).unwrap_or_default();
    openapi::refine(&mut doc, limits);
    (router, doc)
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
        m.live_progress(rec.id).unwrap_or(rec.progress)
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

/// Job ids: 1 ..= `i64::MAX` (SQLite's integer key), as the OpenAPI document says.
pub const ID_MAX: u64 = i64::MAX as u64;

fn parse_id(s: &str) -> ApiResult<u64> {
    s.parse::<u64>()
        .ok()
        .filter(|&i| (1..=ID_MAX).contains(&i))
        .ok_or_else(|| {
            ApiError::bad_parameter(
                "{id}",
                format!("{s:?} is not a job id (an integer in [1, {ID_MAX}])"),
            )
        })
}

/// One job by id, read on the blocking pool (the reader pool of the store means it
/// does not wait behind a large result being read).
async fn load(m: &Arc<Manager>, id: u64) -> ApiResult<JobRecord> {
    m.with_store(move |store| store.get(id))
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no job {id}")))
}

fn one(field: impl Into<String>, problem: impl Into<String>) -> ApiError {
    ApiError::validation(ValidationErrors::one(FieldError::new(field, problem)))
}

/// Longest label [characters].
pub const LABEL_MAX: usize = 200;

/// The field that sets a run's sample count: `/sim/record_dt` where it is given (an
/// override or a grid value), else `/sim/duration` where that is given, else the
/// base's `record_dt`.
fn samples_field(given: impl Fn(&str) -> Option<String>, default: String) -> String {
    given("/sim/record_dt")
        .or_else(|| given("/sim/duration"))
        .unwrap_or(default)
}

fn too_many_samples(samples: u64, max: u64, dt_note: &str) -> String {
    format!(
        "the run records {samples} samples ({dt_note}), more than the limit of {max}: a larger record_dt or a shorter duration"
    )
}

/// Resolves a request to what a worker runs (CPU work: called on a blocking thread).
fn resolve(req: JobRequest, limits: &Limits) -> ApiResult<Submission> {
    let (max_runs, max_steps, max_samples) = (
        limits.max_sweep_runs,
        limits.max_job_steps,
        limits.max_run_samples,
    );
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
        let plan = sweep::plan_sweep(&spec, max_runs, sweep::Check::Submission)
            .map_err(ApiError::validation)?;
        let sizes = plan.sizes();
        if let Some((run, size)) = sizes
            .iter()
            .enumerate()
            .find_map(|(i, s)| s.filter(|s| s.samples > max_samples).map(|s| (i, s)))
        {
            let field = samples_field(
                |t| {
                    plan.parameters
                        .iter()
                        .any(|p| t.starts_with(p.as_str()))
                        .then(|| plan.field_of(&spec, run, t))
                },
                plan.field_of(&spec, run, "/sim/record_dt"),
            );
            let at = plan
                .values(run)
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(", ");
            return Err(one(
                field,
                too_many_samples(size.samples, max_samples, &format!("run {run}, at ({at})")),
            ));
        }
        let steps = sizes
            .iter()
            .flatten()
            .fold(0u64, |a, s| a.saturating_add(s.steps));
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
            name: plan.name.clone(),
            label: req.label,
            progress: Progress {
                simulated_duration: duration,
                runs_total: u32::try_from(plan.len()).unwrap_or(u32::MAX),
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
    let field_of = |target: &str| sweep::base_field("", inline, req.overrides.as_ref(), target);
    let given = |target: &str| {
        let set = inline
            || req
                .overrides
                .iter()
                .flat_map(|o| o.keys())
                .any(|k| target.starts_with(k.as_str()));
        set.then(|| field_of(target))
    };
    let sim = &r.scenario.sim;
    let samples = sim.samples();
    if samples > max_samples {
        let field = if inline {
            field_of("/sim/record_dt")
        } else {
            samples_field(given, field_of("/sim/record_dt"))
        };
        let note = format!(
            "duration {} s / record_dt {} s + 1",
            sim.duration, sim.record_dt
        );
        return Err(one(field, too_many_samples(samples, max_samples, &note)));
    }
    let steps = sim.steps();
    if steps > max_steps {
        let field = if inline {
            field_of("/sim/duration")
        } else {
            given("/sim/duration")
                .or_else(|| given("/sim/dt"))
                .unwrap_or_else(|| "/preset".into())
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
        (status = 202, description = "Queued; `Location` names the job", body = Job,
            headers(("Location" = String, description = "The job's URL"))),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "A cross-origin request from a page not allowed with --cors-origin", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON (no Content-Type, or another one)", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid request; `errors` names each field", body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "Queue full; see `Retry-After`", body = Problem, content_type = "application/problem+json",
            headers(("Retry-After" = u64, description = "Seconds until a queue slot is likely free"))),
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
    let sub = m
        .validate(move || resolve(req, &limits))
        .await
        .map_err(ApiError::internal)??;
    m.metrics.compiles.inc();
    let rec = m.submit(sub).await.map_err(|e| submit_error(&m, e))?;
    accepted(&m, rec)
}

/// 429 (queue full, with `Retry-After`) or 503 for a refused submission.
fn submit_error(m: &Manager, e: SubmitError) -> ApiError {
    match e {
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
    }
}

/// 202 with the job and its `Location`.
fn accepted(m: &Manager, rec: JobRecord) -> ApiResult<Response> {
    let job = job_view(m, rec);
    let location = HeaderValue::from_str(&job.links.self_)
        .map_err(|e| ApiError::internal(format!("job URL: {e}")))?;
    let mut r = (StatusCode::ACCEPTED, Json(&job)).into_response();
    r.headers_mut().insert(header::LOCATION, location);
    Ok(r)
}

/// RFC 9110: a 401 says how to authenticate.
async fn www_authenticate(mut r: Response) -> Response {
    if r.status() == StatusCode::UNAUTHORIZED {
        r.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            HeaderValue::from_static("Bearer realm=\"coopsim instructor\""),
        );
    }
    r
}

/// Query of `GET /v1/jobs`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
struct ListQuery {
    /// Only jobs with this status.
    status: Option<JobStatus>,
    /// Page size (default 50).
    #[param(value_type = Option<u32>, minimum = 1, maximum = 500)]
    limit: Option<InRange<1, 500>>,
    /// Jobs to skip (default 0).
    #[param(value_type = Option<u64>, minimum = 0, maximum = 9223372036854775807_u64)]
    offset: Option<InRange<0, { i64::MAX as u64 }>>,
}

/// List jobs, newest first.
#[utoipa::path(
    get, path = "/v1/jobs", tag = "jobs",
    params(ListQuery),
    responses(
        (status = 200, description = "A page of jobs", body = JobList),
        (status = 400, description = "Bad or unknown query parameter (named in `errors`)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn list_jobs(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<ListQuery>,
) -> ApiResult<Json<JobList>> {
    let limit = q.limit.map_or(50, |l| l.0 as u32);
    let offset = q.offset.map_or(0, |o| o.0);
    let status = q.status;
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
    params(("id" = u64, Path, description = "Job id", minimum = 1, maximum = 9223372036854775807_u64)),
    responses(
        (status = 200, description = "The job", body = Job),
        (status = 400, description = "Bad id", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_job(State(s): State<AppState>, Path(id): Path<String>) -> ApiResult<Json<Job>> {
    let rec = load(&s.manager, parse_id(&id)?).await?;
    Ok(Json(job_view(&s.manager, rec)))
}

/// Delete a job and its result (a job that has not ended is cancelled first).
#[utoipa::path(
    delete, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = u64, Path, description = "Job id", minimum = 1, maximum = 9223372036854775807_u64)),
    responses(
        (status = 204, description = "Deleted"),
        (status = 400, description = "Bad id", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "A class job without the instructor token, or with another one", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "A cross-origin request from a page not allowed with --cors-origin, or a class job with a token of a server without an instructor token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn delete_job(
    State(s): State<AppState>,
    Path(id): Path<String>,
    credentials: labs::Credentials,
) -> ApiResult<StatusCode> {
    let id = parse_id(&id)?;
    authorize_control(&s, id, &credentials).await?;
    s.manager.delete(id).await.map_err(control_error(id))?;
    Ok(StatusCode::NO_CONTENT)
}

/// A class job (its sheet is the instructor's work) is cancelled or deleted only with
/// the instructor token; any other job by anyone who may reach the server.
async fn authorize_control(
    s: &AppState,
    id: u64,
    credentials: &labs::Credentials,
) -> ApiResult<()> {
    if load(&s.manager, id).await?.kind == JobKind::Class {
        labs::authorize(s, credentials)?;
    }
    Ok(())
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

/// The body of `POST /v1/jobs/{id}/cancel`: an empty JSON object. It is required so
/// that a cancel needs a JSON request, which a cross-site page cannot send without a
/// CORS preflight (a bodiless or form POST can be sent by any page a user visits).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CancelRequest {}

/// Cancel a job: a queued job at once, a running one within 100 ms. The body is `{}`
/// with `Content-Type: application/json`.
#[utoipa::path(
    post, path = "/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = u64, Path, description = "Job id", minimum = 1, maximum = 9223372036854775807_u64)),
    request_body(content = CancelRequest, description = "`{}`"),
    responses(
        (status = 202, description = "Cancellation requested (or done); the job as it is now", body = Job),
        (status = 400, description = "Bad id or malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "A class job without the instructor token, or with another one", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "A cross-origin request from a page not allowed with --cors-origin, or a class job with a token of a server without an instructor token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has already ended", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON (no Content-Type, or another one)", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "The body is not `{}`", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn cancel_job(
    State(s): State<AppState>,
    Path(id): Path<String>,
    credentials: labs::Credentials,
    JsonBody(CancelRequest {}): JsonBody<CancelRequest>,
) -> ApiResult<(StatusCode, Json<Job>)> {
    let id = parse_id(&id)?;
    authorize_control(&s, id, &credentials).await?;
    let rec = s.manager.cancel(id).await.map_err(control_error(id))?;
    Ok((StatusCode::ACCEPTED, Json(job_view(&s.manager, rec))))
}

/// A finished job's record and result; a class's result (it holds the answers) only
/// for the instructor.
async fn finished_result(
    s: &AppState,
    id: u64,
    credentials: &labs::Credentials,
) -> ApiResult<(JobRecord, String)> {
    let rec = load(&s.manager, id).await?;
    if rec.kind == JobKind::Class {
        labs::authorize(s, credentials)?;
    }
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

/// Query of `GET /v1/jobs/{id}/result`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
struct ResultQuery {
    /// Runs: `false` leaves out the time series (default `true`).
    series: Option<bool>,
}

/// The result: a run's result (`coopsim-result-v1`, as `coopsim run` prints it), a
/// sweep's table (`coopsim-sweep-v1`) or a class's instructor sheet
/// (`coopsim-lab-class-v1`; only with the instructor token).
#[utoipa::path(
    get, path = "/v1/jobs/{id}/result", tag = "jobs",
    security((), ("instructor_token" = [])),
    params(
        ("id" = u64, Path, description = "Job id", minimum = 1, maximum = 9223372036854775807_u64),
        ResultQuery,
    ),
    responses(
        (status = 200, description = "The result: a run's (`coopsim-result-v1`), a sweep's (`coopsim-sweep-v1`) or a class's instructor sheet (`coopsim-lab-class-v1`, with the instructor token)", body = SimResult),
        (status = 400, description = "Bad id or query parameter", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "A class's result without the instructor token, or with another one", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "A class's result asked with a token of a server without an instructor token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not finished, failed or cancelled", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_result(
    State(s): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<ResultQuery>,
    credentials: labs::Credentials,
) -> ApiResult<Response> {
    let id = parse_id(&id)?;
    let series = q.series.unwrap_or(true);
    let (rec, mut text) = finished_result(&s, id, &credentials).await?;
    if !series && rec.kind == JobKind::Run {
        // Parsing a large stored result is CPU work: off the executor.
        text = tokio::task::spawn_blocking(move || -> ApiResult<String> {
            let mut r: SimResult = serde_json::from_str(&text)
                .map_err(|e| ApiError::unavailable(format!("stored result unreadable: {e}")))?;
            r.series.clear();
            serde_json::to_string(&r).map_err(|e| ApiError::internal(e.to_string()))
        })
        .await
        .map_err(|e| ApiError::internal(e.to_string()))??;
    }
    Ok(([(header::CONTENT_TYPE, "application/json")], text).into_response())
}

/// Shortest round-trip decimal (the same digits as the JSON result).
fn csv_f(v: f64) -> String {
    serde_json::to_string(&v).unwrap_or_default()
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

type CsvResult = Result<String, String>;

fn csv_text(w: csv::Writer<Vec<u8>>) -> CsvResult {
    let bytes = w.into_inner().map_err(|e| e.to_string())?;
    String::from_utf8(bytes).map_err(|e| e.to_string())
}

/// A run's series as CSV (RFC 4180, written by the `csv` crate).
pub fn run_csv(r: &SimResult) -> CsvResult {
    let mut w = csv::Writer::from_writer(Vec::with_capacity(r.series.len() * 512));
    let mut head = vec!["t".to_string()];
    head.extend(joint_columns(r, "q"));
    for what in ["h_int", "h_ext"] {
        for c in ["fx", "fy", "fz", "mx", "my", "mz"] {
            head.push(format!("{what}_{c}"));
        }
    }
    head.extend(
        [
            "abs_pos_err_norm",
            "abs_ori_err_angle",
            "rel_pos_err_norm",
            "rel_ori_err_angle",
            "lyapunov",
            "drift_position",
            "drift_orientation",
        ]
        .map(String::from),
    );
    head.extend(joint_columns(r, "tau"));
    w.write_record(&head).map_err(|e| e.to_string())?;
    let mut row = Vec::with_capacity(head.len());
    for x in &r.series {
        row.clear();
        row.push(csv_f(x.t));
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
        w.write_record(&row).map_err(|e| e.to_string())?;
    }
    csv_text(w)
}

/// A JSON value as a CSV cell: strings as they are, anything else as JSON.
fn cell(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A sweep's table as CSV: index, status, the parameters, the summary columns, error.
pub fn sweep_csv(r: &SweepResult) -> CsvResult {
    let columns = sweep::column_names(r);
    let mut w = csv::Writer::from_writer(Vec::with_capacity(r.rows.len() * 512));
    let mut head = vec!["index".to_string(), "status".to_string()];
    head.extend(r.parameters.iter().cloned());
    head.extend(columns.iter().cloned());
    head.push("error".into());
    w.write_record(&head).map_err(|e| e.to_string())?;
    for row in &r.rows {
        let mut cells = vec![row.index.to_string(), row.status.as_str().to_string()];
        cells.extend(row.values.iter().map(cell));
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
        cells.push(row.error.clone().unwrap_or_default());
        w.write_record(&cells).map_err(|e| e.to_string())?;
    }
    csv_text(w)
}

/// The time series of a run as CSV (one row per recorded sample), a sweep's table, or a
/// class's instructor sheet (the columns `coopsim lab grade` reads; instructor only).
#[utoipa::path(
    get, path = "/v1/jobs/{id}/series.csv", tag = "jobs",
    security((), ("instructor_token" = [])),
    params(("id" = u64, Path, description = "Job id", minimum = 1, maximum = 9223372036854775807_u64)),
    responses(
        (status = 200, description = "CSV (RFC 4180) with a header row", body = String, content_type = "text/csv"),
        (status = 400, description = "Bad id", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "A class's result without the instructor token, or with another one", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "A class's result asked with a token of a server without an instructor token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not finished", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_series_csv(
    State(s): State<AppState>,
    Path(id): Path<String>,
    credentials: labs::Credentials,
) -> ApiResult<Response> {
    let id = parse_id(&id)?;
    let (rec, text) = finished_result(&s, id, &credentials).await?;
    let csv = tokio::task::spawn_blocking(move || -> Result<String, String> {
        match rec.kind {
            JobKind::Run => run_csv(&serde_json::from_str(&text).map_err(|e| e.to_string())?),
            JobKind::Sweep => sweep_csv(&serde_json::from_str(&text).map_err(|e| e.to_string())?),
            JobKind::Class => {
                crate::labs::sheet_csv(&serde_json::from_str(&text).map_err(|e| e.to_string())?)
            }
        }
    })
    .await
    .map_err(|e| ApiError::internal(e.to_string()))?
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

/// Query of the plot route.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
struct PlotQuery {
    /// Pixels (default 800).
    #[param(value_type = Option<u32>, minimum = 200, maximum = 4000)]
    width: Option<InRange<200, 4000>>,
    /// Pixels (default 600).
    #[param(value_type = Option<u32>, minimum = 200, maximum = 4000)]
    height: Option<InRange<200, 4000>>,
    /// Sweeps: index of the swept parameter on the x axis (default 0; an index the
    /// sweep does not have is a plot that does not exist: 404).
    #[param(value_type = Option<u32>, minimum = 0, maximum = 4294967295_u64)]
    parameter: Option<InRange<0, { u32::MAX as u64 }>>,
}

/// A plot as SVG: for runs `abs-errors`, `rel-errors`, `internal-forces` or `lyapunov`;
/// for sweeps any summary column (e.g. `h_int_0.svg?parameter=0`) against a parameter;
/// for classes `answers` (every question's answers across the class; instructor only).
#[utoipa::path(
    get, path = "/v1/jobs/{id}/plots/{file}", tag = "jobs",
    security((), ("instructor_token" = [])),
    params(
        ("id" = u64, Path, description = "Job id", minimum = 1, maximum = 9223372036854775807_u64),
        ("file" = String, Path, description = "`abs-errors.svg`, `rel-errors.svg`, `internal-forces.svg`, `lyapunov.svg`; for sweeps `<column>.svg`; for classes `answers.svg`"),
        PlotQuery,
    ),
    responses(
        (status = 200, description = "SVG image", body = String, content_type = "image/svg+xml"),
        (status = 400, description = "Bad id or query parameter", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "A class's result without the instructor token, or with another one", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "A class's result asked with a token of a server without an instructor token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job or plot", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Not finished", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_plot(
    State(s): State<AppState>,
    Path((id, file)): Path<(String, String)>,
    ApiQuery(q): ApiQuery<PlotQuery>,
    credentials: labs::Credentials,
) -> ApiResult<Response> {
    let id = parse_id(&id)?;
    let (w, h) = (
        q.width.map_or(800, |v| v.0 as u32),
        q.height.map_or(600, |v| v.0 as u32),
    );
    let param = q.parameter.map_or(0, |p| p.0 as usize);
    let name = file
        .strip_suffix(".svg")
        .ok_or_else(|| {
            ApiError::not_found(format!(
                "plots are SVG files: {file:?} does not end in .svg"
            ))
        })?
        .to_string();
    let (rec, text) = finished_result(&s, id, &credentials).await?;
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
                    draw_run(&area, &r, kind, None).map_err(|e| ApiError::internal(format!("plotting failed: {e}")))?;
                }
                JobKind::Sweep => {
                    let r: SweepResult = serde_json::from_str(&text).map_err(|e| ApiError::unavailable(e.to_string()))?;
                    if param >= r.parameters.len() {
                        return Err(ApiError::not_found(format!("no plot against parameter {param}: the sweep has {} parameters (0 ..= {})", r.parameters.len(), r.parameters.len().saturating_sub(1))));
                    }
                    let known = sweep::column_names(&r);
                    if !known.contains(&name) {
                        return Err(ApiError::not_found(format!("no sweep column {name:?}; known: {}", known.join(", "))));
                    }
                    draw_sweep(&area, &r, param, &name).map_err(|e| ApiError::internal(format!("plotting failed: {e}")))?;
                }
                JobKind::Class => {
                    if name != "answers" {
                        return Err(ApiError::not_found(format!("no plot {name:?}; a class has answers.svg")));
                    }
                    let r: crate::labs::LabClassSheet = serde_json::from_str(&text).map_err(|e| ApiError::unavailable(e.to_string()))?;
                    crate::labs::draw_class(&area, &r).map_err(|e| ApiError::internal(format!("plotting failed: {e}")))?;
                }
            }
        }
        Ok(svg)
    })
    .await
    .map_err(|e| ApiError::internal(e.to_string()))??;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

fn event(kind: &str, data: &impl serde::Serialize) -> Event {
    let e = Event::default().event(kind);
    match serde_json::to_string(data) {
        Ok(text) => e.data(text),
        Err(err) => e.data(format!("{{\"error\": {:?}}}", err.to_string())),
    }
}

/// How often an event stream reads the job's record from the store (a job running on
/// another instance: its progress there, at least every second, and its end).
const STORE_POLL: Duration = Duration::from_millis(250);

/// Server-Sent Events: `progress` events (data: Progress JSON) while the job runs, then
/// one `status` event (data: the Job) when it has ended, however it ended.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(("id" = u64, Path, description = "Job id", minimum = 1, maximum = 9223372036854775807_u64)),
    responses(
        (status = 200, description = "An event stream", body = String, content_type = "text/event-stream"),
        (status = 400, description = "Bad id", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn job_events(
    State(s): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<Sse<impl futures_util::Stream<Item = Result<Event, Infallible>>>> {
    let id = parse_id(&id)?;
    let m = s.manager.clone();
    // Subscribe before reading the record: an end published in between is not missed.
    let rx = m.follow(id);
    let rec = load(&m, id).await?;
    let rx = if rec.status.is_terminal() { None } else { rx };
    let first = job_view(&m, rec);
    enum Phase {
        Start(Box<Job>),
        Follow,
        Done,
    }
    let shutdown = m.shutdown_signal();
    let last = first.progress;
    let stream = futures_util::stream::unfold(
        (Phase::Start(Box::new(first)), rx, shutdown, m, last),
        move |(phase, mut rx, mut shutdown, m, mut last)| async move {
            match phase {
                Phase::Done => None,
                Phase::Start(job) => {
                    if job.status.is_terminal() {
                        let ev = event("status", &*job);
                        return Some((Ok(ev), (Phase::Done, rx, shutdown, m, last)));
                    }
                    let ev = event("progress", &job.progress);
                    Some((Ok(ev), (Phase::Follow, rx, shutdown, m, last)))
                }
                Phase::Follow => loop {
                    // The job's live state when it runs here (or was submitted here);
                    // the store, written by the instance running it, in any case.
                    let watched = async {
                        match rx.as_mut() {
                            Some(r) => r.changed().await.is_ok(),
                            None => std::future::pending().await,
                        }
                    };
                    tokio::select! {
                        open = watched => {
                            if !open {
                                rx = None; // dropped without an end: read the store
                                continue;
                            }
                            let Some(st) = rx.as_mut().map(|r| r.borrow_and_update().clone()) else {
                                continue;
                            };
                            if let Some(rec) = st.end {
                                let job = job_view(&m, (*rec).clone());
                                return Some((Ok(event("status", &job)), (Phase::Done, None, shutdown, m, last)));
                            }
                            last = st.progress;
                            return Some((Ok(event("progress", &st.progress)), (Phase::Follow, rx, shutdown, m, last)));
                        }
                        _ = tokio::time::sleep(STORE_POLL) => {
                            if rx.is_none() {
                                rx = m.follow(id);
                            }
                            let rec = m.with_store(move |store| store.get(id)).await.ok()?;
                            let Some(rec) = rec else {
                                return None; // deleted
                            };
                            if rec.status.is_terminal() {
                                let job = job_view(&m, rec);
                                return Some((Ok(event("status", &job)), (Phase::Done, None, shutdown, m, last)));
                            }
                            if m.live_progress(id).is_none() && rec.progress != last {
                                last = rec.progress;
                                return Some((Ok(event("progress", &rec.progress)), (Phase::Follow, rx, shutdown, m, last)));
                            }
                        }
                        _ = shutdown.changed() => return None,
                    }
                },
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
    params(("name" = String, Path, description = "Preset name (see `GET /v1/presets`)")),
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
    json_schema_of::<coopsim_api::Scenario>("/v1/schema/scenario", "coopsim scenario format v1")
}

/// The JSON Schema (2020-12) of a wire type, with its dependencies under `$defs`.
pub fn json_schema_of<T: ToSchema>(id: &str, title: &str) -> serde_json::Value {
    use utoipa::PartialSchema;
    let mut deps = Vec::new();
    <T as ToSchema>::schemas(&mut deps);
    let mut defs = serde_json::Map::new();
    for (name, schema) in deps {
        defs.insert(name, serde_json::to_value(schema).unwrap_or_default());
    }
    let mut root = serde_json::to_value(<T as PartialSchema>::schema()).unwrap_or_default();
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
        map.insert("$id".into(), id.into());
        map.insert("title".into(), title.into());
        map.insert("$defs".into(), defs);
    }
    root
}

/// The JSON Schema of scenario format v1 (for editors and client generators).
#[utoipa::path(get, path = "/v1/schema/scenario", tag = "catalogue", responses((status = 200, description = "JSON Schema 2020-12", body = Object, content_type = "application/schema+json")))]
async fn scenario_schema() -> Response {
    schema_response(scenario_json_schema())
}

/// A JSON Schema document as `application/schema+json`.
fn schema_response(schema: serde_json::Value) -> Response {
    let mut r = Json(schema).into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/schema+json"),
    );
    r
}

/// Liveness and readiness: 200 when the store answers, 503 otherwise.
#[utoipa::path(get, path = "/healthz", tag = "operations", responses((status = 200, description = "Healthy", body = Object), (status = 503, description = "Unhealthy or shutting down", body = Problem, content_type = "application/problem+json")))]
async fn healthz(State(s): State<AppState>) -> ApiResult<Json<serde_json::Value>> {
    let (counts, database) = s
        .manager
        .with_store(|store| Ok((store.counts()?, store.describe()?)))
        .await?;
    if s.manager.is_shutting_down() {
        return Err(ApiError::unavailable("the server is shutting down"));
    }
    Ok(Json(serde_json::json!({
        "status": "ok",
        "queued": crate::store::queued(&counts),
        "workers": s.manager.limits.workers,
        "instance": s.manager.instance,
        "leases_held": s.manager.leases_held(),
        "database": database,
    })))
}

/// Prometheus metrics: jobs by status, simulated seconds, steps and steps per second.
#[utoipa::path(get, path = "/metrics", tag = "operations", responses(
    (status = 200, description = "Prometheus text format 0.0.4", body = String, content_type = "text/plain"),
    (status = 503, description = "Storage unavailable", body = Problem, content_type = "application/problem+json"),
))]
async fn metrics(State(s): State<AppState>) -> ApiResult<Response> {
    let (counts, cluster) = s
        .manager
        .with_store(|store| Ok((store.counts()?, store.cluster(crate::time::now_ms())?)))
        .await?;
    let text = s
        .manager
        .metrics
        .render(&counts, &cluster, s.manager.leases_held());
    Ok(([(header::CONTENT_TYPE, crate::metrics::CONTENT_TYPE)], text).into_response())
}

/// 404 for unknown routes.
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
