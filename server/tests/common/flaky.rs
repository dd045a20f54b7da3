//! A store that fails on demand: the real SQLite file behind switches that make its
//! calls fail as a full or broken disk would.

use coopsim_api::{JobError, JobStatus, Progress};
use coopsim_server::store::{
    Claimed, ClusterCounts, JobRecord, JobState, JobStore, NewJob, Outcome, RowStored, SqliteStore,
    Started, StoreError, StoreResult,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::SeqCst};

/// The SQLite store, with switches that make calls fail as a full disk would.
pub struct Flaky {
    inner: SqliteStore,
    /// `start` fails (after the claim: the job is known, and the failure is its own).
    pub start: AtomicBool,
    /// `finish` with a result fails (a result larger than the store takes).
    pub results: AtomicBool,
    /// `unclaim` fails (a batch cannot give a run back).
    pub unclaim: AtomicBool,
    /// Every write fails.
    pub writes: AtomicBool,
    /// Every call fails.
    pub all: AtomicBool,
}

impl Flaky {
    pub fn open(path: &std::path::Path) -> Arc<Flaky> {
        Arc::new(Flaky {
            inner: SqliteStore::open(path).unwrap(),
            start: AtomicBool::new(false),
            results: AtomicBool::new(false),
            unclaim: AtomicBool::new(false),
            writes: AtomicBool::new(false),
            all: AtomicBool::new(false),
        })
    }
    fn check(&self, write: bool) -> StoreResult<()> {
        if self.all.load(SeqCst) || (write && self.writes.load(SeqCst)) {
            return Err(StoreError::permanent("disk I/O error (test)"));
        }
        Ok(())
    }
}

impl JobStore for Flaky {
    fn insert(&self, job: &NewJob, now_ms: i64) -> StoreResult<JobRecord> {
        self.check(true)?;
        self.inner.insert(job, now_ms)
    }
    fn get(&self, id: u64) -> StoreResult<Option<JobRecord>> {
        self.check(false)?;
        self.inner.get(id)
    }
    fn list(
        &self,
        status: Option<JobStatus>,
        limit: u32,
        offset: u64,
    ) -> StoreResult<(Vec<JobRecord>, u64)> {
        self.check(false)?;
        self.inner.list(status, limit, offset)
    }
    fn claim(&self, owner: &str, now_ms: i64, lease_ms: i64) -> StoreResult<Option<Claimed>> {
        // The lease itself is not a job's write: a failing disk shows at the start.
        self.check(false)?;
        self.inner.claim(owner, now_ms, lease_ms)
    }
    fn claim_more(
        &self,
        job: u64,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
        max: u32,
    ) -> StoreResult<Vec<Claimed>> {
        self.check(false)?;
        self.inner.claim_more(job, owner, now_ms, lease_ms, max)
    }
    fn unclaim(&self, item: &Claimed, owner: &str) -> StoreResult<()> {
        self.check(true)?;
        if self.unclaim.load(SeqCst) {
            return Err(StoreError::permanent("database is locked (test)"));
        }
        self.inner.unclaim(item, owner)
    }
    fn start(&self, item: &Claimed, now_ms: i64, max_attempts: u32) -> StoreResult<Started> {
        self.check(true)?;
        if self.start.load(SeqCst) {
            return Err(StoreError::permanent("database is locked (test)"));
        }
        self.inner.start(item, now_ms, max_attempts)
    }
    fn heartbeat(
        &self,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
        progress: &[(u64, Progress)],
        follow: &[u64],
    ) -> StoreResult<Vec<JobState>> {
        self.check(true)?;
        self.inner
            .heartbeat(owner, now_ms, lease_ms, progress, follow)
    }
    fn finish(&self, id: u64, o: Outcome, p: &Progress, now_ms: i64) -> StoreResult<bool> {
        self.check(true)?;
        if matches!(o, Outcome::Succeeded { .. }) && self.results.load(SeqCst) {
            return Err(StoreError::permanent("string or blob too big (test)"));
        }
        self.inner.finish(id, o, p, now_ms)
    }
    fn fail(&self, id: u64, error: &JobError, now_ms: i64) -> StoreResult<bool> {
        self.check(true)?;
        self.inner.fail(id, error, now_ms)
    }
    fn cancel_queued(&self, id: u64, now_ms: i64) -> StoreResult<bool> {
        self.check(true)?;
        self.inner.cancel_queued(id, now_ms)
    }
    fn request_cancel(&self, id: u64) -> StoreResult<bool> {
        self.check(true)?;
        self.inner.request_cancel(id)
    }
    fn release(&self, item: &Claimed, owner: &str) -> StoreResult<()> {
        self.check(true)?;
        self.inner.release(item, owner)
    }
    fn recover(&self) -> StoreResult<u64> {
        self.check(true)?;
        self.inner.recover()
    }
    fn result(&self, id: u64) -> StoreResult<Option<String>> {
        self.check(false)?;
        self.inner.result(id)
    }
    fn put_sweep_row(&self, job: u64, index: u32, row: &str) -> StoreResult<RowStored> {
        self.check(true)?;
        self.inner.put_sweep_row(job, index, row)
    }
    fn sweep_rows(&self, job: u64) -> StoreResult<Vec<(u32, String)>> {
        self.check(false)?;
        self.inner.sweep_rows(job)
    }
    fn delete(&self, id: u64) -> StoreResult<bool> {
        self.check(true)?;
        self.inner.delete(id)
    }
    fn counts(&self) -> StoreResult<Vec<(JobStatus, u64)>> {
        self.check(false)?;
        self.inner.counts()
    }
    fn cluster(&self, now_ms: i64) -> StoreResult<ClusterCounts> {
        self.check(false)?;
        self.inner.cluster(now_ms)
    }
    fn describe(&self) -> StoreResult<serde_json::Value> {
        self.check(false)?;
        self.inner.describe()
    }
    fn prune(&self, keep: u64) -> StoreResult<u64> {
        self.check(true)?;
        self.inner.prune(keep)
    }
}
