//! Regression tests of the server items of the hardening issue (9), one per defect,
//! each over real TCP against a server on a temporary SQLite file. Every test here
//! failed on the code before its fix (how each was checked is in the issue's note).

mod common;

use common::*;
use serde_json::{Value, json};
use std::time::{Duration, Instant};

/// The problem's error at `field`, asserting the status.
fn error_at<'a>(status: u16, p: &'a Value, want: u16, field: &str) -> &'a Value {
    assert_eq!(status, want, "{p}");
    p["errors"]
        .as_array()
        .and_then(|e| e.iter().find(|e| e["field"] == field))
        .unwrap_or_else(|| panic!("no error at {field:?}: {p}"))
}

/// Item 1: `--max-run-samples` is enforced at submission, naming `/sim/record_dt` (or
/// `/sim/duration` when only that is given) with the sample count and the limit. The
/// issue's case: 200 s at `record_dt` 1 ms is 200 001 samples against 100 000.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn run_sample_limit_is_checked_at_submission_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let cases = [
        (
            json!({"preset": "consistent", "overrides": {"/sim/duration": 200.0, "/sim/record_dt": 0.001}}),
            "/overrides/~1sim~1record_dt",
            200_001,
        ),
        (
            json!({"preset": "consistent", "overrides": {"/sim/duration": 1100.0}}),
            "/overrides/~1sim~1duration",
            110_001,
        ),
        (
            json!({"scenario": preset_scenario("consistent", &[("/sim/duration", json!(1100.0))])}),
            "/scenario/sim/record_dt",
            110_001,
        ),
        (
            json!({"sweep": {"base": {"preset": "consistent", "overrides": {"/sim/duration": 0.2}},
                "grid": [{"path": "/object/mass", "values": [3.0, 3.1]},
                         {"path": "/sim/duration", "values": [0.2, 1100.0]}]}}),
            "/sweep/grid/1/values/1",
            110_001,
        ),
    ];
    for (body, field, samples) in cases {
        let (st, p) = s.post("/v1/jobs", &body).await;
        let e = error_at(st, &p, 422, field);
        let problem = e["problem"].as_str().unwrap();
        assert!(
            problem.contains(&format!("{samples} samples")) && problem.contains("limit of 100000"),
            "{problem}"
        );
    }
    // Within the limit: accepted.
    let id = s.submit(&short("consistent", 0.5)).await;
    assert_eq!(s.wait_terminal(id).await["status"], "succeeded");
    let (_, list) = s.get("/v1/jobs").await;
    assert_eq!(list["total"], 1, "a refused job was stored");
    s.stop().await;
}

/// Item 1: the worker checks the sample limit again (here a job accepted under a
/// higher limit, still queued when the server restarts with a lower one).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_worker_checks_the_sample_limit_again() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    let mut s = start(&db, limits(1)).await;
    let running = s.submit(&long_run()).await;
    s.wait_for(running, |j| j["status"] == "running").await;
    let queued = s.submit(&short("consistent", 50.0)).await; // 5001 samples
    s.stop().await;
    let mut low = limits(1);
    low.max_run_samples = 1000;
    let mut s = start(&db, low).await;
    // Both jobs (the interrupted one records 3001 samples) are now over the limit.
    for (id, samples) in [(running, 3001), (queued, 5001)] {
        let job = s.wait_terminal(id).await;
        assert_eq!(job["status"], "failed", "{job}");
        assert_eq!(job["error"]["code"], "limit_exceeded");
        let m = job["error"]["message"].as_str().unwrap();
        assert!(
            m.contains(&format!("{samples} samples")) && m.contains("limit of 1000"),
            "{m}"
        );
    }
    s.stop().await;
}

/// Runs `f` on a thread of its own with its own runtime (a client apart from the
/// server's executor, as a real client is).
fn on_own_thread<T: Send + 'static>(
    f: impl FnOnce() -> std::pin::Pin<Box<dyn std::future::Future<Output = T>>> + Send + 'static,
) -> std::thread::JoinHandle<T> {
    std::thread::spawn(move || {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
            .block_on(f())
    })
}

