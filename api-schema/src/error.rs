//! Validation errors that name the field (as a JSON pointer, RFC 6901) and the problem.

use serde::{Deserialize, Serialize};
use std::fmt;

/// One problem with one field of an input document.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FieldError {
    /// JSON pointer of the offending field, e.g. `/arms/0/q0`; empty for the whole document.
    pub field: String,
    /// What is wrong, in words a user can act on.
    pub problem: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            problem: problem.into(),
        }
    }
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field.is_empty() {
            write!(f, "{}", self.problem)
        } else {
            write!(f, "{}: {}", self.field, self.problem)
        }
    }
}

/// A non-empty list of field errors.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(transparent)]
pub struct ValidationErrors(pub Vec<FieldError>);

impl ValidationErrors {
    pub fn one(e: FieldError) -> Self {
        Self(vec![e])
    }
    /// The first error (there is always one).
    pub fn first(&self) -> &FieldError {
        &self.0[0]
    }
}

impl fmt::Display for ValidationErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for ValidationErrors {}

impl From<FieldError> for ValidationErrors {
    fn from(e: FieldError) -> Self {
        Self::one(e)
    }
}

/// Escapes one JSON-pointer reference token (RFC 6901): `~` as `~0`, `/` as `~1`.
pub fn escape_token(token: &str) -> String {
    token.replace('~', "~0").replace('/', "~1")
}

/// Converts a `serde_path_to_error` path to a JSON pointer.
pub fn pointer_from_path(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut out = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => out.push_str(&format!("/{index}")),
            Segment::Map { key } | Segment::Enum { variant: key } => {
                out.push('/');
                out.push_str(&escape_token(key));
            }
            Segment::Unknown => out.push_str("/?"),
        }
    }
    out
}

/// Collects field errors during validation.
#[derive(Default)]
pub(crate) struct Collector(pub Vec<FieldError>);

impl Collector {
    pub fn push(&mut self, field: impl Into<String>, problem: impl Into<String>) {
        self.0.push(FieldError::new(field, problem));
    }
    pub fn finite(&mut self, field: &str, values: &[f64]) -> bool {
        for (i, v) in values.iter().enumerate() {
            if !v.is_finite() {
                let f = if values.len() == 1 {
                    field.to_string()
                } else {
                    format!("{field}/{i}")
                };
                self.push(f, format!("must be a finite number, got {v}"));
                return false;
            }
        }
        true
    }
    /// Finite and `>= lo` (or `> lo` when `strict`).
    pub fn at_least(&mut self, field: &str, values: &[f64], lo: f64, strict: bool) {
        if !self.finite(field, values) {
            return;
        }
        for (i, v) in values.iter().enumerate() {
            let bad = if strict { *v <= lo } else { *v < lo };
            if bad {
                let f = if values.len() == 1 {
                    field.to_string()
                } else {
                    format!("{field}/{i}")
                };
                let rel = if strict { ">" } else { ">=" };
                self.push(f, format!("must be {rel} {lo}, got {v}"));
                return;
            }
        }
    }
    pub fn finish(self) -> Result<(), crate::ValidationErrors> {
        if self.0.is_empty() {
            Ok(())
        } else {
            Err(crate::ValidationErrors(self.0))
        }
    }
}
