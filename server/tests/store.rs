//! One test suite for every `JobStore` behaviour, run against both stores: the SQLite
//! file and a real PostgreSQL server ([`common::pg`]; no mock database). Each behaviour
//! is one function over a store factory; each store gets its own `#[test]` per behaviour.

mod common;

use coopsim_api::{JobError, JobKind, JobStatus, Progress};
use coopsim_server::store::{
    Claimed, JobStore, NewJob, Outcome, PgStore, RowStored, SqliteStore, Started,
};
use std::collections::BTreeSet;
use std::sync::Arc;

/// Opens a store on a database of its own; `reopen` opens the same database again (a
/// restart).
struct Db {
    open: Box<dyn Fn() -> Arc<dyn JobStore>>,
    _dir: Option<tempfile::TempDir>,
}

impl Db {
    fn store(&self) -> Arc<dyn JobStore> {
        (self.open)()
    }
}

fn sqlite() -> Db {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("jobs.db");
    Db {
        open: Box::new(move || Arc::new(SqliteStore::open(&path).unwrap())),
        _dir: Some(dir),
    }
}

fn postgres() -> Db {
    let url = common::pg::database();
    Db {
        open: Box::new(move || Arc::new(PgStore::connect(&url, 8).unwrap())),
        _dir: None,
    }
}

fn run_job() -> NewJob {
    NewJob {
        kind: JobKind::Run,
        label: Some("l".into()),
        name: None,
        spec: "{}".into(),
        progress: Progress::default(),
    }
}

fn sweep_job(runs: u32) -> NewJob {
    NewJob {
        kind: JobKind::Sweep,
        label: None,
        name: Some("sweep".into()),
        spec: "{}".into(),
        progress: Progress {
            runs_total: runs,
            ..Progress::default()
        },
    }
}

const LEASE: i64 = 1_000;

fn claim(s: &dyn JobStore, owner: &str, now: i64) -> Option<Claimed> {
    s.claim(owner, now, LEASE).unwrap()
}

fn started(s: &dyn JobStore, item: &Claimed, max: u32) -> coopsim_server::store::JobRecord {
    match s.start(item, 10, max).unwrap() {
        Started::Running { record, .. } => record,
        other => panic!("not started: {other:?}"),
    }
}

fn succeeded(result: &str) -> Outcome {
    Outcome::Succeeded {
        result: result.into(),
    }
}

/// Submit, get, list (newest first, filtered, paged), counts.
fn submit_get_list(db: Db) {
    let s = db.store();
    let a = s.insert(&run_job(), 1).unwrap();
    let b = s.insert(&run_job(), 2).unwrap();
    let c = s.insert(&sweep_job(4), 3).unwrap();
    assert_eq!(
        (a.status, a.created_ms, a.attempts),
        (JobStatus::Queued, 1, 0)
    );
    assert_eq!(s.get(b.id).unwrap().unwrap(), b);
    assert_eq!(s.get(c.id).unwrap().unwrap().progress.runs_total, 4);
    let (page, total) = s.list(None, 2, 0).unwrap();
    assert_eq!(total, 3);
    assert_eq!(page.iter().map(|r| r.id).collect::<Vec<_>>(), [c.id, b.id]);
    let (page, _) = s.list(None, 2, 2).unwrap();
    assert_eq!(page.iter().map(|r| r.id).collect::<Vec<_>>(), [a.id]);
    let it = claim(&*s, "A", 5).unwrap();
    assert_eq!(
        (it.job, it.index, it.attempts, it.took_over),
        (a.id, 0, 1, false)
    );
    started(&*s, &it, 3);
    let (running, n) = s.list(Some(JobStatus::Running), 10, 0).unwrap();
    assert_eq!((running.len(), n, running[0].id), (1, 1, a.id));
    let counts = s.counts().unwrap();
    assert_eq!(coopsim_server::store::queued(&counts), 2);
    assert!(counts.contains(&(JobStatus::Running, 1)));
    assert!(
        s.get(u64::MAX).unwrap().is_none(),
        "ids beyond the key range match nothing"
    );
    assert!(!s.delete(u64::MAX).unwrap());
    let cl = s.cluster(5).unwrap();
    assert_eq!((cl.items_queued, cl.leases, cl.expired), (1 + 4, 1, 0));
}

