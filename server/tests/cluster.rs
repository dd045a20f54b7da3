//! Several `coopsim serve` processes (the real binary) on one real PostgreSQL database
//! ([`common::pg`]): a shared sweep, kill -9 of an instance mid-sweep, cancel and event
//! streams through another instance than the one running the job, visibility, the
//! submit-to-start latency on an idle cluster, and results equal to SQLite's.

mod common;

use common::proc::{Proc, serve};
use common::{WAIT, cli_result, deterministic, long_run, preset_scenario};
use serde_json::{Value, json};
use std::collections::BTreeSet;
use std::ffi::OsStr;
use std::time::{Duration, Instant};

/// The lease of the instances [ms] (short, so that a killed instance's work is taken
/// over quickly).
const LEASE_MS: &str = "1500";

/// An instance on `database` (a PostgreSQL URL, or a SQLite file when it has no
/// scheme), with one worker and a lease of `lease_ms`.
fn spawn_with_lease(database: &str, lease_ms: &str) -> Proc {
    let store = if database.starts_with("postgres://") {
        "--database-url"
    } else {
        "--db"
    };
    let args = ["--lease-ms", lease_ms, store, database];
    let args: Vec<&OsStr> = args.iter().map(OsStr::new).collect();
    serve(&args, &[])
}

fn spawn(database: &str) -> Proc {
    spawn_with_lease(database, LEASE_MS)
}

/// Bounds of this file's waits: generous, so that a loaded machine (CI beside other
/// builds) does not fail them; each is far from what the mechanism under test would
/// give if it were broken. The targets themselves (cancel < 1 s, an update at least
/// every second, a start within 100 ms) are measured by scripts/bench-cluster.sh and
/// printed by these tests.
const CANCEL_BOUND: Duration = Duration::from_secs(5);
const UPDATE_GAP_BOUND: Duration = Duration::from_secs(5);

/// The tests of this file run one at a time: each starts several servers, and timing
/// assertions (latency, cancel) should not measure the other tests' load.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn cluster(n: usize) -> (String, Vec<Proc>) {
    let url = common::pg::database();
    let procs = (0..n).map(|_| spawn(&url)).collect();
    (url, procs)
}

