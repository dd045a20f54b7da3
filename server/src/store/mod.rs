//! Persistence and coordination of jobs behind one trait, with two implementations: the
//! embedded SQLite file ([`SqliteStore`], the default, one instance) and PostgreSQL
//! ([`PgStore`], several `coopsim serve` instances sharing one database).
//!
//! The store is the only coordination point between instances. A job is split into
//! **work items** (one for a single run, one per run for a sweep) that any instance may
//! lease ([`JobStore::claim`]: the oldest queued item, or one whose lease expired, with
//! `FOR UPDATE SKIP LOCKED` on PostgreSQL), keeps alive by a heartbeat
//! ([`JobStore::heartbeat`]) and ends by storing the run's row or the job's result. A
//! lease names its owner (an instance id) and an expiry: an instance that dies loses its
//! leases when they expire and another one takes the work over. Cancel requests,
//! progress and the attempt count live in the jobs table, so any instance answers for
//! any job. Every run row of a sweep is written once (keyed by job and run index).
//!
//! The trait is synchronous; the service calls it from blocking threads only, never on
//! the async executor.

mod postgres;
pub mod retry;
mod sqlite;

pub use postgres::{CLAIM_SEARCH as PG_CLAIM_SEARCH, PgStore};
pub use sqlite::SqliteStore;

use coopsim_api::{JobError, JobKind, JobStatus, Progress};
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;

/// A storage failure (I/O, a corrupt file, a full disk, the database unreachable).
/// Reported as 503; a [`Fault::Unavailable`] or [`Fault::Full`] one is retried first
/// ([`retry`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreError {
    pub message: String,
    pub fault: Fault,
}

/// Whether a store call that failed may succeed when tried again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The database cannot answer now and will later: the connection was lost or
    /// refused, the pool timed out, a serialisation failure or deadlock, an
    /// administrator's shutdown, a database still starting, read-only after a failover,
    /// SQLite busy or locked. Nothing of the call was kept (a transaction that did not
    /// commit), or it is idempotent to repeat.
    Unavailable,
    /// The disk (or the database's size limit) is full: writes fail until space
    /// returns; reads go on.
    Full,
    /// Trying again gives the same error (a corrupt file, a value the store refuses,
    /// a bug): the job that needs the call ends `failed`.
    Permanent,
}

impl StoreError {
    /// A failure that trying again does not cure.
    pub fn permanent(message: impl Into<String>) -> StoreError {
        StoreError {
            message: message.into(),
            fault: Fault::Permanent,
        }
    }
    /// A failure that passes (see [`Fault::Unavailable`]).
    pub fn unavailable(message: impl Into<String>) -> StoreError {
        StoreError {
            message: message.into(),
            fault: Fault::Unavailable,
        }
    }
    /// Whether the call may succeed when tried again ([`Fault::Unavailable`] or
    /// [`Fault::Full`]).
    pub fn is_transient(&self) -> bool {
        self.fault != Fault::Permanent
    }
    /// The same fault with `context` before the message.
    pub fn context(self, context: impl std::fmt::Display) -> StoreError {
        StoreError {
            message: format!("{context}: {}", self.message),
            fault: self.fault,
        }
    }
}

impl std::fmt::Display for StoreError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "job store: {}", self.message)?;
        if self.fault == Fault::Permanent {
            write!(f, " (a permanent error)")?;
        }
        Ok(())
    }
}

impl std::error::Error for StoreError {}

pub type StoreResult<T> = Result<T, StoreError>;

/// A job to insert.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub kind: JobKind,
    pub label: Option<String>,
    pub name: Option<String>,
    /// The resolved job specification (JSON): what a worker runs, also after a restart.
    pub spec: String,
    /// Progress at submission (runs and simulated duration in all). A sweep gets one
    /// work item per run (`runs_total`), a single run one.
    pub progress: Progress,
}

impl NewJob {
    /// Work items of the job.
    pub fn items(&self) -> u32 {
        match self.kind {
            JobKind::Sweep => self.progress.runs_total.max(1),
            // A class job's students run on the instance that holds its one item.
            JobKind::Run | JobKind::Class => 1,
        }
    }
}

/// A stored job, without its (possibly large) spec and result: what the status routes
/// read (the spec is read only to start the job, [`Started::Running`]).
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    pub id: u64,
    pub kind: JobKind,
    pub status: JobStatus,
    pub label: Option<String>,
    pub name: Option<String>,
    pub created_ms: i64,
    pub started_ms: Option<i64>,
    pub finished_ms: Option<i64>,
    /// Starts of the job: the most starts of any of its work items.
    pub attempts: u32,
    pub error: Option<JobError>,
    /// Progress as last recorded (by the heartbeat of the instances running it).
    pub progress: Progress,
}

/// How a running job ended.
#[derive(Debug, Clone)]
pub enum Outcome {
    Succeeded { result: String },
    Failed { error: JobError },
    Cancelled,
}

