//! A finished job's plots as SVG (`GET /v1/jobs/{id}/plots/{file}`).

use super::results::finished_result;
use super::{ApiResult, AppState, parse_id};
use crate::auth;
use crate::problem::{ApiError, ApiQuery, InRange};
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use coopsim_api::{JobKind, Problem, SimResult, SweepResult};
use coopsim_sim::plot::{PlotKind, draw_run, draw_sweep};
use coopsim_sim::sweep;
use serde::Deserialize;
use utoipa::IntoParams;

/// Query of the plot route.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(super) struct PlotQuery {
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
pub(super) async fn get_plot(
    State(s): State<AppState>,
    Path((id, file)): Path<(String, String)>,
    ApiQuery(q): ApiQuery<PlotQuery>,
    credentials: auth::Credentials,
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