/// Item 3: a status read does not wait behind large result reads (a 49 MB result read
/// again and again by three other clients while 200 status requests, 10 ms apart, are
/// timed). Status reads
/// used to run inline on the executor on the one reader connection, which the result
/// read held. The tight target (p99 < 50 ms) is measured by `scripts/bench-server.sh`;
/// this asserts the ordering that the fix guarantees, which no machine's speed changes:
/// the slow status reads (p99) are faster than a typical result read (the median).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn status_reads_do_not_wait_behind_large_result_reads() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let big = s
        .submit(&json!({"preset": "inconsistent_pd", "overrides": {"/sim/duration": 40.0, "/sim/record_dt": 0.001}}))
        .await;
    assert_eq!(s.wait_terminal(big).await["status"], "succeeded");
    let small = s.submit(&short("consistent", 0.2)).await;
    s.wait_terminal(small).await;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let readers: Vec<_> = (0..READERS)
        .map(|_| {
            let (url, stop) = (s.url(&format!("/v1/jobs/{big}/result")), stop.clone());
            on_own_thread(move || {
                Box::pin(async move {
                    let http = reqwest::Client::new();
                    let (mut reads, mut bytes) = (Vec::new(), 0);
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        let t0 = Instant::now();
                        bytes = http
                            .get(&url)
                            .send()
                            .await
                            .unwrap()
                            .bytes()
                            .await
                            .unwrap()
                            .len();
                        reads.push(t0.elapsed());
                    }
                    (reads, bytes)
                })
            })
        })
        .collect();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let status_url = s.url(&format!("/v1/jobs/{small}"));
    let timer = on_own_thread(move || {
        Box::pin(async move {
            let http = reqwest::Client::new();
            let mut took = Vec::new();
            for _ in 0..200 {
                let t0 = Instant::now();
                let r = http.get(&status_url).send().await.unwrap();
                assert_eq!(r.status(), 200);
                r.bytes().await.unwrap();
                took.push(t0.elapsed());
                // Spread over a few seconds, across many result reads.
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            took
        })
    });
    let mut took = tokio::task::spawn_blocking(move || timer.join().unwrap())
        .await
        .unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (mut reads, mut bytes) = (Vec::new(), 0);
    for r in readers {
        let (n, b) = tokio::task::spawn_blocking(move || r.join().unwrap())
            .await
            .unwrap();
        reads.extend(n);
        bytes = b;
    }
    assert!(bytes > 45_000_000, "the result is {bytes} bytes");
    assert!(!reads.is_empty(), "no result read finished");
    took.sort();
    reads.sort();
    let (p50, p99) = (took[100], took[197]);
    let result_p50 = reads[reads.len() / 2];
    eprintln!(
        "status reads behind {} result reads (median {result_p50:?}): p50 {p50:?}, p99 {p99:?}, max {:?}",
        reads.len(),
        took[199]
    );
    // Queued behind a result read, a status read would take up to a whole result read.
    assert!(
        p99 < result_p50,
        "p99 of a status read behind result reads: {p99:?} (median {p50:?}), a result read's median {result_p50:?}"
    );
    s.stop().await;
}

// `status_reads_do_not_wait_behind_large_result_reads`: p99 measured 19-28 ms here
// (p50 0.5-1 ms); before the fix 570-660 ms (p50 255 ms), every status read queued
// behind a result read on the one reader connection. The test asserts the ordering
// (status p99 below a result read's median), not a wall-clock bound.
/// Clients reading the large result at once.
const READERS: usize = 3;

fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or_else(|| panic!("no {name} in\n{text}"))
}

/// Item 4: a sweep is resolved once, and each run is compiled once (right before it
/// runs): a 6-run grid costs one compilation at submission (the base) and six in the
/// runs, where it cost 1 + 5 + 6 at submission and as many again in the worker. A grid
/// combination that makes an invalid scenario is its run's failed row (found by the
/// run's structural check, so it is not compiled either), no longer something the
/// submission finds by compiling every combination. The progress goes
/// through `resolving` to `running` and `done`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sweep_is_resolved_once_and_each_run_compiled_once() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(2)).await;
    let compiles = |t: &str| metric(t, "coopsim_scenario_compiles_total");
    assert_eq!(compiles(&s.text("/metrics").await), 0.0);
    let body = json!({"sweep": {
        "base": {"preset": "consistent", "overrides": {"/sim/duration": 0.3}},
        "grid": [
            {"path": "/sim/dt", "values": [0.001, 0.002]},
            {"path": "/sim/duration", "values": [0.3, 0.301, 0.302]}
        ]
    }});
    let id = s.submit(&body).await;
    assert_eq!(compiles(&s.text("/metrics").await), 1.0, "submission");
    let events = s.text(&format!("/v1/jobs/{id}/events")).await;
    let job = s.wait_terminal(id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["progress"]["phase"], "done");
    assert_eq!(
        compiles(&s.text("/metrics").await),
        6.0,
        "the base once, then each of the 5 valid runs once"
    );
    // Phases in order.
    let order = ["queued", "resolving", "running", "done"];
    let phases: Vec<usize> = events
        .lines()
        .filter_map(|l| l.strip_prefix("data:"))
        .filter_map(|d| serde_json::from_str::<Value>(d.trim()).ok())
        .filter_map(|v| {
            let p = v.get("phase").or_else(|| v["progress"].get("phase"))?;
            order.iter().position(|o| p == o)
        })
        .collect();
    assert!(phases.windows(2).all(|w| w[0] <= w[1]), "{events}");
    assert_eq!(phases.last(), Some(&3), "{events}");
    // dt 2 ms with 0.301 s is not a whole number of steps: that run's row fails.
    let (_, r) = s.get(&format!("/v1/jobs/{id}/result")).await;
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(
        (r["runs"].as_u64(), r["succeeded"].as_u64()),
        (Some(6), Some(5))
    );
    let bad = &rows[4];
    assert_eq!(bad["values"], json!([0.002, 0.301]));
    assert_eq!(bad["status"], "failed");
    assert!(
        bad["error"].as_str().unwrap().contains("/sim/duration"),
        "{bad}"
    );
    s.stop().await;
}

