//! The coopsim job service: long regulation runs and parameter sweeps over a REST API
//! (axum), persisted in SQLite, simulated by `coopsim-sim` on a bounded set of blocking
//! threads. The browser page (`web/`) is served at `/`.
//!
//! * [`api`]: the `/v1` routes and their OpenAPI document;
//! * [`jobs`]: queue, workers, cancellation, progress, shutdown;
//! * [`store`]: the persistence trait and its SQLite implementation;
//! * [`problem`]: RFC 9457 problem details and the JSON body extractor.

pub mod api;
pub mod jobs;
pub mod pool;
pub mod problem;
pub mod store;
pub mod time;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use jobs::{Limits, Manager};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use store::{JobStore, SqliteStore};
use tower_http::compression::CompressionLayer;
use tower_http::services::ServeDir;
use tower_http::trace::TraceLayer;
use utoipa_swagger_ui::SwaggerUi;

/// Settings of `coopsim serve`.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub addr: SocketAddr,
    /// SQLite database file (created if missing).
    pub db: PathBuf,
    pub limits: Limits,
    /// Largest accepted request body [bytes].
    pub max_body_bytes: usize,
    /// Directory of the browser page (`index.html`, `pkg/`); `None` serves no page.
    pub web_dir: Option<PathBuf>,
    /// How long a shutdown waits for running jobs to be re-queued.
    pub shutdown_grace: Duration,
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            db: PathBuf::from("coopsim.db"),
            limits: Limits::default(),
            max_body_bytes: 4 << 20,
            web_dir: default_web_dir(),
            shutdown_grace: Duration::from_secs(10),
        }
    }
}

/// `web/` of this checkout when it exists (running from the source tree), else none.
pub fn default_web_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../web"));
    dir.join("index.html").exists().then_some(dir)
}

/// The whole application: API, OpenAPI document, Swagger UI, web page.
pub fn app(manager: Arc<Manager>, config: &ServeConfig) -> Router {
    let (api, openapi) = api::router();
    let state = api::AppState { manager };
    let mut router = api
        .route("/v1/{*rest}", axum::routing::any(api::api_not_found))
        .merge(SwaggerUi::new("/docs").url("/openapi.json", openapi))
        .method_not_allowed_fallback(api::method_not_allowed)
        .with_state(state);
    router = match &config.web_dir {
        Some(dir) => {
            router.fallback_service(ServeDir::new(dir).append_index_html_on_directories(true))
        }
        None => router.fallback(api::api_not_found),
    };
    router
        .layer(DefaultBodyLimit::max(config.max_body_bytes))
        .layer(CompressionLayer::new())
        .layer(TraceLayer::new_for_http())
}

/// A running server.
pub struct Server {
    pub addr: SocketAddr,
    pub manager: Arc<Manager>,
    stop: tokio::sync::watch::Sender<bool>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
    grace: Duration,
}

impl Server {
    /// Opens the store, re-queues interrupted jobs, binds and serves (on the current
    /// tokio runtime).
    pub async fn start(config: ServeConfig) -> Result<Server, String> {
        let db = config.db.clone();
        let store: Arc<dyn JobStore> = Arc::new(
            tokio::task::spawn_blocking(move || SqliteStore::open(&db))
                .await
                .map_err(|e| e.to_string())?
                .map_err(|e| format!("cannot open the database {}: {e}", config.db.display()))?,
        );
        let manager = Manager::start(store, config.limits.clone()).map_err(|e| e.to_string())?;
        let listener = tokio::net::TcpListener::bind(config.addr)
            .await
            .map_err(|e| format!("cannot listen on {}: {e}", config.addr))?;
        let addr = listener.local_addr().map_err(|e| e.to_string())?;
        let app = app(manager.clone(), &config);
        let (stop, mut stopped) = tokio::sync::watch::channel(false);
        let task = tokio::spawn(async move {
            axum::serve(listener, app)
                .with_graceful_shutdown(async move {
                    let _ = stopped.wait_for(|s| *s).await;
                })
                .await
        });
        tracing::info!(%addr, db = %config.db.display(), workers = config.limits.workers, "coopsim serving");
        Ok(Server {
            addr,
            manager,
            stop,
            task,
            grace: config.shutdown_grace,
        })
    }

    /// Graceful shutdown: stop accepting, re-queue running jobs, close connections.
    pub async fn shutdown(self) {
        self.manager.shutdown(self.grace).await;
        self.stop.send_replace(true);
        match tokio::time::timeout(Duration::from_secs(5), self.task).await {
            Ok(Ok(Ok(()))) => {}
            Ok(Ok(Err(e))) => tracing::error!(error = %e, "server error"),
            Ok(Err(e)) => tracing::error!(error = %e, "server task failed"),
            Err(_) => tracing::warn!("connections still open after 5 s; closing"),
        }
        tracing::info!("coopsim stopped");
    }
}
