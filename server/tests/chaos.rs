//! Faults of the database under a running cluster (issue 25): `coopsim serve` processes
//! (the real binary) on a real PostgreSQL that a test restarts, stops, or cuts off
//! through a fault-injecting proxy ([`common::chaos`]). Each fault must cost seconds,
//! never a job or a row: the sweep ends with one row per run, equal to the table of a
//! run without faults, and after each fault no job is stranded
//! ([`assert_nothing_stranded`]).

mod common;

use common::chaos::Proxy;
use common::pg::Cluster;
use common::proc::{Proc, serve};
use common::{WAIT, cli_sweep_alone};
use serde_json::{Value, json};
use std::ffi::OsStr;
use std::time::{Duration, Instant};

/// The lease of the instances [ms], as in the reproduction.
const LEASE_MS: u64 = 1500;

/// How long after a fault every lease is again held by an instance that runs its item
/// (or its item is queued): a lease expires within [`LEASE_MS`], an idle dispatcher
/// looks for expired ones every half lease, a worker's store calls try again at least
/// every `store::retry::CAP` (2 s); the rest is margin for a loaded CI machine.
const SETTLE: Duration = Duration::from_secs(30);

/// The tests of this file run one at a time (each starts its own database and
/// instances; a restart must not hit another test's).
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn spawn(url: &str) -> Proc {
    let lease = LEASE_MS.to_string();
    let args = ["--lease-ms", &lease, "--lanes", "1", "--database-url", url];
    let args: Vec<&OsStr> = args.iter().map(OsStr::new).collect();
    serve(&args, &[])
}

/// A sweep of `runs` runs of about 0.3 s each (the debug binary), every run alone.
fn sweep(runs: usize) -> Value {
    let masses: Vec<f64> = (0..runs).map(|i| 2.0 + 0.1 * i as f64).collect();
    json!({"sweep": {
        "base": {"preset": "inconsistent_pd", "overrides": {"/sim/duration": 30.0, "/sim/record_dt": 1.0}},
        "grid": [{"path": "/object/mass", "values": masses}]
    }})
}