async fn get(http: &reqwest::Client, url: String) -> Value {
    http.get(url).send().await.unwrap().json().await.unwrap()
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

async fn wait(http: &reqwest::Client, base: &str, id: u64, pred: impl Fn(&Value) -> bool) -> Value {
    let t0 = Instant::now();
    loop {
        let j = get(http, format!("{base}/v1/jobs/{id}")).await;
        if pred(&j) {
            return j;
        }
        assert!(t0.elapsed() < WAIT * 2, "job {id} stuck: {j}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

fn terminal(j: &Value) -> bool {
    ["succeeded", "failed", "cancelled"].contains(&j["status"].as_str().unwrap_or(""))
}

/// A figure of `/metrics`.
async fn metric(http: &reqwest::Client, base: &str, name: &str) -> f64 {
    let text = http
        .get(format!("{base}/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
        .unwrap_or_else(|| panic!("no {name} in {text}"))
        .parse()
        .unwrap()
}

/// The rows of sweep `id` stored in the database so far.
async fn stored_rows(url: &str, id: u64) -> f64 {
    let (client, conn) = tokio_postgres::connect(url, tokio_postgres::NoTls)
        .await
        .unwrap();
    tokio::spawn(conn);
    let job = i64::try_from(id).unwrap();
    let row = client
        .query_one("SELECT COUNT(*) FROM sweep_rows WHERE job = $1", &[&job])
        .await
        .unwrap();
    row.get::<_, i64>(0) as f64
}

/// How many instances hold leases on items of job `id`.
async fn running_owners(url: &str, id: u64) -> u32 {
    let (client, conn) = tokio_postgres::connect(url, tokio_postgres::NoTls)
        .await
        .unwrap();
    tokio::spawn(conn);
    let job = i64::try_from(id).unwrap();
    let row = client
        .query_one(
            "SELECT COUNT(DISTINCT owner) FROM work_items WHERE job = $1 AND state = 'running'",
            &[&job],
        )
        .await
        .unwrap();
    u32::try_from(row.get::<_, i64>(0)).unwrap()
}

fn sweep_body(runs: usize, duration: f64) -> Value {
    let masses: Vec<f64> = (0..runs).map(|i| 2.5 + 0.002 * i as f64).collect();
    json!({"sweep": {
        "base": {"preset": "object_mass_error", "overrides": {"/sim/duration": duration, "/sim/record_dt": 0.1}},
        "grid": [{"path": "/controller/gravity_compensation/object_mass", "values": masses}]
    }})
}

/// A 256-run sweep submitted to A is run by all three instances; C is killed with
/// SIGKILL mid-sweep, its leased run is taken over when the lease expires, and the
/// result has exactly one row per run.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_instances_share_a_256_run_sweep_and_a_kill_9_loses_no_run() {
    let _serial = SERIAL.lock().await;
    let (url, mut procs) = cluster(3);
    let http = reqwest::Client::new();
    let bases: Vec<String> = procs.iter().map(|p| p.base.clone()).collect();
    let id = submit(&http, &bases[0], &sweep_body(256, 0.5)).await;
    // Every instance has run some runs before C dies.
    let t0 = Instant::now();
    loop {
        let mut all = true;
        for b in &bases {
            all &= metric(&http, b, "coopsim_runs_total").await >= 3.0;
        }
        if all {
            break;
        }
        assert!(t0.elapsed() < WAIT, "not every instance takes part");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let c_ran = metric(&http, &bases[2], "coopsim_runs_total").await;
    let j = get(&http, format!("{}/v1/jobs/{id}", bases[1])).await;
    assert_eq!(j["status"], "running", "{j}");
    assert!(
        j["progress"]["runs_done"].as_u64().unwrap() < 200,
        "too late to kill: {j}"
    );
    let mut c = procs.pop().unwrap();
    /// Runs the two survivors can hold completed but not yet stored (`--workers 1`,
    /// one batch of `BATCH_LANES` runs each).
    const IN_FLIGHT: f64 = 2.0 * coopsim_sim::sim::batch::BATCH_LANES as f64;
    // Freeze C first (SIGSTOP: it completes nothing more), then read the survivors' counts
    // and the rows stored so far: every row missing then is A's or B's work, counted after
    // their reads except for the runs each survivor may have completed (counted) but not
    // yet stored at the reads: `IN_FLIGHT` (one batch each). Comparing the three counts with
    // 256 raced: C can finish a run between a read of its count and the kill.
    let stopped = std::process::Command::new("kill")
        .args(["-STOP", &c.child.id().to_string()])
        .status()
        .unwrap();
    assert!(stopped.success());
    let a_before = metric(&http, &bases[0], "coopsim_runs_total").await;
    let b_before = metric(&http, &bases[1], "coopsim_runs_total").await;
    let stored = stored_rows(&url, id).await;
    let owners = running_owners(&url, id).await;
    c.child.kill().unwrap(); // SIGKILL: no shutdown code runs, its lease stays
    c.child.wait().unwrap();
    let j = wait(&http, &bases[1], id, terminal).await;
    assert_eq!(j["status"], "succeeded", "{j}");
    let r = get(&http, format!("{}/v1/jobs/{id}/result", bases[0])).await;
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 256);
    assert_eq!(r["runs"], 256);
    assert_eq!(r["succeeded"], 256, "{}", r["failed"]);
    let idx: BTreeSet<u64> = rows
        .iter()
        .map(|row| row["index"].as_u64().unwrap())
        .collect();
    assert_eq!(idx, (0..256).collect(), "each run exactly once");
    let a_ran = metric(&http, &bases[0], "coopsim_runs_total").await;
    let b_ran = metric(&http, &bases[1], "coopsim_runs_total").await;
    assert!(a_ran > 0.0 && b_ran > 0.0 && c_ran > 0.0);
    assert!(
        (a_ran - a_before) + (b_ran - b_before) + IN_FLIGHT >= 256.0 - stored,
        "the survivors ran {} + {} runs after C stopped, {stored} of 256 rows were stored",
        a_ran - a_before,
        b_ran - b_before
    );
    let takeovers = metric(&http, &bases[0], "coopsim_lease_takeovers_total").await
        + metric(&http, &bases[1], "coopsim_lease_takeovers_total").await;
    eprintln!(
        "runs: A {a_ran}, B {b_ran}, C {c_ran} (killed); takeovers {takeovers}; {owners} instances held leases when C froze"
    );
    // Three owners of running items after C froze: C held one, which only a takeover
    // (after its lease expired) can have finished. (With fewer, C may have been between
    // two claims: nothing to take over.)
    if owners == 3 {
        assert!(
            takeovers >= 1.0,
            "C's leased runs finished without a takeover"
        );
    }
    // The table is the one a single SQLite instance computes.
    let dir = tempfile::tempdir().unwrap();
    let solo = spawn(dir.path().join("solo.db").to_str().unwrap());
    let body = sweep_body(256, 0.5);
    let sid = submit(&http, &solo.base, &body).await;
    wait(&http, &solo.base, sid, terminal).await;
    let s = get(&http, format!("{}/v1/jobs/{sid}/result", solo.base)).await;
    assert_eq!(s["rows"], r["rows"]);
    assert_eq!(s["aggregates"], r["aggregates"]);
}

/// Reads server-sent events until `stop` says so or the stream ends; (event, data, at).
async fn read_events(
    mut r: reqwest::Response,
    until: impl Fn(&str) -> bool,
) -> Vec<(String, Value, Instant)> {
    let mut out = Vec::new();
    let mut buf = String::new();
    let read = tokio::time::timeout(WAIT, async {
        while let Some(chunk) = r.chunk().await.unwrap() {
            buf.push_str(std::str::from_utf8(&chunk).unwrap());
            while let Some(end) = buf.find("\n\n") {
                let block: String = buf.drain(..end + 2).collect();
                let ev = block.lines().find_map(|l| l.strip_prefix("event:"));
                let data = block.lines().find_map(|l| l.strip_prefix("data:"));
                if let (Some(ev), Some(data)) = (ev, data) {
                    let ev = ev.trim().to_string();
                    let stop = until(&ev);
                    out.push((
                        ev,
                        serde_json::from_str(data.trim()).unwrap(),
                        Instant::now(),
                    ));
                    if stop {
                        return;
                    }
                }
            }
        }
    })
    .await;
    assert!(read.is_ok(), "the event stream did not end: {out:?}");
    out
}

/// Which instance holds the lease of a job (from `/healthz`).
async fn runner(http: &reqwest::Client, bases: &[String]) -> usize {
    let t0 = Instant::now();
    loop {
        for (i, b) in bases.iter().enumerate() {
            if get(http, format!("{b}/healthz")).await["leases_held"] == 1 {
                return i;
            }
        }
        assert!(t0.elapsed() < WAIT, "nobody runs the job");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Any instance answers for any job: a job submitted to A is visible at once on C;
/// the events of a job running on X, read through Y, follow its progress (at least
/// once a second) to its final status; a cancel sent to Y stops it on X within 1 s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_and_events_through_another_instance() {
    let _serial = SERIAL.lock().await;
    let (_url, procs) = cluster(3);
    let http = reqwest::Client::new();
    let bases: Vec<String> = procs.iter().map(|p| p.base.clone()).collect();
    let id = submit(&http, &bases[0], &long_run()).await;
    let seen = http
        .get(format!("{}/v1/jobs/{id}", bases[2]))
        .send()
        .await
        .unwrap();
    assert_eq!(
        seen.status(),
        200,
        "a job submitted to A is visible on C at once"
    );
    let x = runner(&http, &bases).await;
    let y = (x + 1) % 3;
    wait(&http, &bases[y], id, |j| {
        j["status"] == "running" && j["progress"]["simulated_time"].as_f64().unwrap() > 0.0
    })
    .await;
    let stream = http
        .get(format!("{}/v1/jobs/{id}/events", bases[y]))
        .send()
        .await
        .unwrap();
    assert_eq!(stream.status(), 200);
    let reader = tokio::spawn(read_events(stream, |ev| ev == "status"));
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let asked = Instant::now();
    let r = http
        .post(format!("{}/v1/jobs/{id}/cancel", bases[y]))
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let j = wait(&http, &bases[x], id, terminal).await;
    let took = asked.elapsed();
    assert_eq!(j["status"], "cancelled", "{j}");
    // Without the store's cancel request the job would run its whole 60 s.
    assert!(took < CANCEL_BOUND, "the cancel took {took:?}");
    let events = reader.await.unwrap();
    let (last, data, _) = events.last().unwrap();
    assert_eq!(
        (last.as_str(), &data["status"]),
        ("status", &json!("cancelled"))
    );
    let progress: Vec<&(String, Value, Instant)> =
        events.iter().filter(|e| e.0 == "progress").collect();
    assert!(progress.len() >= 3, "{events:?}");
    for w in progress.windows(2) {
        let (t0, t1) = (&w[0].1["simulated_time"], &w[1].1["simulated_time"]);
        assert!(
            t1.as_f64() >= t0.as_f64(),
            "progress went back: {t0} -> {t1}"
        );
        assert!(
            w[1].2 - w[0].2 <= UPDATE_GAP_BOUND,
            "a gap in the updates: {:?}",
            w[1].2 - w[0].2
        );
    }
    eprintln!(
        "cancel through another instance took {took:?}; {} progress events",
        progress.len()
    );
}

/// On an idle cluster a submitted job starts at once (woken by NOTIFY, no polling):
/// submit-to-start latency from the jobs' own timestamps.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_idle_cluster_starts_a_job_when_woken_not_at_its_poll() {
    let _serial = SERIAL.lock().await;
    // A lease of 20 s: an instance that is not woken finds new work only at its idle
    // poll, every half lease (10 s), so a median start under the bound below can only
    // come from the NOTIFY wake-up, however loaded the machine.
    const IDLE_LEASE_MS: &str = "20000";
    const START_BOUND_MS: i64 = 2000;
    let url = common::pg::database();
    let procs: Vec<Proc> = (0..3)
        .map(|_| spawn_with_lease(&url, IDLE_LEASE_MS))
        .collect();
    let http = reqwest::Client::new();
    let mut latencies = Vec::new();
    for i in 0..12 {
        let base = &procs[i % 3].base;
        // Let every instance fall idle (waiting for a wake-up, not between polls).
        tokio::time::sleep(Duration::from_millis(100)).await;
        let id = submit(&http, base, &common::short("consistent", 0.05)).await;
        let j = wait(&http, base, id, terminal).await;
        assert_eq!(j["status"], "succeeded");
        let ms = |k: &str| {
            j[k].as_str()
                .unwrap()
                .parse::<jiff::Timestamp>()
                .unwrap()
                .as_millisecond()
        };
        latencies.push(ms("started_at") - ms("created_at"));
    }
    latencies.sort();
    let median = latencies[latencies.len() / 2];
    eprintln!("submit -> start on an idle 3-instance cluster: {latencies:?} ms");
    // The median tells a woken start (milliseconds; the target 100 ms is measured by
    // scripts/bench-cluster.sh) from one found by the idle poll (10 s here).
    assert!(
        median <= START_BOUND_MS,
        "median {median} ms: {latencies:?}"
    );
}

/// A scenario run through PostgreSQL gives the result `coopsim run` gives (apart from
/// the wall time), as through SQLite.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_through_postgres_equals_the_command_line() {
    let _serial = SERIAL.lock().await;
    let (_url, procs) = cluster(1);
    let http = reqwest::Client::new();
    let scenario = preset_scenario("inconsistent_pd", &[("/sim/duration", json!(2.0))]);
    let id = submit(&http, &procs[0].base, &json!({"scenario": scenario})).await;
    let j = wait(&http, &procs[0].base, id, terminal).await;
    assert_eq!(j["status"], "succeeded", "{j}");
    let r = get(&http, format!("{}/v1/jobs/{id}/result", procs[0].base)).await;
    assert_eq!(deterministic(r), deterministic(cli_result(&scenario)));
}