impl Outcome {
    /// The terminal status this outcome records.
    pub fn status(&self) -> JobStatus {
        match self {
            Outcome::Succeeded { .. } => JobStatus::Succeeded,
            Outcome::Failed { .. } => JobStatus::Failed,
            Outcome::Cancelled => JobStatus::Cancelled,
        }
    }
}

/// A work item leased by [`JobStore::claim`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Claimed {
    pub job: u64,
    /// Run index (0 for a single run).
    pub index: u32,
    /// Starts of this item, this one included.
    pub attempts: u32,
    /// Of the earlier starts, those a shutdown gave back ([`JobStore::release`]): they
    /// are not charged against `max_attempts` (a rolling restart of the instances must
    /// not fail a long job; only crashes and lost leases can point at the job itself).
    pub released: u32,
    /// The item was leased by another instance whose lease had expired.
    pub took_over: bool,
}

impl Claimed {
    /// Earlier starts of the item charged against `max_attempts`: those cut short by a
    /// crash or an expired lease (every start before this one but the released ones).
    pub fn charged_before(&self) -> i64 {
        i64::from(self.attempts) - 1 - i64::from(self.released)
    }
}

/// The columns of a [`JobRecord`], in the order both stores' row readers take them.
macro_rules! record_columns {
    () => {
        "id, kind, status, label, name, created_ms, started_ms, finished_ms, attempts, error_code, error_msg, progress"
    };
}
pub(crate) use record_columns;

/// The column counting an item's starts given back by a shutdown (SQLite schema
/// version 3, PostgreSQL version 2: the same column in both).
macro_rules! released_column {
    () => {
        "ALTER TABLE work_items ADD COLUMN released INTEGER NOT NULL DEFAULT 0;"
    };
}
pub(crate) use released_column;

/// What [`JobStore::start`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Started {
    /// The job is `running` (it was queued, or another item of it runs already); the
    /// record has the new attempt count, `spec` is the job's spec as submitted.
    Running { record: JobRecord, spec: String },
    /// The item had been started `max_attempts` times already, each attempt cut short (a
    /// crash or an expired lease; starts given back by a shutdown are not counted)
    /// before it ended: the job ended `failed` instead.
    GaveUp(JobRecord),
    /// The job has ended or is gone (cancelled or deleted meanwhile).
    NotQueued,
}

/// What [`JobStore::put_sweep_row`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowStored {
    /// The job is not running (cancelled, deleted, ended): nothing was kept.
    NotRunning,
    /// Kept; the item is done and `done` of the sweep's items are.
    Done { done: u32 },
    /// Kept, and every other item is done: the caller assembles the result and
    /// finishes the job (its item stays leased until then, so that a crash in between
    /// leaves it to another instance).
    Last,
}

/// What the heartbeat learnt of a job the instance follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JobState {
    pub id: u64,
    /// `None`: the job was deleted.
    pub status: Option<JobStatus>,
    pub cancel_requested: bool,
}

/// Cluster-wide figures for `/metrics`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClusterCounts {
    /// Work items waiting for an instance.
    pub items_queued: u64,
    /// Work items leased (by any instance) with a live lease.
    pub leases: u64,
    /// Work items whose lease expired and that nobody has taken over yet.
    pub expired: u64,
}

/// Error code of a job that was started too often without ending.
pub const GAVE_UP: &str = "gave_up";

/// The message of a job given up after `attempts` starts.
pub fn gave_up_message(attempts: i64) -> String {
    let (noun, times) = if attempts == 1 {
        ("attempt", "once")
    } else {
        ("attempts", "that many times")
    };
    format!(
        "gave up after {attempts} {noun}: the job was started {times} and every attempt was cut short (the server crashed or lost its lease) before it ended"
    )
}

/// A store read as a future (see [`JobStore::async_reader`]).
pub type ReadFuture<'a, T> = Pin<Box<dyn Future<Output = StoreResult<T>> + Send + 'a>>;

/// Reads that an async driver answers on the caller's runtime, without a blocking
/// thread (PostgreSQL); the same answers as the [`JobStore`] methods of the same names.
pub trait AsyncReader: Send + Sync + 'static {
    fn get(&self, id: u64) -> ReadFuture<'_, Option<JobRecord>>;
}