/// Item 6: overlapping sweep paths (one inside the other) are refused with a 422 that
/// names both; the issue's case answered 500 ("task panicked with message checked
/// path").
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn overlapping_sweep_paths_are_refused_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let base = json!({"preset": "force_feedback", "overrides": {"/sim/duration": 0.2}});
    let cases = [
        (
            json!({"sweep": {"base": base, "grid": [
                {"path": "/controller/force_feedback", "values": [null]},
                {"path": "/controller/force_feedback/kf/0", "values": [0.5]}]}}),
            "/sweep/grid/1/path",
        ),
        (
            json!({"sweep": {"base": base, "grid": [
                {"path": "/controller/force_feedback/kf/0", "values": [0.5]},
                {"path": "/controller/force_feedback", "values": [null]}]}}),
            "/sweep/grid/1/path",
        ),
        (
            json!({"sweep": {"base": base, "monte_carlo": {"samples": 2, "seed": 1, "perturbations": [
                {"path": "/controller/force_feedback/kf", "mode": "set", "distribution": "uniform", "low": 0, "high": 1},
                {"path": "/controller/force_feedback/kf/1", "mode": "add", "distribution": "normal", "mean": 0, "std": 0.1}]}}}),
            "/sweep/monte_carlo/perturbations/1/path",
        ),
    ];
    for (body, field) in cases {
        let (st, p) = s.post("/v1/jobs", &body).await;
        let e = error_at(st, &p, 422, field);
        let problem = e["problem"].as_str().unwrap();
        assert!(
            problem.contains("/controller/force_feedback/kf")
                && problem.contains("lies inside /controller/force_feedback"),
            "{problem}"
        );
    }
    // Siblings that share a prefix of characters but not of tokens are fine.
    let ok = json!({"sweep": {"base": {"preset": "consistent", "overrides": {"/sim/duration": 0.2}}, "grid": [
        {"path": "/controller/kp_pos/0", "values": [100.0]},
        {"path": "/controller/kp_ori", "values": [60.0]}]}});
    let id = s.submit(&ok).await;
    assert_eq!(s.wait_terminal(id).await["status"], "succeeded");
    s.stop().await;
}

