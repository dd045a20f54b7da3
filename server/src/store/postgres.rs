//! The PostgreSQL store: several `coopsim serve` instances on one database share the
//! queue, the sweeps, progress and cancel requests.
//!
//! The driver is `tokio-postgres` with a `deadpool-postgres` pool, on a small runtime of
//! the store's own (the trait is synchronous and called from blocking threads). Work is
//! claimed with `SELECT … FOR UPDATE SKIP LOCKED`; inserting work sends
//! `NOTIFY coopsim_work`, and a dedicated connection `LISTEN`s to wake this instance's
//! idle dispatcher at once.

use super::{
    AsyncReader, Claimed, ClusterCounts, Fault, GAVE_UP, JobRecord, JobState, JobStore, NewJob,
    Outcome, ReadFuture, RowStored, Started, StoreError, StoreResult, gave_up_message,
    record_columns, released_column,
};
use coopsim_api::{JobError, JobKind, JobStatus, Progress};
use deadpool_postgres::{Manager, ManagerConfig, Pool, RecyclingMethod};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::Notify;
use tokio_postgres::{NoTls, Row};

impl From<tokio_postgres::Error> for StoreError {
    fn from(e: tokio_postgres::Error) -> Self {
        let fault = pg_fault(&e);
        // The server's own message (e.g. "relation ... does not exist") when there is one.
        let message = match e.as_db_error() {
            Some(db) => format!("postgres: {}", db.message()),
            None => format!("postgres: {e}"),
        };
        StoreError { message, fault }
    }
}

/// Whether a driver error passes: by its SQLSTATE when the server sent one, else (no
/// answer from the server) when the connection failed or closed.
fn pg_fault(e: &tokio_postgres::Error) -> Fault {
    use tokio_postgres::error::SqlState;
    if let Some(code) = e.code() {
        let c = code.code();
        let unavailable = c.starts_with("08") // connection exception
            || *code == SqlState::T_R_SERIALIZATION_FAILURE
            || *code == SqlState::T_R_DEADLOCK_DETECTED
            || *code == SqlState::ADMIN_SHUTDOWN
            || *code == SqlState::CRASH_SHUTDOWN
            || *code == SqlState::CANNOT_CONNECT_NOW
            || *code == SqlState::QUERY_CANCELED
            || *code == SqlState::READ_ONLY_SQL_TRANSACTION // a standby after a failover
            || *code == SqlState::TOO_MANY_CONNECTIONS
            || *code == SqlState::OUT_OF_MEMORY
            || *code == SqlState::LOCK_NOT_AVAILABLE;
        return if *code == SqlState::DISK_FULL {
            Fault::Full
        } else if unavailable {
            Fault::Unavailable
        } else {
            Fault::Permanent
        };
    }
    if e.is_closed() || io_source(e) {
        return Fault::Unavailable;
    }
    // The driver's own kinds without a source: "error connecting to server", "timeout
    // waiting for server", "unexpected message from server", "error communicating ...".
    let text = e.to_string();
    if [
        "connect",
        "timeout",
        "communicating",
        "unexpected message",
        "closed",
    ]
    .iter()
    .any(|k| text.contains(k))
    {
        Fault::Unavailable
    } else {
        Fault::Permanent
    }
}

/// Whether an I/O error is among the causes of `e` (a refused or reset connection).
fn io_source(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut cause = e.source();
    while let Some(c) = cause {
        if c.is::<std::io::Error>() {
            return true;
        }
        cause = c.source();
    }
    false
}

impl From<deadpool_postgres::PoolError> for StoreError {
    fn from(e: deadpool_postgres::PoolError) -> Self {
        use deadpool_postgres::PoolError;
        match e {
            PoolError::Backend(e) => StoreError::from(e).context("postgres pool"),
            PoolError::Timeout(_) | PoolError::PostCreateHook(_) => {
                StoreError::unavailable(format!("postgres pool: {e}"))
            }
            other => StoreError::permanent(format!("postgres pool: {other}")),
        }
    }
}

/// The channel of `NOTIFY` when work is queued.
const CHANNEL: &str = "coopsim_work";

