//! Failures after a job was accepted, and in handlers: the store refusing a result or a
//! start, a panicking handler. The store is the real SQLite file behind a decorator
//! that fails the calls a test switches off ([`common::flaky`]).

mod common;

use common::*;
use coopsim_server::Server;
use coopsim_server::store::{JobStore, SqliteStore};
use serde_json::{Value, json};
use std::sync::Arc;
use std::sync::atomic::Ordering::SeqCst;

/// Reads an event stream to its end (failing after `WAIT`); the (event, data) pairs.
async fn events(mut r: reqwest::Response) -> Vec<(String, Value)> {
    let mut text = String::new();
    let read = tokio::time::timeout(WAIT, async {
        while let Some(chunk) = r.chunk().await.unwrap() {
            text.push_str(std::str::from_utf8(&chunk).unwrap());
        }
    })
    .await;
    assert!(read.is_ok(), "the event stream did not end: {text}");
    text.split("\n\n")
        .filter_map(|block| {
            let event = block.lines().find_map(|l| l.strip_prefix("event:"))?.trim();
            let data = block.lines().find_map(|l| l.strip_prefix("data:"))?.trim();
            Some((event.to_string(), serde_json::from_str(data).unwrap()))
        })
        .collect()
}

/// Item 1: a job whose result the store refuses ends `failed` with the message (it
/// stayed `running` forever and ran again at every restart); its stream gets that
/// status, and a restart leaves it failed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_result_the_store_refuses_ends_the_job_failed() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    let (mut s, store) = start_flaky(&db, limits(1)).await;
    store.results.store(true, SeqCst);
    let id = s.submit(&short("consistent", 0.5)).await;
    let stream = s
        .http
        .get(s.url(&format!("/v1/jobs/{id}/events")))
        .send()
        .await
        .unwrap();
    let job = s.wait_terminal(id).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["error"]["code"], "internal_error");
    let m = job["error"]["message"].as_str().unwrap();
    assert!(
        m.contains("the result could not be stored") && m.contains("too big"),
        "{m}"
    );
    let ev = events(stream).await;
    assert_eq!(
        ev.last().map(|e| (e.0.as_str(), e.1["status"].clone())),
        Some(("status", json!("failed")))
    );
    s.stop().await;
    let mut s = start(&db, limits(1)).await;
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let (_, j) = s.get(&format!("/v1/jobs/{id}")).await;
    assert_eq!(
        (j["status"].as_str(), j["attempts"].as_u64()),
        (Some("failed"), Some(1))
    );
    s.stop().await;
}

/// Item 5: a job that cannot start ends `failed` with the reason (it stayed `queued`
/// and its event streams hung), and every open stream gets the final `status` event
/// and closes, also when the store cannot record the failure.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_that_cannot_start_ends_failed_and_its_streams_close() {
    let dir = tempfile::tempdir().unwrap();
    let (mut s, store) = start_flaky(&dir.path().join("db"), limits(1)).await;
    let blocker = s.submit(&long_run()).await;
    s.wait_for(blocker, |j| j["status"] == "running").await;
    let a = s.submit(&short("consistent", 0.5)).await;
    let open = |id: u64| {
        let (http, url) = (s.http.clone(), s.url(&format!("/v1/jobs/{id}/events")));
        async move { http.get(url).send().await.unwrap() }
    };
    let streams = [open(a).await, open(a).await];
    store.start.store(true, SeqCst);
    let (st, _) = s
        .post(&format!("/v1/jobs/{blocker}/cancel"), &json!({}))
        .await;
    assert_eq!(st, 202);
    let job = s.wait_terminal(a).await;
    assert_eq!(job["status"], "failed", "{job}");
    let m = job["error"]["message"].as_str().unwrap();
    assert!(
        m.contains("could not start") && m.contains("database is locked"),
        "{m}"
    );
    for stream in streams {
        let ev = events(stream).await;
        let (kind, last) = ev.last().unwrap();
        assert_eq!(
            (kind.as_str(), &last["status"]),
            ("status", &json!("failed"))
        );
        assert!(
            last["error"]["message"]
                .as_str()
                .unwrap()
                .contains("could not start")
        );
    }
    // Now the store cannot record the failure either: the stream still gets the final
    // status (the store keeps the job queued, to run at the next start).
    store.start.store(false, SeqCst);
    let blocker = s.submit(&long_run()).await;
    s.wait_for(blocker, |j| j["status"] == "running").await;
    let b = s.submit(&short("consistent", 0.5)).await;
    let stream = open(b).await;
    store.start.store(true, SeqCst);
    store.writes.store(true, SeqCst);
    let (st, _) = s
        .post(&format!("/v1/jobs/{blocker}/cancel"), &json!({}))
        .await;
    assert_eq!(st, 202);
    let ev = events(stream).await;
    let (kind, last) = ev.last().unwrap();
    assert_eq!(
        (kind.as_str(), &last["status"], last["id"].as_u64()),
        ("status", &json!("failed"), Some(b))
    );
    store.writes.store(false, SeqCst);
    store.start.store(false, SeqCst);
    s.stop().await;
}