/// Claim (oldest first, each item once), start, finish with the result.
fn claim_start_finish(db: Db) {
    let s = db.store();
    let a = s.insert(&run_job(), 1).unwrap();
    let b = s.insert(&run_job(), 2).unwrap();
    let ia = claim(&*s, "A", 10).unwrap();
    let ib = claim(&*s, "B", 10).unwrap();
    assert_eq!((ia.job, ib.job), (a.id, b.id), "oldest first");
    assert_eq!(
        claim(&*s, "C", 10),
        None,
        "a leased item is not claimed again"
    );
    let ra = started(&*s, &ia, 3);
    assert_eq!(
        (ra.status, ra.attempts, ra.started_ms),
        (JobStatus::Running, 1, Some(10))
    );
    assert!(
        s.finish(a.id, succeeded("{\"r\":1}"), &Progress::default(), 20)
            .unwrap()
    );
    assert!(
        !s.finish(a.id, succeeded("{\"r\":2}"), &Progress::default(), 21)
            .unwrap(),
        "a job ends once"
    );
    let done = s.get(a.id).unwrap().unwrap();
    assert_eq!(
        (done.status, done.finished_ms),
        (JobStatus::Succeeded, Some(20))
    );
    assert_eq!(s.result(a.id).unwrap().as_deref(), Some("{\"r\":1}"));
    assert_eq!(s.result(b.id).unwrap(), None);
    // A failure outside the simulation.
    started(&*s, &ib, 3);
    let e = JobError {
        code: "internal_error".into(),
        message: "disk".into(),
    };
    assert!(s.fail(b.id, &e, 30).unwrap());
    assert_eq!(s.get(b.id).unwrap().unwrap().error, Some(e.clone()));
    assert!(!s.fail(b.id, &e, 31).unwrap(), "ended already");
    assert_eq!(claim(&*s, "A", 40), None);
}

/// A lease that is not renewed expires and another instance takes the item over; a
/// renewed one does not.
fn lease_expiry_and_takeover(db: Db) {
    let s = db.store();
    let a = s.insert(&run_job(), 1).unwrap();
    let ia = claim(&*s, "A", 0).unwrap();
    started(&*s, &ia, 3);
    // Renewed at 800: alive until 1800.
    s.heartbeat("A", 800, LEASE, &[], &[]).unwrap();
    assert_eq!(claim(&*s, "B", 1500), None, "the lease is alive");
    assert_eq!(s.cluster(1500).unwrap().leases, 1);
    assert_eq!(s.cluster(1900).unwrap().expired, 1);
    let ib = claim(&*s, "B", 1900).unwrap();
    assert_eq!((ib.job, ib.attempts, ib.took_over), (a.id, 2, true));
    let rb = started(&*s, &ib, 3);
    assert_eq!((rb.status, rb.attempts), (JobStatus::Running, 2));
    // A's heartbeat no longer renews what B holds.
    s.heartbeat("A", 2000, 100_000, &[], &[]).unwrap();
    assert!(
        claim(&*s, "C", 3000).is_some(),
        "B's lease (until 2900) expired"
    );
}

/// The heartbeat records the progress of running jobs (a sweep's only forward) and
/// reports the state of followed jobs.
fn heartbeat_progress_and_states(db: Db) {
    let s = db.store();
    let a = s.insert(&sweep_job(3), 1).unwrap();
    let it = claim(&*s, "A", 0).unwrap();
    started(&*s, &it, 3);
    let p = |done: u32| Progress {
        runs_done: done,
        runs_total: 3,
        fraction: f64::from(done) / 3.0,
        ..Progress::default()
    };
    s.heartbeat("A", 10, LEASE, &[(a.id, p(2))], &[]).unwrap();
    s.heartbeat("B", 10, LEASE, &[(a.id, p(1))], &[]).unwrap();
    assert_eq!(
        s.get(a.id).unwrap().unwrap().progress,
        p(2),
        "never backwards"
    );
    let states = s.heartbeat("A", 20, LEASE, &[], &[a.id, 999_999]).unwrap();
    assert_eq!(states[0].status, Some(JobStatus::Running));
    assert!(!states[0].cancel_requested);
    assert_eq!(states[1].status, None, "gone");
}