/// The schema's versions, applied in order at start (each once, recorded in
/// `schema_migrations`, under an advisory lock so that instances starting together do
/// not race).
const MIGRATIONS: &[(i64, &str)] = &[
    (
        1,
        "
CREATE TABLE jobs (
    id               BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    kind             TEXT NOT NULL,
    status           TEXT NOT NULL,
    label            TEXT,
    name             TEXT,
    spec             TEXT NOT NULL,
    created_ms       BIGINT NOT NULL,
    started_ms       BIGINT,
    finished_ms      BIGINT,
    attempts         INTEGER NOT NULL DEFAULT 0,
    error_code       TEXT,
    error_msg        TEXT,
    progress         TEXT NOT NULL,
    result           TEXT,
    cancel_requested BOOLEAN NOT NULL DEFAULT FALSE,
    runs_done        INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX jobs_by_status ON jobs (status, id);
CREATE TABLE work_items (
    job         BIGINT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    idx         INTEGER NOT NULL,
    state       TEXT NOT NULL,
    owner       TEXT,
    lease_until BIGINT,
    attempts    INTEGER NOT NULL DEFAULT 0,
    PRIMARY KEY (job, idx)
);
CREATE INDEX work_items_open ON work_items (job, idx) WHERE state <> 'done';
CREATE INDEX work_items_owner ON work_items (owner) WHERE state = 'running';
CREATE TABLE sweep_rows (
    job  BIGINT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    idx  INTEGER NOT NULL,
    row  TEXT NOT NULL,
    PRIMARY KEY (job, idx)
);
",
    ),
    (
        2,
        concat!(
            released_column!(),
            "CREATE INDEX work_items_claim ON work_items (state, job, idx);"
        ),
    ),
];

/// The claim search (`$1`: now): the oldest item that is queued, and the oldest whose
/// lease has expired, each found by an ordered scan of `work_items_claim` (state, job,
/// idx) that stops at its first row, locked `FOR UPDATE SKIP LOCKED`; `c` is the older
/// of the two. The job's condition is a scalar subquery, which the planner cannot turn
/// into a join driven from `jobs`: as one search with `state = 'queued' OR (...)` and a
/// join, it collected and sorted every open item of the queue at every claim while the
/// planner had no statistics for the table (1.3 ms a claim at 2 096 open items, 0.2 ms
/// now). The second branch may lock one more item for the claim's few milliseconds;
/// other claimers skip it meanwhile.
pub const CLAIM_SEARCH: &str = claim_search!();

macro_rules! claim_search {
    () => {
        "
q AS (
    SELECT w.job, w.idx, w.state FROM work_items w
    WHERE w.state = 'queued'
      AND (SELECT j.status IN ('queued', 'running') AND NOT j.cancel_requested FROM jobs j WHERE j.id = w.job)
    ORDER BY w.job, w.idx LIMIT 1 FOR UPDATE OF w SKIP LOCKED),
e AS (
    SELECT w.job, w.idx, w.state FROM work_items w
    WHERE w.state = 'running' AND w.lease_until < $1
      AND (SELECT j.status IN ('queued', 'running') AND NOT j.cancel_requested FROM jobs j WHERE j.id = w.job)
    ORDER BY w.job, w.idx LIMIT 1 FOR UPDATE OF w SKIP LOCKED),
c AS (SELECT * FROM q UNION ALL SELECT * FROM e ORDER BY job, idx LIMIT 1)"
    };
}
use claim_search;

const COLUMNS: &str = record_columns!();

/// The PostgreSQL store.
pub struct PgStore {
    rt: Option<tokio::runtime::Runtime>,
    pool: Pool,
    reader: Arc<PgReader>,
    wake: Arc<Notify>,
    url: String,
}

fn bad(what: &str) -> StoreError {
    StoreError::permanent(format!("bad {what} in the job table"))
}

fn record(r: &Row) -> StoreResult<JobRecord> {
    let kind: String = r.try_get(1)?;
    let status: String = r.try_get(2)?;
    let code: Option<String> = r.try_get(9)?;
    let msg: Option<String> = r.try_get(10)?;
    let progress: String = r.try_get(11)?;
    Ok(JobRecord {
        id: r.try_get::<_, i64>(0)? as u64,
        kind: JobKind::parse(&kind).ok_or_else(|| bad("kind"))?,
        status: JobStatus::parse(&status).ok_or_else(|| bad("status"))?,
        label: r.try_get(3)?,
        name: r.try_get(4)?,
        created_ms: r.try_get(5)?,
        started_ms: r.try_get(6)?,
        finished_ms: r.try_get(7)?,
        attempts: u32::try_from(r.try_get::<_, i32>(8)?).unwrap_or(0),
        error: code.map(|code| JobError {
            code,
            message: msg.unwrap_or_default(),
        }),
        progress: serde_json::from_str(&progress).map_err(|_| bad("progress"))?,
    })
}

fn key(id: u64) -> i64 {
    i64::try_from(id).unwrap_or(-1)
}

fn int(n: u32) -> i32 {
    i32::try_from(n).unwrap_or(i32::MAX)
}

fn progress_json(p: &Progress) -> StoreResult<String> {
    serde_json::to_string(p).map_err(|e| StoreError::permanent(format!("progress: {e}")))
}

async fn drop_work(tx: &deadpool_postgres::Transaction<'_>, id: i64) -> StoreResult<()> {
    tx.execute("DELETE FROM work_items WHERE job = $1", &[&id])
        .await?;
    tx.execute("DELETE FROM sweep_rows WHERE job = $1", &[&id])
        .await?;
    Ok(())
}

async fn get_with(
    c: &impl deadpool_postgres::GenericClient,
    id: u64,
) -> StoreResult<Option<JobRecord>> {
    // Prepared once per connection (deadpool's statement cache): one round trip per
    // status read instead of two (parse + describe, then execute).
    let stmt = c
        .prepare_cached(concat!(
            "SELECT ",
            record_columns!(),
            " FROM jobs WHERE id = $1"
        ))
        .await?;
    let row = c.query_opt(&stmt, &[&key(id)]).await?;
    row.as_ref().map(record).transpose()
}

/// Connections kept for the status reads of [`PgReader`].
const READER_POOL: usize = 8;

/// The status reads on the caller's runtime, with a pool of their own: its connections
/// are opened by the first reads, so the server's runtime drives them, and a read
/// crosses no other thread on its way to the database and back (through the store's
/// runtime it took 3-4 wake-ups, each a wait for a time slice on a busy machine).
struct PgReader {
    pool: Pool,
}

impl AsyncReader for PgReader {
    fn get(&self, id: u64) -> ReadFuture<'_, Option<JobRecord>> {
        Box::pin(async move {
            let c = self.pool.get().await?;
            get_with(&c, id).await
        })
    }
}

