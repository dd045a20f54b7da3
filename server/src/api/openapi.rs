//! What the generated OpenAPI document cannot learn from the Rust types, added to it
//! once at start-up: the request shapes as `oneOf` (a run, a preset or a sweep; a
//! sweep's base; a grid or a Monte Carlo design; a uniform or a normal perturbation),
//! the real ranges and patterns the validator enforces (preset names, label length,
//! pointer syntax, non-empty lists, the configured sweep size), JSON values that may be
//! of any type, the result as a run's or a sweep's, and the OpenAPI links from
//! `POST /v1/jobs` to the job's routes (so that clients and schema-driven testers can
//! follow a created job).
//!
//! The schema states each constraint the server checks on one field; what depends on
//! several fields or on physics (a grid's size as a product, `high >= low`, a pointer
//! that must exist in the base scenario, a grasp the arms can reach) stays a 422.

use crate::jobs::Limits;
use serde_json::{Value, json};

fn pointer_schema() -> Value {
    json!({ "type": "string", "pattern": coopsim_api::SCENARIO_POINTER_PATTERN, "description": "A JSON pointer into the scenario (RFC 6901), e.g. `/controller/sigma/0`." })
}

fn label_schema() -> Value {
    json!({ "type": ["string", "null"], "maxLength": super::LABEL_MAX, "description": "A free label shown in job listings." })
}

fn overrides_schema() -> Value {
    json!({
        "type": ["object", "null"],
        "propertyNames": { "pattern": coopsim_api::SCENARIO_POINTER_PATTERN },
        "additionalProperties": {},
        "description": "Values to set in the preset's scenario, keyed by JSON pointer (RFC 6901), e.g. `{\"/controller/sigma/0\": 0.5, \"/sim/duration\": 20}`."
    })
}

/// `{ key: schema, others: null }`, closed, `key` required.
fn variant(key: &str, schema: Value, optional: &[(&str, Value)], others: &[&str]) -> Value {
    let mut props = serde_json::Map::new();
    props.insert(key.into(), schema);
    for (k, s) in optional {
        props.insert((*k).into(), s.clone());
    }
    for k in others {
        props.insert((*k).into(), json!({ "type": "null" }));
    }
    json!({
        "type": "object",
        "required": [key],
        "properties": props,
        "additionalProperties": false,
    })
}

fn schema_ref(name: &str) -> Value {
    json!({ "$ref": format!("#/components/schemas/{name}") })
}

