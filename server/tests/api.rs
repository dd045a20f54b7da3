//! The job service over real TCP: lifecycle of runs and sweeps, equality with the CLI,
//! cancellation, SSE, bad input, the queue bound, graceful shutdown, OpenAPI.

mod common;

use common::*;
use serde_json::{Value, json};
use std::time::{Duration, Instant};

/// A running job ends within this time of its cancel request. The service's target is
/// 100 ms (measured by `scripts/bench-server.sh`, BENCHMARKS.md); a test on a loaded
/// 2-core machine can only assert a bound that no scheduling delay reaches: the run it
/// cancels would take about 30 s of computation, so 5 s still proves the cancel, not
/// the end of the run, stopped it.
const CANCEL_BOUND: Duration = Duration::from_secs(5);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn run_lifecycle_result_equals_cli_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(2)).await;
    let scenario = preset_scenario("inconsistent_pd", &[("/sim/duration", json!(1.5))]);
    let (status, job) = s
        .post("/v1/jobs", &json!({"scenario": scenario, "label": "lab 1"}))
        .await;
    assert_eq!(status, 202, "{job}");
    assert_eq!(job["status"], "queued");
    assert_eq!(job["label"], "lab 1");
    let id = job["id"].as_u64().unwrap();
    let job = s.wait_terminal(id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["progress"]["fraction"], 1.0);
    assert_eq!(job["attempts"], 1);
    assert!(job["finished_at"].as_str().unwrap() >= job["started_at"].as_str().unwrap());

    let (status, result) = s.get(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(status, 200);
    // The same scenario from the CLI: every number equal (only the wall time differs).
    assert_eq!(
        deterministic(result.clone()),
        deterministic(cli_result(&scenario))
    );

    // The same job submitted as preset + overrides gives the same numbers.
    let id2 = s.submit(&short("inconsistent_pd", 1.5)).await;
    s.wait_terminal(id2).await;
    let (_, r2) = s.get(&format!("/v1/jobs/{id2}/result")).await;
    assert_eq!(deterministic(r2), deterministic(result.clone()));

    // Summary-only view.
    let (_, brief) = s.get(&format!("/v1/jobs/{id}/result?series=false")).await;
    assert_eq!(brief["series"], json!([]));
    assert_eq!(brief["summary"]["final"], result["summary"]["final"]);

    // CSV: a header and one row per sample, with the JSON's digits.
    let csv = s
        .http
        .get(s.url(&format!("/v1/jobs/{id}/series.csv")))
        .send()
        .await
        .unwrap();
    assert!(
        csv.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    let csv = csv.text().await.unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    let series = result["series"].as_array().unwrap();
    assert_eq!(lines.len(), series.len() + 1);
    let head: Vec<&str> = lines[0].split(',').collect();
    let last: Vec<&str> = lines.last().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let lyap: f64 = last[col("lyapunov")].parse().unwrap();
    assert_eq!(lyap, series.last().unwrap()["lyapunov"].as_f64().unwrap());
    let hint: f64 = last[col("h_int_fx")].parse().unwrap();
    assert_eq!(hint, series.last().unwrap()["h_int"][0].as_f64().unwrap());

    // Plots: SVG documents with their captions.
    for (kind, caption) in [
        ("abs-errors", "absolute position error"),
        ("rel-errors", "relative orientation error"),
        ("internal-forces", "internal force (dashed: predicted)"),
        ("lyapunov", "Lyapunov function"),
    ] {
        let r = s
            .http
            .get(s.url(&format!(
                "/v1/jobs/{id}/plots/{kind}.svg?width=640&height=480"
            )))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{kind}");
        assert_eq!(r.headers()["content-type"], "image/svg+xml");
        let svg = r.text().await.unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains(caption),
            "{kind}: {}",
            &svg[..200.min(svg.len())]
        );
        assert!(svg.matches("<polyline").count() >= 1, "{kind} has no curve");
        assert_drawn(&svg, kind);
    }

    // Listing, filtering, paging.
    let (_, list) = s.get("/v1/jobs?status=succeeded&limit=1").await;
    assert_eq!(list["total"], 2);
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1);
    assert_eq!(list["jobs"][0]["id"], id2, "newest first");
    let (_, list) = s.get("/v1/jobs?limit=1&offset=1").await;
    assert_eq!(list["jobs"][0]["id"], id);

    // Delete.
    let r = s
        .http
        .delete(s.url(&format!("/v1/jobs/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(s.get(&format!("/v1/jobs/{id}")).await.0, 404);
    s.stop().await;
}

/// The workers run a sweep's runs in SIMD batches when the runs share their model: the
/// job's table equals, number for number, the table of every run alone (`coopsim sweep
/// --lanes 1`), and the metrics count the runs that ran batched. A sweep of the true
/// object mass (runs that cannot share lanes) runs each run alone on either worker; the
/// runs a batch gave back are not counted as attempts. `--lanes 1` batches nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn workers_run_sweeps_in_batches_equal_to_every_run_alone() {
    use coopsim_sim::sim::batch::BATCH_LANES;
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    // Eight runs on one worker: batches of BATCH_LANES consecutive runs, none alone.
    let shared = json!({"sweep": {
        "base": {"preset": "inconsistent_pd", "overrides": {"/sim/duration": 0.3}},
        "monte_carlo": {"samples": 8, "seed": 11, "perturbations": [
            {"path": "/controller/kp_pos/0", "mode": "scale", "distribution": "uniform", "low": 0.8, "high": 1.2},
            {"path": "/setpoint/p_ad/2", "mode": "add", "distribution": "normal", "mean": 0.0, "std": 0.01}
        ]}
    }});
    let mass = json!({"sweep": {
        "base": {"preset": "inconsistent_pd", "overrides": {"/sim/duration": 0.3}},
        "grid": [{"path": "/object/mass", "values": [2.0, 2.5, 3.0, 3.5, 4.0]}]
    }});
    for (body, batched) in [
        (&shared, if BATCH_LANES > 1 { 8.0 } else { 0.0 }),
        (&mass, 0.0),
    ] {
        let before = s.metric("coopsim_batched_runs_total").await;
        let (job, table) = s.finished_sweep(body).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        assert_eq!(job["attempts"], 1, "{job}");
        let alone = cli_sweep_alone(body);
        assert_eq!(alone["succeeded"], alone["runs"], "{alone}");
        assert_eq!(table, alone);
        assert_eq!(
            s.metric("coopsim_batched_runs_total").await - before,
            batched,
            "{body}"
        );
        assert_eq!(s.metric("coopsim_leases_held").await, 0.0);
    }
    s.stop().await;
    // A model that changes every third run, two lanes: (0, 1) batch, 3 does not join 2
    // (given back) but batches with 4, 5 is last and alone; the one try that found no
    // run of its model does not stop the batching.
    let mixed = json!({"sweep": {
        "base": {"preset": "inconsistent_pd", "overrides": {"/sim/duration": 0.3}},
        "grid": [{"path": "/object/mass", "values": [2.0, 3.0]},
                 {"path": "/controller/kp_ori", "values": [60.0, 90.0, 120.0]}]
    }});
    let mut two = limits(1);
    two.lanes = 2;
    let mut s = start(&dir.path().join("db3"), two).await;
    let (job, table) = s.finished_sweep(&mixed).await;
    assert_eq!(
        (&job["status"], &job["attempts"]),
        (&json!("succeeded"), &json!(1)),
        "{job}"
    );
    assert_eq!(table, cli_sweep_alone(&mixed));
    assert_eq!(s.metric("coopsim_batched_runs_total").await, 4.0);
    s.stop().await;
    // Batches off (`--lanes 1`): every run alone, the same table.
    let mut alone_limits = limits(1);
    alone_limits.lanes = 1;
    let mut s = start(&dir.path().join("db1"), alone_limits).await;
    let (job, table) = s.finished_sweep(&shared).await;
    assert_eq!(job["status"], "succeeded");
    assert_eq!(table, cli_sweep_alone(&shared));
    assert_eq!(s.metric("coopsim_batched_runs_total").await, 0.0);
    s.stop().await;
    // Two workers: each takes runs of the mass sweep and gives back what it cannot batch.
    let mut s = start(&dir.path().join("db2"), limits(2)).await;
    let (job, table) = s.finished_sweep(&mass).await;
    assert_eq!(
        (&job["status"], &job["attempts"]),
        (&json!("succeeded"), &json!(1)),
        "{job}"
    );
    assert_eq!(table, cli_sweep_alone(&mass));
    assert_eq!(s.metric("coopsim_batched_runs_total").await, 0.0);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grid_sweep_rows_equal_single_runs_and_aggregates_hold() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(2)).await;
    let body = json!({"sweep": {
        "base": {"preset": "inconsistent_pd", "overrides": {"/sim/duration": 1.0}},
        "grid": [
            {"path": "/controller/sigma/0", "values": [0.0, 1.0]},
            {"path": "/controller/kp_ori", "values": [60.0, 120.0, 240.0]}
        ]
    }});
    let (status, job) = s.post("/v1/jobs", &body).await;
    assert_eq!(status, 202, "{job}");
    assert_eq!(job["kind"], "sweep");
    assert_eq!(job["progress"]["runs_total"], 6);
    let id = job["id"].as_u64().unwrap();
    let job = s.wait_terminal(id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let (_, r) = s.get(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(r["format"], "coopsim-sweep-v1");
    assert_eq!(
        r["parameters"],
        json!(["/controller/sigma/0", "/controller/kp_ori"])
    );
    assert_eq!(
        (r["runs"].as_u64(), r["succeeded"].as_u64()),
        (Some(6), Some(6))
    );
    let rows = r["rows"].as_array().unwrap();
    // Cartesian product, last axis fastest.
    let values: Vec<Value> = rows.iter().map(|x| x["values"].clone()).collect();
    assert_eq!(values[0], json!([0.0, 60.0]));
    assert_eq!(values[1], json!([0.0, 120.0]));
    assert_eq!(values[5], json!([1.0, 240.0]));
    // Each row equals a single run of its scenario (bit for bit).
    for row in [&rows[1], &rows[5]] {
        let sc = preset_scenario(
            "inconsistent_pd",
            &[
                ("/sim/duration", json!(1.0)),
                ("/controller/sigma/0", row["values"][0].clone()),
                ("/controller/kp_ori", row["values"][1].clone()),
            ],
        );
        let single = cli_result(&sc);
        assert_eq!(row["summary"]["h_int"], single["summary"]["final"]["h_int"]);
        assert_eq!(
            row["summary"]["ee_errors"],
            single["summary"]["final"]["ee_errors"]
        );
        assert_eq!(
            row["summary"]["prediction_h_int"],
            single["summary"]["prediction"]["h_int"]
        );
    }
    // Aggregates: min <= mean <= max, and the max of a column is one of its values.
    let agg = &r["aggregates"]["lyapunov"];
    let col: Vec<f64> = rows
        .iter()
        .map(|x| x["summary"]["lyapunov"].as_f64().unwrap())
        .collect();
    let max = col.iter().cloned().fold(f64::MIN, f64::max);
    let min = col.iter().cloned().fold(f64::MAX, f64::min);
    let mean = col.iter().sum::<f64>() / col.len() as f64;
    assert_eq!(agg["max"].as_f64().unwrap(), max);
    assert_eq!(agg["min"].as_f64().unwrap(), min);
    // The mean of six values, summed in any order: a few ulps.
    const MEAN_ROUNDING: f64 = 1e-14;
    let got = agg["mean"].as_f64().unwrap();
    assert!(
        (got - mean).abs() <= MEAN_ROUNDING * mean.abs(),
        "mean {got} for {mean}"
    );
    assert!(min < max, "the swept parameters change V: {col:?}");
    // Sweep table as CSV and a sweep plot.
    let csv = s.text(&format!("/v1/jobs/{id}/series.csv")).await;
    assert_eq!(csv.lines().count(), 7);
    assert!(csv.starts_with("index,status,/controller/sigma/0,/controller/kp_ori,"));
    let plot = s
        .http
        .get(s.url(&format!("/v1/jobs/{id}/plots/h_int_0.svg?parameter=1")))
        .send()
        .await
        .unwrap();
    assert_eq!(plot.status(), 200);
    assert_eq!(plot.headers()["content-type"], "image/svg+xml");
    assert_drawn(&plot.text().await.unwrap(), "sweep h_int_0");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn monte_carlo_is_seeded_and_respects_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(2)).await;
    let body = |seed: u64| {
        json!({"sweep": {
            "base": {"preset": "object_mass_error", "overrides": {"/sim/duration": 0.5}},
            "monte_carlo": {"samples": 5, "seed": seed, "perturbations": [
                {"path": "/object/mass", "mode": "set", "distribution": "uniform", "low": 2.5, "high": 3.5},
                {"path": "/controller/kp_ori", "mode": "add", "distribution": "normal", "mean": 0.0, "std": 5.0}
            ]}
        }})
    };
    let a = s.submit(&body(7)).await;
    let b = s.submit(&body(7)).await;
    let c = s.submit(&body(8)).await;
    let mut results = Vec::new();
    for id in [a, b, c] {
        assert_eq!(s.wait_terminal(id).await["status"], "succeeded");
        results.push(s.get(&format!("/v1/jobs/{id}/result")).await.1);
    }
    let rows = |r: &Value| {
        r["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x["values"].clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(
        rows(&results[0]),
        rows(&results[1]),
        "same seed, same draws"
    );
    assert_ne!(
        rows(&results[0]),
        rows(&results[2]),
        "another seed, other draws"
    );
    for v in rows(&results[0]) {
        let m = v[0].as_f64().unwrap();
        assert!(
            (2.5..=3.5).contains(&m),
            "uniform draw {m} outside [2.5, 3.5]"
        );
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn running_job_stops_soon_after_cancel() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let id = s.submit(&long_run()).await;
    s.wait_for(id, |j| {
        j["status"] == "running" && j["progress"]["simulated_time"].as_f64().unwrap() > 0.0
    })
    .await;
    let t0 = Instant::now();
    let r = s
        .http
        .post(s.url(&format!("/v1/jobs/{id}/cancel")))
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let job = s.wait_terminal(id).await;
    let took = t0.elapsed();
    assert_eq!(job["status"], "cancelled");
    assert!(took < CANCEL_BOUND, "cancel took {took:?}");
    // It stopped where the cancel found it, long before its end.
    let t_end = job["progress"]["simulated_time"].as_f64().unwrap();
    assert!(t_end < 3000.0 * 0.5, "cancelled at t = {t_end} s of 3000 s");
    assert_eq!(s.get(&format!("/v1/jobs/{id}/result")).await.0, 409);
    // A queued job is cancelled without running.
    let long = s.submit(&long_run()).await;
    let queued = s.submit(&short("consistent", 1.0)).await;
    let (st, j) = s
        .post(&format!("/v1/jobs/{queued}/cancel"), &json!({}))
        .await;
    assert_eq!((st, j["status"].as_str()), (202, Some("cancelled")));
    assert!(j["started_at"].is_null());
    // Deleting a queued job ends the event streams that follow it.
    let doomed = s.submit(&short("consistent", 1.0)).await;
    let mut events = s
        .http
        .get(s.url(&format!("/v1/jobs/{doomed}/events")))
        .send()
        .await
        .unwrap();
    let first = events.chunk().await.unwrap().unwrap();
    assert!(std::str::from_utf8(&first).unwrap().contains("progress"));
    let r = s
        .http
        .delete(s.url(&format!("/v1/jobs/{doomed}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let rest = tokio::time::timeout(WAIT, async {
        while events.chunk().await.unwrap().is_some() {}
    })
    .await;
    assert!(
        rest.is_ok(),
        "the event stream of a deleted job did not end"
    );
    assert_eq!(s.get(&format!("/v1/jobs/{doomed}")).await.0, 404);
    s.post(&format!("/v1/jobs/{long}/cancel"), &json!({})).await;
    s.wait_terminal(long).await;
    s.stop().await;
}

/// Parses a text/event-stream body into (event, data) pairs.
fn parse_sse(text: &str) -> Vec<(String, Value)> {
    let mut out = Vec::new();
    for block in text.split("\n\n") {
        let mut event = String::from("message");
        let mut data = String::new();
        for line in block.lines() {
            if let Some(e) = line.strip_prefix("event:") {
                event = e.trim().to_string();
            } else if let Some(d) = line.strip_prefix("data:") {
                data.push_str(d.trim());
            }
        }
        if !data.is_empty() {
            out.push((event, serde_json::from_str(&data).unwrap()));
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sse_reports_progress_then_the_final_status() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let id = s.submit(&short("inconsistent_pd", 40.0)).await;
    let mut r = s
        .http
        .get(s.url(&format!("/v1/jobs/{id}/events")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    let mut text = String::new();
    while let Some(chunk) = tokio::time::timeout(WAIT, r.chunk())
        .await
        .expect("stream stalled")
        .unwrap()
    {
        text.push_str(std::str::from_utf8(&chunk).unwrap());
    }
    let events = parse_sse(&text);
    let (last_kind, last) = events.last().unwrap();
    assert_eq!(last_kind, "status");
    assert_eq!(last["status"], "succeeded");
    let fractions: Vec<f64> = events
        .iter()
        .filter(|(k, _)| k == "progress")
        .map(|(_, p)| p["fraction"].as_f64().unwrap())
        .collect();
    assert!(
        fractions.len() >= 3,
        "too few progress events: {fractions:?}"
    );
    assert!(
        fractions.windows(2).all(|w| w[0] <= w[1]),
        "progress went back: {fractions:?}"
    );
    assert!(
        fractions.iter().any(|&f| f > 0.0 && f < 1.0),
        "no intermediate progress: {fractions:?}"
    );
    // A finished job's stream is its final status alone.
    let text = s.text(&format!("/v1/jobs/{id}/events")).await;
    let events = parse_sse(&text);
    assert_eq!(events.len(), 1);
    assert_eq!(events[0].0, "status");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_queue_answers_429_with_retry_after() {
    let dir = tempfile::tempdir().unwrap();
    let mut l = limits(1);
    l.queue_limit = 2;
    let mut s = start(&dir.path().join("db"), l).await;
    let running = s.submit(&long_run()).await;
    s.wait_for(running, |j| j["status"] == "running").await;
    let q1 = s.submit(&short("consistent", 0.5)).await;
    let q2 = s.submit(&short("consistent", 0.5)).await;
    let r = s
        .http
        .post(s.url("/v1/jobs"))
        .json(&short("consistent", 0.5))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 429);
    let retry: u64 = r.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!(retry >= 1);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["type"], "/problems/queue-full");
    // Nothing was stored for the refused job; the others complete.
    let (_, list) = s.get("/v1/jobs").await;
    assert_eq!(list["total"], 3);
    s.post(&format!("/v1/jobs/{running}/cancel"), &json!({}))
        .await;
    for id in [q1, q2] {
        assert_eq!(s.wait_terminal(id).await["status"], "succeeded");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn graceful_shutdown_requeues_and_restart_completes() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    let mut s = start(&db, limits(1)).await;
    let done = s.submit(&short("consistent", 0.5)).await;
    s.wait_terminal(done).await;
    let (_, done_result) = s.get(&format!("/v1/jobs/{done}/result")).await;
    let long = s.submit(&short("inconsistent_pd", 60.0)).await;
    let queued = s.submit(&short("general_grasp", 0.5)).await;
    s.wait_for(long, |j| j["status"] == "running").await;
    s.stop().await;
    let mut s = start(&db, limits(1)).await;
    let j = s.wait_terminal(long).await;
    assert_eq!(j["status"], "succeeded");
    assert_eq!(
        j["attempts"], 2,
        "the interrupted job re-ran from the start"
    );
    assert_eq!(s.wait_terminal(queued).await["status"], "succeeded");
    assert_eq!(
        s.get(&format!("/v1/jobs/{done}/result")).await.1,
        done_result
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulation_failure_ends_as_failed_with_its_code() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    // The sampled force loop with K_f > I diverges when run long enough.
    let id = s
        .submit(&short("force_feedback_sampled_unstable", 60.0))
        .await;
    let job = s.wait_terminal(id).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["error"]["code"], "simulation_error");
    assert!(
        job["error"]["message"]
            .as_str()
            .unwrap()
            .contains("diverged"),
        "{job}"
    );
    let (st, p) = s.get(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(st, 409);
    assert!(p["detail"].as_str().unwrap().contains("failed"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_is_3_1_covers_every_route_and_refs_resolve() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(1)).await;
    let (st, doc) = s.get("/openapi.json").await;
    assert_eq!(st, 200);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"));
    let expected = [
        ("/v1/jobs", "post"),
        ("/v1/jobs", "get"),
        ("/v1/jobs/{id}", "get"),
        ("/v1/jobs/{id}", "delete"),
        ("/v1/jobs/{id}/result", "get"),
        ("/v1/jobs/{id}/series.csv", "get"),
        ("/v1/jobs/{id}/plots/{file}", "get"),
        ("/v1/jobs/{id}/cancel", "post"),
        ("/v1/jobs/{id}/events", "get"),
        ("/v1/presets", "get"),
        ("/v1/presets/{name}", "get"),
        ("/v1/schema/scenario", "get"),
        ("/v1/labs", "get"),
        ("/v1/labs/{id}", "get"),
        ("/v1/labs/{id}/variants/{seed}", "get"),
        ("/v1/labs/{id}/class", "post"),
        ("/v1/schema/lab", "get"),
        ("/healthz", "get"),
        ("/metrics", "get"),
    ];
    let paths = doc["paths"].as_object().unwrap();
    for (p, m) in expected {
        let op = &paths.get(p).unwrap_or_else(|| panic!("{p} missing"))[m];
        assert!(op.is_object(), "{m} {p} missing");
        assert!(
            op["responses"].as_object().is_some_and(|r| !r.is_empty()),
            "{m} {p} has no responses"
        );
    }
    // OpenAPI 3.1 requires a description on every response object (checked once with
    // openapi-spec-validator, which found them missing; this keeps them there).
    for (p, item) in paths {
        for (m, op) in item.as_object().unwrap() {
            for (code, resp) in op["responses"].as_object().unwrap() {
                assert!(
                    resp["description"].as_str().is_some_and(|d| !d.is_empty()),
                    "{m} {p} response {code} has no description"
                );
            }
        }
    }
    let documented: usize = paths.values().map(|v| v.as_object().unwrap().len()).sum();
    assert_eq!(
        documented,
        expected.len(),
        "undocumented or unexpected operations"
    );
    // Every route's documented statuses and content types: tests/contract.rs.
    // Every $ref points at a component.
    fn refs(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                if let Some(Value::String(r)) = m.get("$ref") {
                    out.push(r.clone());
                }
                m.values().for_each(|x| refs(x, out));
            }
            Value::Array(a) => a.iter().for_each(|x| refs(x, out)),
            _ => {}
        }
    }
    let mut all = Vec::new();
    refs(&doc, &mut all);
    assert!(all.len() > 20);
    for r in all {
        let name = r
            .strip_prefix("#/components/schemas/")
            .unwrap_or_else(|| panic!("odd ref {r}"));
        assert!(
            doc["components"]["schemas"][name].is_object(),
            "unresolved {r}"
        );
    }
    // The JSON Schema endpoint: self-contained, all refs local.
    let (_, schema) = s.get("/v1/schema/scenario").await;
    assert_eq!(
        schema["$schema"],
        "https://json-schema.org/draft/2020-12/schema"
    );
    let mut srefs = Vec::new();
    refs(&schema, &mut srefs);
    for r in srefs {
        let name = r.strip_prefix("#/$defs/").unwrap();
        assert!(schema["$defs"][name].is_object(), "unresolved {r}");
    }
    for field in ["arms", "object", "controller", "setpoint", "sim"] {
        assert!(
            schema["required"]
                .as_array()
                .unwrap()
                .contains(&json!(field))
        );
    }
    // Every object of the scenario refuses unknown fields (a typo must not pass silently).
    fn closed_objects(v: &Value, path: &str, open: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                if m.contains_key("properties")
                    && m.get("additionalProperties") != Some(&json!(false))
                {
                    open.push(path.to_string());
                }
                for (k, x) in m {
                    closed_objects(x, &format!("{path}/{k}"), open);
                }
            }
            Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    closed_objects(x, &format!("{path}/{i}"), open);
                }
            }
            _ => {}
        }
    }
    let mut open = Vec::new();
    closed_objects(&schema, "", &mut open);
    assert!(
        open.is_empty(),
        "object schemas admitting unknown fields: {open:?}"
    );
    // Swagger UI is served offline.
    let ui = s.http.get(s.url("/docs/")).send().await.unwrap();
    assert_eq!(ui.status(), 200);
    assert!(ui.text().await.unwrap().to_lowercase().contains("swagger"));
    // Presets and health.
    let (_, presets) = s.get("/v1/presets").await;
    assert_eq!(
        presets.as_array().unwrap().len(),
        coopsim_sim::presets::presets().len()
    );
    let (st, p) = s.get("/v1/presets/general_grasp").await;
    assert_eq!(st, 200);
    assert!(p["scenario"]["arms"].is_array() && p["description"].as_str().unwrap().len() > 40);
    assert_eq!(s.get("/healthz").await.0, 200);
    let metrics = s.text("/metrics").await;
    assert!(metrics.contains("coopsim_jobs{status=\"queued\"} 0"));
    assert!(metrics.contains("# TYPE coopsim_steps_total counter"));
    s.stop().await;
}

/// URDF arms through the job service: a Panda + UR5 run equals the CLI bit for bit, the
/// result reports each arm, and the CSV has one column per joint of each arm.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn urdf_arms_run_on_the_server_like_on_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = start(&dir.path().join("db"), limits(2)).await;
    let scenario = preset_scenario("panda_ur5", &[("/sim/duration", json!(0.5))]);
    let (status, job) = s.post("/v1/jobs", &json!({"scenario": scenario})).await;
    assert_eq!(status, 202, "{job}");
    let id = job["id"].as_u64().unwrap();
    let job = s.wait_terminal(id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let (_, result) = s.get(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(
        deterministic(result.clone()),
        deterministic(cli_result(&scenario))
    );
    assert_eq!(result["arms"][0]["model"], "panda");
    assert_eq!(result["arms"][1]["model"], "ur5");
    assert_eq!(
        result["summary"]["final"]["q"].as_array().unwrap().len(),
        13
    );
    let csv = s.text(&format!("/v1/jobs/{id}/series.csv")).await;
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let q_cols: Vec<&&str> = head.iter().filter(|h| h.starts_with('q')).collect();
    assert_eq!(q_cols.len(), 13);
    assert_eq!(*q_cols[7], "q2_1");
    assert!(head.contains(&"tau1_7") && head.contains(&"tau2_6"));
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let series = result["series"].as_array().unwrap();
    let q26: f64 = last[col("q2_6")].parse().unwrap();
    assert_eq!(q26, series.last().unwrap()["q"][12].as_f64().unwrap());
    // The inverse-kinematics preset as preset + overrides.
    let id = s.submit(&short("panda_pair_ik", 0.2)).await;
    let job = s.wait_terminal(id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let (_, r) = s.get(&format!("/v1/jobs/{id}/result?series=false")).await;
    assert_eq!(r["arms"][1]["q0_source"], "inverse_kinematics");
    s.stop().await;
}

/// An SVG plot with its curves drawn: every polyline's points are finite numbers (a NaN
/// series would still give a `<polyline`), and some line has two different points.
#[track_caller]
fn assert_drawn(svg: &str, what: &str) {
    let mut moving = false;
    for line in svg.split("<polyline").skip(1) {
        let points = line
            .split_once("points=\"")
            .and_then(|(_, rest)| rest.split_once('"'))
            .map_or_else(|| panic!("{what}: a polyline without points"), |(p, _)| p);
        let xy: Vec<(f64, f64)> = points
            .split_whitespace()
            .map(|pair| {
                let (x, y) = pair
                    .split_once(',')
                    .unwrap_or_else(|| panic!("{what}: point {pair:?}"));
                let num = |v: &str| -> f64 {
                    v.parse()
                        .ok()
                        .filter(|v: &f64| v.is_finite())
                        .unwrap_or_else(|| panic!("{what}: coordinate {v:?}"))
                };
                (num(x), num(y))
            })
            .collect();
        moving |= xy.windows(2).any(|w| w[0] != w[1]);
    }
    assert!(moving, "{what}: no curve has two different points");
}