/// Item 7: a cancel needs a JSON body (a page on another site can send a bodiless or
/// `text/plain` POST without asking, not an `application/json` one), and a request
/// that changes jobs from another origin is refused (403); the default CORS policy
/// grants no other origin.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_needs_a_json_body_and_other_origins_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let id = s.submit(&long_run()).await;
    s.wait_for(id, |j| j["status"] == "running").await;
    let cancel = s.url(&format!("/v1/jobs/{id}/cancel"));
    // The issue's case: no body, no Content-Type.
    let r = s.http.post(&cancel).send().await.unwrap();
    assert_eq!(r.status(), 415);
    // A form post and a text/plain body (what a cross-site page sends without a preflight).
    for ct in ["application/x-www-form-urlencoded", "text/plain"] {
        let r = s
            .http
            .post(&cancel)
            .header("content-type", ct)
            .body("{}")
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 415, "{ct}");
    }
    // A job submitted without a Content-Type is refused the same way.
    let r = s
        .http
        .post(s.url("/v1/jobs"))
        .body(r#"{"preset": "consistent"}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 415);
    // JSON from a page of another origin.
    for (method, url) in [
        ("POST", cancel.clone()),
        ("DELETE", s.url(&format!("/v1/jobs/{id}"))),
    ] {
        let r = s
            .http
            .request(
                reqwest::Method::from_bytes(method.as_bytes()).unwrap(),
                &url,
            )
            .header("origin", "http://evil.example")
            .json(&json!({}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 403, "{method}");
        let p: Value = r.json().await.unwrap();
        assert!(
            p["detail"]
                .as_str()
                .unwrap()
                .contains("http://evil.example")
        );
    }
    assert_eq!(
        s.get(&format!("/v1/jobs/{id}")).await.1["status"],
        "running"
    );
    // Reads from another origin get no CORS grant; a preflight gets none either.
    let r = s
        .http
        .get(s.url("/v1/jobs"))
        .header("origin", "http://evil.example")
        .send()
        .await
        .unwrap();
    assert!(r.headers().get("access-control-allow-origin").is_none());
    let r = s
        .http
        .request(reqwest::Method::OPTIONS, &cancel)
        .header("origin", "http://evil.example")
        .header("access-control-request-method", "POST")
        .send()
        .await
        .unwrap();
    assert!(r.headers().get("access-control-allow-origin").is_none());
    // The same origin (the page served here) and programs without an Origin may.
    let host = s.base.trim_start_matches("http://").to_string();
    let r = s
        .http
        .post(&cancel)
        .header("origin", format!("http://{host}"))
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    assert_eq!(s.wait_terminal(id).await["status"], "cancelled");
    s.stop().await;
}

/// Item 8: only the page's own files are served from the web folder, with
/// `Cache-Control` and a `Content-Security-Policy` whose only relaxation is
/// `'wasm-unsafe-eval'`; the folder's tools, tests and packages answer 404.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_page_files_are_served_with_cache_and_csp_headers() {
    let dir = tempfile::tempdir().unwrap();
    let web = dir.path().join("web");
    let page = [
        "index.html",
        "style.css",
        "favicon.svg",
        "app.js",
        "worker.js",
        "pkg/coopsim_sim.js",
        "pkg/coopsim_sim_bg.wasm",
        "pkg/sweep/coopsim_sim.js",
        "pkg/sweep/coopsim_sim_bg.wasm",
        "pkg/licenses/panda.LICENSE",
    ];
    let others = [
        "package.json",
        "package-lock.json",
        "e2e.mjs",
        ".flows.mjs",
        "node_modules/playwright-core/package.json",
        "pkg/coopsim_sim.d.ts",
        "pkg/package.json",
        "pkg/sweep/coopsim_sim.d.ts",
        "pkg/licenses/other.txt",
    ];
    for f in page.iter().chain(&others) {
        let path = web.join(f);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, format!("contents of {f}")).unwrap();
    }
    let mut config = config(&dir.path().join("db"), limits(1));
    config.web_dir = Some(web);
    let mut s = serve(coopsim_server::Server::start(config).await.unwrap());
    for f in std::iter::once("").chain(page) {
        let r = s.http.get(s.url(&format!("/{f}"))).send().await.unwrap();
        assert_eq!(r.status(), 200, "/{f}");
        let h = r.headers().clone();
        let csp = h["content-security-policy"].to_str().unwrap();
        assert!(
            csp.contains("script-src 'self' 'wasm-unsafe-eval'"),
            "{csp}"
        );
        assert!(csp.contains("default-src 'self'") && csp.contains("object-src 'none'"));
        // No inline script, no eval; inline style only as attributes (plotters'
        // text measurement in the wasm build), never as <style> elements.
        let directive = |name: &str| {
            csp.split(';')
                .map(str::trim)
                .find(|d| d.split(' ').next() == Some(name))
                .unwrap_or("")
                .to_string()
        };
        assert_eq!(
            directive("script-src"),
            "script-src 'self' 'wasm-unsafe-eval'"
        );
        assert_eq!(directive("style-src"), "style-src 'self'");
        assert_eq!(
            directive("style-src-attr"),
            "style-src-attr 'unsafe-inline'"
        );
        assert!(
            !csp.contains("'unsafe-eval'") && !csp.contains("*"),
            "{csp}"
        );
        assert_eq!(csp.matches("'unsafe-inline'").count(), 1, "{csp}");
        assert_eq!(h["cache-control"], "no-cache", "/{f}");
        assert_eq!(h["x-content-type-options"], "nosniff");
        let text = r.text().await.unwrap();
        let name = if f.is_empty() { "index.html" } else { f };
        assert_eq!(text, format!("contents of {name}"));
        if f.ends_with(".wasm") {
            assert_eq!(h["content-type"], "application/wasm");
        }
    }
    for f in others
        .iter()
        .chain(&["web/index.html", "pkg/", "..%2fdb", "%2e%2e/db"])
    {
        let r = s.http.get(s.url(&format!("/{f}"))).send().await.unwrap();
        assert_eq!(r.status(), 404, "/{f}");
        assert_eq!(r.headers()["content-type"], "application/problem+json");
    }
    s.stop().await;
}

