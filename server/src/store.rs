//! Persistence of jobs behind a trait, with the embedded SQLite implementation.
//!
//! The trait is synchronous (the SQLite driver is); the service calls it from blocking
//! threads only, never on the async executor. A shared-queue store (PostgreSQL, several
//! server instances) implements the same trait without touching the handlers: `start`
//! claims a job atomically (a conditional UPDATE), and the runs of a sweep are rows of
//! their own, keyed by (job, index) and written idempotently ([`JobStore::put_sweep_row`]),
//! so that instances can share one sweep and a re-run after a crash runs only the
//! missing runs.

use coopsim_api::{JobError, JobKind, JobStatus, Progress};
use rusqlite::{Connection, OptionalExtension, params};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// A storage failure (I/O, a corrupt file, a full disk). Reported as 503.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreError(pub String);

impl std::fmt::Display for StoreError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "job store: {}", self.0)
    }
}

impl std::error::Error for StoreError {}

impl From<rusqlite::Error> for StoreError {
    fn from(e: rusqlite::Error) -> Self {
        StoreError(e.to_string())
    }
}

pub type StoreResult<T> = Result<T, StoreError>;

/// A job to insert.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub kind: JobKind,
    pub label: Option<String>,
    pub name: Option<String>,
    /// The resolved job specification (JSON): what a worker runs, also after a restart.
    pub spec: String,
    /// Progress at submission (runs and simulated duration in all).
    pub progress: Progress,
}

/// A stored job, without its (possibly large) result.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    pub id: u64,
    pub kind: JobKind,
    pub status: JobStatus,
    pub label: Option<String>,
    pub name: Option<String>,
    pub spec: String,
    pub created_ms: i64,
    pub started_ms: Option<i64>,
    pub finished_ms: Option<i64>,
    pub attempts: u32,
    pub error: Option<JobError>,
    /// Progress as of the last status change.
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

/// What [`JobStore::start`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Started {
    /// `queued -> running`; the record has the new attempt count.
    Running(JobRecord),
    /// The job had been started `max_attempts` times already, each attempt cut short (a
    /// crash or a shutdown) before it ended: it ended `failed` instead.
    GaveUp(JobRecord),
    /// The job is not queued (cancelled or deleted meanwhile, or claimed elsewhere).
    NotQueued,
}

/// Error code of a job that was started too often without ending.
pub const GAVE_UP: &str = "gave_up";

/// Job persistence.
pub trait JobStore: Send + Sync + 'static {
    fn insert(&self, job: &NewJob, now_ms: i64) -> StoreResult<JobRecord>;
    fn get(&self, id: u64) -> StoreResult<Option<JobRecord>>;
    /// Newest first, with the total matching the filter.
    fn list(
        &self,
        status: Option<JobStatus>,
        limit: u32,
        offset: u64,
    ) -> StoreResult<(Vec<JobRecord>, u64)>;
    /// `queued -> running` (attempts + 1) while the job has been started fewer than
    /// `max_attempts` times; else `queued -> failed` ("gave up after N attempts").
    fn start(&self, id: u64, now_ms: i64, max_attempts: u32) -> StoreResult<Started>;
    /// `running -> succeeded | failed | cancelled`, dropping a sweep's run rows (the
    /// result holds them now). False when the job is gone or not running.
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
    /// `running -> queued` (a shutdown interrupted it: it runs again, a sweep from its
    /// stored rows on).
    fn requeue(&self, id: u64) -> StoreResult<()>;
    /// At start-up: every `running` job (interrupted by a crash) back to `queued`; returns
    /// all queued jobs, oldest first.
    fn recover(&self) -> StoreResult<Vec<u64>>;
    fn result(&self, id: u64) -> StoreResult<Option<String>>;
    /// Records the row (JSON) of run `index` of the running sweep `job`. Idempotent: the
    /// first write of a (job, index) stays, a repeated one (a re-run after a crash,
    /// another instance) changes nothing. False when the job is not running (cancelled
    /// or deleted meanwhile): then nothing is kept.
    fn put_sweep_row(&self, job: u64, index: u32, row: &str) -> StoreResult<bool>;
    /// The stored rows of a sweep, by index.
    fn sweep_rows(&self, job: u64) -> StoreResult<Vec<(u32, String)>>;
    fn delete(&self, id: u64) -> StoreResult<bool>;
    fn counts(&self) -> StoreResult<Vec<(JobStatus, u64)>>;
    /// Deletes the oldest finished jobs until at most `keep` jobs are stored; returns how
    /// many were deleted.
    fn prune(&self, keep: u64) -> StoreResult<u64>;
}