/// Cancel: a queued job at once; a running one by a request every instance sees, and
/// that the store carries out itself when nobody holds the job any more.
fn cancel(db: Db) {
    let s = db.store();
    let a = s.insert(&run_job(), 1).unwrap();
    assert!(!s.request_cancel(a.id).unwrap(), "not running");
    assert!(s.cancel_queued(a.id, 5).unwrap());
    assert!(!s.cancel_queued(a.id, 6).unwrap());
    assert_eq!(s.get(a.id).unwrap().unwrap().status, JobStatus::Cancelled);
    assert_eq!(claim(&*s, "A", 7), None, "a cancelled job has no work");
    let b = s.insert(&sweep_job(2), 10).unwrap();
    let ib = claim(&*s, "A", 10).unwrap();
    started(&*s, &ib, 3);
    assert!(s.request_cancel(b.id).unwrap());
    assert_eq!(
        claim(&*s, "B", 10),
        None,
        "no new work of a job being cancelled"
    );
    let st = s.heartbeat("A", 20, LEASE, &[], &[b.id]).unwrap();
    assert!(st[0].cancel_requested && st[0].status == Some(JobStatus::Running));
    assert!(
        s.finish(b.id, Outcome::Cancelled, &Progress::default(), 30)
            .unwrap()
    );
    assert_eq!(s.get(b.id).unwrap().unwrap().status, JobStatus::Cancelled);
    // The instance running it died: the next heartbeat of any instance after the
    // lease ends it.
    let c = s.insert(&run_job(), 40).unwrap();
    let ic = claim(&*s, "A", 40).unwrap();
    started(&*s, &ic, 3);
    assert!(s.request_cancel(c.id).unwrap());
    s.heartbeat("B", 500, LEASE, &[], &[]).unwrap();
    assert_eq!(s.get(c.id).unwrap().unwrap().status, JobStatus::Running);
    s.heartbeat("B", 40 + LEASE + 1, LEASE, &[], &[]).unwrap();
    let c = s.get(c.id).unwrap().unwrap();
    assert_eq!(
        (c.status, c.finished_ms),
        (JobStatus::Cancelled, Some(40 + LEASE + 1))
    );
}

/// Delete: the job, its work and its rows.
fn delete(db: Db) {
    let s = db.store();
    let a = s.insert(&sweep_job(2), 1).unwrap();
    let it = claim(&*s, "A", 1).unwrap();
    started(&*s, &it, 3);
    assert_eq!(
        s.put_sweep_row(a.id, it.index, "r").unwrap(),
        RowStored::Done { done: 1 }
    );
    assert!(s.delete(a.id).unwrap());
    assert!(!s.delete(a.id).unwrap());
    assert!(s.get(a.id).unwrap().is_none());
    assert!(s.sweep_rows(a.id).unwrap().is_empty());
    assert_eq!(claim(&*s, "A", 2), None);
    assert_eq!(
        s.put_sweep_row(a.id, 1, "r").unwrap(),
        RowStored::NotRunning
    );
    assert_eq!(s.cluster(2).unwrap(), Default::default());
}

/// A sweep's runs are items of their own that several instances claim; each row is
/// written once; the last one is reported (its item stays leased until the end).
fn sweep_items_and_rows(db: Db) {
    let s = db.store();
    let a = s.insert(&sweep_job(3), 1).unwrap();
    let i0 = claim(&*s, "A", 1).unwrap();
    let i1 = claim(&*s, "B", 1).unwrap();
    let i2 = claim(&*s, "A", 1).unwrap();
    assert_eq!((i0.index, i1.index, i2.index), (0, 1, 2));
    assert_eq!(
        s.put_sweep_row(a.id, 0, "early").unwrap(),
        RowStored::NotRunning,
        "not started"
    );
    for it in [i0, i1, i2] {
        started(&*s, &it, 3);
    }
    assert_eq!(s.get(a.id).unwrap().unwrap().attempts, 1);
    assert_eq!(
        s.put_sweep_row(a.id, 2, "two").unwrap(),
        RowStored::Done { done: 1 }
    );
    assert_eq!(
        s.put_sweep_row(a.id, 0, "zero").unwrap(),
        RowStored::Done { done: 2 }
    );
    assert_eq!(
        s.put_sweep_row(a.id, 0, "again").unwrap(),
        RowStored::Done { done: 2 }
    );
    assert_eq!(s.put_sweep_row(a.id, 1, "one").unwrap(), RowStored::Last);
    assert_eq!(
        s.put_sweep_row(a.id, 1, "one'").unwrap(),
        RowStored::Last,
        "idempotent"
    );
    let rows = s.sweep_rows(a.id).unwrap();
    assert_eq!(
        rows,
        vec![(0, "zero".into()), (1, "one".into()), (2, "two".into())],
        "the first write of a row stays"
    );
    assert_eq!(
        s.cluster(1).unwrap().leases,
        1,
        "the last item is held until the end"
    );
    assert!(
        s.finish(a.id, succeeded("{}"), &Progress::default(), 5)
            .unwrap()
    );
    assert!(s.sweep_rows(a.id).unwrap().is_empty(), "dropped at the end");
    assert_eq!(s.cluster(5).unwrap(), Default::default());
}

