//! The one error shape of the API: RFC 9457 problem details
//! (`application/problem+json`), with per-field errors for validation failures, and the
//! JSON body extractor that produces them (400 malformed JSON, 413 too large, 422 a
//! field with the wrong type or value).

use axum::extract::{FromRequest, Request};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use coopsim_api::{FieldError, Problem, ValidationErrors};
use serde::de::DeserializeOwned;

/// An error response.
#[derive(Debug, Clone)]
pub struct ApiError {
    pub status: StatusCode,
    pub problem: Box<Problem>,
    pub retry_after: Option<u64>,
}

impl ApiError {
    pub fn new(status: StatusCode, kind: &str, title: &str, detail: impl Into<String>) -> Self {
        ApiError {
            status,
            problem: Box::new(Problem {
                type_: format!("/problems/{kind}"),
                title: title.into(),
                status: status.as_u16(),
                detail: detail.into(),
                errors: Vec::new(),
            }),
            retry_after: None,
        }
    }

    /// 422 with one error per field.
    pub fn validation(errors: ValidationErrors) -> Self {
        let detail = errors.to_string();
        let mut e = ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "validation",
            "The request is not valid",
            detail,
        );
        e.problem.errors = errors.0;
        e
    }

    /// 400 for a bad query or path parameter (`field` is e.g. `?status` or `{id}`).
    pub fn bad_parameter(field: &str, problem: impl Into<String>) -> Self {
        let problem = problem.into();
        let mut e = ApiError::new(
            StatusCode::BAD_REQUEST,
            "bad-parameter",
            "A request parameter is not valid",
            format!("{field}: {problem}"),
        );
        e.problem.errors = vec![FieldError::new(field, problem)];
        e
    }

    pub fn not_found(what: impl Into<String>) -> Self {
        ApiError::new(StatusCode::NOT_FOUND, "not-found", "Not found", what)
    }

    pub fn conflict(detail: impl Into<String>) -> Self {
        ApiError::new(
            StatusCode::CONFLICT,
            "conflict",
            "Conflict with the job's state",
            detail,
        )
    }

    pub fn unavailable(detail: impl Into<String>) -> Self {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "unavailable",
            "Service unavailable",
            detail,
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::to_vec(&*self.problem).expect("a problem serialises");
        let mut r = (self.status, body).into_response();
        r.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if let Some(s) = self.retry_after {
            r.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        r
    }
}

impl From<crate::store::StoreError> for ApiError {
    fn from(e: crate::store::StoreError) -> Self {
        tracing::error!(error = %e, "store failure");
        ApiError::unavailable(e.to_string())
    }
}

/// A JSON request body with problem-details rejections.
pub struct JsonBody<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for JsonBody<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if let Some(ct) = req.headers().get(header::CONTENT_TYPE) {
            let ok = ct
                .to_str()
                .map(|s| {
                    let s = s.to_ascii_lowercase();
                    s.starts_with("application/json") || s.contains("+json")
                })
                .unwrap_or(false);
            if !ok {
                return Err(ApiError::new(
                    StatusCode::UNSUPPORTED_MEDIA_TYPE,
                    "unsupported-media-type",
                    "The body must be JSON",
                    format!("Content-Type {ct:?} is not application/json"),
                ));
            }
        }
        let bytes = axum::body::Bytes::from_request(req, state)
            .await
            .map_err(|rej| {
                if rej.status() == StatusCode::PAYLOAD_TOO_LARGE {
                    ApiError::new(
                        StatusCode::PAYLOAD_TOO_LARGE,
                        "too-large",
                        "The request body is too large",
                        rej.body_text(),
                    )
                } else {
                    ApiError::new(
                        rej.status(),
                        "bad-body",
                        "Cannot read the request body",
                        rej.body_text(),
                    )
                }
            })?;
        let value: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| {
            ApiError::new(
                StatusCode::BAD_REQUEST,
                "malformed-json",
                "The body is not valid JSON",
                format!(
                    "invalid JSON at line {} column {}: {e}",
                    e.line(),
                    e.column()
                ),
            )
        })?;
        let t = serde_path_to_error::deserialize(value).map_err(|e| {
            let field = coopsim_api::error::pointer_from_path(e.path());
            ApiError::validation(ValidationErrors::one(FieldError::new(
                field,
                e.into_inner().to_string(),
            )))
        })?;
        Ok(JsonBody(t))
    }
}
