//! The teaching-lab routes: the shipped labs, a student's variant (with its answers for
//! the instructor), the JSON Schema of the lab format, and the class job whose result is
//! the instructor sheet (`POST /v1/labs/{id}/class`; the sheet is read through the
//! job's routes, with the instructor token).
//!
//! The instructor token and its check are [`crate::auth`]'s.

use super::jobs::{accepted, submit_error};
use super::{ApiResult, AppState, LABEL_MAX, one};
use crate::auth::{Credentials, Instructor, authorize};
use crate::jobs::{ClassSpec, JobSpec, Limits, Submission};
use crate::labs::{self as class_labs, LabClassRequest, LabInfo, LabVariantView};
use crate::problem::{ApiError, JsonBody};
use axum::Json;
use axum::extract::{Path, State};
use axum::response::Response;
use coopsim_api::{Job, Lab, Problem, Progress};
use coopsim_sim::labs;
use std::sync::OnceLock;

/// The shipped labs, parsed and validated once (at start-up, from [`super::router`]).
pub(super) fn shipped() -> &'static [Lab] {
    static LABS: OnceLock<Vec<Lab>> = OnceLock::new();
    LABS.get_or_init(labs::labs)
}

fn find(id: &str) -> ApiResult<&'static Lab> {
    shipped().iter().find(|l| l.id == id).ok_or_else(|| {
        let ids: Vec<&str> = shipped().iter().map(|l| l.id.as_str()).collect();
        ApiError::not_found(format!("no lab {id:?}; available: {}", ids.join(", ")))
    })
}

/// The shipped labs, in teaching order.
#[utoipa::path(get, path = "/v1/labs", tag = "labs", responses((status = 200, description = "The labs", body = Vec<LabInfo>)))]
pub(super) async fn list_labs() -> Json<Vec<LabInfo>> {
    Json(shipped().iter().map(LabInfo::of).collect())
}