/// `claim_more` takes up to `max` more claimable items of one job, lowest index first
/// (queued ones and ones whose lease expired, never another job's or a live lease);
/// `unclaim` makes an item claimable again with its start uncounted.
fn claim_more_and_unclaim(db: Db) {
    let s = db.store();
    let a = s.insert(&sweep_job(6), 1).unwrap();
    let b = s.insert(&sweep_job(2), 2).unwrap();
    let i0 = claim(&*s, "A", 10).unwrap();
    assert_eq!((i0.job, i0.index), (a.id, 0));
    let more = s.claim_more(a.id, "A", 10, LEASE, 2).unwrap();
    let idx: Vec<u32> = more.iter().map(|c| c.index).collect();
    assert_eq!(idx, [1, 2]);
    assert!(
        more.iter()
            .all(|c| c.job == a.id && c.attempts == 1 && !c.took_over)
    );
    for it in std::iter::once(&i0).chain(&more) {
        started(&*s, it, 3);
    }
    // B's batch: the rest of A's sweep, capped at `max`, never B's other job.
    let rest = s.claim_more(a.id, "B", 20, LEASE, 10).unwrap();
    assert_eq!(rest.iter().map(|c| c.index).collect::<Vec<_>>(), [3, 4, 5]);
    assert!(s.claim_more(a.id, "C", 20, LEASE, 4).unwrap().is_empty());
    assert_eq!(s.cluster(20).unwrap().leases, 6);
    // Given back before its start: claimable again, its claim not counted.
    s.unclaim(&rest[1], "B").unwrap();
    s.unclaim(&rest[2], "someone else").unwrap(); // not theirs: nothing changes
    assert_eq!(s.cluster(20).unwrap().leases, 5);
    let again = s.claim_more(a.id, "C", 30, LEASE, 4).unwrap();
    assert_eq!(again.len(), 1);
    assert_eq!((again[0].index, again[0].attempts), (4, 1));
    // Expired leases are taken over (A's, renewed last at 10: expired at 1010).
    s.heartbeat("B", 1000, LEASE, &[], &[]).unwrap();
    s.heartbeat("C", 1000, LEASE, &[], &[]).unwrap();
    let taken = s.claim_more(a.id, "D", 1500, LEASE, 8).unwrap();
    assert_eq!(taken.iter().map(|c| c.index).collect::<Vec<_>>(), [0, 1, 2]);
    assert!(taken.iter().all(|c| c.took_over && c.attempts == 2));
    // A job being cancelled gives nothing.
    let i_b = claim(&*s, "E", 1500).unwrap();
    assert_eq!(i_b.job, b.id);
    started(&*s, &i_b, 3);
    assert!(s.request_cancel(b.id).unwrap());
    assert!(s.claim_more(b.id, "E", 1500, LEASE, 4).unwrap().is_empty());
    assert_eq!(
        s.get(a.id).unwrap().unwrap().attempts,
        1,
        "no start counted twice"
    );
}

/// An item started `max_attempts` times, each cut short, ends the job failed.
fn attempts_are_capped(db: Db) {
    let s = db.store();
    let _a = s.insert(&run_job(), 1).unwrap();
    let mut now = 0;
    for attempt in 1..=2 {
        let it = claim(&*s, &format!("I{attempt}"), now).unwrap();
        assert_eq!(started(&*s, &it, 2).attempts, attempt);
        now += LEASE + 1; // the instance dies: its lease expires
    }
    let it = claim(&*s, "I3", now).unwrap();
    let Started::GaveUp(rec) = s.start(&it, now, 2).unwrap() else {
        panic!("started a third time");
    };
    assert_eq!((rec.status, rec.attempts), (JobStatus::Failed, 2));
    let e = rec.error.unwrap();
    assert_eq!(e.code, coopsim_server::store::GAVE_UP);
    assert!(e.message.starts_with("gave up after 2 attempts"), "{e:?}");
    assert_eq!(claim(&*s, "I4", now + 10 * LEASE), None, "no more work");
}