/// Item 9: query parameters are read by serde structs: an unknown, repeated or bad
/// parameter is a 400 naming it, checked before anything else (the plot route used to
/// look the job up first and answer 409 for a running job's bad `?parameter`, and a
/// repeated parameter silently took one of the values).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn query_parameters_are_checked_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let done = s.submit(&short("consistent", 0.2)).await;
    s.wait_terminal(done).await;
    let running = s.submit(&long_run()).await;
    s.wait_for(running, |j| j["status"] == "running").await;
    let cases = [
        (
            "/v1/jobs?sort=asc".to_string(),
            "?sort",
            "unknown query parameter",
        ),
        ("/v1/jobs?limit=abc".into(), "?limit", "[1, 500]"),
        ("/v1/jobs?limit=0".into(), "?limit", "[1, 500], got 0"),
        ("/v1/jobs?limit=5&limit=6".into(), "?limit", "duplicate"),
        ("/v1/jobs?offset=-1".into(), "?offset", "\"-1\""),
        ("/v1/jobs?status=done".into(), "?status", "unknown variant"),
        (
            format!("/v1/jobs/{done}/result?series=yes"),
            "?series",
            "\"yes\"",
        ),
        (
            format!("/v1/jobs/{done}/result?serie=false"),
            "?serie",
            "unknown query parameter",
        ),
        (
            format!("/v1/jobs/{done}/result?series=true&series=false"),
            "?series",
            "duplicate",
        ),
        (
            format!("/v1/jobs/{done}/plots/lyapunov.svg?width=10"),
            "?width",
            "[200, 4000]",
        ),
        (
            format!("/v1/jobs/{done}/plots/lyapunov.svg?height=5000"),
            "?height",
            "[200, 4000]",
        ),
        (
            format!("/v1/jobs/{done}/plots/lyapunov.svg?depth=3"),
            "?depth",
            "unknown query parameter",
        ),
        (
            format!("/v1/jobs/{running}/plots/lyapunov.svg?parameter=x"),
            "?parameter",
            "\"x\"",
        ),
        (
            format!("/v1/jobs/{running}/result?series=1"),
            "?series",
            "\"1\"",
        ),
        (
            "/v1/jobs/999999/result?series=maybe".into(),
            "?series",
            "\"maybe\"",
        ),
    ];
    let mut wrong = Vec::new();
    for (path, field, says) in &cases {
        let (st, p) = s.get(path).await;
        let found = p["errors"]
            .as_array()
            .and_then(|e| e.iter().find(|e| e["field"] == *field))
            .and_then(|e| e["problem"].as_str());
        if st != 400 || !found.is_some_and(|m| m.contains(says)) {
            wrong.push(format!("{path}: {st} {p}"));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    // Good values still work.
    let (st, l) = s.get("/v1/jobs?status=succeeded&limit=1&offset=0").await;
    assert_eq!((st, l["jobs"][0]["id"].as_u64()), (200, Some(done)));
    s.post(&format!("/v1/jobs/{running}/cancel"), &json!({}))
        .await;
    s.wait_terminal(running).await;
    s.stop().await;
}

/// Item 10: the CSV is RFC 4180 (written by the `csv` crate): a cell with a carriage
/// return, a comma or a quote reads back as one cell (the hand-written writer quoted
/// only `,` `"` and `\n`, so a `\r` split the record).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn csv_reads_back_cell_for_cell() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(2)).await;
    let names = ["carriage\rreturn", "comma, here", "quote \" here", "plain"];
    let body = json!({"sweep": {
        "base": {"preset": "consistent", "overrides": {"/sim/duration": 0.2}},
        "grid": [{"path": "/name", "values": names}]
    }});
    let id = s.submit(&body).await;
    assert_eq!(s.wait_terminal(id).await["status"], "succeeded");
    let text = s.text(&format!("/v1/jobs/{id}/series.csv")).await;
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let head = reader.headers().unwrap().clone();
    assert_eq!(&head[2], "/name");
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), names.len(), "{text:?}");
    for (row, name) in rows.iter().zip(names) {
        assert_eq!(&row[2], name);
        assert_eq!(row.len(), head.len());
    }
    // A run's CSV reads back too, with the JSON's numbers.
    let run = s.submit(&short("consistent", 0.3)).await;
    s.wait_terminal(run).await;
    let (_, result) = s.get(&format!("/v1/jobs/{run}/result")).await;
    let text = s.text(&format!("/v1/jobs/{run}/series.csv")).await;
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    let series = result["series"].as_array().unwrap();
    assert_eq!(rows.len(), series.len());
    let t: f64 = rows[rows.len() - 1][0].parse().unwrap();
    assert_eq!(t, series[series.len() - 1]["t"].as_f64().unwrap());
    s.stop().await;
}