/// One lab (format `coopsim-lab-v1`): goals, theory, base scenario, variant rule,
/// steps, questions (how each answer is computed, never the answer) and the figure.
#[utoipa::path(
    get, path = "/v1/labs/{id}", tag = "labs",
    params(("id" = String, Path, description = "Lab id (see `GET /v1/labs`)")),
    responses(
        (status = 200, description = "The lab", body = Lab),
        (status = 404, description = "No such lab", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn get_lab(Path(id): Path<String>) -> ApiResult<Json<&'static Lab>> {
    find(&id).map(Json)
}

fn parse_seed(s: &str) -> ApiResult<u64> {
    s.parse::<u64>().map_err(|_| {
        ApiError::bad_parameter(
            "{seed}",
            format!(
                "{s:?} is not a seed (an integer in [0, {}]; a student's seed is the FNV-1a hash of their id, as the page shows it)",
                u64::MAX
            ),
        )
    })
}

/// A variant: the values of the lab's varied parameters for this seed and the scenario
/// of every step; with the instructor token, also the answers (computed by running the
/// steps the questions need: up to a few seconds).
#[utoipa::path(
    get, path = "/v1/labs/{id}/variants/{seed}", tag = "labs",
    params(
        ("id" = String, Path, description = "Lab id"),
        ("seed" = u64, Path, description = "The variant's seed (0: the reference variant; a student's is the FNV-1a hash of their id)", minimum = 0, maximum = 18446744073709551615_u64),
    ),
    security((), ("instructor_token" = [])),
    responses(
        (status = 200, description = "The variant; `answers` only with the instructor token", body = LabVariantView),
        (status = 400, description = "Bad seed", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "An Authorization header with a token that is not the instructor's", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "An Authorization header on a server without an instructor token (answers are off)", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such lab", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn get_variant(
    State(s): State<AppState>,
    Path((id, seed)): Path<(String, String)>,
    credentials: Credentials,
) -> ApiResult<Json<LabVariantView>> {
    let seed = parse_seed(&seed)?;
    let lab = find(&id)?;
    let with_answers = credentials.presented();
    if with_answers {
        authorize(s.instructor.as_deref(), &credentials)?;
    }
    let view = s
        .manager
        .validate(move || -> ApiResult<LabVariantView> {
            let variant = labs::variant(lab, seed, None)
                .map_err(|e| ApiError::internal(format!("lab {:?}: {e}", lab.id)))?;
            let answers = if with_answers {
                Some(
                    labs::answers(lab, &variant, &mut coopsim_sim::NoObserver).map_err(|e| {
                        ApiError::internal(format!("lab {:?}, seed {seed}: {e}", lab.id))
                    })?,
                )
            } else {
                None
            };
            Ok(LabVariantView { variant, answers })
        })
        .await
        .map_err(ApiError::internal)??;
    Ok(Json(view))
}

/// The JSON Schema (2020-12) of the lab format `coopsim-lab-v1`.
#[utoipa::path(get, path = "/v1/schema/lab", tag = "labs", responses((status = 200, description = "JSON Schema 2020-12", body = Object, content_type = "application/schema+json")))]
pub(super) async fn lab_schema() -> Response {
    super::catalogue::schema_response(super::catalogue::json_schema_of::<Lab>(
        "/v1/schema/lab",
        "coopsim lab format coopsim-lab-v1",
    ))
}

/// Resolves a class request (CPU work: called on a blocking thread).
fn resolve_class(lab: &Lab, req: LabClassRequest, limits: &Limits) -> ApiResult<Submission> {
    if let Some(l) = &req.label
        && l.chars().count() > LABEL_MAX
    {
        return Err(one("/label", format!("at most {LABEL_MAX} characters")));
    }
    if req.students.len() > limits.max_sweep_runs {
        return Err(one(
            "/students",
            format!(
                "{} students, more than the limit of {} (--max-sweep-runs): split the class",
                req.students.len(),
                limits.max_sweep_runs
            ),
        ));
    }
    let students = class_labs::check_students(&req.students).map_err(|(i, p)| match i {
        Some(i) => one(format!("/students/{i}"), p),
        None => one("/students", p),
    })?;
    let (mut steps, mut duration) = (0u64, 0.0);
    for (i, st) in students.iter().enumerate() {
        let v = labs::variant(lab, labs::seed_of(st), Some(st))
            .map_err(|e| ApiError::internal(format!("lab {:?}: {e}", lab.id)))?;
        let c = class_labs::variant_cost(lab, &v)
            .map_err(|e| ApiError::internal(format!("lab {:?}: {e}", lab.id)))?;
        if c.max_samples > limits.max_run_samples {
            return Err(one(
                format!("/students/{i}"),
                format!(
                    "a run of this student's variant records {} samples, more than the limit of {} (--max-run-samples)",
                    c.max_samples, limits.max_run_samples
                ),
            ));
        }
        steps = steps.saturating_add(c.steps);
        duration += c.duration;
    }
    if steps > limits.max_job_steps {
        return Err(one(
            "/students",
            format!(
                "the class needs {steps} integration steps in all, more than the limit of {} (--max-job-steps): fewer students per class",
                limits.max_job_steps
            ),
        ));
    }
    Ok(Submission {
        name: Some(lab.title.clone()),
        label: req.label,
        progress: Progress {
            simulated_duration: duration,
            runs_total: u32::try_from(students.len()).unwrap_or(u32::MAX),
            ..Progress::default()
        },
        spec: JobSpec::Class {
            class: ClassSpec {
                lab: lab.clone(),
                students,
            },
        },
    })
}

/// Run a lab for a class (instructor only): one job that computes every student's
/// variant and answers. Its result is the instructor sheet: `GET /v1/jobs/{id}/result`
/// (JSON), `/series.csv` (the CSV that `coopsim lab grade` reads) and
/// `/plots/answers.svg` (the answers across the class), each with the instructor token.
#[utoipa::path(
    post, path = "/v1/labs/{id}/class", tag = "labs",
    params(("id" = String, Path, description = "Lab id")),
    request_body(content = LabClassRequest, description = "The students' ids (at most the server's sweep limit, --max-sweep-runs)"),
    security(("instructor_token" = [])),
    responses(
        (status = 202, description = "Queued; `Location` names the job", body = Job,
            headers(("Location" = String, description = "The job's URL"))),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "No Authorization header, or another token than the instructor's", body = Problem, content_type = "application/problem+json",
            headers(("WWW-Authenticate" = String, description = "`Bearer realm=\"coopsim instructor\"`"))),
        (status = 403, description = "A token presented to a server without an instructor token (answers are off), or a cross-origin request from a page not allowed with --cors-origin", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such lab", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON (no Content-Type, or another one)", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid request; `errors` names each field (e.g. `/students/3`: a repeated id)", body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "Queue full; see `Retry-After`", body = Problem, content_type = "application/problem+json",
            headers(("Retry-After" = u64, description = "Seconds until a queue slot is likely free"))),
        (status = 503, description = "Shutting down or storage unavailable", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn create_class(
    State(s): State<AppState>,
    Path(id): Path<String>,
    _instructor: Instructor,
    JsonBody(req): JsonBody<LabClassRequest>,
) -> ApiResult<Response> {
    let lab = find(&id)?;
    let m = s.manager.clone();
    if m.is_shutting_down() {
        return Err(ApiError::unavailable("the server is shutting down"));
    }
    let limits = m.limits.clone();
    let sub = m
        .validate(move || resolve_class(lab, req, &limits))
        .await
        .map_err(ApiError::internal)??;
    let rec = m.submit(sub).await.map_err(|e| submit_error(&m, e))?;
    accepted(&m, rec)
}
