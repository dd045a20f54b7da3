//! The embedded SQLite store: one file, one instance (the default of `coopsim serve`).

use super::{
    Claimed, ClusterCounts, Fault, GAVE_UP, JobRecord, JobState, JobStore, NewJob, Outcome,
    RowStored, Started, StoreError, StoreResult, gave_up_message, record_columns, released_column,
};
use coopsim_api::{JobError, JobKind, JobStatus, Progress};
use rusqlite::{Connection, OptionalExtension, Transaction, params};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

impl From<rusqlite::Error> for StoreError {
    fn from(e: rusqlite::Error) -> Self {
        use rusqlite::ErrorCode;
        let fault = match e.sqlite_error_code() {
            Some(ErrorCode::DiskFull) => Fault::Full,
            Some(
                ErrorCode::DatabaseBusy
                | ErrorCode::DatabaseLocked
                | ErrorCode::ReadOnly
                | ErrorCode::CannotOpen
                | ErrorCode::SystemIoFailure,
            ) => Fault::Unavailable,
            _ => Fault::Permanent,
        };
        StoreError {
            message: e.to_string(),
            fault,
        }
    }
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

/// The schema's versions, applied in order at open (each once, recorded in
/// `schema_migrations`). Version 1 is the schema before work items (databases of
/// earlier releases have it without the table of versions, hence `IF NOT EXISTS`).
const MIGRATIONS: &[(i64, &str)] = &[
    (
        1,
        "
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
",
    ),
    (
        2,
        "
ALTER TABLE jobs ADD COLUMN cancel_requested INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN runs_done INTEGER NOT NULL DEFAULT 0;
CREATE TABLE work_items (
    job         INTEGER NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    idx         INTEGER NOT NULL,
    state       TEXT NOT NULL,
    owner       TEXT,
    lease_until INTEGER,
    attempts    INTEGER NOT NULL DEFAULT 0,
    PRIMARY KEY (job, idx)
) WITHOUT ROWID;
CREATE INDEX work_items_open ON work_items (state, job, idx);
WITH RECURSIVE n(i) AS (
    SELECT 0 UNION ALL SELECT i + 1 FROM n
    WHERE i + 1 < (SELECT MAX(COALESCE(json_extract(progress, '$.runs_total'), 1)) FROM jobs)
)
INSERT INTO work_items (job, idx, state, attempts)
SELECT j.id, n.i,
       CASE WHEN EXISTS (SELECT 1 FROM sweep_rows r WHERE r.job = j.id AND r.idx = n.i)
            THEN 'done' ELSE 'queued' END,
       j.attempts
FROM jobs j JOIN n ON n.i < (CASE WHEN j.kind = 'sweep'
                                  THEN MAX(1, COALESCE(json_extract(j.progress, '$.runs_total'), 1))
                                  ELSE 1 END)
WHERE j.status IN ('queued', 'running');
",
    ),
    (3, released_column!()),
];

const COLUMNS: &str = record_columns!();

/// The oldest claimable work item: queued, or running under an expired lease, of a job
/// that has not ended and is not being cancelled. Two index-ordered searches of
/// `work_items_open` (state, job, idx), each stopping at its first row, and the smaller
/// of the two: one query with `state = 'queued' OR (...)` collected and sorted every
/// open item at every claim, quadratic over a sweep (2.5 ms a claim at 4096 queued
/// items, against 9 µs).
const CLAIM: &str = "
SELECT job, idx, state FROM (
    SELECT * FROM (
        SELECT w.job, w.idx, w.state FROM work_items w JOIN jobs j ON j.id = w.job
        WHERE w.state = 'queued' AND j.status IN ('queued', 'running') AND j.cancel_requested = 0
        ORDER BY w.job, w.idx LIMIT 1)
    UNION ALL
    SELECT * FROM (
        SELECT w.job, w.idx, w.state FROM work_items w JOIN jobs j ON j.id = w.job
        WHERE w.state = 'running' AND w.lease_until < ?1
          AND j.status IN ('queued', 'running') AND j.cancel_requested = 0
        ORDER BY w.job, w.idx LIMIT 1))
ORDER BY job, idx LIMIT 1";

/// Leases item (`?1` job, `?2` index) to `?3` until `?4`, counting the start: after
/// [`CLAIM`] and [`CLAIM_MORE`].
const LEASE_ITEM: &str =
    "UPDATE work_items SET state = 'running', owner = ?3, lease_until = ?4, attempts = attempts + 1
 WHERE job = ?1 AND idx = ?2 RETURNING attempts, released";

/// [`CLAIM`] within one job (`?2`), up to `?3` items, lowest index first: the same two
/// index-ordered searches of `work_items_open`.
const CLAIM_MORE: &str = "
SELECT idx, state FROM (
    SELECT * FROM (
        SELECT w.idx, w.state FROM work_items w JOIN jobs j ON j.id = w.job
        WHERE w.state = 'queued' AND w.job = ?2
          AND j.status IN ('queued', 'running') AND j.cancel_requested = 0
        ORDER BY w.idx LIMIT ?3)
    UNION ALL
    SELECT * FROM (
        SELECT w.idx, w.state FROM work_items w JOIN jobs j ON j.id = w.job
        WHERE w.state = 'running' AND w.job = ?2 AND w.lease_until < ?1
          AND j.status IN ('queued', 'running') AND j.cancel_requested = 0
        ORDER BY w.idx LIMIT ?3))
ORDER BY idx LIMIT ?3";

fn open(path: &Path) -> StoreResult<Connection> {
    let c = Connection::open(path)?;
    c.busy_timeout(std::time::Duration::from_secs(5))?;
    c.pragma_update(None, "journal_mode", "WAL")?;
    c.pragma_update(None, "synchronous", "FULL")?;
    c.pragma_update(None, "foreign_keys", "ON")?;
    Ok(c)
}

fn migrate(c: &mut Connection) -> StoreResult<()> {
    c.execute_batch(
        "CREATE TABLE IF NOT EXISTS schema_migrations (version INTEGER PRIMARY KEY, applied_ms INTEGER NOT NULL)",
    )?;
    let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    let current: i64 = tx.query_row(
        "SELECT COALESCE(MAX(version), 0) FROM schema_migrations",
        [],
        |r| r.get(0),
    )?;
    for (version, sql) in MIGRATIONS.iter().filter(|(v, _)| *v > current) {
        tx.execute_batch(sql)
            .map_err(|e| StoreError::from(e).context(format!("schema migration {version}")))?;
        tx.execute(
            "INSERT INTO schema_migrations (version, applied_ms) VALUES (?1, ?2)",
            params![version, crate::time::now_ms()],
        )?;
    }
    tx.commit()?;
    Ok(())
}

fn row_to_record(r: &rusqlite::Row) -> rusqlite::Result<JobRecord> {
    let kind: String = r.get(1)?;
    let status: String = r.get(2)?;
    let code: Option<String> = r.get(9)?;
    let msg: Option<String> = r.get(10)?;
    let progress: String = r.get(11)?;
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
        created_ms: r.get(5)?,
        started_ms: r.get(6)?,
        finished_ms: r.get(7)?,
        attempts: u32::try_from(r.get::<_, i64>(8)?).unwrap_or(u32::MAX),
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

fn progress_json(p: &Progress) -> StoreResult<String> {
    serde_json::to_string(p).map_err(|e| StoreError::permanent(format!("progress: {e}")))
}

/// Drops what a job that ended no longer needs: its work items and run rows.
fn drop_work(tx: &Transaction, id: u64) -> StoreResult<()> {
    tx.execute("DELETE FROM work_items WHERE job = ?1", params![key(id)])?;
    tx.execute("DELETE FROM sweep_rows WHERE job = ?1", params![key(id)])?;
    Ok(())
}

impl SqliteStore {
    /// Opens (creating if needed) the database file and brings its schema up to date.
    pub fn open(path: &Path) -> StoreResult<SqliteStore> {
        let mut writer = open(path)?;
        migrate(&mut writer)?;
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

    /// Caps the file at `pages` pages (`PRAGMA max_page_count` of the writer; SQLite
    /// keeps at least the file's current size), or lifts the cap (None): a write that
    /// needs more pages fails as on a full disk (`SQLITE_FULL`, "database or disk is
    /// full"), which the service rides over ([`crate::store::Fault::Full`]). The cap's
    /// value after the call.
    pub fn limit_pages(&self, pages: Option<u64>) -> StoreResult<u64> {
        /// SQLite's own default and largest cap.
        const NO_LIMIT: u64 = 4_294_967_294;
        let c = self.w();
        // SQLite ignores a cap of 0 and raises one below the file's size to it.
        let size: i64 = c.query_row("PRAGMA page_count", [], |r| r.get(0))?;
        let n = i64::try_from(pages.unwrap_or(NO_LIMIT))
            .unwrap_or(i64::MAX)
            .max(size);
        let set: i64 = c.query_row(&format!("PRAGMA max_page_count = {n}"), [], |r| r.get(0))?;
        Ok(u64::try_from(set).unwrap_or(0))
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

    /// One job's record. The statement is prepared once per connection and cached:
    /// parsing it again took a third of a status request's instructions (callgrind).
    fn get_with(c: &Connection, id: u64) -> StoreResult<Option<JobRecord>> {
        Ok(c.prepare_cached(concat!(
            "SELECT ",
            record_columns!(),
            " FROM jobs WHERE id = ?1"
        ))?
        .query_row(params![key(id)], row_to_record)
        .optional()?)
    }
}

impl JobStore for SqliteStore {
    fn insert(&self, job: &NewJob, now_ms: i64) -> StoreResult<JobRecord> {
        let progress = progress_json(&job.progress)?;
        let mut c = self.w();
        let tx = c.transaction()?;
        tx.execute(
            "INSERT INTO jobs (kind, status, label, name, spec, created_ms, progress) VALUES (?1, 'queued', ?2, ?3, ?4, ?5, ?6)",
            params![job.kind.as_str(), job.label, job.name, job.spec, now_ms, progress],
        )?;
        let id = tx.last_insert_rowid() as u64;
        {
            let mut stmt = tx.prepare_cached(
                "INSERT INTO work_items (job, idx, state) VALUES (?1, ?2, 'queued')",
            )?;
            for idx in 0..job.items() {
                stmt.execute(params![key(id), idx])?;
            }
        }
        let rec = Self::get_with(&tx, id)?
            .ok_or_else(|| StoreError::permanent("inserted job vanished"))?;
        tx.commit()?;
        Ok(rec)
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

    fn claim(&self, owner: &str, now_ms: i64, lease_ms: i64) -> StoreResult<Option<Claimed>> {
        let mut c = self.w();
        let tx = c.transaction()?;
        let found: Option<(i64, u32, String)> = tx
            .prepare_cached(CLAIM)?
            .query_row(params![now_ms], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .optional()?;
        let Some((job, index, state)) = found else {
            return Ok(None);
        };
        let (attempts, released): (i64, i64) = tx
            .prepare_cached(LEASE_ITEM)?
            .query_row(params![job, index, owner, now_ms + lease_ms], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })?;
        tx.commit()?;
        Ok(Some(Claimed {
            job: job as u64,
            index,
            attempts: u32::try_from(attempts).unwrap_or(u32::MAX),
            released: u32::try_from(released).unwrap_or(0),
            took_over: state == "running",
        }))
    }

    fn claim_more(
        &self,
        job: u64,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
        max: u32,
    ) -> StoreResult<Vec<Claimed>> {
        let mut c = self.w();
        let tx = c.transaction()?;
        let found: Vec<(u32, String)> = tx
            .prepare_cached(CLAIM_MORE)?
            .query_map(params![now_ms, key(job), max], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })?
            .collect::<Result<_, _>>()?;
        let mut claimed = Vec::with_capacity(found.len());
        for (index, state) in found {
            let (attempts, released): (i64, i64) = tx
                .prepare_cached(LEASE_ITEM)?
                .query_row(params![key(job), index, owner, now_ms + lease_ms], |r| {
                    Ok((r.get(0)?, r.get(1)?))
                })?;
            claimed.push(Claimed {
                job,
                index,
                attempts: u32::try_from(attempts).unwrap_or(u32::MAX),
                released: u32::try_from(released).unwrap_or(0),
                took_over: state == "running",
            });
        }
        tx.commit()?;
        Ok(claimed)
    }

    fn unclaim(&self, item: &Claimed, owner: &str) -> StoreResult<()> {
        self.w().execute(
            "UPDATE work_items SET state = 'queued', owner = NULL, lease_until = NULL, attempts = attempts - 1
             WHERE job = ?1 AND idx = ?2 AND owner = ?3 AND state = 'running'",
            params![key(item.job), item.index, owner],
        )?;
        Ok(())
    }

    fn start(&self, item: &Claimed, now_ms: i64, max_attempts: u32) -> StoreResult<Started> {
        let mut c = self.w();
        let tx = c.transaction()?;
        let id = item.job;
        let status: Option<String> = tx
            .query_row(
                "SELECT status FROM jobs WHERE id = ?1",
                params![key(id)],
                |r| r.get(0),
            )
            .optional()?;
        let started = match status.as_deref() {
            Some("queued") | Some("running") => {
                let before = item.charged_before();
                if before < i64::from(max_attempts) {
                    tx.execute(
                        "UPDATE jobs SET started_ms = CASE WHEN status = 'queued' THEN ?2 ELSE started_ms END,
                                         status = 'running', attempts = MAX(attempts, ?3) WHERE id = ?1",
                        params![key(id), now_ms, item.attempts],
                    )?;
                    Some(true)
                } else {
                    tx.execute(
                        "UPDATE jobs SET status = 'failed', finished_ms = ?2, error_code = ?3, error_msg = ?4, attempts = MAX(attempts, ?5) WHERE id = ?1",
                        params![key(id), now_ms, GAVE_UP, gave_up_message(before), before],
                    )?;
                    drop_work(&tx, id)?;
                    Some(false)
                }
            }
            _ => None,
        };
        let rec = Self::get_with(&tx, id)?;
        let spec = match started {
            Some(true) => Some(tx.query_row(
                "SELECT spec FROM jobs WHERE id = ?1",
                params![key(id)],
                |r| r.get::<_, String>(0),
            )?),
            _ => None,
        };
        tx.commit()?;
        Ok(match (started, rec, spec) {
            (Some(true), Some(record), Some(spec)) => Started::Running { record, spec },
            (Some(false), Some(rec), _) => Started::GaveUp(rec),
            _ => Started::NotQueued,
        })
    }

    fn heartbeat(
        &self,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
        progress: &[(u64, Progress)],
        follow: &[u64],
    ) -> StoreResult<Vec<JobState>> {
        let mut c = self.w();
        let tx = c.transaction()?;
        tx.execute(
            "UPDATE work_items SET lease_until = ?2 WHERE owner = ?1 AND state = 'running'",
            params![owner, now_ms + lease_ms],
        )?;
        for (id, p) in progress {
            tx.execute(
                "UPDATE jobs SET progress = ?2, runs_done = ?3 WHERE id = ?1 AND status = 'running' AND runs_done <= ?3",
                params![key(*id), progress_json(p)?, p.runs_done],
            )?;
        }
        // Cancelled jobs that nobody holds any more (their instance died).
        let orphans: Vec<i64> = {
            let mut stmt = tx.prepare_cached(
                "SELECT id FROM jobs j WHERE status = 'running' AND cancel_requested = 1
                 AND NOT EXISTS (SELECT 1 FROM work_items w WHERE w.job = j.id AND w.state = 'running' AND w.lease_until >= ?1)",
            )?;
            stmt.query_map(params![now_ms], |r| r.get(0))?
                .collect::<Result<_, _>>()?
        };
        for id in orphans {
            tx.execute(
                "UPDATE jobs SET status = 'cancelled', finished_ms = ?2 WHERE id = ?1",
                params![id, now_ms],
            )?;
            drop_work(&tx, id as u64)?;
        }
        let mut states = Vec::with_capacity(follow.len());
        {
            let mut stmt =
                tx.prepare_cached("SELECT status, cancel_requested FROM jobs WHERE id = ?1")?;
            for &id in follow {
                let found: Option<(String, bool)> = stmt
                    .query_row(params![key(id)], |r| Ok((r.get(0)?, r.get(1)?)))
                    .optional()?;
                states.push(JobState {
                    id,
                    status: found.as_ref().and_then(|(s, _)| JobStatus::parse(s)),
                    cancel_requested: found.is_some_and(|(_, c)| c),
                });
            }
        }
        tx.commit()?;
        Ok(states)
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
        if n > 0 {
            drop_work(&tx, id)?;
        }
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
        drop_work(&tx, id)?;
        tx.commit()?;
        Ok(n > 0)
    }

    fn cancel_queued(&self, id: u64, now_ms: i64) -> StoreResult<bool> {
        let mut c = self.w();
        let tx = c.transaction()?;
        let n = tx.execute(
            "UPDATE jobs SET status = 'cancelled', finished_ms = ?2 WHERE id = ?1 AND status = 'queued'",
            params![key(id), now_ms],
        )?;
        if n > 0 {
            drop_work(&tx, id)?;
        }
        tx.commit()?;
        Ok(n > 0)
    }

    fn request_cancel(&self, id: u64) -> StoreResult<bool> {
        let n = self.w().execute(
            "UPDATE jobs SET cancel_requested = 1 WHERE id = ?1 AND status = 'running'",
            params![key(id)],
        )?;
        Ok(n > 0)
    }

    fn release(&self, item: &Claimed, owner: &str) -> StoreResult<()> {
        let mut c = self.w();
        let tx = c.transaction()?;
        tx.execute(
            "UPDATE work_items SET state = 'queued', owner = NULL, lease_until = NULL, released = released + 1
             WHERE job = ?1 AND idx = ?2 AND owner = ?3 AND state = 'running'",
            params![key(item.job), item.index, owner],
        )?;
        tx.execute(
            "UPDATE jobs SET status = 'queued', started_ms = NULL WHERE id = ?1 AND status = 'running'
             AND NOT EXISTS (SELECT 1 FROM work_items WHERE job = ?1 AND state = 'running')",
            params![key(item.job)],
        )?;
        tx.commit()?;
        Ok(())
    }

    fn recover(&self) -> StoreResult<u64> {
        let mut c = self.w();
        let tx = c.transaction()?;
        tx.execute(
            "UPDATE work_items SET state = 'queued', owner = NULL, lease_until = NULL WHERE state = 'running'",
            [],
        )?;
        tx.execute(
            "UPDATE jobs SET status = 'queued', started_ms = NULL WHERE status = 'running'",
            [],
        )?;
        let n: i64 = tx.query_row(
            "SELECT COUNT(*) FROM jobs WHERE status = 'queued'",
            [],
            |r| r.get(0),
        )?;
        tx.commit()?;
        Ok(n as u64)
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

    fn put_sweep_row(&self, job: u64, index: u32, row: &str) -> StoreResult<RowStored> {
        let mut c = self.w();
        let tx = c.transaction()?;
        let running: bool = tx.query_row(
            "SELECT EXISTS (SELECT 1 FROM jobs WHERE id = ?1 AND status = 'running')",
            params![key(job)],
            |r| r.get(0),
        )?;
        if !running {
            return Ok(RowStored::NotRunning);
        }
        tx.execute(
            "INSERT INTO sweep_rows (job, idx, row) VALUES (?1, ?2, ?3) ON CONFLICT (job, idx) DO NOTHING",
            params![key(job), index, row],
        )?;
        let open: i64 = tx.query_row(
            "SELECT COUNT(*) FROM work_items WHERE job = ?1 AND idx <> ?2 AND state <> 'done'",
            params![key(job), index],
            |r| r.get(0),
        )?;
        let out = if open == 0 {
            RowStored::Last
        } else {
            tx.execute(
                "UPDATE work_items SET state = 'done', owner = NULL, lease_until = NULL WHERE job = ?1 AND idx = ?2",
                params![key(job), index],
            )?;
            let done: i64 = tx.query_row(
                "SELECT COUNT(*) FROM work_items WHERE job = ?1 AND state = 'done'",
                params![key(job)],
                |r| r.get(0),
            )?;
            RowStored::Done {
                done: u32::try_from(done).unwrap_or(u32::MAX),
            }
        };
        tx.commit()?;
        Ok(out)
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

    fn cluster(&self, now_ms: i64) -> StoreResult<ClusterCounts> {
        self.read(|c| {
            let (q, l, e): (i64, i64, i64) = c.query_row(
                "SELECT COALESCE(SUM(state = 'queued'), 0),
                        COALESCE(SUM(state = 'running' AND lease_until >= ?1), 0),
                        COALESCE(SUM(state = 'running' AND lease_until < ?1), 0) FROM work_items",
                params![now_ms],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )?;
            Ok(ClusterCounts {
                items_queued: q as u64,
                leases: l as u64,
                expired: e as u64,
            })
        })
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

    fn describe(&self) -> StoreResult<serde_json::Value> {
        self.read(|c| {
            let version: String = c.query_row("SELECT sqlite_version()", [], |r| r.get(0))?;
            let schema: i64 =
                c.query_row("SELECT MAX(version) FROM schema_migrations", [], |r| {
                    r.get(0)
                })?;
            Ok(serde_json::json!({
                "kind": "sqlite",
                "version": version,
                "schema_version": schema,
                "path": self.path.display().to_string(),
            }))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A database of the release before work items (schema version 1, no table of
    /// versions) opens with its queued jobs runnable and its stored sweep rows kept, at
    /// the latest version (3: starts given back by a shutdown, none yet).
    #[test]
    fn a_version_1_database_is_migrated() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.db");
        {
            let c = open(&path).unwrap();
            c.execute_batch(MIGRATIONS[0].1).unwrap();
            c.execute(
                "INSERT INTO jobs (kind, status, spec, created_ms, progress, attempts) VALUES ('sweep', 'running', '{}', 1, ?1, 1)",
                params![r#"{"phase":"running","fraction":0,"simulated_time":0,"simulated_duration":3,"runs_done":1,"runs_total":3}"#],
            )
            .unwrap();
            c.execute(
                "INSERT INTO sweep_rows (job, idx, row) VALUES (1, 1, 'r1')",
                [],
            )
            .unwrap();
        }
        let s = SqliteStore::open(&path).unwrap();
        assert_eq!(s.describe().unwrap()["schema_version"], 3);
        assert_eq!(s.recover().unwrap(), 1);
        let a = s.claim("me", 0, 1000).unwrap().unwrap();
        let b = s.claim("me", 0, 1000).unwrap().unwrap();
        assert_eq!((a.index, b.index, a.attempts, a.released), (0, 2, 2, 0));
        assert_eq!(s.claim("me", 0, 1000).unwrap(), None, "run 1 is done");
        drop(s);
        // Opening again applies nothing twice.
        assert!(SqliteStore::open(&path).is_ok());
    }

    /// SQLite virtual-machine steps of one claim search among 4096 queued items, once
    /// the search's statement is prepared: a claim reads its item and stops, whatever
    /// the number of open items.
    const CLAIM_STEPS_MAX: i32 = 400;

    /// A claim does not visit every open item (it did: the search collected and
    /// sorted all of them, so a 4096-run sweep cost 4096 × 4096 item visits). Counted
    /// in SQLite's VM steps, which do not depend on the machine's speed.
    #[test]
    fn a_claim_reads_one_item_not_every_open_one() {
        let dir = tempfile::tempdir().unwrap();
        let s = SqliteStore::open(&dir.path().join("claims.db")).unwrap();
        let progress = Progress {
            runs_total: 4096,
            ..Progress::default()
        };
        let job = NewJob {
            kind: JobKind::Sweep,
            label: None,
            name: None,
            spec: "{}".into(),
            progress,
        };
        let id = s.insert(&job, 1).unwrap().id;
        let c = s.w();
        let mut stmt = c.prepare(CLAIM).unwrap();
        let first: (i64, u32) = stmt
            .query_row(params![0], |r| Ok((r.get(0)?, r.get(1)?)))
            .unwrap();
        assert_eq!(first, (id as i64, 0));
        let steps = stmt.get_status(rusqlite::StatementStatus::VmStep);
        assert!(
            steps <= CLAIM_STEPS_MAX,
            "{steps} VM steps for one claim among 4096 queued items"
        );
    }
}
