//! A full disk under the SQLite store (issue 25 item 3): the file capped at its size
//! (`PRAGMA max_page_count`, [`SqliteStore::limit_pages`]: what a full filesystem does
//! to SQLite, "database or disk is full"). Accepted jobs all ended `failed` with that
//! message while `/healthz` said ok, and stayed failed once space returned; now their
//! results wait in memory and are written when space returns, submissions answer 503
//! with `Retry-After` meanwhile, and `/healthz` says the store is full.

mod common;

use common::*;
use coopsim_server::Server;
use coopsim_server::store::SqliteStore;
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A run of a few seconds (debug build) whose result (61 samples, ~90 KB) needs new
/// pages of the file.
fn run(mass: f64) -> Value {
    json!({"preset": "inconsistent_pd", "overrides": {"/sim/duration": 300.0, "/sim/record_dt": 5.0, "/object/mass": mass}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_loses_no_accepted_job_and_healthz_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    let store = Arc::new(SqliteStore::open(&db).unwrap());
    let server = Server::start_with_store(config(&db, limits(2)), store.clone())
        .await
        .unwrap();
    let mut s = serve(server);
    let bodies: Vec<Value> = (0..6).map(|i| run(2.0 + 0.25 * f64::from(i))).collect();
    let mut ids = Vec::new();
    for b in &bodies {
        ids.push(s.submit(b).await);
    }
    // The disk is full from now on (the file may not grow by a page).
    store.limit_pages(Some(0)).unwrap();
    // A worker's write fails within the runs' time: /healthz says so.
    let t0 = Instant::now();
    loop {
        let (status, h) = s.get("/healthz").await;
        if status == 503 {
            assert!(h["detail"].as_str().unwrap_or("").contains("full"), "{h}");
            break;
        }
        assert!(
            t0.elapsed() < WAIT,
            "/healthz never reported the full store: {h}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let r = s
        .http
        .post(s.url("/v1/jobs"))
        .json(&bodies[0])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 503, "a submission to a full store");
    assert!(r.headers().contains_key("retry-after"));
    // No accepted job fails meanwhile (they all did, "database or disk is full").
    tokio::time::sleep(Duration::from_secs(3)).await;
    for &id in &ids {
        let (_, j) = s.get(&format!("/v1/jobs/{id}")).await;
        assert_ne!(j["status"], "failed", "{j}");
        assert_ne!(
            j["status"], "succeeded",
            "a result written to a full store: {j}"
        );
    }
    // Space returns: every job ends with its result, as without the fault.
    store.limit_pages(None).unwrap();
    for (&id, b) in ids.iter().zip(&bodies) {
        let j = s.wait_terminal(id).await;
        assert_eq!(j["status"], "succeeded", "{j}");
        let (_, r) = s.get(&format!("/v1/jobs/{id}/result")).await;
        let scenario = preset_scenario(
            "inconsistent_pd",
            &[
                ("/sim/duration", json!(300.0)),
                ("/sim/record_dt", json!(5.0)),
                ("/object/mass", b["overrides"]["/object/mass"].clone()),
            ],
        );
        assert_eq!(deterministic(r), deterministic(cli_result(&scenario)));
    }
    assert_eq!(ids.len(), bodies.len());
    let t0 = Instant::now();
    while s.get("/healthz").await.0 != 200 {
        assert!(
            t0.elapsed() < WAIT,
            "/healthz stays unhealthy after space returned"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let id = s.submit(&bodies[1]).await;
    assert_eq!(s.wait_terminal(id).await["status"], "succeeded");
    s.stop().await;
}
