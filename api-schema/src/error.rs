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

/// Marks the JSON pointer, relative to the value being deserialized, that a nested
/// deserializer (one that buffers its input, as [`crate::ArmModelSpec`] does) puts in
/// front of its error message: `\u{1}/links/2/mass\u{1}invalid type ...`. serde's
/// errors carry only a message, so the inner path travels in it; [`field_error_from`]
/// moves it back into the pointer. The marker is a control character no message has.
pub(crate) const INNER_PATH_MARK: char = '\u{1}';

/// A message with the inner JSON pointer `inner` for [`field_error_from`] to read back.
pub(crate) fn message_with_inner_path(inner: &str, message: &str) -> String {
    format!("{INNER_PATH_MARK}{inner}{INNER_PATH_MARK}{message}")
}

/// The field error of a failed `serde_path_to_error` deserialization: the pointer of the
/// failing field (including the part a nested deserializer found, see
/// [`INNER_PATH_MARK`]) and the message.
pub fn field_error_from<E: std::fmt::Display>(e: serde_path_to_error::Error<E>) -> FieldError {
    let mut pointer = pointer_from_path(e.path());
    let message = e.into_inner().to_string();
    let mut rest = message.as_str();
    // Nested buffering deserializers each add one mark pair, outermost first.
    while let Some(after) = rest.strip_prefix(INNER_PATH_MARK)
        && let Some((inner, tail)) = after.split_once(INNER_PATH_MARK)
    {
        pointer.push_str(inner);
        rest = tail;
    }
    FieldError::new(pointer, rest)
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

/// The largest magnitude accepted for any number of a scenario or of a robot description
/// (SI units). No quantity of two arms holding an object comes near it (a million
/// kilometres, a billion kilograms or newton-metres per radian), and the model's
/// computations multiply up to a few dozen such factors (inertias, their transforms, the
/// mass matrix and its Cholesky factor, products of gains and states) without leaving the
/// range of f64 (1e9^30 = 1e270 < 1.8e308). Larger finite values would overflow there
/// and surface as a wrong diagnosis of another field.
pub const MAX_MAGNITUDE: f64 = 1e9;

/// Collects field errors during validation.
#[derive(Default)]
pub(crate) struct Collector(pub Vec<FieldError>);

impl Collector {
    pub fn push(&mut self, field: impl Into<String>, problem: impl Into<String>) {
        self.0.push(FieldError::new(field, problem));
    }
    /// Every value finite and of magnitude at most [`MAX_MAGNITUDE`].
    pub fn finite(&mut self, field: &str, values: &[f64]) -> bool {
        for (i, v) in values.iter().enumerate() {
            let problem = if !v.is_finite() {
                format!("must be a finite number, got {v}")
            } else if v.abs() > MAX_MAGNITUDE {
                format!("must be of magnitude at most {MAX_MAGNITUDE:e} (SI units), got {v:e}")
            } else {
                continue;
            };
            let f = if values.len() == 1 {
                field.to_string()
            } else {
                format!("{field}/{i}")
            };
            self.push(f, problem);
            return false;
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