/// Item 6: a panic in a handler answers a 500 problem document (the connection used
/// to be dropped). The panicking route exists only in this test's router.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panicking_handler_answers_a_500_problem() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    let extra = axum::Router::new().route(
        "/test/panic",
        axum::routing::get(|| async {
            let v: Vec<u8> = Vec::new();
            if v.is_empty() {
                panic!("index out of bounds (test)");
            }
            "unreachable"
        }),
    );
    let store: Arc<dyn JobStore> = Arc::new(SqliteStore::open(&db).unwrap());
    let server = Server::start_with_routes(config(&db, limits(1)), store, extra)
        .await
        .unwrap();
    let mut s = serve(server);
    let r = s.http.get(s.url("/test/panic")).send().await.unwrap();
    assert_eq!(r.status(), 500);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["status"], 500);
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("index out of bounds (test)"),
        "{p}"
    );
    assert_eq!(s.get("/healthz").await.0, 200, "the server goes on");
    s.stop().await;
}

/// Item 7: origins listed with `--cors-origin` get CORS grants (preflight and
/// responses) and may change jobs; others still may not.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn listed_origins_get_cors_and_may_change_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("db"), limits(1));
    c.cors_origins = vec![coopsim_server::parse_origin("http://lab.example:3000").unwrap()];
    let mut s = serve(Server::start(c).await.unwrap());
    let allowed = "http://lab.example:3000";
    let pre = s
        .http
        .request(reqwest::Method::OPTIONS, s.url("/v1/jobs"))
        .header("origin", allowed)
        .header("access-control-request-method", "POST")
        .header("access-control-request-headers", "content-type")
        .send()
        .await
        .unwrap();
    assert!(pre.status().is_success(), "{}", pre.status());
    assert_eq!(pre.headers()["access-control-allow-origin"], allowed);
    let methods = pre.headers()["access-control-allow-methods"]
        .to_str()
        .unwrap();
    assert!(
        methods.contains("POST") && methods.contains("DELETE"),
        "{methods}"
    );
    let r = s
        .http
        .post(s.url("/v1/jobs"))
        .header("origin", allowed)
        .json(&short("consistent", 0.2))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    assert_eq!(r.headers()["access-control-allow-origin"], allowed);
    assert!(
        r.headers()["access-control-expose-headers"]
            .to_str()
            .unwrap()
            .to_lowercase()
            .contains("location")
    );
    let r = s
        .http
        .post(s.url("/v1/jobs"))
        .header("origin", "http://lab.example:3001")
        .json(&short("consistent", 0.2))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403);
    assert!(r.headers().get("access-control-allow-origin").is_none());
    for bad in ["lab.example", "http://lab.example/", "ftp://x", "http://"] {
        assert!(coopsim_server::parse_origin(bad).is_err(), "{bad}");
    }
    s.stop().await;
}

/// A batch that cannot give back the runs that do not share its lanes (the store
/// refuses the give-back) runs them itself, each alone, after the batch: the sweep ends
/// with every row, the table of every run alone. (They stayed leased by this instance,
/// whose heartbeat renewed the lease for ever, and the sweep never ended.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn runs_a_batch_cannot_give_back_run_here_alone() {
    let dir = tempfile::tempdir().unwrap();
    let mut two = limits(1);
    two.lanes = 2;
    let (mut s, store) = start_flaky(&dir.path().join("db"), two).await;
    store.unclaim.store(true, SeqCst);
    let body = json!({"sweep": {
        "base": {"preset": "inconsistent_pd", "overrides": {"/sim/duration": 0.3}},
        "grid": [{"path": "/object/mass", "values": [2.0, 2.5, 3.0, 3.5]}]
    }});
    let (job, table) = s.finished_sweep(&body).await;
    assert_eq!(
        (&job["status"], &job["attempts"]),
        (&json!("succeeded"), &json!(1)),
        "{job}"
    );
    assert_eq!(table, cli_sweep_alone(&body));
    assert_eq!(s.metric("coopsim_leases_held").await, 0.0);
    s.stop().await;
}