impl PgStore {
    /// Connects to `url` (`postgres://user@host:port/db` or `postgres:///db?host=/socket/dir`),
    /// brings the schema up to date and starts listening for queued work. Call from a
    /// thread that is not running async code (a blocking thread).
    pub fn connect(url: &str, pool_size: usize) -> StoreResult<PgStore> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("coopsim-pg")
            .enable_all()
            .build()
            .map_err(|e| StoreError::permanent(format!("postgres runtime: {e}")))?;
        let config: tokio_postgres::Config = url
            .parse()
            .map_err(|e| StoreError::permanent(format!("bad database URL: {e}")))?;
        let pool_of = |size: usize| {
            let manager = Manager::from_config(
                config.clone(),
                NoTls,
                ManagerConfig {
                    recycling_method: RecyclingMethod::Fast,
                },
            );
            Pool::builder(manager)
                .max_size(size)
                .runtime(deadpool_postgres::Runtime::Tokio1)
                .wait_timeout(Some(Duration::from_secs(10)))
                .create_timeout(Some(Duration::from_secs(5)))
                .build()
                .map_err(|e| StoreError::permanent(format!("postgres pool: {e}")))
        };
        let pool = pool_of(pool_size.max(2))?;
        let reader = Arc::new(PgReader {
            pool: pool_of(READER_POOL)?,
        });
        let wake = Arc::new(Notify::new());
        rt.block_on(migrate(&pool))?;
        rt.spawn(listen(config, wake.clone()));
        Ok(PgStore {
            rt: Some(rt),
            reader,
            pool,
            wake,
            url: redact(url),
        })
    }

    fn block<T>(&self, f: impl std::future::Future<Output = StoreResult<T>>) -> StoreResult<T> {
        match &self.rt {
            Some(rt) => rt.block_on(f),
            None => Err(StoreError::permanent("postgres store closed")),
        }
    }
}