/// The embedded SQLite store (WAL journal, full sync: a crash or kill -9 loses no
/// acknowledged write and never corrupts the file). One writer connection; readers
/// come from a pool (WAL readers block neither each other nor the writer), so a status
/// read never waits behind a large result being read.
pub struct SqliteStore {
    path: PathBuf,
    writer: Mutex<Connection>,
    readers: Mutex<Vec<Connection>>,
}

/// Idle reader connections kept open.
const READERS_KEPT: usize = 8;

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS jobs (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    kind        TEXT NOT NULL,
    status      TEXT NOT NULL,
    label       TEXT,
    name        TEXT,
    spec        TEXT NOT NULL,
    created_ms  INTEGER NOT NULL,
    started_ms  INTEGER,
    finished_ms INTEGER,
    attempts    INTEGER NOT NULL DEFAULT 0,
    error_code  TEXT,
    error_msg   TEXT,
    progress    TEXT NOT NULL,
    result      TEXT
);
CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs (status, id);
CREATE TABLE IF NOT EXISTS sweep_rows (
    job  INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    idx  INTEGER NOT NULL,
    row  TEXT NOT NULL,
    PRIMARY KEY (job, idx)
) WITHOUT ROWID;
";

const COLUMNS: &str = "id, kind, status, label, name, spec, created_ms, started_ms, finished_ms, attempts, error_code, error_msg, progress";

fn open(path: &Path) -> StoreResult<Connection> {
    let c = Connection::open(path)?;
    c.busy_timeout(std::time::Duration::from_secs(5))?;
    c.pragma_update(None, "journal_mode", "WAL")?;
    c.pragma_update(None, "synchronous", "FULL")?;
    c.pragma_update(None, "foreign_keys", "ON")?;
    Ok(c)
}

fn row_to_record(r: &rusqlite::Row) -> rusqlite::Result<JobRecord> {
    let kind: String = r.get(1)?;
    let status: String = r.get(2)?;
    let code: Option<String> = r.get(10)?;
    let msg: Option<String> = r.get(11)?;
    let progress: String = r.get(12)?;
    let bad = |what: &str, v: &str| {
        rusqlite::Error::FromSqlConversionFailure(
            0,
            rusqlite::types::Type::Text,
            format!("bad {what} {v:?} in the job table").into(),
        )
    };
    Ok(JobRecord {
        id: r.get::<_, i64>(0)? as u64,
        kind: JobKind::parse(&kind).ok_or_else(|| bad("kind", &kind))?,
        status: JobStatus::parse(&status).ok_or_else(|| bad("status", &status))?,
        label: r.get(3)?,
        name: r.get(4)?,
        spec: r.get(5)?,
        created_ms: r.get(6)?,
        started_ms: r.get(7)?,
        finished_ms: r.get(8)?,
        attempts: u32::try_from(r.get::<_, i64>(9)?).unwrap_or(u32::MAX),
        error: code.map(|code| JobError {
            code,
            message: msg.unwrap_or_default(),
        }),
        progress: serde_json::from_str(&progress).map_err(|_| bad("progress", &progress))?,
    })
}

/// Ids are positive and at most `i64::MAX` (SQLite's integer key); others match nothing.
fn key(id: u64) -> i64 {
    i64::try_from(id).unwrap_or(-1)
}

impl SqliteStore {
    /// Opens (creating if needed) the database file.
    pub fn open(path: &Path) -> StoreResult<SqliteStore> {
        let writer = open(path)?;
        writer.execute_batch(SCHEMA)?;
        let reader = open(path)?;
        Ok(SqliteStore {
            path: path.to_path_buf(),
            writer: Mutex::new(writer),
            readers: Mutex::new(vec![reader]),
        })
    }