/// A shutdown gives its items back: queued again, for any instance.
fn release(db: Db) {
    let s = db.store();
    let a = s.insert(&sweep_job(2), 1).unwrap();
    let i0 = claim(&*s, "A", 1).unwrap();
    let i1 = claim(&*s, "B", 1).unwrap();
    started(&*s, &i0, 3);
    started(&*s, &i1, 3);
    s.release(&i0, "not the owner").unwrap();
    assert_eq!(
        claim(&*s, "C", 2),
        None,
        "only the owner gives an item back"
    );
    s.release(&i0, "A").unwrap();
    assert_eq!(
        s.get(a.id).unwrap().unwrap().status,
        JobStatus::Running,
        "B still runs"
    );
    s.release(&i1, "B").unwrap();
    let rec = s.get(a.id).unwrap().unwrap();
    assert_eq!((rec.status, rec.started_ms), (JobStatus::Queued, None));
    let again = claim(&*s, "C", 3).unwrap();
    assert_eq!((again.index, again.attempts), (0, 2));
}

/// Starts given back by a shutdown are not charged against `max_attempts`: after
/// three graceful stops the item still starts (it failed on `gave_up` before schema 3),
/// and a crash after them is charged again.
fn released_starts_are_not_charged(db: Db) {
    let s = db.store();
    let a = s.insert(&run_job(), 1).unwrap();
    for stop in 1..=3 {
        let it = claim(&*s, "A", stop).unwrap();
        assert_eq!((it.attempts, it.released), (stop as u32, stop as u32 - 1));
        started(&*s, &it, 2);
        s.release(&it, "A").unwrap();
    }
    let it = claim(&*s, "A", 10).unwrap();
    assert_eq!((it.attempts, it.charged_before()), (4, 0));
    let rec = started(&*s, &it, 2);
    assert_eq!((rec.status, rec.attempts), (JobStatus::Running, 4));
    // Two crashes (lost leases) after the stops: the third charged start gives up.
    let mut now = 10 + LEASE + 1;
    let it = claim(&*s, "B", now).unwrap();
    started(&*s, &it, 2);
    now += LEASE + 1;
    let it = claim(&*s, "C", now).unwrap();
    let Started::GaveUp(rec) = s.start(&it, now, 2).unwrap() else {
        panic!("a third charged start ran");
    };
    assert_eq!(rec.id, a.id);
    assert!(
        rec.error
            .unwrap()
            .message
            .starts_with("gave up after 2 attempts"),
        "two charged starts"
    );
}

/// After a crash (the store dropped with work leased) and a restart, the work runs
/// again: SQLite re-queues it at start (one instance), PostgreSQL once the dead
/// instance's lease has expired; finished results survive.
fn restart_recovery(db: Db, immediate: bool) {
    let s = db.store();
    let done = s.insert(&run_job(), 1).unwrap();
    let it = claim(&*s, "A", 1).unwrap();
    started(&*s, &it, 3);
    assert!(
        s.finish(done.id, succeeded("{\"ok\":1}"), &Progress::default(), 2)
            .unwrap()
    );
    let a = s.insert(&run_job(), 3).unwrap();
    let it = claim(&*s, "A", 3).unwrap();
    started(&*s, &it, 3);
    let b = s.insert(&run_job(), 4).unwrap();
    drop(s); // the process dies
    let s = db.store();
    assert_eq!(s.recover().unwrap(), if immediate { 2 } else { 1 });
    let now = if immediate { 5 } else { 3 + LEASE + 1 };
    let first = claim(&*s, "A2", now).unwrap();
    assert_eq!((first.job, first.attempts), (a.id, 2));
    assert_eq!(started(&*s, &first, 3).attempts, 2);
    assert_eq!(claim(&*s, "A2", now).unwrap().job, b.id);
    assert_eq!(s.result(done.id).unwrap().as_deref(), Some("{\"ok\":1}"));
}

