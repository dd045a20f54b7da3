//! Operations: health (`/healthz`) and Prometheus metrics (`/metrics`).

use super::{ApiResult, AppState};
use crate::problem::ApiError;
use axum::Json;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use coopsim_api::Problem;

/// Liveness and readiness: 200 when the store answers, 503 otherwise (also while its
/// last write failed on a full disk, or its last call found it unavailable).
#[utoipa::path(get, path = "/healthz", tag = "operations", responses((status = 200, description = "Healthy", body = Object), (status = 503, description = "Unhealthy or shutting down", body = Problem, content_type = "application/problem+json")))]
pub(super) async fn healthz(State(s): State<AppState>) -> ApiResult<Json<serde_json::Value>> {
    let (counts, database) = s
        .manager
        .with_store(|store| Ok((store.counts()?, store.describe()?)))
        .await?;
    if s.manager.is_shutting_down() {
        return Err(ApiError::unavailable("the server is shutting down"));
    }
    if let Some((fault, message)) = s.manager.health.fault() {
        let what = match fault {
            crate::store::Fault::Full => "full",
            _ => "unavailable",
        };
        let mut e = ApiError::unavailable(format!("the job store is {what}: {message}"));
        e.retry_after = Some(crate::store::retry::RETRY_AFTER_S);
        return Err(e);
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
pub(super) async fn metrics(State(s): State<AppState>) -> ApiResult<Response> {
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
