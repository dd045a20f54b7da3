//! The catalogue: the built-in presets (`/v1/presets`) and the JSON Schema of the
//! scenario format (`/v1/schema/scenario`), with the schema writer the lab schema shares.

use super::ApiResult;
use crate::problem::ApiError;
use axum::Json;
use axum::extract::Path;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use coopsim_api::{PresetDetail, PresetInfo, Problem};
use coopsim_sim::presets;
use utoipa::ToSchema;

fn preset_info(p: &presets::Preset) -> PresetInfo {
    PresetInfo {
        name: p.name.into(),
        title: p.title.into(),
        description: p.description.into(),
        duration: p.scenario.sim.duration,
    }
}

/// The built-in presets, with what each shows and which equations.
#[utoipa::path(get, path = "/v1/presets", tag = "catalogue", responses((status = 200, description = "The presets", body = Vec<PresetInfo>)))]
pub(super) async fn list_presets() -> Json<Vec<PresetInfo>> {
    Json(presets::presets().iter().map(preset_info).collect())
}

/// One preset with its full scenario (a starting point for your own).
#[utoipa::path(
    get, path = "/v1/presets/{name}", tag = "catalogue",
    params(("name" = String, Path, description = "Preset name (see `GET /v1/presets`)")),
    responses(
        (status = 200, description = "The preset and its scenario", body = PresetDetail),
        (status = 404, description = "No such preset", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(super) async fn get_preset(Path(name): Path<String>) -> ApiResult<Json<PresetDetail>> {
    let p = presets::preset(&name).ok_or_else(|| {
        ApiError::not_found(format!(
            "no preset {name:?}; available: {}",
            presets::preset_names().join(", ")
        ))
    })?;
    Ok(Json(PresetDetail {
        info: preset_info(&p),
        scenario: p.scenario,
    }))
}

/// The JSON Schema (2020-12) of scenario format v1.
pub fn scenario_json_schema() -> serde_json::Value {
    json_schema_of::<coopsim_api::Scenario>("/v1/schema/scenario", "coopsim scenario format v1")
}

/// The JSON Schema (2020-12) of a wire type, with its dependencies under `$defs`.
pub fn json_schema_of<T: ToSchema>(id: &str, title: &str) -> serde_json::Value {
    use utoipa::PartialSchema;
    let mut deps = Vec::new();
    <T as ToSchema>::schemas(&mut deps);
    let mut defs = serde_json::Map::new();
    for (name, schema) in deps {
        defs.insert(name, serde_json::to_value(schema).unwrap_or_default());
    }
    let mut root = serde_json::to_value(<T as PartialSchema>::schema()).unwrap_or_default();
    fn rewrite(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                if let Some(serde_json::Value::String(r)) = map.get_mut("$ref")
                    && let Some(name) = r.strip_prefix("#/components/schemas/")
                {
                    *r = format!("#/$defs/{name}");
                }
                map.values_mut().for_each(rewrite);
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(rewrite),
            _ => {}
        }
    }
    let mut defs = serde_json::Value::Object(defs);
    rewrite(&mut root);
    rewrite(&mut defs);
    if let serde_json::Value::Object(map) = &mut root {
        map.insert(
            "$schema".into(),
            "https://json-schema.org/draft/2020-12/schema".into(),
        );
        map.insert("$id".into(), id.into());
        map.insert("title".into(), title.into());
        map.insert("$defs".into(), defs);
    }
    root
}

/// The JSON Schema of scenario format v1 (for editors and client generators).
#[utoipa::path(get, path = "/v1/schema/scenario", tag = "catalogue", responses((status = 200, description = "JSON Schema 2020-12", body = Object, content_type = "application/schema+json")))]
pub(super) async fn scenario_schema() -> Response {
    schema_response(scenario_json_schema())
}

/// A JSON Schema document as `application/schema+json`.
pub(super) fn schema_response(schema: serde_json::Value) -> Response {
    let mut r = Json(schema).into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/schema+json"),
    );
    r
}
