//! The coopsim job service: long regulation runs and parameter sweeps over a REST API
//! (axum), persisted in SQLite or, for several instances sharing one queue, PostgreSQL, simulated by `coopsim-sim` on a bounded set of blocking
//! threads. The browser page (`web/`) is served at `/`.
//!
//! * [`api`]: the `/v1` routes and their OpenAPI document;
//! * [`jobs`]: queue, workers, cancellation, progress, shutdown;
//! * [`auth`]: the instructor token and the check of the routes that give answers;
//! * [`labs`]: teaching labs: class sheets, grading;
//! * [`store`]: the persistence and coordination trait, with the SQLite and PostgreSQL stores;
//! * [`problem`]: RFC 9457 problem details and the body and query extractors;
//! * [`web`]: the page's files and their headers;
//! * [`metrics`]: the Prometheus exposition.

pub mod api;
pub mod auth;
pub mod jobs;
pub mod labs;
pub mod metrics;
pub mod pool;
pub mod problem;
pub mod store;
pub mod time;
pub mod web;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use jobs::{Limits, Manager};
use problem::ApiError;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use store::{JobStore, PgStore, SqliteStore};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::trace::TraceLayer;
use utoipa_swagger_ui::SwaggerUi;

/// Settings of `coopsim serve`.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub addr: SocketAddr,
    /// SQLite database file (created if missing), unless `database_url` is set.
    pub db: PathBuf,
    /// PostgreSQL (`postgres://user@host:port/db`): several instances share its queue.
    pub database_url: Option<String>,
    pub limits: Limits,
    /// Largest accepted request body [bytes].
    pub max_body_bytes: usize,
    /// Directory of the browser page (`index.html`, `pkg/`); `None` serves no page.
    pub web_dir: Option<PathBuf>,
    /// How long a shutdown waits for running jobs to be re-queued.
    pub shutdown_grace: Duration,
    /// Other origins (`scheme://host[:port]`) whose pages may call the API. None by
    /// default: only the page served here (same origin).
    pub cors_origins: Vec<HeaderValue>,
    /// The instructor token that unlocks the labs' answers (`None`: answers are off).
    pub instructor_token: Option<auth::InstructorToken>,
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            db: PathBuf::from("coopsim.db"),
            database_url: None,
            limits: Limits::default(),
            max_body_bytes: 4 << 20,
            web_dir: default_web_dir(),
            shutdown_grace: Duration::from_secs(10),
            cors_origins: Vec::new(),
            instructor_token: None,
        }
    }
}

/// `web/` of this checkout when it exists (running from the source tree), else none.
pub fn default_web_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../web"));
    dir.join("index.html").exists().then_some(dir)
}

/// Checks a `--cors-origin` value: an origin is `scheme://host[:port]`, nothing more.
pub fn parse_origin(s: &str) -> Result<HeaderValue, String> {
    let rest = s
        .strip_prefix("http://")
        .or_else(|| s.strip_prefix("https://"))
        .ok_or_else(|| format!("{s:?} is not an origin: it starts with http:// or https://"))?;
    if rest.is_empty() || rest.contains(['/', '?', '#', ' ']) {
        return Err(format!(
            "{s:?} is not an origin: scheme://host[:port], without a path"
        ));
    }
    HeaderValue::from_str(s).map_err(|e| format!("{s:?}: {e}"))
}

/// The whole application: API, OpenAPI document, Swagger UI, web page.
pub fn app(manager: Arc<Manager>, config: &ServeConfig) -> Router {
    app_with_routes(manager, config, Router::new())
}

/// [`app`] with `extra` routes merged in under the same layers (catch-panic, CORS,
/// origin check, limits). Production uses none; tests add routes of their own (for
/// example one that panics) without such a route existing in a build.
pub fn app_with_routes(
    manager: Arc<Manager>,
    config: &ServeConfig,
    extra: Router<api::AppState>,
) -> Router {
    let (api, openapi) = api::router(&manager.limits);
    let state = api::AppState {
        manager,
        instructor: config.instructor_token.clone().map(Arc::new),
    };
    let mut router = api
        .merge(extra)
        .route("/v1/{*rest}", axum::routing::any(api::api_not_found))
        .merge(SwaggerUi::new("/docs").external_url_unchecked("/openapi.json", openapi))
        .method_not_allowed_fallback(api::method_not_allowed);
    router = match &config.web_dir {
        Some(dir) => router.merge(web::page_routes(dir)),
        None => router,
    };
    let router = router.fallback(api::api_not_found).with_state(state);
    let allowed = Arc::new(config.cors_origins.clone());
    let mut router = router
        .layer(DefaultBodyLimit::max(config.max_body_bytes))
        .layer(axum::middleware::from_fn(move |req, next| {
            same_origin_only(allowed.clone(), req, next)
        }));
    if !config.cors_origins.is_empty() {
        router = router.layer(
            CorsLayer::new()
                .allow_origin(AllowOrigin::list(config.cors_origins.clone()))
                .allow_methods([Method::GET, Method::POST, Method::DELETE])
                .allow_headers([header::CONTENT_TYPE, header::AUTHORIZATION])
                .expose_headers([header::LOCATION, header::RETRY_AFTER])
                .max_age(Duration::from_secs(600)),
        );
    }
    router
        .layer(SetResponseHeaderLayer::if_not_present(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ))
        .layer(CatchPanicLayer::custom(problem::panic_response))
        .layer(CompressionLayer::new())
        .layer(TraceLayer::new_for_http())
}

