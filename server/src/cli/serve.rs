//! `coopsim serve`: the REST job service and the browser page, until SIGINT or SIGTERM.

use super::{Failure, invalid};
use std::path::PathBuf;

/// The target of this command's log lines: the binary's crate, as when they were
/// written in `main.rs`, so that log filters (`COOPSIM_LOG=coopsim=warn`) and the lines
/// themselves are what they were.
const LOG_TARGET: &str = "coopsim";

#[derive(clap::Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "COOPSIM_ADDR", default_value = "127.0.0.1:8080")]
    addr: std::net::SocketAddr,
    /// SQLite database file (created if missing); not used with --database-url.
    #[arg(long, env = "COOPSIM_DB", default_value = "coopsim.db")]
    db: PathBuf,
    /// PostgreSQL database (postgres://user[:password]@host:port/dbname, or
    /// postgres://user@/dbname?host=/socket/dir): several instances on one database
    /// share the queue, the sweeps, progress and cancel.
    #[arg(long, env = "COOPSIM_DATABASE_URL")]
    database_url: Option<String>,
    /// Lease of a work item in milliseconds: an instance that dies loses its work to
    /// the others after at most this long (renewed every quarter lease, at most every
    /// 250 ms).
    #[arg(long, env = "COOPSIM_LEASE_MS", default_value_t = 10_000)]
    lease_ms: u64,
    /// Simulations running at once (default: the number of cores).
    #[arg(long, env = "COOPSIM_WORKERS")]
    workers: Option<usize>,
    /// Runs of a sweep one worker runs together in SIMD lanes: 1 (every run alone), 2,
    /// 4 or 8 (default: one SIMD register, 2 in a default x86-64 build, 4 with AVX).
    #[arg(long, env = "COOPSIM_LANES")]
    lanes: Option<usize>,
    /// Queued jobs before submissions are refused with 429.
    #[arg(long, env = "COOPSIM_QUEUE_LIMIT", default_value_t = 1000)]
    queue_limit: usize,
    /// Largest request body in bytes.
    #[arg(long, env = "COOPSIM_MAX_BODY_BYTES", default_value_t = 4 << 20)]
    max_body_bytes: usize,
    /// Integration steps allowed per job (all runs of a sweep together).
    #[arg(long, env = "COOPSIM_MAX_JOB_STEPS", default_value_t = 1_000_000_000)]
    max_job_steps: u64,
    /// Runs allowed per sweep.
    #[arg(long, env = "COOPSIM_MAX_SWEEP_RUNS", default_value_t = 4096)]
    max_sweep_runs: usize,
    /// Jobs kept in the database; beyond it the oldest finished ones are deleted.
    #[arg(long, env = "COOPSIM_MAX_STORED_JOBS", default_value_t = 10_000)]
    max_stored_jobs: u64,
    /// Recorded samples allowed per run (its whole result is stored): checked at
    /// submission (422) and again before the run.
    #[arg(long, env = "COOPSIM_MAX_RUN_SAMPLES", default_value_t = 100_000)]
    max_run_samples: u64,
    /// Starts allowed per job: a job whose every attempt was cut short (a crash or a
    /// lost lease during the run; a graceful stop is not counted) ends failed ("gave
    /// up after N attempts").
    #[arg(long, env = "COOPSIM_MAX_ATTEMPTS", default_value_t = 3)]
    max_attempts: u32,
    /// An origin (scheme://host[:port]) whose pages may call the API, besides this
    /// server's own page; repeat, or separate with commas. Default: none.
    #[arg(
        long = "cors-origin",
        env = "COOPSIM_CORS_ORIGIN",
        value_delimiter = ',',
        value_name = "ORIGIN"
    )]
    cors_origins: Vec<String>,
    /// Directory of the browser page (default: web/ of the source tree when built).
    #[arg(long, env = "COOPSIM_WEB_DIR")]
    web_dir: Option<PathBuf>,
    /// The instructor token (16 to 512 visible ASCII characters) that unlocks the labs'
    /// answers and class sheets (clients send `Authorization: Bearer TOKEN`). Prefer the
    /// environment variable: a command line is visible to other users. Default: none,
    /// and the server gives no answers.
    #[arg(
        long,
        env = "COOPSIM_INSTRUCTOR_TOKEN",
        hide_env_values = true,
        value_name = "TOKEN"
    )]
    instructor_token: Option<String>,
}

