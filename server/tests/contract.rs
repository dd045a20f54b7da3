//! The API against its OpenAPI document (hardening item 22): every response of every
//! request here must have a status the document lists for its route and method, and a
//! `Content-Type` the document lists for that status; and every status the document
//! lists for every route is produced by at least one request here. (The schemas of the
//! bodies are checked by schemathesis in `scripts/test.sh`.)

mod common;

use common::*;
use coopsim_api::{JobKind, Progress};
use coopsim_server::labs::InstructorToken;
use coopsim_server::store::{JobStore, NewJob};
use serde_json::{Value, json};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::Ordering::SeqCst;

/// (route, method) -> status -> documented media types (empty: no body).
type Documented = BTreeMap<(String, String), BTreeMap<u16, BTreeSet<String>>>;

fn documented(doc: &Value) -> Documented {
    let mut out = Documented::new();
    for (route, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            let mut codes = BTreeMap::new();
            for (code, resp) in op["responses"].as_object().unwrap() {
                let types = resp["content"]
                    .as_object()
                    .map(|c| c.keys().cloned().collect())
                    .unwrap_or_default();
                codes.insert(code.parse().unwrap(), types);
            }
            out.insert((route.clone(), method.to_uppercase()), codes);
        }
    }
    out
}

const TOKEN: &str = "contract-token-0123456789";
/// The cheapest lab to compute.
const LAB: &str = "quaternion-equilibria";

/// The lab routes' statuses (those that need a queue full or the store failing are
/// produced next to the job routes' ones): `s` has an instructor token, `open` none.
async fn lab_routes(
    c: &mut Checker,
    s: &TestServer,
    open: &TestServer,
    open_store: &std::sync::Arc<flaky::Flaky>,
) {
    let h = s.http.clone();
    let u = |p: &str| s.url(p);
    c.call("GET", "/v1/labs", h.get(u("/v1/labs"))).await;
    c.call("GET", "/v1/schema/lab", h.get(u("/v1/schema/lab")))
        .await;
    for id in [LAB, "no-such-lab"] {
        c.call("GET", "/v1/labs/{id}", h.get(u(&format!("/v1/labs/{id}"))))
            .await;
    }
    let variant = "/v1/labs/{id}/variants/{seed}";
    let v = |lab: &str, seed: &str| format!("/v1/labs/{lab}/variants/{seed}");
    c.call("GET", variant, h.get(u(&v(LAB, "7")))).await;
    c.call("GET", variant, h.get(u(&v(LAB, "7"))).bearer_auth(TOKEN))
        .await;
    c.call("GET", variant, h.get(u(&v(LAB, "7"))).bearer_auth("wrong"))
        .await;
    c.call("GET", variant, h.get(u(&v(LAB, "x")))).await;
    c.call("GET", variant, h.get(u(&v("nope", "7")))).await;
    c.call(
        "GET",
        variant,
        open.http.get(open.url(&v(LAB, "7"))).bearer_auth(TOKEN),
    )
    .await;
    // The class: every way of getting it wrong, then one that is queued.
    let route = "/v1/labs/{id}/class";
    let class = u(&format!("/v1/labs/{LAB}/class"));
    let post = || h.post(&class).bearer_auth(TOKEN);
    let good = json!({"students": ["ada"], "label": "contract"});
    c.call("POST", route, h.post(&class).json(&good)).await;
    c.call(
        "POST",
        route,
        h.post(&class).bearer_auth("wrong").json(&good),
    )
    .await;
    c.call(
        "POST",
        route,
        open.http
            .post(open.url(&format!("/v1/labs/{LAB}/class")))
            .bearer_auth(TOKEN)
            .json(&good),
    )
    .await;
    c.call(
        "POST",
        route,
        post().json(&good).header("origin", "http://evil.example"),
    )
    .await;
    c.call(
        "POST",
        route,
        post()
            .header("content-type", "application/json")
            .body("{\"students\":"),
    )
    .await;
    c.call(
        "POST",
        route,
        post().header("content-type", "text/plain").body("{}"),
    )
    .await;
    c.call(
        "POST",
        route,
        post()
            .header("content-type", "application/json")
            .body(format!("{{\"students\": [\"{}\"]}}", "y".repeat(300 << 10))),
    )
    .await;
    c.call("POST", route, post().json(&json!({"students": []})))
        .await;
    c.call(
        "POST",
        route,
        h.post(u("/v1/labs/nope/class"))
            .bearer_auth(TOKEN)
            .json(&good),
    )
    .await;
    let (status, body) = c.call("POST", route, post().json(&good)).await;
    assert_eq!(status, 202, "{body}");
    let id: Value = serde_json::from_str(&body).unwrap();
    let id = id["id"].as_u64().unwrap();
    // A class's result, sheet and plot: 401 without the token (here), 403 on a server
    // without one (a class job stored there, e.g. before a restart without the token).
    let stored = open_store
        .insert(
            &NewJob {
                kind: JobKind::Class,
                label: None,
                name: None,
                spec: "{}".into(),
                progress: Progress::default(),
            },
            0,
        )
        .unwrap();
    for (route, file) in [
        ("/v1/jobs/{id}/result", ""),
        ("/v1/jobs/{id}/series.csv", ""),
        ("/v1/jobs/{id}/plots/{file}", "answers.svg"),
    ] {
        let at = |id: u64| {
            route
                .replace("{id}", &id.to_string())
                .replace("{file}", file)
        };
        c.call("GET", route, h.get(u(&at(id)))).await;
        c.call(
            "GET",
            route,
            open.http.get(open.url(&at(stored.id))).bearer_auth(TOKEN),
        )
        .await;
    }
    // Cancelling or deleting a class job is the instructor's: 401 without the token, 403
    // on a server without one.
    let cancel = "/v1/jobs/{id}/cancel";
    let (status, _) = c
        .call(
            "POST",
            cancel,
            h.post(u(&format!("/v1/jobs/{id}/cancel"))).json(&json!({})),
        )
        .await;
    assert_eq!(status, 401);
    let (status, _) = c
        .call(
            "POST",
            cancel,
            open.http
                .post(open.url(&format!("/v1/jobs/{}/cancel", stored.id)))
                .bearer_auth(TOKEN)
                .json(&json!({})),
        )
        .await;
    assert_eq!(status, 403);
    let (status, _) = c
        .call(
            "DELETE",
            "/v1/jobs/{id}",
            h.delete(u(&format!("/v1/jobs/{id}"))),
        )
        .await;
    assert_eq!(status, 401);
    let (status, _) = c
        .call(
            "DELETE",
            "/v1/jobs/{id}",
            open.http
                .delete(open.url(&format!("/v1/jobs/{}", stored.id)))
                .bearer_auth(TOKEN),
        )
        .await;
    assert_eq!(status, 403);
}