async fn migrate(pool: &Pool) -> StoreResult<()> {
    {
        let mut c = pool.get().await?;
        let tx = c.transaction().await?;
        tx.execute("SELECT pg_advisory_xact_lock(7235001)", &[])
            .await?;
        tx.batch_execute(
            "CREATE TABLE IF NOT EXISTS schema_migrations (version BIGINT PRIMARY KEY, applied_ms BIGINT NOT NULL)",
        )
        .await?;
        let current: i64 = tx
            .query_one(
                "SELECT COALESCE(MAX(version), 0) FROM schema_migrations",
                &[],
            )
            .await?
            .try_get(0)?;
        for (version, sql) in MIGRATIONS.iter().filter(|(v, _)| *v > current) {
            tx.batch_execute(sql)
                .await
                .map_err(|e| StoreError::from(e).context(format!("schema migration {version}")))?;
            tx.execute(
                "INSERT INTO schema_migrations (version, applied_ms) VALUES ($1, $2)",
                &[version, &crate::time::now_ms()],
            )
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }
}

/// The URL without its password (for logs and `/healthz`).
fn redact(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(s), Some(at)) if at > s => {
            let user = &url[s + 3..at];
            let user = user.split(':').next().unwrap_or("");
            format!("{}{user}@{}", &url[..s + 3], &url[at + 1..])
        }
        _ => url.to_string(),
    }
}