/// Job persistence and coordination.
pub trait JobStore: Send + Sync + 'static {
    /// The status reads on the caller's async runtime, where the driver is async
    /// (PostgreSQL: a status read is then one pool checkout and one round trip, with no
    /// blocking thread and no second runtime in between). None (SQLite, whose driver
    /// blocks): the caller runs the [`JobStore`] method on a blocking thread.
    fn async_reader(&self) -> Option<Arc<dyn AsyncReader>> {
        None
    }
    /// Inserts a `queued` job with its work items and wakes idle instances.
    fn insert(&self, job: &NewJob, now_ms: i64) -> StoreResult<JobRecord>;
    fn get(&self, id: u64) -> StoreResult<Option<JobRecord>>;
    /// Newest first, with the total matching the filter.
    fn list(
        &self,
        status: Option<JobStatus>,
        limit: u32,
        offset: u64,
    ) -> StoreResult<(Vec<JobRecord>, u64)>;
    /// Leases for `owner` until `now_ms + lease_ms` the oldest work item that is queued
    /// or whose lease has expired, of a job that has not ended and is not being
    /// cancelled (its start count + 1). None when there is no such item.
    fn claim(&self, owner: &str, now_ms: i64, lease_ms: i64) -> StoreResult<Option<Claimed>>;
    /// [`JobStore::claim`] within one job: up to `max` more of its claimable items,
    /// lowest index first (a worker runs a batch of a sweep's runs in SIMD lanes).
    fn claim_more(
        &self,
        job: u64,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
        max: u32,
    ) -> StoreResult<Vec<Claimed>>;
    /// Undoes the claim of an item whose run did not begin (a batch gives back the runs
    /// that cannot share its lanes): the item is `queued` again and its claim is not
    /// counted as a start. The job is left as it is: it is `running` (the batch's own
    /// run holds it), and its attempts, the most of its items' starts, may already count
    /// the claim undone (they count it again when the item runs).
    fn unclaim(&self, item: &Claimed, owner: &str) -> StoreResult<()>;
    /// After a claim: the job `queued | running -> running` (attempts: the most of its
    /// items) while the item has been started at most `max_attempts` times; else the
    /// job `-> failed` ("gave up after N attempts").
    fn start(&self, item: &Claimed, now_ms: i64, max_attempts: u32) -> StoreResult<Started>;
    /// Renews every lease `owner` holds, records the progress of the running jobs
    /// listed (a sweep's only forward: never fewer finished runs than recorded), ends
    /// `cancelled` the jobs being cancelled that nobody holds any more, and returns the
    /// state of the jobs `follow`ed.
    fn heartbeat(
        &self,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
        progress: &[(u64, Progress)],
        follow: &[u64],
    ) -> StoreResult<Vec<JobState>>;
    /// `running -> succeeded | failed | cancelled`, dropping the work items and a
    /// sweep's run rows (the result holds them now). False when the job is gone or not
    /// running.
    fn finish(
        &self,
        id: u64,
        outcome: Outcome,
        progress: &Progress,
        now_ms: i64,
    ) -> StoreResult<bool>;
    /// `queued | running -> failed` with `error`: a failure outside the simulation (the
    /// job could not start, its result could not be stored). False when the job is gone
    /// or has ended.
    fn fail(&self, id: u64, error: &JobError, now_ms: i64) -> StoreResult<bool>;
    /// `queued -> cancelled`. False when the job is not queued.
    fn cancel_queued(&self, id: u64, now_ms: i64) -> StoreResult<bool>;
    /// Asks the instances running the job to stop it (they see it at their next
    /// heartbeat). False when the job is not running.
    fn request_cancel(&self, id: u64) -> StoreResult<bool>;
    /// Gives a leased item back (a shutdown interrupted it: it runs again, on any
    /// instance); the job is `queued` again when no other item of it is leased.
    fn release(&self, item: &Claimed, owner: &str) -> StoreResult<()>;
    /// At start-up. SQLite (one instance by design): every lease is dropped and every
    /// `running` job is `queued` again (interrupted by a crash). PostgreSQL: nothing
    /// (other instances may be running; dead ones' leases expire). Returns the number
    /// of queued jobs.
    fn recover(&self) -> StoreResult<u64>;
    fn result(&self, id: u64) -> StoreResult<Option<String>>;
    /// Records the row (JSON) of run `index` of the running sweep `job` and marks its
    /// item done. Idempotent: the first write of a (job, index) stays, a repeated one (a
    /// re-run after a lease expiry, another instance) changes nothing.
    fn put_sweep_row(&self, job: u64, index: u32, row: &str) -> StoreResult<RowStored>;
    /// The stored rows of a sweep, by index.
    fn sweep_rows(&self, job: u64) -> StoreResult<Vec<(u32, String)>>;
    fn delete(&self, id: u64) -> StoreResult<bool>;
    fn counts(&self) -> StoreResult<Vec<(JobStatus, u64)>>;
    /// Work items queued, leased and with an expired lease, over all instances.
    fn cluster(&self, now_ms: i64) -> StoreResult<ClusterCounts>;
    /// Deletes the oldest finished jobs until at most `keep` jobs are stored; returns how
    /// many were deleted.
    fn prune(&self, keep: u64) -> StoreResult<u64>;
    /// Woken when another instance queued work (PostgreSQL `LISTEN`); None when only
    /// this process submits (SQLite).
    fn wakeups(&self) -> Option<Arc<tokio::sync::Notify>> {
        None
    }
    /// What `/healthz` shows of the database (`sqlite` or `postgres`, and its version).
    fn describe(&self) -> StoreResult<serde_json::Value>;
}

/// Queued jobs, from [`JobStore::counts`].
pub fn queued(counts: &[(JobStatus, u64)]) -> u64 {
    counts
        .iter()
        .find(|(s, _)| *s == JobStatus::Queued)
        .map_or(0, |(_, n)| *n)
}