/// Pruning removes the oldest finished jobs, never queued or running ones.
fn prune(db: Db) {
    let s = db.store();
    let a = s.insert(&run_job(), 1).unwrap();
    let b = s.insert(&run_job(), 2).unwrap();
    let c = s.insert(&run_job(), 3).unwrap();
    s.cancel_queued(a.id, 4).unwrap();
    s.cancel_queued(c.id, 4).unwrap();
    assert_eq!(s.prune(1).unwrap(), 2);
    assert!(s.get(b.id).unwrap().is_some());
    assert!(s.get(a.id).unwrap().is_none());
}

/// Instances claiming at once each get distinct items: every run of a sweep exactly
/// once.
fn concurrent_claims_take_each_item_once(db: Db) {
    let s = db.store();
    let a = s.insert(&sweep_job(64), 1).unwrap();
    let got: Vec<Vec<u32>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4)
            .map(|w| {
                let s = s.clone();
                scope.spawn(move || {
                    let mut mine = Vec::new();
                    while let Some(it) = s.claim(&format!("W{w}"), 10, 60_000).unwrap() {
                        assert_eq!(it.job, a.id);
                        mine.push(it.index);
                    }
                    mine
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let all: Vec<u32> = got.iter().flatten().copied().collect();
    let unique: BTreeSet<u32> = all.iter().copied().collect();
    assert_eq!(all.len(), 64, "{got:?}");
    assert_eq!(unique, (0..64).collect());
}

/// Rows any step of the PostgreSQL claim search may produce: it reads its item and stops.
const CLAIM_ROWS_MAX: u64 = 2;

/// The PostgreSQL claim search reads one item, not the whole queue: with 4096 queued
/// items of a fresh table (no statistics yet, as after a large sweep is submitted) no
/// step of its plan produces more than [`CLAIM_ROWS_MAX`] rows (`EXPLAIN ANALYZE`). The
/// search it replaced, one `state = 'queued' OR (...)` query joined to `jobs`, sorted
/// all 4096 (a Sort fed by 4096 rows), so a sweep's claims were quadratic.
#[test]
fn postgres_claim_reads_one_item_not_the_queue() {
    let url = common::pg::database();
    let s = PgStore::connect(&url, 2).unwrap();
    let a = s.insert(&sweep_job(4096), 1).unwrap();
    let rows = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let (client, conn) = tokio_postgres::connect(&url, tokio_postgres::NoTls)
                .await
                .unwrap();
            tokio::spawn(conn);
            // The simple protocol answers in text (the plan is `json`); now = 0.
            let sql = format!(
                "EXPLAIN (ANALYZE, FORMAT JSON) WITH {} SELECT job, idx FROM c",
                coopsim_server::store::PG_CLAIM_SEARCH.replace("$1", "0")
            );
            let text = client
                .simple_query(&sql)
                .await
                .unwrap()
                .into_iter()
                .find_map(|m| match m {
                    tokio_postgres::SimpleQueryMessage::Row(r) => r.get(0).map(str::to_owned),
                    _ => None,
                })
                .unwrap();
            let plan: serde_json::Value = serde_json::from_str(&text).unwrap();
            // Every node's actual rows per loop, walking the plan tree.
            fn most(node: &serde_json::Value) -> u64 {
                let own = node["Actual Rows"].as_u64().unwrap_or(0);
                node["Plans"]
                    .as_array()
                    .map_or(0, |ps| ps.iter().map(most).max().unwrap_or(0))
                    .max(own)
            }
            most(&plan[0]["Plan"])
        })
    })
    .join()
    .unwrap();
    assert!(rows <= CLAIM_ROWS_MAX, "a plan step produced {rows} rows");
    let first = claim(&s, "A", 1).unwrap();
    assert_eq!((first.job, first.index), (a.id, 0));
}

macro_rules! both {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(#[test] fn $name() { super::$name(super::sqlite()) })*
            #[test] fn restart_recovery() { super::restart_recovery(super::sqlite(), true) }
        }
        mod postgres {
            $(#[test] fn $name() { super::$name(super::postgres()) })*
            #[test] fn restart_recovery() { super::restart_recovery(super::postgres(), false) }
        }
    };
}

both!(
    submit_get_list,
    claim_start_finish,
    lease_expiry_and_takeover,
    heartbeat_progress_and_states,
    cancel,
    delete,
    sweep_items_and_rows,
    claim_more_and_unclaim,
    attempts_are_capped,
    released_starts_are_not_charged,
    release,
    prune,
    concurrent_claims_take_each_item_once,
);