    fn w(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.writer.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Runs `f` on a reader connection of its own (an idle one from the pool, or a new
    /// one): concurrent reads never wait for each other.
    fn read<T>(&self, f: impl FnOnce(&Connection) -> StoreResult<T>) -> StoreResult<T> {
        let idle = self.readers.lock().unwrap_or_else(|p| p.into_inner()).pop();
        let c = match idle {
            Some(c) => c,
            None => open(&self.path)?,
        };
        let out = f(&c);
        let mut pool = self.readers.lock().unwrap_or_else(|p| p.into_inner());
        if pool.len() < READERS_KEPT {
            pool.push(c);
        }
        out
    }

    fn get_with(c: &Connection, id: u64) -> StoreResult<Option<JobRecord>> {
        Ok(c.query_row(
            &format!("SELECT {COLUMNS} FROM jobs WHERE id = ?1"),
            params![key(id)],
            row_to_record,
        )
        .optional()?)
    }
}

fn progress_json(p: &Progress) -> StoreResult<String> {
    serde_json::to_string(p).map_err(|e| StoreError(format!("progress: {e}")))
}

impl JobStore for SqliteStore {
    fn insert(&self, job: &NewJob, now_ms: i64) -> StoreResult<JobRecord> {
        let progress = progress_json(&job.progress)?;
        let c = self.w();
        c.execute(
            "INSERT INTO jobs (kind, status, label, name, spec, created_ms, progress) VALUES (?1, 'queued', ?2, ?3, ?4, ?5, ?6)",
            params![job.kind.as_str(), job.label, job.name, job.spec, now_ms, progress],
        )?;
        let id = c.last_insert_rowid() as u64;
        Self::get_with(&c, id)?.ok_or_else(|| StoreError("inserted job vanished".into()))
    }

    fn get(&self, id: u64) -> StoreResult<Option<JobRecord>> {
        self.read(|c| Self::get_with(c, id))
    }

    fn list(
        &self,
        status: Option<JobStatus>,
        limit: u32,
        offset: u64,
    ) -> StoreResult<(Vec<JobRecord>, u64)> {
        self.read(|c| {
            let filter = status.map(|s| s.as_str()).unwrap_or("");
            let cond = "(?1 = '' OR status = ?1)";
            let total: i64 = c.query_row(
                &format!("SELECT COUNT(*) FROM jobs WHERE {cond}"),
                params![filter],
                |r| r.get(0),
            )?;
            let mut stmt = c.prepare_cached(&format!(
                "SELECT {COLUMNS} FROM jobs WHERE {cond} ORDER BY id DESC LIMIT ?2 OFFSET ?3"
            ))?;
            let offset = i64::try_from(offset).unwrap_or(i64::MAX);
            let rows = stmt
                .query_map(params![filter, i64::from(limit), offset], row_to_record)?
                .collect::<Result<Vec<_>, _>>()?;
            Ok((rows, total as u64))
        })
    }

    fn start(&self, id: u64, now_ms: i64, max_attempts: u32) -> StoreResult<Started> {
        let mut c = self.w();
        let tx = c.transaction()?;
        let found: Option<(String, i64)> = tx
            .query_row(
                "SELECT status, attempts FROM jobs WHERE id = ?1",
                params![key(id)],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()?;
        let started = match found {
            Some((status, attempts)) if status == JobStatus::Queued.as_str() => {
                if attempts < i64::from(max_attempts) {
                    tx.execute(
                        "UPDATE jobs SET status = 'running', started_ms = ?2, attempts = attempts + 1 WHERE id = ?1",
                        params![key(id), now_ms],
                    )?;
                    Some(true)
                } else {
                    let (noun, times) = if attempts == 1 {
                        ("attempt", "once")
                    } else {
                        ("attempts", "that many times")
                    };
                    let why = format!(
                        "gave up after {attempts} {noun}: the job was started {times} and every attempt was cut short (the server stopped or crashed) before it ended"
                    );
                    tx.execute(
                        "UPDATE jobs SET status = 'failed', finished_ms = ?2, error_code = ?3, error_msg = ?4 WHERE id = ?1",
                        params![key(id), now_ms, GAVE_UP, why],
                    )?;
                    tx.execute("DELETE FROM sweep_rows WHERE job = ?1", params![key(id)])?;
                    Some(false)
                }
            }
            _ => None,
        };
        let rec = Self::get_with(&tx, id)?;
        tx.commit()?;
        Ok(match (started, rec) {
            (Some(true), Some(rec)) => Started::Running(rec),
            (Some(false), Some(rec)) => Started::GaveUp(rec),
            _ => Started::NotQueued,
        })
    }

    fn finish(
        &self,
        id: u64,
        outcome: Outcome,
        progress: &Progress,
        now_ms: i64,
    ) -> StoreResult<bool> {
        let status = outcome.status().as_str();
        let (result, code, msg) = match outcome {
            Outcome::Succeeded { result } => (Some(result), None, None),
            Outcome::Failed { error } => (None, Some(error.code), Some(error.message)),
            Outcome::Cancelled => (None, None, None),
        };
        let progress = progress_json(progress)?;
        let mut c = self.w();
        let tx = c.transaction()?;
        let n = tx.execute(
            "UPDATE jobs SET status = ?2, result = ?3, error_code = ?4, error_msg = ?5, progress = ?6, finished_ms = ?7 WHERE id = ?1 AND status = 'running'",
            params![key(id), status, result, code, msg, progress, now_ms],
        )?;
        tx.execute("DELETE FROM sweep_rows WHERE job = ?1", params![key(id)])?;
        tx.commit()?;
        Ok(n > 0)
    }

    fn fail(&self, id: u64, error: &JobError, now_ms: i64) -> StoreResult<bool> {
        let mut c = self.w();
        let tx = c.transaction()?;
        let n = tx.execute(
            "UPDATE jobs SET status = 'failed', error_code = ?2, error_msg = ?3, finished_ms = ?4 WHERE id = ?1 AND status IN ('queued', 'running')",
            params![key(id), error.code, error.message, now_ms],
        )?;
        tx.execute("DELETE FROM sweep_rows WHERE job = ?1", params![key(id)])?;
        tx.commit()?;
        Ok(n > 0)
    }

    fn cancel_queued(&self, id: u64, now_ms: i64) -> StoreResult<bool> {
        let n = self.w().execute(
            "UPDATE jobs SET status = 'cancelled', finished_ms = ?2 WHERE id = ?1 AND status = 'queued'",
            params![key(id), now_ms],
        )?;
        Ok(n > 0)
    }

    fn requeue(&self, id: u64) -> StoreResult<()> {
        self.w().execute(
            "UPDATE jobs SET status = 'queued', started_ms = NULL WHERE id = ?1 AND status = 'running'",
            params![key(id)],
        )?;
        Ok(())
    }

    fn recover(&self) -> StoreResult<Vec<u64>> {
        let mut c = self.w();
        let tx = c.transaction()?;
        tx.execute(
            "UPDATE jobs SET status = 'queued', started_ms = NULL WHERE status = 'running'",
            [],
        )?;
        let ids = {
            let mut stmt = tx.prepare("SELECT id FROM jobs WHERE status = 'queued' ORDER BY id")?;
            stmt.query_map([], |r| r.get::<_, i64>(0))?
                .map(|r| r.map(|i| i as u64))
                .collect::<Result<Vec<_>, _>>()?
        };
        tx.commit()?;
        Ok(ids)
    }

    fn result(&self, id: u64) -> StoreResult<Option<String>> {
        self.read(|c| {
            Ok(c.query_row(
                "SELECT result FROM jobs WHERE id = ?1",
                params![key(id)],
                |r| r.get::<_, Option<String>>(0),
            )
            .optional()?
            .flatten())
        })
    }

    fn put_sweep_row(&self, job: u64, index: u32, row: &str) -> StoreResult<bool> {
        let c = self.w();
        let running: bool = c.query_row(
            "SELECT EXISTS (SELECT 1 FROM jobs WHERE id = ?1 AND status = 'running')",
            params![key(job)],
            |r| r.get(0),
        )?;
        if running {
            c.execute(
                "INSERT INTO sweep_rows (job, idx, row) VALUES (?1, ?2, ?3) ON CONFLICT (job, idx) DO NOTHING",
                params![key(job), index, row],
            )?;
        }
        Ok(running)
    }

    fn sweep_rows(&self, job: u64) -> StoreResult<Vec<(u32, String)>> {
        self.read(|c| {
            let mut stmt =
                c.prepare_cached("SELECT idx, row FROM sweep_rows WHERE job = ?1 ORDER BY idx")?;
            let rows = stmt
                .query_map(params![key(job)], |r| Ok((r.get(0)?, r.get(1)?)))?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(rows)
        })
    }

    fn delete(&self, id: u64) -> StoreResult<bool> {
        Ok(self
            .w()
            .execute("DELETE FROM jobs WHERE id = ?1", params![key(id)])?
            > 0)
    }

    fn counts(&self) -> StoreResult<Vec<(JobStatus, u64)>> {
        let found: Vec<(String, i64)> = self.read(|c| {
            let mut stmt = c.prepare_cached("SELECT status, COUNT(*) FROM jobs GROUP BY status")?;
            let found = stmt
                .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?
                .collect::<Result<_, _>>()?;
            Ok(found)
        })?;
        Ok(JobStatus::ALL
            .iter()
            .map(|s| {
                let n = found
                    .iter()
                    .find(|(k, _)| k == s.as_str())
                    .map_or(0, |(_, n)| *n as u64);
                (*s, n)
            })
            .collect())
    }

    fn prune(&self, keep: u64) -> StoreResult<u64> {
        let c = self.w();
        let total: i64 = c.query_row("SELECT COUNT(*) FROM jobs", [], |r| r.get(0))?;
        let excess = total - i64::try_from(keep).unwrap_or(i64::MAX);
        if excess <= 0 {
            return Ok(0);
        }
        let n = c.execute(
            "DELETE FROM jobs WHERE id IN (SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') ORDER BY id LIMIT ?1)",
            params![excess],
        )?;
        Ok(n as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job() -> NewJob {
        NewJob {
            kind: JobKind::Run,
            label: Some("l".into()),
            name: None,
            spec: "{}".into(),
            progress: Progress::default(),
        }
    }

    fn running(s: &SqliteStore, id: u64, max: u32) -> JobRecord {
        match s.start(id, 10, max).unwrap() {
            Started::Running(r) => r,
            other => panic!("not started: {other:?}"),
        }
    }

    #[test]
    fn lifecycle_recovery_and_pruning() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.db");
        let s = SqliteStore::open(&path).unwrap();
        let a = s.insert(&job(), 1).unwrap();
        let b = s.insert(&job(), 2).unwrap();
        let c = s.insert(&job(), 3).unwrap();
        assert_eq!(a.status, JobStatus::Queued);
        running(&s, a.id, 3);
        assert_eq!(
            s.start(a.id, 10, 3).unwrap(),
            Started::NotQueued,
            "a job starts once"
        );
        running(&s, b.id, 3);
        let done = Outcome::Succeeded {
            result: "{\"r\":1}".into(),
        };
        assert!(s.finish(a.id, done, &Progress::default(), 20).unwrap());
        assert!(s.cancel_queued(c.id, 21).unwrap());
        drop(s);
        // b was running when the "process died": it comes back queued.
        let s = SqliteStore::open(&path).unwrap();
        assert_eq!(s.recover().unwrap(), vec![b.id]);
        let rb = s.get(b.id).unwrap().unwrap();
        assert_eq!((rb.status, rb.attempts), (JobStatus::Queued, 1));
        assert_eq!(s.result(a.id).unwrap().as_deref(), Some("{\"r\":1}"));
        let (page, total) = s.list(None, 2, 0).unwrap();
        assert_eq!(total, 3);
        assert_eq!(
            page.iter().map(|r| r.id).collect::<Vec<_>>(),
            vec![c.id, b.id]
        );
        // Pruning removes the oldest finished jobs, never queued ones.
        assert_eq!(s.prune(1).unwrap(), 2);
        assert!(s.get(b.id).unwrap().is_some());
        assert!(s.get(a.id).unwrap().is_none());
        // Ids beyond SQLite's integer range match nothing (no panic, no wrap-around).
        assert!(s.get(u64::MAX).unwrap().is_none());
        assert!(!s.delete(u64::MAX).unwrap());
    }

    /// Hardening item 1: a job started `max_attempts` times without ending is not
    /// started again but ends failed, saying so.
    #[test]
    fn a_job_cut_short_max_attempts_times_gives_up() {
        let dir = tempfile::tempdir().unwrap();
        let s = SqliteStore::open(&dir.path().join("t.db")).unwrap();
        let a = s.insert(&job(), 1).unwrap();
        for attempt in 1..=2 {
            assert_eq!(running(&s, a.id, 2).attempts, attempt);
            s.recover().unwrap(); // the process died during the attempt
        }
        let Started::GaveUp(rec) = s.start(a.id, 30, 2).unwrap() else {
            panic!("started a third time");
        };
        assert_eq!((rec.status, rec.attempts), (JobStatus::Failed, 2));
        let e = rec.error.unwrap();
        assert_eq!(e.code, GAVE_UP);
        assert!(e.message.starts_with("gave up after 2 attempts"), "{e:?}");
        assert_eq!(rec.finished_ms, Some(30));
        assert!(
            s.recover().unwrap().is_empty(),
            "a failed job is not re-queued"
        );
    }

    /// Hardening item 2: sweep rows are written once per (job, index), only while the
    /// job runs, read back by index, and dropped when the job ends or is deleted.
    #[test]
    fn sweep_rows_are_idempotent_and_follow_the_job() {
        let dir = tempfile::tempdir().unwrap();
        let s = SqliteStore::open(&dir.path().join("t.db")).unwrap();
        let a = s.insert(&job(), 1).unwrap();
        assert!(!s.put_sweep_row(a.id, 0, "q").unwrap(), "queued: not kept");
        running(&s, a.id, 3);
        assert!(s.put_sweep_row(a.id, 2, "two").unwrap());
        assert!(s.put_sweep_row(a.id, 0, "zero").unwrap());
        assert!(
            s.put_sweep_row(a.id, 2, "again").unwrap(),
            "a repeat is fine"
        );
        let rows = s.sweep_rows(a.id).unwrap();
        assert_eq!(rows, vec![(0, "zero".into()), (2, "two".into())]);
        // A crash and a re-queue keep them (the re-run resumes from them).
        s.recover().unwrap();
        running(&s, a.id, 3);
        assert_eq!(s.sweep_rows(a.id).unwrap().len(), 2);
        let b = s.insert(&job(), 2).unwrap();
        running(&s, b.id, 3);
        assert!(s.put_sweep_row(b.id, 0, "b0").unwrap());
        assert!(s.delete(b.id).unwrap());
        assert!(
            s.sweep_rows(b.id).unwrap().is_empty(),
            "deleted with the job"
        );
        let done = Outcome::Succeeded {
            result: "{}".into(),
        };
        assert!(s.finish(a.id, done, &Progress::default(), 5).unwrap());
        assert!(s.sweep_rows(a.id).unwrap().is_empty(), "dropped at the end");
        assert!(!s.put_sweep_row(a.id, 3, "late").unwrap());
    }

    /// Hardening item 3: a read does not wait for another reader (each has its own
    /// connection), so a status read is not held up by a large result being read.
    #[test]
    fn concurrent_readers_do_not_share_a_connection() {
        let dir = tempfile::tempdir().unwrap();
        let s = SqliteStore::open(&dir.path().join("t.db")).unwrap();
        let a = s.insert(&job(), 1).unwrap();
        let inside = s
            .read(|_outer| {
                // A second read while the first one still holds its connection.
                Ok(s.get(a.id)?.map(|r| r.id))
            })
            .unwrap();
        assert_eq!(inside, Some(a.id));
    }
}