async fn get(http: &reqwest::Client, url: String) -> (u16, Value) {
    match http.get(url).send().await {
        Ok(r) => {
            let status = r.status().as_u16();
            let text = r.text().await.unwrap_or_default();
            (
                status,
                serde_json::from_str(&text).unwrap_or(Value::String(text)),
            )
        }
        Err(e) => (0, Value::String(e.to_string())),
    }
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

/// Waits for job `id` to end (read through any instance that answers); the job.
async fn wait_end(http: &reqwest::Client, bases: &[&str], id: u64) -> Value {
    let t0 = Instant::now();
    loop {
        for base in bases {
            let (status, j) = get(http, format!("{base}/v1/jobs/{id}")).await;
            if status == 200
                && ["succeeded", "failed", "cancelled"]
                    .contains(&j["status"].as_str().unwrap_or(""))
            {
                return j;
            }
        }
        assert!(t0.elapsed() < WAIT * 2, "job {id} never ended");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn runs_done(http: &reqwest::Client, base: &str, id: u64) -> u64 {
    let (_, j) = get(http, format!("{base}/v1/jobs/{id}")).await;
    j["progress"]["runs_done"].as_u64().unwrap_or(0)
}

/// A gauge or counter of an instance's `/metrics`, None while it cannot answer.
async fn metric(http: &reqwest::Client, base: &str, name: &str) -> Option<f64> {
    let r = http.get(format!("{base}/metrics")).send().await.ok()?;
    if !r.status().is_success() {
        return None;
    }
    let text = r.text().await.ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
        .and_then(|v| v.parse().ok())
}

/// The invariant after a fault (issue 25 item 2): within [`SETTLE`], every work item
/// the database says is leased is held by an instance that runs it (the instances'
/// `coopsim_leases_held` add up to the cluster's live leases) and no lease is left
/// expired. A worker that gave up an item without giving it back (it stayed leased to
/// an instance whose heartbeat renewed it for ever, and its job never ended) breaks it.
async fn assert_nothing_stranded(http: &reqwest::Client, bases: &[&str]) {
    let t0 = Instant::now();
    let mut last = String::new();
    while t0.elapsed() < SETTLE {
        let mut held = 0.0;
        let mut all = true;
        for base in bases {
            match metric(http, base, "coopsim_leases_held").await {
                Some(h) => held += h,
                None => all = false,
            }
        }
        let leases = metric(http, bases[0], "coopsim_cluster_leases").await;
        let expired = metric(http, bases[0], "coopsim_cluster_leases_expired").await;
        if all && leases == Some(held) && expired == Some(0.0) {
            return;
        }
        last = format!("held {held}, cluster leases {leases:?}, expired {expired:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("a job is stranded {SETTLE:?} after the fault: {last}");
}

/// The reproduction: two instances with 1.5 s leases and one worker each, a
/// sweep in flight, the database restarted (fast shutdown, back after a second). Both instances failed the rows they could
/// not store ("the row of run N could not be stored") and the sweep never ended; now
/// they keep the rows and write them once the database is back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_database_restart_mid_sweep_loses_no_row() {
    let _serial = SERIAL.lock().await;
    let db = Cluster::start();
    let (a, b) = (spawn(&db.url()), spawn(&db.url()));
    let bases = [a.base.as_str(), b.base.as_str()];
    let http = reqwest::Client::new();
    let body = sweep(16);
    let id = submit(&http, &a.base, &body).await;
    let t0 = Instant::now();
    while runs_done(&http, &a.base, id).await < 2 {
        assert!(t0.elapsed() < WAIT, "the sweep does not progress");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // A restart whose database is back after a second (as in the issue): a bare
    // `pg_ctl restart` of this small database takes a few tenths of a second, between
    // two row writes often enough that no write would fail.
    db.pg_ctl(&["stop"]);
    tokio::time::sleep(Duration::from_secs(1)).await;
    db.pg_ctl(&["start"]);
    assert_nothing_stranded(&http, &bases).await;
    let job = wait_end(&http, &bases, id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["progress"]["runs_done"], 16, "{job}");
    let (_, mut table) = get(&http, format!("{}/v1/jobs/{id}/result", a.base)).await;
    table.as_object_mut().unwrap().remove("wall_time_s");
    assert_eq!(
        (table["rows"].as_array().map(Vec::len), &table["succeeded"]),
        (Some(16), &json!(16)),
        "one row per run"
    );
    assert_eq!(
        table,
        cli_sweep_alone(&body),
        "the table differs from a run without faults"
    );
    assert_nothing_stranded(&http, &bases).await;
}

/// Every connection to the database cut, and new ones refused, for 5 s while a sweep
/// runs on two instances: the sweep ends with every row, as without the cut.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_cut_for_5_s_lose_no_row() {
    let _serial = SERIAL.lock().await;
    let db = Cluster::start();
    let proxy = Proxy::start(db.port()).await;
    let url = proxy.url(&db.url(), db.port());
    let (a, b) = (spawn(&url), spawn(&url));
    let bases = [a.base.as_str(), b.base.as_str()];
    let http = reqwest::Client::new();
    let body = sweep(12);
    let id = submit(&http, &a.base, &body).await;
    let t0 = Instant::now();
    while runs_done(&http, &a.base, id).await < 2 {
        assert!(t0.elapsed() < WAIT, "the sweep does not progress");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    proxy.cut_for(Duration::from_secs(5)).await;
    assert_nothing_stranded(&http, &bases).await;
    let job = wait_end(&http, &bases, id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let (_, mut table) = get(&http, format!("{}/v1/jobs/{id}/result", b.base)).await;
    table.as_object_mut().unwrap().remove("wall_time_s");
    assert_eq!(
        table,
        cli_sweep_alone(&body),
        "the table differs from a run without faults"
    );
}

/// The database stopped for 20 s: submissions answer 503 with `Retry-After` meanwhile,
/// the jobs accepted before run to their end once it is back, and the service resumes
/// by itself (a new submission is accepted and runs).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_database_stopped_for_20_s_loses_nothing_accepted() {
    let _serial = SERIAL.lock().await;
    let db = Cluster::start();
    let a = spawn(&db.url());
    let bases = [a.base.as_str()];
    let http = reqwest::Client::new();
    let body = sweep(6);
    let id = submit(&http, &a.base, &body).await;
    let single = json!({"preset": "consistent", "overrides": {"/sim/duration": 0.5}});
    let queued = submit(&http, &a.base, &single).await;
    db.pg_ctl(&["stop"]);
    let t0 = Instant::now();
    let r = http
        .post(format!("{}/v1/jobs", a.base))
        .json(&single)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 503, "a submission while the database is down");
    let retry: u64 = r.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!(retry >= 1, "Retry-After {retry}");
    let (status, _) = get(&http, format!("{}/healthz", a.base)).await;
    assert_eq!(status, 503, "/healthz while the database is down");
    tokio::time::sleep(Duration::from_secs(20).saturating_sub(t0.elapsed())).await;
    db.pg_ctl(&["start"]);
    let job = wait_end(&http, &bases, id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let (_, mut table) = get(&http, format!("{}/v1/jobs/{id}/result", a.base)).await;
    table.as_object_mut().unwrap().remove("wall_time_s");
    assert_eq!(table, cli_sweep_alone(&body));
    let job = wait_end(&http, &bases, queued).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_nothing_stranded(&http, &bases).await;
    let after = submit(&http, &a.base, &single).await;
    let job = wait_end(&http, &bases, after).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(get(&http, format!("{}/healthz", a.base)).await.0, 200);
}