/// Listens on [`CHANNEL`] and wakes the dispatcher at each notification; reconnects
/// after a second when the connection drops (and wakes it then too: work may have been
/// queued meanwhile).
async fn listen(config: tokio_postgres::Config, wake: Arc<Notify>) {
    loop {
        match config.connect(NoTls).await {
            Ok((client, mut conn)) => {
                let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
                let pump = tokio::spawn(async move {
                    loop {
                        let msg = std::future::poll_fn(|cx| conn.poll_message(cx)).await;
                        match msg {
                            Some(Ok(tokio_postgres::AsyncMessage::Notification(_))) => {
                                if tx.send(()).is_err() {
                                    return;
                                }
                            }
                            Some(Ok(_)) => {}
                            Some(Err(_)) | None => return,
                        }
                    }
                });
                if client
                    .batch_execute(&format!("LISTEN {CHANNEL}"))
                    .await
                    .is_ok()
                {
                    wake.notify_one();
                    while rx.recv().await.is_some() {
                        wake.notify_one();
                    }
                }
                pump.abort();
                tracing::warn!("the LISTEN connection to PostgreSQL dropped; reconnecting");
            }
            Err(e) => tracing::warn!(error = %e, "cannot LISTEN on PostgreSQL; retrying"),
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
        wake.notify_one();
    }
}

impl Drop for PgStore {
    fn drop(&mut self) {
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

impl JobStore for PgStore {
    fn insert(&self, job: &NewJob, now_ms: i64) -> StoreResult<JobRecord> {
        let progress = progress_json(&job.progress)?;
        self.block(async {
            let mut c = self.pool.get().await?;
            let tx = c.transaction().await?;
            let row = tx
                .query_one(
                    &format!(
                        "INSERT INTO jobs (kind, status, label, name, spec, created_ms, progress)
                         VALUES ($1, 'queued', $2, $3, $4, $5, $6) RETURNING {COLUMNS}"
                    ),
                    &[
                        &job.kind.as_str(),
                        &job.label,
                        &job.name,
                        &job.spec,
                        &now_ms,
                        &progress,
                    ],
                )
                .await?;
            let rec = record(&row)?;
            tx.execute(
                "INSERT INTO work_items (job, idx, state) SELECT $1, i, 'queued' FROM generate_series(0, $2 - 1) AS i",
                &[&key(rec.id), &int(job.items())],
            )
            .await?;
            tx.execute("SELECT pg_notify($1, '')", &[&CHANNEL]).await?;
            tx.commit().await?;
            Ok(rec)
        })
    }

    fn async_reader(&self) -> Option<Arc<dyn AsyncReader>> {
        Some(self.reader.clone())
    }

    fn get(&self, id: u64) -> StoreResult<Option<JobRecord>> {
        self.block(self.reader.get(id))
    }

    fn list(
        &self,
        status: Option<JobStatus>,
        limit: u32,
        offset: u64,
    ) -> StoreResult<(Vec<JobRecord>, u64)> {
        let filter = status.map(|s| s.as_str()).unwrap_or("").to_string();
        let offset = i64::try_from(offset).unwrap_or(i64::MAX);
        self.block(async {
            let c = self.pool.get().await?;
            let cond = "($1 = '' OR status = $1)";
            let total: i64 = c
                .query_one(&format!("SELECT COUNT(*) FROM jobs WHERE {cond}"), &[&filter])
                .await?
                .try_get(0)?;
            let rows = c
                .query(
                    &format!(
                        "SELECT {COLUMNS} FROM jobs WHERE {cond} ORDER BY id DESC LIMIT $2 OFFSET $3"
                    ),
                    &[&filter, &i64::from(limit), &offset],
                )
                .await?;
            let recs = rows.iter().map(record).collect::<StoreResult<Vec<_>>>()?;
            Ok((recs, total as u64))
        })
    }

    fn claim(&self, owner: &str, now_ms: i64, lease_ms: i64) -> StoreResult<Option<Claimed>> {
        self.block(async {
            let c = self.pool.get().await?;
            let claim = c
                .prepare_cached(concat!(
                    "WITH ",
                    claim_search!(),
                    " UPDATE work_items w SET state = 'running', owner = $2, lease_until = $3, attempts = w.attempts + 1
                      FROM c WHERE w.job = c.job AND w.idx = c.idx
                      RETURNING w.job, w.idx, w.attempts, c.state, w.released"
                ))
                .await?;
            let row = c
                .query_opt(&claim, &[&now_ms, &owner, &(now_ms + lease_ms)])
                .await?;
            let Some(row) = row else {
                return Ok(None);
            };
            let state: String = row.try_get(3)?;
            Ok(Some(Claimed {
                job: row.try_get::<_, i64>(0)? as u64,
                index: u32::try_from(row.try_get::<_, i32>(1)?).unwrap_or(0),
                attempts: u32::try_from(row.try_get::<_, i32>(2)?).unwrap_or(0),
                released: u32::try_from(row.try_get::<_, i32>(4)?).unwrap_or(0),
                took_over: state == "running",
            }))
        })
    }

    fn claim_more(
        &self,
        job: u64,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
        max: u32,
    ) -> StoreResult<Vec<Claimed>> {
        self.block(async {
            let c = self.pool.get().await?;
            // The claim search within one job: its open items by index (the primary
            // key), locked `FOR UPDATE SKIP LOCKED` as at a claim.
            let claim = c
                .prepare_cached(
                    "WITH c AS (
                         SELECT w.job, w.idx, w.state FROM work_items w
                         WHERE w.job = $4
                           AND (w.state = 'queued' OR (w.state = 'running' AND w.lease_until < $1))
                           AND (SELECT j.status IN ('queued', 'running') AND NOT j.cancel_requested FROM jobs j WHERE j.id = w.job)
                         ORDER BY w.idx LIMIT $5 FOR UPDATE OF w SKIP LOCKED)
                     UPDATE work_items w SET state = 'running', owner = $2, lease_until = $3, attempts = w.attempts + 1
                     FROM c WHERE w.job = c.job AND w.idx = c.idx
                     RETURNING w.idx, w.attempts, c.state, w.released",
                )
                .await?;
            let rows = c
                .query(
                    &claim,
                    &[
                        &now_ms,
                        &owner,
                        &(now_ms + lease_ms),
                        &key(job),
                        &i64::from(max),
                    ],
                )
                .await?;
            let mut claimed = rows
                .iter()
                .map(|row| {
                    let state: String = row.try_get(2)?;
                    Ok(Claimed {
                        job,
                        index: u32::try_from(row.try_get::<_, i32>(0)?).unwrap_or(0),
                        attempts: u32::try_from(row.try_get::<_, i32>(1)?).unwrap_or(0),
                        released: u32::try_from(row.try_get::<_, i32>(3)?).unwrap_or(0),
                        took_over: state == "running",
                    })
                })
                .collect::<Result<Vec<_>, tokio_postgres::Error>>()?;
            claimed.sort_by_key(|c| c.index);
            Ok(claimed)
        })
    }

    fn unclaim(&self, item: &Claimed, owner: &str) -> StoreResult<()> {
        self.block(async {
            let c = self.pool.get().await?;
            c.execute(
                "UPDATE work_items SET state = 'queued', owner = NULL, lease_until = NULL, attempts = attempts - 1
                 WHERE job = $1 AND idx = $2 AND owner = $3 AND state = 'running'",
                &[&key(item.job), &int(item.index), &owner],
            )
            .await?;
            c.execute("SELECT pg_notify($1, '')", &[&CHANNEL]).await?;
            Ok(())
        })
    }

    fn start(&self, item: &Claimed, now_ms: i64, max_attempts: u32) -> StoreResult<Started> {
        self.block(async {
            let mut c = self.pool.get().await?;
            let tx = c.transaction().await?;
            let id = key(item.job);
            let status: Option<String> = tx
                .query_opt("SELECT status FROM jobs WHERE id = $1 FOR UPDATE", &[&id])
                .await?
                .map(|r| r.try_get(0))
                .transpose()?;
            let before = item.charged_before();
            let started = match status.as_deref() {
                Some("queued") | Some("running") => {
                    if before < i64::from(max_attempts) {
                        tx.execute(
                            "UPDATE jobs SET started_ms = CASE WHEN status = 'queued' THEN $2 ELSE started_ms END,
                                             status = 'running', attempts = GREATEST(attempts, $3) WHERE id = $1",
                            &[&id, &now_ms, &int(item.attempts)],
                        )
                        .await?;
                        Some(true)
                    } else {
                        tx.execute(
                            "UPDATE jobs SET status = 'failed', finished_ms = $2, error_code = $3, error_msg = $4,
                                             attempts = GREATEST(attempts, $5) WHERE id = $1",
                            &[
                                &id,
                                &now_ms,
                                &GAVE_UP,
                                &gave_up_message(before),
                                &i32::try_from(before).unwrap_or(i32::MAX),
                            ],
                        )
                        .await?;
                        drop_work(&tx, id).await?;
                        Some(false)
                    }
                }
                _ => None,
            };
            let rec = get_with(&tx, item.job).await?;
            let spec = match started {
                Some(true) => Some(
                    tx.query_one("SELECT spec FROM jobs WHERE id = $1", &[&id])
                        .await?
                        .try_get::<_, String>(0)?,
                ),
                _ => None,
            };
            tx.commit().await?;
            Ok(match (started, rec, spec) {
                (Some(true), Some(record), Some(spec)) => Started::Running { record, spec },
                (Some(false), Some(rec), _) => Started::GaveUp(rec),
                _ => Started::NotQueued,
            })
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
        let updates = progress
            .iter()
            .map(|(id, p)| Ok((key(*id), progress_json(p)?, int(p.runs_done))))
            .collect::<StoreResult<Vec<_>>>()?;
        let follow_keys: Vec<i64> = follow.iter().map(|&id| key(id)).collect();
        self.block(async {
            // Statements of their own, not one transaction: each takes its row locks in
            // the order every other write takes them (a job before its items), so a
            // heartbeat never deadlocks with a sweep's row being stored.
            let mut c = self.pool.get().await?;
            c.execute(
                "UPDATE work_items SET lease_until = $2 WHERE owner = $1 AND state = 'running'",
                &[&owner, &(now_ms + lease_ms)],
            )
            .await?;
            for (id, p, done) in &updates {
                c.execute(
                    "UPDATE jobs SET progress = $2, runs_done = $3 WHERE id = $1 AND status = 'running' AND runs_done <= $3",
                    &[id, p, done],
                )
                .await?;
            }
            // Cancelled jobs that nobody holds any more (their instance died).
            let orphans = c
                .query(
                    "SELECT id FROM jobs j WHERE status = 'running' AND cancel_requested
                       AND NOT EXISTS (SELECT 1 FROM work_items w WHERE w.job = j.id AND w.state = 'running' AND w.lease_until >= $1)",
                    &[&now_ms],
                )
                .await?;
            for o in orphans {
                let id: i64 = o.try_get(0)?;
                let tx = c.transaction().await?;
                let n = tx
                    .execute(
                        "UPDATE jobs SET status = 'cancelled', finished_ms = $2 WHERE id = $1 AND status = 'running'",
                        &[&id, &now_ms],
                    )
                    .await?;
                if n > 0 {
                    drop_work(&tx, id).await?;
                }
                tx.commit().await?;
            }
            let found = c
                .query(
                    "SELECT id, status, cancel_requested FROM jobs WHERE id = ANY($1)",
                    &[&follow_keys],
                )
                .await?;
            let mut states = Vec::with_capacity(follow.len());
            for &id in follow {
                let row = found
                    .iter()
                    .find(|r| r.try_get::<_, i64>(0).ok() == Some(key(id)));
                let (status, cancel) = match row {
                    Some(r) => (
                        JobStatus::parse(&r.try_get::<_, String>(1)?),
                        r.try_get::<_, bool>(2)?,
                    ),
                    None => (None, false),
                };
                states.push(JobState {
                    id,
                    status,
                    cancel_requested: cancel,
                });
            }
            Ok(states)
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
        self.block(async {
            let mut c = self.pool.get().await?;
            let tx = c.transaction().await?;
            let n = tx
                .execute(
                    "UPDATE jobs SET status = $2, result = $3, error_code = $4, error_msg = $5, progress = $6, finished_ms = $7
                     WHERE id = $1 AND status = 'running'",
                    &[&key(id), &status, &result, &code, &msg, &progress, &now_ms],
                )
                .await?;
            if n > 0 {
                drop_work(&tx, key(id)).await?;
            }
            tx.commit().await?;
            Ok(n > 0)
        })
    }

    fn fail(&self, id: u64, error: &JobError, now_ms: i64) -> StoreResult<bool> {
        self.block(async {
            let mut c = self.pool.get().await?;
            let tx = c.transaction().await?;
            let n = tx
                .execute(
                    "UPDATE jobs SET status = 'failed', error_code = $2, error_msg = $3, finished_ms = $4
                     WHERE id = $1 AND status IN ('queued', 'running')",
                    &[&key(id), &error.code, &error.message, &now_ms],
                )
                .await?;
            drop_work(&tx, key(id)).await?;
            tx.commit().await?;
            Ok(n > 0)
        })
    }

    fn cancel_queued(&self, id: u64, now_ms: i64) -> StoreResult<bool> {
        self.block(async {
            let mut c = self.pool.get().await?;
            let tx = c.transaction().await?;
            let n = tx
                .execute(
                    "UPDATE jobs SET status = 'cancelled', finished_ms = $2 WHERE id = $1 AND status = 'queued'",
                    &[&key(id), &now_ms],
                )
                .await?;
            if n > 0 {
                drop_work(&tx, key(id)).await?;
            }
            tx.commit().await?;
            Ok(n > 0)
        })
    }

    fn request_cancel(&self, id: u64) -> StoreResult<bool> {
        self.block(async {
            let c = self.pool.get().await?;
            let n = c
                .execute(
                    "UPDATE jobs SET cancel_requested = TRUE WHERE id = $1 AND status = 'running'",
                    &[&key(id)],
                )
                .await?;
            Ok(n > 0)
        })
    }

    fn release(&self, item: &Claimed, owner: &str) -> StoreResult<()> {
        self.block(async {
            let mut c = self.pool.get().await?;
            let tx = c.transaction().await?;
            let id = key(item.job);
            tx.execute("SELECT 1 FROM jobs WHERE id = $1 FOR UPDATE", &[&id])
                .await?;
            tx.execute(
                "UPDATE work_items SET state = 'queued', owner = NULL, lease_until = NULL, released = released + 1
                 WHERE job = $1 AND idx = $2 AND owner = $3 AND state = 'running'",
                &[&id, &int(item.index), &owner],
            )
            .await?;
            tx.execute(
                "UPDATE jobs SET status = 'queued', started_ms = NULL WHERE id = $1 AND status = 'running'
                 AND NOT EXISTS (SELECT 1 FROM work_items WHERE job = $1 AND state = 'running')",
                &[&id],
            )
            .await?;
            tx.execute("SELECT pg_notify($1, '')", &[&CHANNEL]).await?;
            tx.commit().await?;
            Ok(())
        })
    }

    fn recover(&self) -> StoreResult<u64> {
        self.block(async {
            let c = self.pool.get().await?;
            let n: i64 = c
                .query_one("SELECT COUNT(*) FROM jobs WHERE status = 'queued'", &[])
                .await?
                .try_get(0)?;
            Ok(n as u64)
        })
    }

    fn result(&self, id: u64) -> StoreResult<Option<String>> {
        self.block(async {
            let c = self.pool.get().await?;
            let row = c
                .query_opt("SELECT result FROM jobs WHERE id = $1", &[&key(id)])
                .await?;
            Ok(row.map(|r| r.try_get(0)).transpose()?.flatten())
        })
    }

    fn put_sweep_row(&self, job: u64, index: u32, row: &str) -> StoreResult<RowStored> {
        self.block(async {
            let mut c = self.pool.get().await?;
            let tx = c.transaction().await?;
            let id = key(job);
            // The job's row lock orders the completions of one sweep: exactly one of
            // them sees every other item done.
            let running = tx
                .query_opt(
                    "SELECT 1 FROM jobs WHERE id = $1 AND status = 'running' FOR UPDATE",
                    &[&id],
                )
                .await?
                .is_some();
            if !running {
                return Ok(RowStored::NotRunning);
            }
            tx.execute(
                "INSERT INTO sweep_rows (job, idx, row) VALUES ($1, $2, $3) ON CONFLICT (job, idx) DO NOTHING",
                &[&id, &int(index), &row],
            )
            .await?;
            let open: i64 = tx
                .query_one(
                    "SELECT COUNT(*) FROM work_items WHERE job = $1 AND idx <> $2 AND state <> 'done'",
                    &[&id, &int(index)],
                )
                .await?
                .try_get(0)?;
            let out = if open == 0 {
                RowStored::Last
            } else {
                tx.execute(
                    "UPDATE work_items SET state = 'done', owner = NULL, lease_until = NULL WHERE job = $1 AND idx = $2",
                    &[&id, &int(index)],
                )
                .await?;
                let done: i64 = tx
                    .query_one(
                        "SELECT COUNT(*) FROM work_items WHERE job = $1 AND state = 'done'",
                        &[&id],
                    )
                    .await?
                    .try_get(0)?;
                RowStored::Done {
                    done: u32::try_from(done).unwrap_or(u32::MAX),
                }
            };
            tx.commit().await?;
            Ok(out)
        })
    }

    fn sweep_rows(&self, job: u64) -> StoreResult<Vec<(u32, String)>> {
        self.block(async {
            let c = self.pool.get().await?;
            let rows = c
                .query(
                    "SELECT idx, row FROM sweep_rows WHERE job = $1 ORDER BY idx",
                    &[&key(job)],
                )
                .await?;
            rows.iter()
                .map(|r| {
                    Ok((
                        u32::try_from(r.try_get::<_, i32>(0)?).unwrap_or(0),
                        r.try_get(1)?,
                    ))
                })
                .collect()
        })
    }

    fn delete(&self, id: u64) -> StoreResult<bool> {
        self.block(async {
            let c = self.pool.get().await?;
            Ok(c.execute("DELETE FROM jobs WHERE id = $1", &[&key(id)])
                .await?
                > 0)
        })
    }

    fn counts(&self) -> StoreResult<Vec<(JobStatus, u64)>> {
        let found: Vec<(String, i64)> = self.block(async {
            let c = self.pool.get().await?;
            let rows = c
                .query("SELECT status, COUNT(*) FROM jobs GROUP BY status", &[])
                .await?;
            rows.iter()
                .map(|r| Ok((r.try_get(0)?, r.try_get(1)?)))
                .collect()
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
        self.block(async {
            let c = self.pool.get().await?;
            let r = c
                .query_one(
                    "SELECT COUNT(*) FILTER (WHERE state = 'queued'),
                            COUNT(*) FILTER (WHERE state = 'running' AND lease_until >= $1),
                            COUNT(*) FILTER (WHERE state = 'running' AND lease_until < $1)
                     FROM work_items",
                    &[&now_ms],
                )
                .await?;
            Ok(ClusterCounts {
                items_queued: r.try_get::<_, i64>(0)? as u64,
                leases: r.try_get::<_, i64>(1)? as u64,
                expired: r.try_get::<_, i64>(2)? as u64,
            })
        })
    }

    fn prune(&self, keep: u64) -> StoreResult<u64> {
        self.block(async {
            let c = self.pool.get().await?;
            let total: i64 = c
                .query_one("SELECT COUNT(*) FROM jobs", &[])
                .await?
                .try_get(0)?;
            let excess = total - i64::try_from(keep).unwrap_or(i64::MAX);
            if excess <= 0 {
                return Ok(0);
            }
            let n = c
                .execute(
                    "DELETE FROM jobs WHERE id IN (SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') ORDER BY id LIMIT $1)",
                    &[&excess],
                )
                .await?;
            Ok(n)
        })
    }

    fn wakeups(&self) -> Option<Arc<Notify>> {
        Some(self.wake.clone())
    }

    fn describe(&self) -> StoreResult<serde_json::Value> {
        self.block(async {
            let c = self.pool.get().await?;
            let version: String = c.query_one("SHOW server_version", &[]).await?.try_get(0)?;
            let schema: i64 = c
                .query_one("SELECT MAX(version) FROM schema_migrations", &[])
                .await?
                .try_get(0)?;
            let (status, reads) = (self.pool.status(), self.reader.pool.status());
            Ok(serde_json::json!({
                "kind": "postgres",
                "version": version,
                "schema_version": schema,
                "url": self.url,
                "pool": {"size": status.size, "available": status.available, "max": status.max_size},
                "status_read_pool": {"size": reads.size, "available": reads.available, "max": reads.max_size},
            }))
        })
    }
}
