//! The one error shape of the API: RFC 9457 problem details
//! (`application/problem+json`), with per-field errors for validation failures, and the
//! extractors that produce them: [`JsonBody`] (415 not JSON, 400 malformed JSON, 413 too
//! large, 422 a field with the wrong type or value) and [`ApiQuery`] (400 naming the
//! query parameter).

use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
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

    /// 500: a bug (a caught panic, a failed internal task); the detail says what.
    pub fn internal(detail: impl Into<String>) -> Self {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "Internal error",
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
        // A problem is strings and a number: it always serialises.
        let body = serde_json::to_vec(&*self.problem).unwrap_or_default();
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
        let transient = e.is_transient();
        let mut a = ApiError::unavailable(e.to_string());
        if transient {
            // The store should answer again soon (a restart, a full disk freed).
            a.retry_after = Some(crate::store::retry::RETRY_AFTER_S);
        }
        a
    }
}

/// The 500 problem document for a panic in a handler (`tower_http::catch_panic`): the
/// connection stays usable and the client gets the one error shape.
pub fn panic_response(panic: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let what = panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    tracing::error!(panic = %what, "a request handler panicked");
    ApiError::internal(format!("the request handler failed: {what}")).into_response()
}

/// Whether a `Content-Type` is JSON (`application/json` or `application/*+json`).
fn is_json(ct: &str) -> bool {
    let essence = ct
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || essence
            .strip_prefix("application/")
            .is_some_and(|sub| sub.ends_with("+json"))
}

/// A JSON request body with problem-details rejections. The `Content-Type` must say
/// JSON: a body without one is refused (415) like any other type, since a cross-site
/// page can send a body without a `Content-Type` (or as `text/plain`) without a CORS
/// preflight, but not one declared `application/json`.
pub struct JsonBody<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for JsonBody<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let ct = req.headers().get(header::CONTENT_TYPE);
        if !ct.and_then(|c| c.to_str().ok()).is_some_and(is_json) {
            let detail = match ct {
                Some(ct) => format!("Content-Type {ct:?} is not application/json"),
                None => {
                    "the body must be JSON, sent with Content-Type: application/json (none was given)"
                        .to_string()
                }
            };
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-media-type",
                "The body must be JSON",
                detail,
            ));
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
            ApiError::validation(ValidationErrors::one(coopsim_api::error::field_error_from(
                e,
            )))
        })?;
        Ok(JsonBody(t))
    }
}

/// The query string as a serde struct, with the same decoding as axum's `Query`
/// (`serde_urlencoded`), plus the name of the failing parameter: an unknown parameter
/// (the structs deny unknown fields), a repeated one or a bad value is a 400 naming it
/// as `?name`.
pub struct ApiQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let query = parts.uri.query().unwrap_or("");
        let pairs = form_urlencoded::parse(query.as_bytes());
        let de = serde_urlencoded::Deserializer::new(pairs);
        serde_path_to_error::deserialize(de)
            .map(ApiQuery)
            .map_err(|e| {
                let name = e.path().to_string();
                let message = e.into_inner().to_string();
                // Unknown and repeated parameters are found before a path is known.
                let quoted = message.split('`').nth(1).map(str::to_string);
                let name = match (name.as_str(), quoted) {
                    ("" | ".", Some(q)) => q,
                    _ => name,
                };
                let given = form_urlencoded::parse(query.as_bytes())
                    .filter(|(k, _)| *k == name)
                    .map(|(_, v)| format!("{v:?}"))
                    .collect::<Vec<_>>();
                let problem = if message.starts_with("unknown field") {
                    let known = message
                        .split_once("expected ")
                        .map_or(String::new(), |(_, k)| format!(" (known: {k})"));
                    format!("unknown query parameter{known}")
                } else if given.len() == 1 && !message.contains("got") {
                    format!("{message}, got {}", given[0])
                } else {
                    message
                };
                ApiError::bad_parameter(&format!("?{name}"), problem)
            })
    }
}

/// A query integer in `[LO, HI]`, refused with the range when outside it (or not an
/// integer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InRange<const LO: u64, const HI: u64>(pub u64);

impl<'de, const LO: u64, const HI: u64> serde::Deserialize<'de> for InRange<LO, HI> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let bad = || serde::de::Error::custom(format!("must be an integer in [{LO}, {HI}]"));
        let v = u64::deserialize(d).map_err(|_| bad())?;
        if (LO..=HI).contains(&v) {
            Ok(InRange(v))
        } else {
            Err(serde::de::Error::custom(format!(
                "must be an integer in [{LO}, {HI}], got {v}"
            )))
        }
    }
}
