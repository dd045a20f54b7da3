//! A finished job's result (`GET /v1/jobs/{id}/result`) and its CSV
//! (`GET /v1/jobs/{id}/series.csv`): a run's series, a sweep's table or a class's
//! instructor sheet, with the CSV writers.

use super::{ApiResult, AppState, load, parse_id};
use crate::auth;
use crate::problem::{ApiError, ApiQuery};
use crate::store::JobRecord;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use coopsim_api::{JobKind, JobStatus, Problem, SimResult, SweepResult};
use coopsim_sim::sweep;
use serde::Deserialize;
use std::collections::HashMap;
use utoipa::IntoParams;

/// A finished job's record and result; a class's result (it holds the answers) only
/// for the instructor.
pub(super) async fn finished_result(
    s: &AppState,
    id: u64,
    credentials: &auth::Credentials,
) -> ApiResult<(JobRecord, String)> {
    let rec = load(&s.manager, id).await?;
    if rec.kind == JobKind::Class {
        auth::authorize(s.instructor.as_deref(), credentials)?;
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
pub(super) struct ResultQuery {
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
pub(super) async fn get_result(
    State(s): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<ResultQuery>,
    credentials: auth::Credentials,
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
pub(super) async fn get_series_csv(
    State(s): State<AppState>,
    Path(id): Path<String>,
    credentials: auth::Credentials,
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
