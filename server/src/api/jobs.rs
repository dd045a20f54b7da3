//! The job routes: submit (`POST /v1/jobs`, with the request resolved to what a worker
//! runs and checked against the limits), list, get, delete and cancel; the answers to
//! a submission (202 with `Location`, or 429/503) that the class route shares.

use super::{ApiResult, AppState, LABEL_MAX, job_view, load, one, parse_id};
use crate::auth;
use crate::jobs::{ControlError, JobSpec, Limits, Manager, Submission, SubmitError, freeze_sweep};
use crate::problem::{ApiError, ApiQuery, InRange, JsonBody};
use crate::store::JobRecord;
use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use coopsim_api::{Job, JobKind, JobList, JobRequest, JobStatus, Problem, Progress};
use coopsim_sim::sweep;
use serde::Deserialize;
use utoipa::{IntoParams, ToSchema};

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
pub(super) async fn create_job(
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
pub(super) fn submit_error(m: &Manager, e: SubmitError) -> ApiError {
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
pub(super) fn accepted(m: &Manager, rec: JobRecord) -> ApiResult<Response> {
    let job = job_view(m, rec);
    let location = HeaderValue::from_str(&job.links.self_)
        .map_err(|e| ApiError::internal(format!("job URL: {e}")))?;
    let mut r = (StatusCode::ACCEPTED, Json(&job)).into_response();
    r.headers_mut().insert(header::LOCATION, location);
    Ok(r)
}

/// Query of `GET /v1/jobs`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(super) struct ListQuery {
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
pub(super) async fn list_jobs(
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
pub(super) async fn get_job(
    State(s): State<AppState>,
    Path(id): Path<String>,
) -> ApiResult<Json<Job>> {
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
pub(super) async fn delete_job(
    State(s): State<AppState>,
    Path(id): Path<String>,
    credentials: auth::Credentials,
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
    credentials: &auth::Credentials,
) -> ApiResult<()> {
    if load(&s.manager, id).await?.kind == JobKind::Class {
        auth::authorize(s.instructor.as_deref(), credentials)?;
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
pub(super) async fn cancel_job(
    State(s): State<AppState>,
    Path(id): Path<String>,
    credentials: auth::Credentials,
    JsonBody(CancelRequest {}): JsonBody<CancelRequest>,
) -> ApiResult<(StatusCode, Json<Job>)> {
    let id = parse_id(&id)?;
    authorize_control(&s, id, &credentials).await?;
    let rec = s.manager.cancel(id).await.map_err(control_error(id))?;
    Ok((StatusCode::ACCEPTED, Json(job_view(&s.manager, rec))))
}
