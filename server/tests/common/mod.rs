//! Helpers of the server tests: a server on an ephemeral port over a temporary database,
//! an HTTP client, polling.

#![allow(dead_code)]

pub mod chaos;
pub mod flaky;
pub mod pg;
pub mod proc;

use coopsim_server::jobs::Limits;
use coopsim_server::{ServeConfig, Server};
use serde_json::{Value, json};
use std::path::Path;
use std::time::{Duration, Instant};

/// How long a test waits for a job to reach a state before it fails: generous, since
/// CI machines are shared (the runs themselves take milliseconds to a few seconds).
pub const WAIT: Duration = Duration::from_secs(60);

pub struct TestServer {
    pub server: Option<Server>,
    pub base: String,
    pub http: reqwest::Client,
}

pub fn limits(workers: usize) -> Limits {
    Limits {
        workers,
        queue_limit: 1000,
        max_job_steps: 50_000_000,
        max_sweep_runs: 100,
        max_stored_jobs: 10_000,
        max_run_samples: 100_000,
        max_attempts: 3,
        lease_ms: 10_000,
        lanes: coopsim_sim::sim::batch::BATCH_LANES,
    }
}

/// The configuration of a test server on an ephemeral port.
pub fn config(db: &Path, limits: Limits) -> ServeConfig {
    ServeConfig {
        addr: "127.0.0.1:0".parse().unwrap(),
        db: db.to_path_buf(),
        database_url: None,
        limits,
        max_body_bytes: 256 << 10,
        web_dir: None,
        shutdown_grace: Duration::from_secs(10),
        cors_origins: Vec::new(),
        instructor_token: None,
    }
}

pub async fn start(db: &Path, limits: Limits) -> TestServer {
    serve(
        Server::start(config(db, limits))
            .await
            .expect("server starts"),
    )
}

/// A test server over a store that fails on demand ([`flaky::Flaky`]).
pub async fn start_flaky(db: &Path, limits: Limits) -> (TestServer, std::sync::Arc<flaky::Flaky>) {
    let store = flaky::Flaky::open(db);
    let server = Server::start_with_store(config(db, limits), store.clone())
        .await
        .expect("server starts");
    (serve(server), store)
}

/// A test server around a started [`Server`].
pub fn serve(server: Server) -> TestServer {
    let base = format!("http://{}", server.addr);
    TestServer {
        server: Some(server),
        base,
        http: reqwest::Client::new(),
    }
}

impl TestServer {
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn get(&self, path: &str) -> (u16, Value) {
        let r = self.http.get(self.url(path)).send().await.unwrap();
        let status = r.status().as_u16();
        let text = r.text().await.unwrap();
        (
            status,
            serde_json::from_str(&text).unwrap_or(Value::String(text)),
        )
    }

    /// The body of a GET as text (CSV, SVG, event streams, metrics).
    pub async fn text(&self, path: &str) -> String {
        self.http
            .get(self.url(path))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap()
    }

    pub async fn post(&self, path: &str, body: &Value) -> (u16, Value) {
        let r = self
            .http
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        let text = r.text().await.unwrap();
        (
            status,
            serde_json::from_str(&text).unwrap_or(Value::String(text)),
        )
    }

    /// Submits a job and returns its id (asserting 202).
    pub async fn submit(&self, body: &Value) -> u64 {
        let (status, job) = self.post("/v1/jobs", body).await;
        assert_eq!(status, 202, "submission refused: {job}");
        job["id"].as_u64().unwrap()
    }

    /// Polls until the job's status satisfies `pred`; returns the job.
    pub async fn wait_for(&self, id: u64, pred: impl Fn(&Value) -> bool) -> Value {
        let t0 = Instant::now();
        loop {
            let (status, job) = self.get(&format!("/v1/jobs/{id}")).await;
            assert_eq!(status, 200, "{job}");
            if pred(&job) {
                return job;
            }
            assert!(
                t0.elapsed() < WAIT,
                "job {id} never reached the state: {job}"
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    pub async fn wait_terminal(&self, id: u64) -> Value {
        self.wait_for(id, |j| {
            ["succeeded", "failed", "cancelled"].contains(&j["status"].as_str().unwrap())
        })
        .await
    }

    pub async fn stop(&mut self) {
        if let Some(s) = self.server.take() {
            s.shutdown().await;
        }
    }
}

/// A preset's scenario as JSON, with the given pointer overrides applied.
pub fn preset_scenario(name: &str, overrides: &[(&str, Value)]) -> Value {
    let mut v = serde_json::to_value(coopsim_sim::presets::preset(name).unwrap().scenario).unwrap();
    for (p, x) in overrides {
        coopsim_sim::sweep::set_pointer(&mut v, p, x.clone()).unwrap();
    }
    v
}

/// A result with its only non-deterministic field (`summary.wall_time_s`) removed.
pub fn deterministic(mut r: Value) -> Value {
    r["summary"].as_object_mut().unwrap().remove("wall_time_s");
    r
}

/// The JSON that `coopsim COMMAND FILE ARGS` writes for `doc` (written to FILE),
/// asserting that it succeeds.
fn cli_json(command: &str, doc: &Value, args: &[&str]) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("input.json");
    std::fs::write(&path, doc.to_string()).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_coopsim"))
        .arg(command)
        .arg(&path)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The result of the same scenario from the `coopsim run` binary.
pub fn cli_result(scenario: &Value) -> Value {
    cli_json("run", scenario, &[])
}

/// The table of a sweep body (`{"sweep": …}`) from `coopsim sweep` with every run alone
/// on one thread (`--lanes 1 --threads 1`), without its wall time.
pub fn cli_sweep_alone(body: &Value) -> Value {
    let mut v = cli_json("sweep", body, &["--lanes", "1", "--threads", "1"]);
    v.as_object_mut().unwrap().remove("wall_time_s");
    v
}

impl TestServer {
    /// Submits a sweep and waits for its end: the job, and its table without the wall
    /// time (`Null` when it has none).
    pub async fn finished_sweep(&self, body: &Value) -> (Value, Value) {
        let id = self.submit(body).await;
        let job = self.wait_terminal(id).await;
        let (_, mut table) = self.get(&format!("/v1/jobs/{id}/result")).await;
        if let Some(t) = table.as_object_mut() {
            t.remove("wall_time_s");
        }
        (job, table)
    }

    /// The value of a counter or gauge on `/metrics` (0 when it is not there).
    pub async fn metric(&self, name: &str) -> f64 {
        let text = self.text("/metrics").await;
        text.lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
            .map_or(0.0, |v| v.parse().unwrap())
    }
}

pub fn short(name: &str, duration: f64) -> Value {
    json!({"preset": name, "overrides": {"/sim/duration": duration}})
}

/// A run that takes about half a minute of computation (3000 s simulated), recording
/// one sample a second (within the sample limit): a job that is still running when a
/// test acts on it.
pub fn long_run() -> Value {
    json!({"preset": "inconsistent_pd", "overrides": {"/sim/duration": 3000.0, "/sim/record_dt": 1.0}})
}
