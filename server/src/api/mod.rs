//! The HTTP API (versioned under `/v1`), documented by the OpenAPI 3.1 document that
//! utoipa generates from these handlers and the `coopsim-api` types, refined with what
//! the types cannot say ([`openapi`]: `oneOf` request shapes, real ranges, links).
//!
//! One module per resource; this one holds the [`router`] of all routes, the
//! [`AppState`] of the handlers, the OpenAPI root, and what several modules share (job
//! ids, loading a job, a job's view and links, one-field validation errors, the label
//! limit, the 404 and 405 fallbacks):
//!
//! * [`jobs`]: submit (a request resolved to what a worker runs, with its size
//!   checks), list, get, delete and cancel jobs;
//! * [`results`]: a finished job's result and `series.csv` (the CSV writers);
//! * [`plots`]: a finished job's plots as SVG;
//! * [`events`]: a job's Server-Sent Events (progress, then its end);
//! * [`catalogue`]: the presets and the scenario JSON Schema;
//! * [`labs`]: the teaching labs, students' variants and class jobs;
//! * [`ops`]: health and Prometheus metrics;
//! * [`openapi`]: what the generated document cannot learn from the types.

mod catalogue;
mod events;
mod jobs;
mod labs;
mod openapi;
mod ops;
mod plots;
mod results;

pub use catalogue::{json_schema_of, scenario_json_schema};
pub use jobs::CancelRequest;
pub use results::{run_csv, sweep_csv};

use crate::jobs::{Limits, Manager};
use crate::problem::ApiError;
use crate::store::JobRecord;
use crate::time::rfc3339;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::Response;
use coopsim_api::{FieldError, Job, JobLinks, SweepResult, ValidationErrors};
use std::sync::Arc;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Shared state of the handlers.
#[derive(Clone)]
pub struct AppState {
    pub manager: Arc<Manager>,
    /// The instructor token: answers of the teaching labs only with it ([`crate::auth`]).
    pub instructor: crate::auth::ConfiguredToken,
}

/// The instructor token, for the [`crate::auth::Instructor`] extractor.
impl axum::extract::FromRef<AppState> for crate::auth::ConfiguredToken {
    fn from_ref(s: &AppState) -> Self {
        s.instructor.clone()
    }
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
        .routes(routes!(jobs::create_job, jobs::list_jobs))
        .routes(routes!(jobs::get_job, jobs::delete_job))
        .routes(routes!(results::get_result))
        .routes(routes!(results::get_series_csv))
        .routes(routes!(plots::get_plot))
        .routes(routes!(jobs::cancel_job))
        .routes(routes!(events::job_events))
        .routes(routes!(catalogue::list_presets))
        .routes(routes!(catalogue::get_preset))
        .routes(routes!(catalogue::scenario_schema))
        .routes(routes!(labs::list_labs))
        .routes(routes!(labs::get_lab))
        .routes(routes!(labs::get_variant))
        .routes(routes!(labs::lab_schema))
        .routes(routes!(labs::create_class))
        .routes(routes!(ops::healthz))
        .routes(routes!(ops::metrics))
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

/// One job by id ([`Manager::get`]: never blocking the executor, nor behind a large result
/// being read: SQLite's reader pool, PostgreSQL's connection pool).
async fn load(m: &Arc<Manager>, id: u64) -> ApiResult<JobRecord> {
    m.get(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no job {id}")))
}

fn one(field: impl Into<String>, problem: impl Into<String>) -> ApiError {
    ApiError::validation(ValidationErrors::one(FieldError::new(field, problem)))
}

/// Longest label [characters].
pub const LABEL_MAX: usize = 200;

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
