//! Wire types of coopsim: one JSON contract for the CLI, the server and the browser.
//!
//! * [`scenario`]: scenario format v1 (input), with [`parse_scenario`] and structural
//!   validation ([`Scenario::validate`]) that names the offending field as a JSON pointer.
//! * [`result`]: the result of one simulation run (summary, prediction, series).
//! * [`jobs`]: the job service's requests, job views, sweep results and problem details.
//! * [`lab`]: teaching labs (format `coopsim-lab-v1`), student variants and answers.
//!
//! All quantities are SI (m, rad, kg, N, N m, s). Quaternions are always objects
//! `{"w", "x", "y", "z"}` (Hamilton convention), poses are `{"position", "orientation"}`,
//! twists and wrenches are 6-vectors `[linear; angular]` in world axes.

pub mod error;
pub mod jobs;
pub mod lab;
pub mod result;
pub mod scenario;

pub use error::{FieldError, ValidationErrors};
pub use jobs::*;
pub use lab::*;
pub use result::*;
pub use scenario::*;

/// Parses a scenario from JSON text.
///
/// Accepts either a bare v1 scenario or a reference-fixture wrapper
/// `{"scenario": <v1 scenario>, "expected": ...}` (the `expected` part is ignored).
/// Errors carry the JSON pointer of the failing field, relative to the scenario object
/// (also when it came wrapped). The structural checks of [`Scenario::validate`] are run.
pub fn parse_scenario(json: &str) -> Result<Scenario, ValidationErrors> {
    let value: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| ValidationErrors::one(FieldError::new("", format!("invalid JSON: {e}"))))?;
    scenario_from_value(value)
}

/// Same as [`parse_scenario`], from an already parsed JSON value.
pub fn scenario_from_value(value: serde_json::Value) -> Result<Scenario, ValidationErrors> {
    let value = match value {
        serde_json::Value::Object(mut map)
            if map.contains_key("scenario") && !map.contains_key("arms") =>
        {
            map.remove("scenario").unwrap_or_default()
        }
        other => other,
    };
    let scenario: Scenario = serde_path_to_error::deserialize(value)
        .map_err(|e| ValidationErrors::one(error::field_error_from(e)))?;
    scenario.validate()?;
    Ok(scenario)
}
