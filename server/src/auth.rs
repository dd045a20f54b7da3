//! The instructor token: what the server keeps of it, what a request presents and the
//! check that every route giving answers makes (a variant's answers, a class job, its
//! sheet and plot, cancelling or deleting it).
//!
//! The instructor token (`--instructor-token`, `COOPSIM_INSTRUCTOR_TOKEN`) travels as
//! `Authorization: Bearer TOKEN`. A request for answers without that header gets 401
//! (with `WWW-Authenticate: Bearer`), as does one with another token. Without a token
//! configured the server has no answers at all: a request that presents one gets 403
//! (`instructor-disabled`: the feature exists and is off here, which a teacher can fix;
//! a 404 would hide the route the page and the docs name), and the 401 says so too. The
//! header's value is never logged (the trace layer records method, path and status only).

use crate::problem::ApiError;
use axum::extract::{FromRef, FromRequestParts};
use axum::http::request::Parts;
use axum::http::{StatusCode, header};
use sha2::{Digest, Sha256};
use std::sync::Arc;
use subtle::ConstantTimeEq;

/// Shortest instructor token [characters].
pub const TOKEN_MIN: usize = 16;
/// Longest instructor token [characters].
pub const TOKEN_MAX: usize = 512;

/// The instructor token (`--instructor-token`, `COOPSIM_INSTRUCTOR_TOKEN`): only its
/// SHA-256 digest is kept, and a presented token is compared digest to digest in
/// constant time (`subtle`), so neither its bytes nor its length leak through timing.
/// `Debug` never shows it.
#[derive(Clone)]
pub struct InstructorToken {
    digest: [u8; 32],
}

impl std::fmt::Debug for InstructorToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("InstructorToken(<redacted>)")
    }
}

fn sha256(bytes: &[u8]) -> [u8; 32] {
    Sha256::digest(bytes).into()
}

impl InstructorToken {
    /// A token: 16 to 512 visible ASCII characters (it travels in an HTTP header).
    pub fn new(token: &str) -> Result<InstructorToken, String> {
        let n = token.chars().count();
        if !(TOKEN_MIN..=TOKEN_MAX).contains(&n) {
            return Err(format!(
                "an instructor token has {TOKEN_MIN} to {TOKEN_MAX} characters, this one has {n}"
            ));
        }
        if !token.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(
                "an instructor token is visible ASCII characters only (no blanks)".to_string(),
            );
        }
        Ok(InstructorToken {
            digest: sha256(token.as_bytes()),
        })
    }

    /// Whether `presented` is this token (constant time).
    pub fn matches(&self, presented: &[u8]) -> bool {
        sha256(presented).ct_eq(&self.digest).into()
    }
}

/// What a request presents in `Authorization` (never rejects; see [`authorize`]).
pub struct Credentials(Option<Result<Vec<u8>, &'static str>>);

impl<S: Send + Sync> FromRequestParts<S> for Credentials {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let presented = parts.headers.get(header::AUTHORIZATION).map(|v| {
            let v = v.as_bytes();
            // RFC 7235: the scheme is case-insensitive; one space, then the token.
            match v.get(..7) {
                Some(scheme) if scheme.eq_ignore_ascii_case(b"bearer ") => {
                    Ok(v.get(7..).unwrap_or_default().trim_ascii().to_vec())
                }
                _ => Err("the Authorization header is not `Bearer TOKEN`"),
            }
        });
        Ok(Credentials(presented))
    }
}

impl Credentials {
    pub fn presented(&self) -> bool {
        self.0.is_some()
    }
}

/// The server's instructor token as the routes' state holds it (`None`: answers are
/// off), which [`Instructor`] takes from the state.
pub type ConfiguredToken = Option<Arc<InstructorToken>>;

/// Checks the instructor token: 401 when the request has none (whatever the server's
/// configuration: it must authenticate first), 403 when it has one but the server has
/// no token to accept it (`instructor` is `None`), 401 when it is another one.
pub fn authorize(instructor: Option<&InstructorToken>, c: &Credentials) -> Result<(), ApiError> {
    let unauthorized = |detail: &str| {
        ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "The instructor token is required",
            detail,
        )
    };
    if c.0.is_none() {
        return Err(unauthorized(if instructor.is_some() {
            "answers need the instructor token: send Authorization: Bearer TOKEN"
        } else {
            "answers need the instructor token (Authorization: Bearer TOKEN), and this server has none: start it with --instructor-token or COOPSIM_INSTRUCTOR_TOKEN"
        }));
    }
    let Some(token) = instructor else {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "instructor-disabled",
            "Instructor features are off on this server",
            "this server has no instructor token, so it gives no answers: start it with --instructor-token or COOPSIM_INSTRUCTOR_TOKEN",
        ));
    };
    match &c.0 {
        None => Err(unauthorized("no Authorization header")),
        Some(Err(why)) => Err(unauthorized(why)),
        Some(Ok(presented)) if token.matches(presented) => Ok(()),
        Some(Ok(_)) => {
            // The target the line had when this check lived in the lab routes, so that
            // log filters and the lines themselves stay what they were.
            tracing::warn!(
                target: "coopsim_server::api::labs",
                "a request presented a wrong instructor token"
            );
            Err(unauthorized("the instructor token is not this server's"))
        }
    }
}

/// The instructor, or the request is refused before its body is read (401/403 before
/// 400/415/422: an unauthorised caller learns nothing about the body it would need).
pub struct Instructor;

impl<S> FromRequestParts<S> for Instructor
where
    S: Send + Sync,
    ConfiguredToken: FromRef<S>,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, s: &S) -> Result<Self, Self::Rejection> {
        let c = match Credentials::from_request_parts(parts, s).await {
            Ok(c) => c,
            Err(never) => match never {},
        };
        authorize(ConfiguredToken::from_ref(s).as_deref(), &c).map(|()| Instructor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_compare_by_digest_and_never_print() {
        let t = InstructorToken::new("correct-horse-battery-staple").unwrap();
        assert!(t.matches(b"correct-horse-battery-staple"));
        assert!(!t.matches(b"correct-horse-battery-stapl"));
        assert!(!t.matches(b""));
        assert!(!format!("{t:?}").contains("horse"));
        assert!(InstructorToken::new("short").is_err());
        assert!(InstructorToken::new("has a blank in it, sadly").is_err());
    }
}