/// Refines the generated document in place.
pub fn refine(doc: &mut Value, limits: &Limits) {
    let presets: Vec<&str> = coopsim_sim::presets::preset_names();
    let preset = json!({ "type": "string", "enum": presets, "description": "A built-in preset (see `GET /v1/presets`)." });
    let label = ("label", label_schema());
    if let Some(schemas) = doc
        .pointer_mut("/components/schemas")
        .and_then(Value::as_object_mut)
    {
        schemas.insert(
            "JobRequest".into(),
            json!({
                "description": "The body of `POST /v1/jobs`: a scenario, a preset with overrides, or a sweep (with an optional label).",
                "examples": [
                    { "preset": "inconsistent_pd", "overrides": { "/sim/duration": 2.0 }, "label": "a short run" },
                    { "sweep": { "base": { "preset": "consistent", "overrides": { "/sim/duration": 0.5 } },
                                 "grid": [{ "path": "/controller/sigma/0", "values": [0.0, 0.5, 1.0] }] } },
                ],
                "oneOf": [
                    variant("scenario", schema_ref("Scenario"), std::slice::from_ref(&label), &["preset", "overrides", "sweep"]),
                    variant("preset", preset.clone(), &[label.clone(), ("overrides", overrides_schema())], &["scenario", "sweep"]),
                    variant("sweep", schema_ref("SweepSpec"), std::slice::from_ref(&label), &["scenario", "preset", "overrides"]),
                ],
            }),
        );
        schemas.insert(
            "SweepBase".into(),
            json!({
                "description": "The base scenario of a sweep: `{\"scenario\": ...}` or `{\"preset\": NAME, \"overrides\": {...}}`.",
                "oneOf": [
                    variant("scenario", schema_ref("Scenario"), &[], &["preset", "overrides"]),
                    variant("preset", preset.clone(), &[("overrides", overrides_schema())], &["scenario"]),
                ],
            }),
        );
        let base = ("base", schema_ref("SweepBase"));
        let grid = json!({ "type": "array", "minItems": 1, "items": schema_ref("GridAxis"), "description": "Grid axes; the runs are the cartesian product (at most the server's sweep limit), the last axis varying fastest." });
        let mut sweep = json!({
            "description": "A sweep: a base scenario and either a grid (cartesian product of the axes) or a seeded Monte Carlo over perturbations. Every run is a full simulation.",
            "oneOf": [
                variant("grid", grid, std::slice::from_ref(&base), &["monte_carlo"]),
                variant("monte_carlo", schema_ref("MonteCarloSpec"), std::slice::from_ref(&base), &["grid"]),
            ],
        });
        for v in sweep["oneOf"].as_array_mut().into_iter().flatten() {
            v["required"] = json!([v["required"][0].clone(), "base"]);
        }
        schemas.insert("SweepSpec".into(), sweep);
        schemas.insert(
            "GridAxis".into(),
            json!({
                "description": "One grid axis: a JSON pointer into the scenario and the values it takes.",
                "type": "object",
                "required": ["path", "values"],
                "properties": {
                    "path": pointer_schema(),
                    "values": { "type": "array", "minItems": 1, "items": {}, "description": "The values (any JSON: numbers, strings such as `\"sampled\"`, arrays)." },
                },
                "additionalProperties": false,
            }),
        );
        if let Some(mc) = schemas.get_mut("MonteCarloSpec") {
            mc["properties"]["samples"]["minimum"] = json!(1);
            mc["properties"]["samples"]["maximum"] = json!(limits.max_sweep_runs);
            mc["properties"]["seed"]["maximum"] = json!(u64::MAX);
            mc["properties"]["perturbations"]["minItems"] = json!(1);
        }
        if let Some(p) = schemas.get_mut("Perturbation") {
            p["properties"]["path"] = pointer_schema();
            let number = json!({ "type": "number" });
            p["oneOf"] = json!([
                {
                    "properties": { "distribution": { "const": "uniform" }, "low": number, "high": number },
                    "required": ["low", "high"],
                },
                {
                    "properties": { "distribution": { "const": "normal" }, "mean": number, "std": { "type": "number", "minimum": 0 } },
                    "required": ["mean", "std"],
                },
            ]);
        }
        if let Some(row) = schemas.get_mut("SweepRow") {
            row["properties"]["values"]["items"] = json!({});
        }
    }
    // A result is a run's or a sweep's.
    if let Some(content) = doc
        .pointer_mut("/paths/~1v1~1jobs~1{id}~1result/get/responses/200/content/application~1json")
    {
        content["schema"] = json!({ "oneOf": [schema_ref("SimResult"), schema_ref("SweepResult"), schema_ref("LabClassSheet")] });
    }
    labs(doc, limits);
    // Each event of the stream (OpenAPI 3.1: the schema of a text/event-stream is the
    // schema of one event): `progress` with a Progress, then one `status` with the Job.
    if let Some(content) = doc
        .pointer_mut("/paths/~1v1~1jobs~1{id}~1events/get/responses/200/content/text~1event-stream")
    {
        let data = |schema: &str| json!({ "type": "string", "contentMediaType": "application/json", "contentSchema": schema_ref(schema) });
        content["schema"] = json!({
            "description": "One server-sent event: `progress` (data: a Progress) while the job runs, then one `status` (data: the Job) when it has ended.",
            "oneOf": [
                { "type": "object", "required": ["event", "data"], "properties": { "event": { "const": "progress" }, "data": data("Progress") } },
                { "type": "object", "required": ["event", "data"], "properties": { "event": { "const": "status" }, "data": data("Job") } },
            ],
        });
    }
    // Preset names in the path of `GET /v1/presets/{name}`.
    if let Some(params) = doc
        .pointer_mut("/paths/~1v1~1presets~1{name}/get/parameters")
        .and_then(Value::as_array_mut)
    {
        for p in params.iter_mut().filter(|p| p["name"] == "name") {
            p["schema"] = json!({ "type": "string", "enum": coopsim_sim::presets::preset_names() });
        }
    }
    // Links from the created job to the routes of that job.
    let by_id = [
        ("GetJob", "get_job"),
        ("DeleteJob", "delete_job"),
        ("CancelJob", "cancel_job"),
        ("GetResult", "get_result"),
        ("GetSeriesCsv", "get_series_csv"),
        ("GetPlot", "get_plot"),
        ("FollowEvents", "job_events"),
    ];
    let links: serde_json::Map<String, Value> = by_id
        .iter()
        .map(|(name, op)| {
            let mut parameters = json!({ "id": "$response.body#/id" });
            if *op == "get_plot" {
                // A plot every run and every sweep has.
                parameters["file"] = json!("lyapunov.svg");
            }
            (
                (*name).to_string(),
                json!({ "operationId": op, "parameters": parameters, "description": format!("`{op}` of the created job") }),
            )
        })
        .collect();
    if let Some(created) = doc.pointer_mut("/paths/~1v1~1jobs/post/responses/202") {
        created["links"] = Value::Object(links.clone());
    }
    if let Some(created) = doc.pointer_mut("/paths/~1v1~1labs~1{id}~1class/post/responses/202") {
        let mut links = links;
        if let Some(plot) = links.get_mut("GetPlot") {
            plot["parameters"]["file"] = json!("answers.svg");
        }
        created["links"] = Value::Object(links);
    }
}

