//! Persistence of jobs behind a trait, with the embedded SQLite implementation.
//!
//! The trait is synchronous (the SQLite driver is); the service calls it from blocking
//! threads. A shared-queue store (PostgreSQL, several server instances) implements the
//! same trait, with `start` claiming a job atomically, without touching the handlers.

use coopsim_api::{JobError, JobKind, JobStatus, Progress};
use rusqlite::{Connection, OptionalExtension, params};
use std::path::Path;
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
    /// `queued -> running` (attempts + 1). `None` when the job is no longer queued.
    fn start(&self, id: u64, now_ms: i64) -> StoreResult<Option<JobRecord>>;
    /// `running -> succeeded | failed | cancelled`. False when the job is gone or not running.
    fn finish(
        &self,
        id: u64,
        outcome: Outcome,
        progress: &Progress,
        now_ms: i64,
    ) -> StoreResult<bool>;
    /// `queued -> cancelled`. False when the job is not queued.
    fn cancel_queued(&self, id: u64, now_ms: i64) -> StoreResult<bool>;
    /// `running -> queued` (a shutdown interrupted it: it is re-run from the start).
    fn requeue(&self, id: u64) -> StoreResult<()>;
    /// At start-up: every `running` job (interrupted by a crash) back to `queued`; returns
    /// all queued jobs, oldest first.
    fn recover(&self) -> StoreResult<Vec<u64>>;
    fn result(&self, id: u64) -> StoreResult<Option<String>>;
    fn delete(&self, id: u64) -> StoreResult<bool>;
    fn counts(&self) -> StoreResult<Vec<(JobStatus, u64)>>;
    /// Deletes the oldest finished jobs until at most `keep` jobs are stored; returns how
    /// many were deleted.
    fn prune(&self, keep: u64) -> StoreResult<u64>;
}

/// The embedded SQLite store (WAL journal, full sync: a crash or kill -9 loses no
/// acknowledged write and never corrupts the file).
pub struct SqliteStore {
    writer: Mutex<Connection>,
    reader: Mutex<Connection>,
}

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
        attempts: r.get::<_, i64>(9)? as u32,
        error: code.map(|code| JobError {
            code,
            message: msg.unwrap_or_default(),
        }),
        progress: serde_json::from_str(&progress).map_err(|_| bad("progress", &progress))?,
    })
}

impl SqliteStore {
    /// Opens (creating if needed) the database file.
    pub fn open(path: &Path) -> StoreResult<SqliteStore> {
        let writer = open(path)?;
        writer.execute_batch(SCHEMA)?;
        let reader = open(path)?;
        Ok(SqliteStore {
            writer: Mutex::new(writer),
            reader: Mutex::new(reader),
        })
    }

    fn w(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.writer.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn r(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.reader.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn get_with(c: &Connection, id: u64) -> StoreResult<Option<JobRecord>> {
        Ok(c.query_row(
            &format!("SELECT {COLUMNS} FROM jobs WHERE id = ?1"),
            params![id as i64],
            row_to_record,
        )
        .optional()?)
    }
}

fn progress_json(p: &Progress) -> String {
    serde_json::to_string(p).expect("progress serialises")
}

impl JobStore for SqliteStore {
    fn insert(&self, job: &NewJob, now_ms: i64) -> StoreResult<JobRecord> {
        let c = self.w();
        c.execute(
            "INSERT INTO jobs (kind, status, label, name, spec, created_ms, progress) VALUES (?1, 'queued', ?2, ?3, ?4, ?5, ?6)",
            params![job.kind.as_str(), job.label, job.name, job.spec, now_ms, progress_json(&job.progress)],
        )?;
        let id = c.last_insert_rowid() as u64;
        Self::get_with(&c, id)?.ok_or_else(|| StoreError("inserted job vanished".into()))
    }

    fn get(&self, id: u64) -> StoreResult<Option<JobRecord>> {
        Self::get_with(&self.r(), id)
    }

    fn list(
        &self,
        status: Option<JobStatus>,
        limit: u32,
        offset: u64,
    ) -> StoreResult<(Vec<JobRecord>, u64)> {
        let c = self.r();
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
        let rows = stmt
            .query_map(params![filter, limit as i64, offset as i64], row_to_record)?
            .collect::<Result<Vec<_>, _>>()?;
        Ok((rows, total as u64))
    }

    fn start(&self, id: u64, now_ms: i64) -> StoreResult<Option<JobRecord>> {
        let c = self.w();
        let n = c.execute(
            "UPDATE jobs SET status = 'running', started_ms = ?2, attempts = attempts + 1 WHERE id = ?1 AND status = 'queued'",
            params![id as i64, now_ms],
        )?;
        if n == 0 {
            return Ok(None);
        }
        Self::get_with(&c, id)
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
        let n = self.w().execute(
            "UPDATE jobs SET status = ?2, result = ?3, error_code = ?4, error_msg = ?5, progress = ?6, finished_ms = ?7 WHERE id = ?1 AND status = 'running'",
            params![id as i64, status, result, code, msg, progress_json(progress), now_ms],
        )?;
        Ok(n > 0)
    }

    fn cancel_queued(&self, id: u64, now_ms: i64) -> StoreResult<bool> {
        let n = self.w().execute(
            "UPDATE jobs SET status = 'cancelled', finished_ms = ?2 WHERE id = ?1 AND status = 'queued'",
            params![id as i64, now_ms],
        )?;
        Ok(n > 0)
    }

    fn requeue(&self, id: u64) -> StoreResult<()> {
        self.w().execute(
            "UPDATE jobs SET status = 'queued', started_ms = NULL WHERE id = ?1 AND status = 'running'",
            params![id as i64],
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
        Ok(self
            .r()
            .query_row(
                "SELECT result FROM jobs WHERE id = ?1",
                params![id as i64],
                |r| r.get::<_, Option<String>>(0),
            )
            .optional()?
            .flatten())
    }

    fn delete(&self, id: u64) -> StoreResult<bool> {
        Ok(self
            .w()
            .execute("DELETE FROM jobs WHERE id = ?1", params![id as i64])?
            > 0)
    }

    fn counts(&self) -> StoreResult<Vec<(JobStatus, u64)>> {
        let c = self.r();
        let mut stmt = c.prepare_cached("SELECT status, COUNT(*) FROM jobs GROUP BY status")?;
        let found: Vec<(String, i64)> = stmt
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?
            .collect::<Result<_, _>>()?;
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
        let excess = total - keep as i64;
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

    #[test]
    fn lifecycle_recovery_and_pruning() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.db");
        let s = SqliteStore::open(&path).unwrap();
        let a = s.insert(&job(), 1).unwrap();
        let b = s.insert(&job(), 2).unwrap();
        let c = s.insert(&job(), 3).unwrap();
        assert_eq!(a.status, JobStatus::Queued);
        assert!(s.start(a.id, 10).unwrap().is_some());
        assert!(s.start(a.id, 10).unwrap().is_none(), "a job starts once");
        assert!(s.start(b.id, 11).unwrap().is_some());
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
    }
}
