//! Crash persistence with the real binary: kill -9 while a job runs, restart on the same
//! database, and every job reaches a terminal state with correct results.

mod common;

use common::proc::{Proc, serve};
use common::{WAIT, deterministic, long_run, preset_scenario, short};
use serde_json::{Value, json};
use std::ffi::OsStr;
use std::process::Command;
use std::time::{Duration, Instant};

fn spawn(db: &std::path::Path) -> Proc {
    spawn_with(db, &[], &[])
}

fn spawn_with(db: &std::path::Path, args: &[&str], env: &[(&str, &str)]) -> Proc {
    let mut all: Vec<&OsStr> = vec![OsStr::new("--db"), db.as_os_str()];
    all.extend(args.iter().map(OsStr::new));
    serve(&all, env)
}

async fn get(http: &reqwest::Client, url: String) -> Value {
    http.get(url).send().await.unwrap().json().await.unwrap()
}

async fn wait(http: &reqwest::Client, base: &str, id: u64, pred: impl Fn(&Value) -> bool) -> Value {
    let t0 = Instant::now();
    loop {
        let j = get(http, format!("{base}/v1/jobs/{id}")).await;
        if pred(&j) {
            return j;
        }
        assert!(t0.elapsed() < WAIT, "job {id} stuck: {j}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

fn terminal(j: &Value) -> bool {
    ["succeeded", "failed", "cancelled"].contains(&j["status"].as_str().unwrap_or(""))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_while_running_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let http = reqwest::Client::new();
    let mut p = spawn(&db);
    let submit = |base: String, body: Value| {
        let http = http.clone();
        async move {
            let r = http
                .post(format!("{base}/v1/jobs"))
                .json(&body)
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 202);
            r.json::<Value>().await.unwrap()["id"].as_u64().unwrap()
        }
    };
    let done = submit(p.base.clone(), short("consistent", 0.5)).await;
    wait(&http, &p.base, done, terminal).await;
    let done_result = get(&http, format!("{}/v1/jobs/{done}/result", p.base)).await;
    let long_scenario = preset_scenario("inconsistent_pd", &[("/sim/duration", json!(150.0))]);
    let long = submit(p.base.clone(), json!({"scenario": long_scenario})).await;
    let queued = submit(p.base.clone(), short("general_grasp", 0.5)).await;
    let sweep = submit(
        p.base.clone(),
        json!({"sweep": {"base": {"preset": "consistent", "overrides": {"/sim/duration": 0.2}},
                "grid": [{"path": "/object/mass", "values": [2.5, 3.0]}]}}),
    )
    .await;
    wait(&http, &p.base, long, |j| {
        j["status"] == "running" && j["progress"]["simulated_time"].as_f64().unwrap() > 0.0
    })
    .await;
    p.child.kill().unwrap(); // SIGKILL: no shutdown code runs
    p.child.wait().unwrap();

    let mut p = spawn(&db);
    for id in [long, queued, sweep] {
        let j = wait(&http, &p.base, id, terminal).await;
        assert_eq!(j["status"], "succeeded", "{j}");
    }
    let j = get(&http, format!("{}/v1/jobs/{long}", p.base)).await;
    assert_eq!(j["attempts"], 2, "the interrupted job was re-run: {j}");
    // The re-run's result is the simulation's, bit for bit.
    let r = get(&http, format!("{}/v1/jobs/{long}/result", p.base)).await;
    let scenario: coopsim_api::Scenario = serde_json::from_value(long_scenario).unwrap();
    let direct = coopsim_sim::Simulation::new(&scenario)
        .unwrap()
        .run(&mut coopsim_sim::NoObserver)
        .unwrap();
    assert_eq!(
        deterministic(r),
        deterministic(serde_json::to_value(direct).unwrap())
    );
    // The finished job's result survived the crash unchanged.
    assert_eq!(
        get(&http, format!("{}/v1/jobs/{done}/result", p.base)).await,
        done_result
    );
    let list = get(&http, format!("{}/v1/jobs", p.base)).await;
    assert_eq!(list["total"], 4);
    p.child.kill().unwrap();
    p.child.wait().unwrap();
}

async fn submit(http: &reqwest::Client, base: &str, body: &Value) -> u64 {
    let r = http
        .post(format!("{base}/v1/jobs"))
        .json(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    r.json::<Value>().await.unwrap()["id"].as_u64().unwrap()
}

fn kill(p: &mut Proc) {
    p.child.kill().unwrap(); // SIGKILL: no shutdown code runs
    p.child.wait().unwrap();
}

/// Item 1: a job whose every attempt ends with the server killed is given up after
/// `--max-attempts` (or COOPSIM_MAX_ATTEMPTS) starts: `failed`, "gave up after N
/// attempts", instead of running again at every start.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_killed_with_the_server_max_attempts_times_is_given_up() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let http = reqwest::Client::new();
    let mut p = spawn_with(&db, &["--max-attempts", "2"], &[]);
    let id = submit(&http, &p.base, &long_run()).await;
    for attempt in 1..=2 {
        wait(&http, &p.base, id, |j| {
            j["status"] == "running" && j["attempts"] == attempt
        })
        .await;
        kill(&mut p);
        // The second start takes the limit from the environment.
        p = spawn_with(&db, &[], &[("COOPSIM_MAX_ATTEMPTS", "2")]);
    }
    let j = wait(&http, &p.base, id, terminal).await;
    assert_eq!(j["status"], "failed", "{j}");
    assert_eq!(j["attempts"], 2);
    assert_eq!(j["error"]["code"], "gave_up");
    assert!(
        j["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("gave up after 2 attempts"),
        "{j}"
    );
    // Other jobs still run.
    let ok = submit(&http, &p.base, &short("consistent", 0.2)).await;
    assert_eq!(
        wait(&http, &p.base, ok, terminal).await["status"],
        "succeeded"
    );
    kill(&mut p);
    let out = Command::new(env!("CARGO_BIN_EXE_coopsim"))
        .args(["serve", "--max-attempts", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--max-attempts: must be at least 1"));
    let out = Command::new(env!("CARGO_BIN_EXE_coopsim"))
        .args(["serve", "--lanes", "3"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--lanes: must be 1, 2, 4 or 8, got 3"));
}

/// Item 2: a sweep writes each run's row to the store as it finishes; killed midway,
/// it resumes after the restart from the stored rows and runs only the missing runs,
/// with the same table as an uninterrupted sweep.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sweep_killed_midway_runs_only_its_missing_runs() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("jobs.db");
    let http = reqwest::Client::new();
    let mut p = spawn(&db);
    const RUNS: usize = 40;
    let masses: Vec<f64> = (0..RUNS).map(|i| 2.5 + 0.025 * i as f64).collect();
    let body = json!({"sweep": {
        "base": {"preset": "object_mass_error", "overrides": {"/sim/duration": 3.0, "/sim/record_dt": 0.1}},
        "grid": [{"path": "/controller/gravity_compensation/object_mass", "values": masses}]
    }});
    let id = submit(&http, &p.base, &body).await;
    wait(&http, &p.base, id, |j| {
        let done = j["progress"]["runs_done"].as_u64().unwrap_or(0);
        (5..RUNS as u64 - 5).contains(&done)
    })
    .await;
    kill(&mut p);
    let stored: i64 = rusqlite::Connection::open(&db)
        .unwrap()
        .query_row(
            "SELECT COUNT(*) FROM sweep_rows WHERE job = ?1",
            [id as i64],
            |r| r.get(0),
        )
        .unwrap();
    assert!(stored >= 5 && stored < RUNS as i64, "{stored} rows stored");
    let mut p = spawn(&db);
    let j = wait(&http, &p.base, id, terminal).await;
    assert_eq!(j["status"], "succeeded", "{j}");
    assert_eq!(j["attempts"], 2);
    let metrics = http
        .get(format!("{}/metrics", p.base))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let runs: f64 = metrics
        .lines()
        .find_map(|l| l.strip_prefix("coopsim_runs_total "))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(
        runs as i64,
        RUNS as i64 - stored,
        "the restart ran only the missing runs"
    );
    let resumed = get(&http, format!("{}/v1/jobs/{id}/result", p.base)).await;
    let again = submit(&http, &p.base, &body).await;
    assert_eq!(
        wait(&http, &p.base, again, terminal).await["status"],
        "succeeded"
    );
    let fresh = get(&http, format!("{}/v1/jobs/{again}/result", p.base)).await;
    assert_eq!(resumed["rows"], fresh["rows"], "the resumed table differs");
    assert_eq!(resumed["aggregates"], fresh["aggregates"]);
    assert_eq!(resumed["rows"].as_array().unwrap().len(), RUNS);
    kill(&mut p);
}