/// Item 10: overrides and sweep paths are set through serde_json's RFC 6901 pointers:
/// an array index is `1`, never `01` or `+1` (which the hand-written setter parsed as 1
/// and silently set `sigma[1]`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pointer_indices_follow_rfc_6901() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    for token in ["01", "+1", "1.0", "-"] {
        let key = format!("/controller/sigma/{token}");
        let (st, p) = s
            .post(
                "/v1/jobs",
                &json!({"preset": "consistent", "overrides": {key.clone(): 0.5}}),
            )
            .await;
        let field = format!("/overrides/{}", key.replace('/', "~1"));
        let e = error_at(st, &p, 422, &field);
        assert!(
            e["problem"].as_str().unwrap().contains("is not an index"),
            "{e}"
        );
    }
    let id = s
        .submit(&json!({"preset": "consistent", "overrides": {"/controller/sigma/1": 0.5, "/sim/duration": 0.1}}))
        .await;
    assert_eq!(s.wait_terminal(id).await["status"], "succeeded");
    // The entry set is sigma[1] and only it: the run's final state is the one of the
    // scenario with that entry changed, computed here, and differs from the preset's.
    let (_, result) = s.get(&format!("/v1/jobs/{id}/result")).await;
    let direct = |sigma_1: f64| {
        let mut sc = coopsim_sim::presets::preset("consistent").unwrap().scenario;
        sc.controller.sigma[1] = sigma_1;
        sc.sim.duration = 0.1;
        let r = coopsim_sim::Simulation::new(&sc)
            .unwrap()
            .run(&mut coopsim_sim::NoObserver)
            .unwrap();
        serde_json::to_value(r.summary.final_state).unwrap()
    };
    assert_eq!(result["summary"]["final"], direct(0.5));
    assert_ne!(direct(0.5), direct(1.0), "sigma[1] changes the run");
    s.stop().await;
}

/// Item 10: `/metrics` is well-formed Prometheus text 0.0.4 (now written by
/// `prometheus-client`): every sample's family has its HELP and TYPE first, counters
/// end in `_total`, every value is a number.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_are_well_formed_prometheus_text() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let id = s.submit(&short("consistent", 0.2)).await;
    s.wait_terminal(id).await;
    let r = s.http.get(s.url("/metrics")).send().await.unwrap();
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain; version=0.0.4")
    );
    let text = r.text().await.unwrap();
    let mut typed: std::collections::HashMap<String, String> = Default::default();
    let mut helped = std::collections::HashSet::new();
    for line in text.lines().filter(|l| !l.is_empty()) {
        if let Some(rest) = line.strip_prefix("# HELP ") {
            helped.insert(rest.split(' ').next().unwrap().to_string());
        } else if let Some(rest) = line.strip_prefix("# TYPE ") {
            let (name, kind) = rest.split_once(' ').unwrap();
            typed.insert(name.to_string(), kind.to_string());
        } else {
            let (name, value) = line.rsplit_once(' ').unwrap();
            let family = name.split('{').next().unwrap();
            assert!(value.parse::<f64>().is_ok(), "{line}");
            let kind = typed
                .get(family)
                .unwrap_or_else(|| panic!("{family} has no TYPE before it"));
            assert!(helped.contains(family), "{family} has no HELP");
            if kind == "counter" {
                assert!(family.ends_with("_total"), "{line}");
            }
        }
    }
    assert_eq!(metric(&text, "coopsim_runs_total"), 1.0);
    assert_eq!(metric(&text, "coopsim_jobs{status=\"succeeded\"}"), 1.0);
    s.stop().await;
}