/// Refuses (403) a request that changes something (any method but GET, HEAD and
/// OPTIONS) when it comes from a page of another origin than this server's and not one
/// of `allowed`: browsers send such requests without asking (a form post, a
/// `fetch` without custom headers) and only hide the answer, so the CORS policy alone
/// would not stop them. Requests without an `Origin` (curl, other programs) pass.
async fn same_origin_only(allowed: Arc<Vec<HeaderValue>>, req: Request, next: Next) -> Response {
    let safe = matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS);
    if let (false, Some(origin)) = (safe, req.headers().get(header::ORIGIN)) {
        let host = req
            .headers()
            .get(header::HOST)
            .and_then(|h| h.to_str().ok());
        let same = match (origin.to_str().ok(), host) {
            (Some(o), Some(h)) => {
                o.strip_prefix("http://")
                    .or_else(|| o.strip_prefix("https://"))
                    == Some(h)
            }
            _ => false,
        };
        if !same && !allowed.iter().any(|a| a == origin) {
            let shown = origin.to_str().unwrap_or("?");
            return ApiError::new(
                StatusCode::FORBIDDEN,
                "cross-origin",
                "Cross-origin request refused",
                format!(
                    "a page of {shown} may not change jobs here (allow it with --cors-origin {shown})"
                ),
            )
            .into_response();
        }
    }
    next.run(req).await
}

/// Opens the store `config` names (on a blocking thread: both drivers block here).
pub async fn open_store(config: &ServeConfig) -> Result<Arc<dyn JobStore>, String> {
    let (db, url) = (config.db.clone(), config.database_url.clone());
    let pool = config.limits.workers * 2 + 8;
    tokio::task::spawn_blocking(move || match url {
        Some(url) => PgStore::connect(&url, pool)
            .map(|s| Arc::new(s) as Arc<dyn JobStore>)
            .map_err(|e| format!("cannot open the database: {e}")),
        None => SqliteStore::open(&db)
            .map(|s| Arc::new(s) as Arc<dyn JobStore>)
            .map_err(|e| format!("cannot open the database {}: {e}", db.display())),
    })
    .await
    .map_err(|e| e.to_string())?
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
    /// Opens the store (PostgreSQL when `database_url` is set, else the SQLite file;
    /// migrations run first), re-queues interrupted jobs (SQLite), binds and serves (on
    /// the current tokio runtime).
    pub async fn start(config: ServeConfig) -> Result<Server, String> {
        let store = open_store(&config).await?;
        Server::start_with_store(config, store).await
    }

    /// [`Server::start`] over another store (`config.db` is not used).
    pub async fn start_with_store(
        config: ServeConfig,
        store: Arc<dyn JobStore>,
    ) -> Result<Server, String> {
        Server::start_with_routes(config, store, Router::new()).await
    }

    /// [`Server::start_with_store`] with extra routes (see [`app_with_routes`]).
    pub async fn start_with_routes(
        config: ServeConfig,
        store: Arc<dyn JobStore>,
        extra: Router<api::AppState>,
    ) -> Result<Server, String> {
        let limits = config.limits.clone();
        let manager = tokio::task::spawn_blocking({
            let handle = tokio::runtime::Handle::current();
            move || {
                let _guard = handle.enter();
                Manager::start(store, limits)
            }
        })
        .await
        .map_err(|e| e.to_string())?
        .map_err(|e| e.to_string())?;
        let listener = tokio::net::TcpListener::bind(config.addr)
            .await
            .map_err(|e| format!("cannot listen on {}: {e}", config.addr))?;
        let addr = listener.local_addr().map_err(|e| e.to_string())?;
        let app = app_with_routes(manager.clone(), &config, extra);
        let (stop, mut stopped) = tokio::sync::watch::channel(false);
        let task = tokio::spawn(async move {
            axum::serve(listener, app)
                .with_graceful_shutdown(async move {
                    let _ = stopped.wait_for(|s| *s).await;
                })
                .await
        });
        let db = match &config.database_url {
            Some(_) => "postgres".to_string(),
            None => config.db.display().to_string(),
        };
        tracing::info!(%addr, %db, instance = %manager.instance, workers = config.limits.workers, instructor_token = config.instructor_token.is_some(), "coopsim serving");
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