struct Checker {
    doc: Documented,
    produced: BTreeSet<(String, String, u16)>,
    wrong: Vec<String>,
}

impl Checker {
    /// Sends `rq` (for `route`, `method`) and checks the answer against the document.
    async fn call(
        &mut self,
        method: &str,
        route: &str,
        rq: reqwest::RequestBuilder,
    ) -> (u16, String) {
        let r = rq.send().await.unwrap();
        let status = r.status().as_u16();
        let ct = r
            .headers()
            .get("content-type")
            .map(|v| v.to_str().unwrap().to_string());
        let body = r.text().await.unwrap_or_default();
        let key = (route.to_string(), method.to_string());
        match self.doc.get(&key).and_then(|codes| codes.get(&status)) {
            None => self.wrong.push(format!(
                "{method} {route}: undocumented status {status}: {body:.200}"
            )),
            Some(types) => {
                let essence = ct
                    .as_deref()
                    .map(|c| c.split(';').next().unwrap().trim().to_string());
                let ok = match &essence {
                    None => types.is_empty(),
                    Some(e) => types.contains(e),
                };
                if !(ok || types.is_empty() && body.is_empty()) {
                    self.wrong.push(format!(
                        "{method} {route} {status}: content type {ct:?}, documented {types:?}"
                    ));
                }
                self.produced.insert((route.into(), method.into(), status));
            }
        }
        (status, body)
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_route_answers_its_documented_statuses_and_content_types() {
    let dir = tempfile::tempdir().unwrap();
    let mut l = limits(1);
    l.queue_limit = 2;
    // This server has an instructor token; `open` below has none.
    let db = dir.path().join("db");
    let store = flaky::Flaky::open(&db);
    let mut cfg = config(&db, l);
    cfg.instructor_token = Some(InstructorToken::new(TOKEN).unwrap());
    let mut s = serve(
        coopsim_server::Server::start_with_store(cfg, store.clone())
            .await
            .unwrap(),
    );
    let (mut open, open_store) = start_flaky(&dir.path().join("open.db"), limits(1)).await;
    let (_, doc) = s.get("/openapi.json").await;
    let mut c = Checker {
        doc: documented(&doc),
        produced: BTreeSet::new(),
        wrong: Vec::new(),
    };
    let h = s.http.clone();
    let u = |p: &str| s.url(p);
    let json_body = |v: Value| v.to_string();

    // A finished run, a finished sweep, a running job and a queued one.
    let run = s.submit(&short("consistent", 0.3)).await;
    let sweep = s
        .submit(
            &json!({"sweep": {"base": {"preset": "consistent", "overrides": {"/sim/duration": 0.2}},
            "grid": [{"path": "/object/mass", "values": [3.0, 3.1]}]}}),
        )
        .await;
    s.wait_terminal(run).await;
    s.wait_terminal(sweep).await;
    let running = s.submit(&long_run()).await;
    s.wait_for(running, |j| j["status"] == "running").await;
    let queued = s.submit(&short("consistent", 0.3)).await;

    // POST /v1/jobs
    let post = |body: String, ct: &str| h.post(u("/v1/jobs")).header("content-type", ct).body(body);
    c.call(
        "POST",
        "/v1/jobs",
        post(json_body(short("consistent", 0.2)), "application/json"),
    )
    .await;
    c.call(
        "POST",
        "/v1/jobs",
        post("{\"preset\":".into(), "application/json"),
    )
    .await;
    c.call(
        "POST",
        "/v1/jobs",
        post(json_body(short("consistent", 0.2)), "application/json")
            .header("origin", "http://evil.example"),
    )
    .await;
    c.call(
        "POST",
        "/v1/jobs",
        post(
            format!("{{\"label\": \"{}\"}}", "x".repeat(300 << 10)),
            "application/json",
        ),
    )
    .await;
    c.call("POST", "/v1/jobs", post("{}".into(), "text/plain"))
        .await;
    c.call(
        "POST",
        "/v1/jobs",
        post(json_body(json!({"preset": "nope"})), "application/json"),
    )
    .await;
    c.call(
        "POST",
        "/v1/jobs",
        post(json_body(short("consistent", 0.2)), "application/json"),
    )
    .await; // 429: queue full
    let class = format!("/v1/labs/{LAB}/class");
    let one_student = json!({"students": ["ada"]});
    c.call(
        "POST",
        "/v1/labs/{id}/class",
        h.post(u(&class)).bearer_auth(TOKEN).json(&one_student),
    )
    .await; // 429: queue full
    // GET /v1/jobs
    c.call("GET", "/v1/jobs", h.get(u("/v1/jobs?limit=2")))
        .await;
    c.call("GET", "/v1/jobs", h.get(u("/v1/jobs?sort=id")))
        .await;

    // The routes of one job, with a good id, a bad one and an unknown one.
    let job_routes = [
        ("GET", "/v1/jobs/{id}", ""),
        ("DELETE", "/v1/jobs/{id}", ""),
        ("POST", "/v1/jobs/{id}/cancel", ""),
        ("GET", "/v1/jobs/{id}/result", ""),
        ("GET", "/v1/jobs/{id}/series.csv", ""),
        ("GET", "/v1/jobs/{id}/plots/{file}", "lyapunov.svg"),
        ("GET", "/v1/jobs/{id}/events", ""),
    ];
    let path =
        |route: &str, id: &str, file: &str| route.replace("{id}", id).replace("{file}", file);
    let request = |method: &str, url: String| {
        let rq = h.request(reqwest::Method::from_bytes(method.as_bytes()).unwrap(), url);
        if method == "POST" {
            rq.header("content-type", "application/json").body("{}")
        } else {
            rq
        }
    };
    for (method, route, file) in job_routes {
        if method == "DELETE" {
            continue; // below, last
        }
        for id in [
            run.to_string(),
            "0".into(),
            "9223372036854775808".into(),
            "424242".into(),
        ] {
            c.call(method, route, request(method, u(&path(route, &id, file))))
                .await;
        }
    }
    // 409: not finished (and for cancel: already ended).
    for (method, route, file) in &job_routes[3..6] {
        c.call(
            method,
            route,
            request(method, u(&path(route, &queued.to_string(), file))),
        )
        .await;
    }
    c.call(
        "POST",
        "/v1/jobs/{id}/cancel",
        request("POST", u(&format!("/v1/jobs/{run}/cancel"))),
    )
    .await;
    // Results of a sweep.
    c.call(
        "GET",
        "/v1/jobs/{id}/result",
        h.get(u(&format!("/v1/jobs/{sweep}/result"))),
    )
    .await;
    c.call(
        "GET",
        "/v1/jobs/{id}/series.csv",
        h.get(u(&format!("/v1/jobs/{sweep}/series.csv"))),
    )
    .await;
    c.call(
        "GET",
        "/v1/jobs/{id}/plots/{file}",
        h.get(u(&format!(
            "/v1/jobs/{sweep}/plots/h_int_0.svg?parameter=0"
        ))),
    )
    .await;
    c.call(
        "GET",
        "/v1/jobs/{id}/plots/{file}",
        h.get(u(&format!(
            "/v1/jobs/{sweep}/plots/h_int_0.svg?parameter=3"
        ))),
    )
    .await;
    // Bad queries.
    c.call(
        "GET",
        "/v1/jobs/{id}/result",
        h.get(u(&format!("/v1/jobs/{run}/result?series=no"))),
    )
    .await;
    c.call(
        "GET",
        "/v1/jobs/{id}/plots/{file}",
        h.get(u(&format!("/v1/jobs/{run}/plots/lyapunov.svg?width=1"))),
    )
    .await;
    // Cancel: every way of getting its body wrong.
    let cancel = u(&format!("/v1/jobs/{queued}/cancel"));
    c.call("POST", "/v1/jobs/{id}/cancel", h.post(&cancel))
        .await;
    c.call(
        "POST",
        "/v1/jobs/{id}/cancel",
        h.post(&cancel)
            .header("content-type", "application/json")
            .body("{"),
    )
    .await;
    c.call(
        "POST",
        "/v1/jobs/{id}/cancel",
        h.post(&cancel).json(&json!({"now": true})),
    )
    .await;
    c.call(
        "POST",
        "/v1/jobs/{id}/cancel",
        h.post(&cancel)
            .header("content-type", "application/json")
            .body(format!("{{\"x\": \"{}\"}}", "y".repeat(300 << 10))),
    )
    .await;
    c.call(
        "POST",
        "/v1/jobs/{id}/cancel",
        h.post(&cancel)
            .header("origin", "http://evil.example")
            .json(&json!({})),
    )
    .await;
    c.call(
        "POST",
        "/v1/jobs/{id}/cancel",
        h.post(&cancel).json(&json!({})),
    )
    .await;
    // DELETE
    for id in [queued.to_string(), "abc".into(), "424242".into()] {
        c.call(
            "DELETE",
            "/v1/jobs/{id}",
            h.delete(u(&format!("/v1/jobs/{id}"))),
        )
        .await;
    }
    c.call(
        "DELETE",
        "/v1/jobs/{id}",
        h.delete(u(&format!("/v1/jobs/{run}")))
            .header("origin", "http://evil.example"),
    )
    .await;
    // The catalogue and operations.
    c.call("GET", "/v1/presets", h.get(u("/v1/presets"))).await;
    c.call(
        "GET",
        "/v1/presets/{name}",
        h.get(u("/v1/presets/consistent")),
    )
    .await;
    c.call("GET", "/v1/presets/{name}", h.get(u("/v1/presets/nope")))
        .await;
    c.call(
        "GET",
        "/v1/schema/scenario",
        h.get(u("/v1/schema/scenario")),
    )
    .await;
    c.call("GET", "/healthz", h.get(u("/healthz"))).await;
    c.call("GET", "/metrics", h.get(u("/metrics"))).await;

    // The store fails: 503 wherever the store is read or written.
    store.all.store(true, SeqCst);
    for (method, route, file) in job_routes {
        c.call(
            method,
            route,
            request(method, u(&path(route, &run.to_string(), file))),
        )
        .await;
    }
    for (method, route) in [
        ("GET", "/v1/jobs"),
        ("GET", "/healthz"),
        ("GET", "/metrics"),
    ] {
        c.call(method, route, request(method, u(route))).await;
    }
    // POST /v1/jobs, once with the store failing (the queue has room again: the
    // queued job was deleted).
    c.call(
        "POST",
        "/v1/jobs",
        post(json_body(short("consistent", 0.2)), "application/json"),
    )
    .await;
    c.call(
        "POST",
        "/v1/labs/{id}/class",
        h.post(u(&class)).bearer_auth(TOKEN).json(&one_student),
    )
    .await;
    store.all.store(false, SeqCst);
    s.post(&format!("/v1/jobs/{running}/cancel"), &json!({}))
        .await;
    s.wait_terminal(running).await;
    lab_routes(&mut c, &s, &open, &open_store).await;
    open.stop().await;

    let missing: Vec<String> = c
        .doc
        .iter()
        .flat_map(|((route, method), codes)| {
            codes
                .keys()
                .map(move |code| (route.clone(), method.clone(), *code))
        })
        .filter(|k| !c.produced.contains(k))
        .map(|(r, m, code)| format!("{m} {r} {code}"))
        .collect();
    s.stop().await;
    assert!(
        c.wrong.is_empty(),
        "answers the document does not list:\n{}",
        c.wrong.join("\n")
    );
    assert!(
        missing.is_empty(),
        "documented but never produced:\n{}",
        missing.join("\n")
    );
}