/// The lab routes: the instructor token as a bearer scheme, the shipped lab ids, the
/// class request's list of students.
fn labs(doc: &mut Value, limits: &Limits) {
    if let Some(components) = doc
        .pointer_mut("/components")
        .and_then(Value::as_object_mut)
    {
        components.insert(
            "securitySchemes".into(),
            json!({ "instructor_token": {
                "type": "http", "scheme": "bearer",
                "description": "The server's instructor token (`--instructor-token`, `COOPSIM_INSTRUCTOR_TOKEN`): unlocks the labs' answers and class sheets. A server without one gives no answers (403)."
            } }),
        );
    }
    let ids: Vec<String> = super::labs::shipped()
        .iter()
        .map(|l| l.id.clone())
        .collect();
    for route in [
        "/v1/labs/{id}",
        "/v1/labs/{id}/variants/{seed}",
        "/v1/labs/{id}/class",
    ] {
        let at = format!("/paths/{}", route.replace('/', "~1"));
        let Some(item) = doc.pointer_mut(&at).and_then(Value::as_object_mut) else {
            continue;
        };
        for op in item.values_mut() {
            for p in op["parameters"].as_array_mut().into_iter().flatten() {
                if p["name"] == "id" {
                    p["schema"] = json!({ "type": "string", "enum": ids });
                }
            }
        }
    }
    if let Some(req) = doc.pointer_mut("/components/schemas/LabClassRequest") {
        req["properties"]["students"] = json!({
            "type": "array",
            "minItems": 1,
            "maxItems": limits.max_sweep_runs,
            "uniqueItems": true,
            "items": {
                "type": "string",
                "minLength": 1,
                "maxLength": crate::labs::STUDENT_MAX,
                "pattern": "^[^\\x00-\\x1f\\x7f-\\x9f]*[^\\s\\x00-\\x1f\\x7f-\\x9f][^\\x00-\\x1f\\x7f-\\x9f]*$",
                "description": "A student id: not blank, no control characters; blanks around it are ignored (so ids equal without them count as repeated: 422)."
            },
            "description": "The students' ids, each giving its variant (FNV-1a hash of the id)."
        });
        req["properties"]["label"] = label_schema();
    }
}