pub fn serve(args: ServeArgs) -> Result<(), Failure> {
    use tracing_subscriber::EnvFilter;
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_env("COOPSIM_LOG")
                .unwrap_or_else(|_| EnvFilter::new("info,tower_http=warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let bad = |field: &str, why: &str| invalid(format!("--{field}: {why}"));
    if args.workers == Some(0) {
        return Err(bad("workers", "must be at least 1"));
    }
    if let Some(l) = args.lanes
        && ![1, 2, 4, 8].contains(&l)
    {
        return Err(bad("lanes", &format!("must be 1, 2, 4 or 8, got {l}")));
    }
    if args.queue_limit == 0 {
        return Err(bad("queue-limit", "must be at least 1"));
    }
    if args.max_sweep_runs == 0 {
        return Err(bad("max-sweep-runs", "must be at least 1"));
    }
    if args.lease_ms < 100 {
        return Err(bad("lease-ms", "must be at least 100"));
    }
    if let Some(url) = &args.database_url
        && !(url.starts_with("postgres://") || url.starts_with("postgresql://"))
    {
        return Err(bad(
            "database-url",
            "must start with postgres:// or postgresql://",
        ));
    }
    if args.max_attempts == 0 {
        return Err(bad("max-attempts", "must be at least 1"));
    }
    let cors_origins = args
        .cors_origins
        .iter()
        .map(|o| coopsim_server::parse_origin(o.trim()).map_err(|e| bad("cors-origin", &e)))
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(dir) = &args.web_dir
        && !dir.join("index.html").exists()
    {
        return Err(bad(
            "web-dir",
            &format!("{} has no index.html", dir.display()),
        ));
    }
    let instructor_token = args
        .instructor_token
        .as_deref()
        .map(coopsim_server::auth::InstructorToken::new)
        .transpose()
        .map_err(|e| bad("instructor-token", &e))?;
    let defaults = coopsim_server::ServeConfig::default();
    let config = coopsim_server::ServeConfig {
        addr: args.addr,
        db: args.db,
        database_url: args.database_url,
        limits: coopsim_server::jobs::Limits {
            workers: args.workers.unwrap_or(defaults.limits.workers),
            queue_limit: args.queue_limit,
            max_job_steps: args.max_job_steps,
            max_sweep_runs: args.max_sweep_runs,
            max_stored_jobs: args.max_stored_jobs,
            max_run_samples: args.max_run_samples,
            max_attempts: args.max_attempts,
            lease_ms: args.lease_ms,
            lanes: args.lanes.unwrap_or(defaults.limits.lanes),
        },
        max_body_bytes: args.max_body_bytes,
        web_dir: args.web_dir.or(defaults.web_dir),
        shutdown_grace: defaults.shutdown_grace,
        cors_origins,
        instructor_token,
    };
    match &config.web_dir {
        None => {
            tracing::warn!(target: LOG_TARGET, "no web page directory (web/index.html not found): serving the API only")
        }
        Some(dir) if !dir.join("pkg/coopsim_sim.js").exists() => tracing::warn!(
            target: LOG_TARGET,
            "{} has no pkg/ (the page's wasm build): run `bash scripts/build-web.sh` first, or start with `bash scripts/serve.sh`",
            dir.display()
        ),
        Some(_) => {}
    }
    let rt = tokio::runtime::Runtime::new().map_err(|e| Failure {
        message: format!("cannot start the runtime: {e}"),
        code: 1,
    })?;
    rt.block_on(async move {
        let server = coopsim_server::Server::start(config)
            .await
            .map_err(|e| Failure {
                message: e,
                code: 1,
            })?;
        eprintln!(
            "coopsim serving on http://{} (API docs at http://{}/docs)",
            server.addr, server.addr
        );
        shutdown_signal().await;
        tracing::info!(target: LOG_TARGET, "shutting down: running jobs are re-queued");
        server.shutdown().await;
        Ok(())
    })
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
