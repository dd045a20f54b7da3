//! Bad requests: each gets the right status and an RFC 9457 problem naming the field and
//! the problem, and none has any effect on the stored jobs.

mod common;

use common::*;
use serde_json::{Value, json};

struct Case {
    what: &'static str,
    method: &'static str,
    path: String,
    body: Option<Value>,
    raw: Option<(&'static str, Vec<u8>)>,
    status: u16,
    field: Option<&'static str>,
    says: &'static str,
}

fn post(
    what: &'static str,
    body: Value,
    status: u16,
    field: &'static str,
    says: &'static str,
) -> Case {
    Case {
        what,
        method: "POST",
        path: "/v1/jobs".into(),
        body: Some(body),
        raw: None,
        status,
        field: Some(field),
        says,
    }
}

fn get(
    what: &'static str,
    path: String,
    status: u16,
    field: Option<&'static str>,
    says: &'static str,
) -> Case {
    Case {
        what,
        method: "GET",
        path,
        body: None,
        raw: None,
        status,
        field,
        says,
    }
}

fn sweep(spec: Value) -> Value {
    let mut s = json!({"base": {"preset": "consistent", "overrides": {"/sim/duration": 0.2}}});
    for (k, v) in spec.as_object().unwrap() {
        s[k] = v.clone();
    }
    json!({ "sweep": s })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_requests_get_specific_problems_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let good = s.submit(&short("consistent", 0.3)).await;
    s.wait_terminal(good).await;
    let (_, good_result) = s.get(&format!("/v1/jobs/{good}/result")).await;
    let running = s.submit(&long_run()).await;
    s.wait_for(running, |j| j["status"] == "running").await;

    let sc = |over: &[(&str, Value)]| json!({"scenario": preset_scenario("consistent", over)});
    let big = "x".repeat(300 << 10);
    let cases = vec![
        Case {
            what: "malformed JSON",
            method: "POST",
            path: "/v1/jobs".into(),
            body: None,
            raw: Some(("application/json", b"{\"preset\": \"consistent\",".to_vec())),
            status: 400,
            field: None,
            says: "invalid JSON at line 1",
        },
        Case {
            what: "not JSON",
            method: "POST",
            path: "/v1/jobs".into(),
            body: None,
            raw: Some(("text/plain", b"preset=consistent".to_vec())),
            status: 415,
            field: None,
            says: "not application/json",
        },
        Case {
            what: "body too large",
            method: "POST",
            path: "/v1/jobs".into(),
            body: None,
            raw: Some((
                "application/json",
                format!("{{\"label\": \"{big}\"}}").into_bytes(),
            )),
            status: 413,
            field: None,
            says: "length limit",
        },
        post(
            "empty request",
            json!({}),
            422,
            "",
            "give one of \"scenario\"",
        ),
        post(
            "unknown top-level field",
            json!({"preset": "consistent", "priority": 1}),
            422,
            "/priority",
            "unknown field `priority`",
        ),
        post(
            "unknown preset",
            json!({"preset": "nope"}),
            422,
            "/preset",
            "unknown preset \"nope\"",
        ),
        post(
            "preset and scenario",
            json!({"preset": "consistent", "scenario": preset_scenario("consistent", &[])}),
            422,
            "",
            "not both",
        ),
        post(
            "sigma out of range via override",
            json!({"preset": "consistent", "overrides": {"/controller/sigma/0": 2.0}}),
            422,
            "/overrides/~1controller~1sigma~10",
            "[0, 1]",
        ),
        post(
            "override is not a pointer",
            json!({"preset": "consistent", "overrides": {"controller": 1}}),
            422,
            "/overrides/controller",
            "must start with '/'",
        ),
        post(
            "override of a missing field",
            json!({"preset": "consistent", "overrides": {"/sim/nope/x": 1}}),
            422,
            "/overrides/~1sim~1nope~1x",
            "no field /sim/nope",
        ),
        post(
            "zero dt via override",
            json!({"preset": "consistent", "overrides": {"/sim/dt": 0.0}}),
            422,
            "/overrides/~1sim~1dt",
            "[0.000001, 0.01]",
        ),
        post(
            "q0 of the wrong length",
            sc(&[("/arms/0/q0", json!([0, 0, 0, 0, 0]))]),
            422,
            "/scenario/arms/0/q0",
            "6",
        ),
        post(
            "negative object mass",
            sc(&[("/object/mass", json!(-1.0))]),
            422,
            "/scenario/object/mass",
            "must be > 0",
        ),
        post(
            "zero quaternion",
            sc(&[("/setpoint/q_ad", json!({"w": 0, "x": 0, "y": 0, "z": 0}))]),
            422,
            "/scenario/setpoint/q_ad",
            "zero",
        ),
        post(
            "quaternion as an array",
            sc(&[("/setpoint/q_rd", json!([1, 0, 0, 0]))]),
            422,
            "/scenario/setpoint/q_rd",
            "not an array",
        ),
        post(
            "grasp violated",
            sc(&[("/arms/1/q0/1", json!(0.9))]),
            422,
            "/scenario/arms/1/q0",
            "violates the grasp",
        ),
        post(
            "label too long",
            json!({"preset": "consistent", "label": "y".repeat(201)}),
            422,
            "/label",
            "200",
        ),
        post(
            "too many steps",
            json!({"preset": "consistent", "overrides": {"/sim/duration": 100.0, "/sim/dt": 0.000001}}),
            422,
            "/overrides/~1sim~1duration",
            "limit",
        ),
        post(
            "sweep and preset",
            json!({"preset": "consistent", "sweep": sweep(json!({"grid": [{"path": "/object/mass", "values": [3.0]}]}))["sweep"]}),
            422,
            "/preset",
            "own base",
        ),
        post(
            "sweep without a design",
            sweep(json!({})),
            422,
            "/sweep",
            "exactly one of",
        ),
        post(
            "grid value invalid",
            sweep(json!({"grid": [{"path": "/controller/sigma/1", "values": [0.5, 3.0]}]})),
            422,
            "/sweep/grid/0/values/1",
            "[0, 1]",
        ),
        post(
            "grid path missing",
            sweep(json!({"grid": [{"path": "/controller/gain", "values": [1.0]}]})),
            422,
            "/sweep/grid/0/path",
            "no field /controller/gain",
        ),
        post(
            "grid too large",
            sweep(
                json!({"grid": [{"path": "/object/mass", "values": (0..11).map(|i| 2.0 + i as f64 * 0.1).collect::<Vec<_>>()}, {"path": "/controller/kp_ori", "values": (0..11).map(|i| 50.0 + i as f64).collect::<Vec<_>>()}]}),
            ),
            422,
            "/sweep/grid",
            "121 runs, more than the limit of 100",
        ),
        post(
            "grid axis twice",
            sweep(
                json!({"grid": [{"path": "/object/mass", "values": [3.0]}, {"path": "/object/mass", "values": [3.1]}]}),
            ),
            422,
            "/sweep/grid/1/path",
            "twice",
        ),
        post(
            "monte carlo without samples",
            sweep(
                json!({"monte_carlo": {"samples": 0, "seed": 1, "perturbations": [{"path": "/object/mass", "mode": "add", "distribution": "normal", "mean": 0, "std": 0.1}]}}),
            ),
            422,
            "/sweep/monte_carlo/samples",
            "[1, 100]",
        ),
        post(
            "uniform without high",
            sweep(
                json!({"monte_carlo": {"samples": 2, "seed": 1, "perturbations": [{"path": "/object/mass", "mode": "set", "distribution": "uniform", "low": 2.0}]}}),
            ),
            422,
            "/sweep/monte_carlo/perturbations/0/high",
            "required",
        ),
        post(
            "negative std",
            sweep(
                json!({"monte_carlo": {"samples": 2, "seed": 1, "perturbations": [{"path": "/object/mass", "mode": "add", "distribution": "normal", "mean": 0, "std": -1}]}}),
            ),
            422,
            "/sweep/monte_carlo/perturbations/0/std",
            ">= 0",
        ),
        post(
            "unknown distribution",
            sweep(
                json!({"monte_carlo": {"samples": 2, "seed": 1, "perturbations": [{"path": "/object/mass", "mode": "add", "distribution": "cauchy"}]}}),
            ),
            422,
            "/sweep/monte_carlo/perturbations/0/distribution",
            "unknown variant",
        ),
        get(
            "non-numeric id",
            "/v1/jobs/abc".into(),
            400,
            Some("{id}"),
            "not a job id",
        ),
        get(
            "unknown job",
            "/v1/jobs/999999".into(),
            404,
            None,
            "no job 999999",
        ),
        get(
            "bad status filter",
            "/v1/jobs?status=done".into(),
            400,
            Some("?status"),
            "unknown variant `done`, expected one of `queued`",
        ),
        get(
            "page size zero",
            "/v1/jobs?limit=0".into(),
            400,
            Some("?limit"),
            "[1, 500]",
        ),
        get(
            "unknown query parameter",
            "/v1/jobs?sort=asc".into(),
            400,
            Some("?sort"),
            "unknown query parameter",
        ),
        get(
            "result of a running job",
            format!("/v1/jobs/{running}/result"),
            409,
            None,
            "is running",
        ),
        get(
            "unknown plot",
            format!("/v1/jobs/{good}/plots/torques.svg"),
            404,
            None,
            "no plot \"torques\"",
        ),
        get(
            "plot not svg",
            format!("/v1/jobs/{good}/plots/lyapunov.png"),
            404,
            None,
            "SVG",
        ),
        get(
            "plot too small",
            format!("/v1/jobs/{good}/plots/lyapunov.svg?width=10"),
            400,
            Some("?width"),
            "[200, 4000]",
        ),
        post(
            "urdf_file in a request (the server reads no files)",
            json!({"scenario": preset_scenario("panda_pair", &[(
                "/arms/0/model",
                json!({"urdf_file": "/etc/passwd", "tip_link": "panda_hand"}),
            )])}),
            422,
            "/scenario/arms/0/model/urdf_file",
            "only the command line",
        ),
        post(
            "malformed URDF",
            json!({"scenario": preset_scenario("panda_pair", &[(
                "/arms/1/model",
                json!({"urdf": "<robot name=\"r\">\n<link name=\"a\">\n</robot>", "tip_link": "a"}),
            )])}),
            422,
            "/scenario/arms/1/model/urdf",
            "line 3, column 1",
        ),
        post(
            "URDF with entity declarations",
            json!({"scenario": preset_scenario("panda_pair", &[(
                "/arms/0/model",
                json!({"urdf": "<?xml version=\"1.0\"?>\n<!DOCTYPE r [<!ENTITY a \"b\">]><robot name=\"&a;\"/>", "tip_link": "a"}),
            )])}),
            422,
            "/scenario/arms/0/model/urdf",
            "no entity is expanded",
        ),
        post(
            "unknown tip link of a built-in URDF robot",
            json!({"preset": "panda_pair", "overrides": {
                "/arms/0/model": {"builtin": "panda", "tip_link": "panda_hnad"}
            }}),
            422,
            "/overrides/~1arms~10~1model",
            "nearest link names: \"panda_hand\"",
        ),
        post(
            "q0 of the wrong length for a 7-joint arm",
            json!({"scenario": preset_scenario("panda_pair", &[(
                "/arms/1/q0",
                json!([0.0, 0.0, 0.0, -1.5, 0.0, 1.5]),
            )])}),
            422,
            "/scenario/arms/1/q0",
            "7 values expected",
        ),
        post(
            "an unreachable object pose",
            json!({"preset": "panda_pair_ik", "overrides": {
                "/object/pose0/position": [0.0, 0.0, 3.0]
            }}),
            422,
            "/overrides/~1object~1pose0~1position",
            "cannot reach its grasp",
        ),
        get(
            "unknown preset",
            "/v1/presets/nope".into(),
            404,
            None,
            "available",
        ),
        get("unknown route", "/v1/jobz".into(), 404, None, "no route"),
        Case {
            what: "cancel a finished job",
            method: "POST",
            path: format!("/v1/jobs/{good}/cancel"),
            body: Some(json!({})),
            raw: None,
            status: 409,
            field: None,
            says: "already ended (succeeded)",
        },
        Case {
            what: "delete an unknown job",
            method: "DELETE",
            path: "/v1/jobs/424242".into(),
            body: None,
            raw: None,
            status: 404,
            field: None,
            says: "no job",
        },
        Case {
            what: "wrong method",
            method: "PUT",
            path: "/v1/jobs".into(),
            body: None,
            raw: None,
            status: 405,
            field: None,
            says: "method",
        },
    ];
    assert!(cases.len() >= 20);
    let (_, before) = s.get("/v1/jobs").await;
    let mut failures = Vec::new();
    for c in &cases {
        let method = reqwest::Method::from_bytes(c.method.as_bytes()).unwrap();
        let mut rq = s.http.request(method, s.url(&c.path));
        if let Some(b) = &c.body {
            rq = rq.json(b);
        }
        if let Some((ct, bytes)) = &c.raw {
            rq = rq.header("content-type", *ct).body(bytes.clone());
        }
        let r = rq.send().await.unwrap();
        let status = r.status().as_u16();
        let ct = r
            .headers()
            .get("content-type")
            .map(|v| v.to_str().unwrap().to_string());
        let text = r.text().await.unwrap();
        if let Err(why) = check(c, status, ct.as_deref(), &text) {
            failures.push(format!("{}: {why}", c.what));
        }
    }
    // No effect: the same jobs, the running one still running, the result unchanged.
    let (_, after) = s.get("/v1/jobs").await;
    assert_eq!(after["total"], before["total"]);
    let (_, j) = s.get(&format!("/v1/jobs/{running}")).await;
    assert_eq!(j["status"], "running");
    assert_eq!(
        s.get(&format!("/v1/jobs/{good}/result")).await.1,
        good_result
    );
    s.post(&format!("/v1/jobs/{running}/cancel"), &json!({}))
        .await;
    s.wait_terminal(running).await;
    s.stop().await;
    assert!(
        failures.is_empty(),
        "{} of {} cases wrong:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

fn check(c: &Case, status: u16, ct: Option<&str>, text: &str) -> Result<(), String> {
    if status != c.status {
        return Err(format!("status {status}, expected {}: {text}", c.status));
    }
    if ct != Some("application/problem+json") {
        return Err(format!("content type {ct:?}"));
    }
    let p: Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
    if p["status"] != c.status || !p["type"].as_str().unwrap_or("").starts_with("/problems/") {
        return Err(format!("not a problem document: {p}"));
    }
    match c.field {
        Some(field) => {
            let errors = p["errors"].as_array().ok_or(format!("no errors in {p}"))?;
            let e = errors
                .iter()
                .find(|e| e["field"] == field)
                .ok_or(format!("no error at {field:?} in {p}"))?;
            if !e["problem"].as_str().unwrap_or("").contains(c.says) {
                return Err(format!("problem does not say {:?}: {e}", c.says));
            }
        }
        None => {
            if !p["detail"].as_str().unwrap_or("").contains(c.says) {
                return Err(format!("detail does not say {:?}: {p}", c.says));
            }
        }
    }
    Ok(())
}
