//! The browser page: the `--web-dir` folder is served as a directory, limited to the
//! kinds of file a page is made of ([`is_page_file`]: [`PAGE_EXTENSIONS`], outside
//! [`NOT_SERVED_DIRS`] and hidden files), each with `Cache-Control` and a
//! `Content-Security-Policy`; every other path is a 404 problem document. The folder
//! also holds the page's build tools (`package.json`, `node_modules/`), its tests
//! (`tests/`) and benchmarks (`bench/`) and the wasm build's type declarations
//! (`pkg/*.d.ts`): none of them is served.

use crate::api::api_not_found;
use axum::Router;
use axum::extract::Request;
use axum::http::{HeaderName, HeaderValue, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tower_http::services::{ServeDir, ServeFile};
use tower_http::set_header::SetResponseHeaderLayer;

/// The extensions of the page's files: the document, its style sheets and scripts, the
/// icon, the wasm modules, KaTeX's fonts and the built-in robots' license texts
/// (`pkg/licenses/NAME.LICENSE`, linked from the page). `server/tests/page.rs` checks
/// that every file of these kinds in `web/` is one the page loads, and the other way
/// round.
pub const PAGE_EXTENSIONS: &[&str] = &[
    "html", "css", "js", "svg", "wasm", "woff2", "woff", "ttf", "LICENSE",
];

/// Folders never served, at any depth of `--web-dir`, whatever they hold: the page's
/// tests and benchmarks and npm packages.
pub const NOT_SERVED_DIRS: &[&str] = &["tests", "bench", "node_modules"];

/// Whether `path` (a request path relative to `--web-dir`, without its leading `/`)
/// names a file of the page: segments that are neither empty nor hidden (a leading
/// `.`, which also refuses `..`), no percent-encoding (no file of the page has a name
/// that needs one; a decoded `..` must not slip through), not in [`NOT_SERVED_DIRS`],
/// and an extension of [`PAGE_EXTENSIONS`].
pub fn is_page_file(path: &str) -> bool {
    let segments: Vec<&str> = path.split('/').collect();
    let plain = segments
        .iter()
        .all(|s| !s.is_empty() && !s.starts_with('.') && !s.contains(['%', '\\']));
    let excluded = segments.iter().any(|s| NOT_SERVED_DIRS.contains(s));
    let extension = segments
        .last()
        .and_then(|name| name.rsplit_once('.'))
        .is_some_and(|(stem, ext)| !stem.is_empty() && PAGE_EXTENSIONS.contains(&ext));
    plain && !excluded && extension
}

/// The page's Content-Security-Policy: its own origin only, no inline script, no eval,
/// no `<style>` elements. Two relaxations: `'wasm-unsafe-eval'` lets it compile its
/// WebAssembly module, and `style-src-attr 'unsafe-inline'` lets plotters (in the wasm
/// build) measure text on a `<span>` whose `style` attribute it sets; without it each
/// plot label logs a CSP violation and is measured with the default font. Style
/// attributes carry no script and, with `default-src 'self'`, cannot load anything
/// from elsewhere.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; style-src 'self'; style-src-attr 'unsafe-inline'; object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

/// The page's files are not content-hashed: caches must revalidate (`ETag`/
/// `Last-Modified` make that a 304 when unchanged).
pub const CACHE_CONTROL: &str = "no-cache";

/// The routes of the page in `dir`: `/` (index.html) and `/{file}` for each file of
/// `dir` that [`is_page_file`] admits and that exists; any other path below `/` that no
/// other route takes answers the API's 404 problem document (without the page's
/// headers, as before the page's routes).
pub fn page_routes<S: Clone + Send + Sync + 'static>(dir: &Path) -> Router<S> {
    let root: Arc<PathBuf> = Arc::new(dir.to_path_buf());
    Router::new()
        .route_service("/", ServeFile::new(dir.join("index.html")))
        .route_service(
            "/{*file}",
            ServeDir::new(dir).append_index_html_on_directories(false),
        )
        .layer(SetResponseHeaderLayer::overriding(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(CONTENT_SECURITY_POLICY),
        ))
        .layer(SetResponseHeaderLayer::overriding(
            header::CACHE_CONTROL,
            HeaderValue::from_static(CACHE_CONTROL),
        ))
        .layer(SetResponseHeaderLayer::overriding(
            HeaderName::from_static("cross-origin-opener-policy"),
            HeaderValue::from_static("same-origin"),
        ))
        .route_layer(axum::middleware::from_fn(move |req, next| {
            only_page_files(root.clone(), req, next)
        }))
}

/// Lets through `/` and the page's existing files; answers 404 for anything else.
async fn only_page_files(dir: Arc<PathBuf>, req: Request, next: Next) -> Response {
    let path = req.uri().path().trim_start_matches('/');
    let served = path.is_empty()
        || (is_page_file(path)
            && tokio::fs::metadata(dir.join(path))
                .await
                .is_ok_and(|m| m.is_file()));
    if served {
        next.run(req).await
    } else {
        api_not_found(req.uri().clone()).await.into_response()
    }
}

#[cfg(test)]
mod tests {
    use super::is_page_file;

    #[test]
    fn page_files_are_told_from_the_rest() {
        for yes in [
            "index.html",
            "app.js",
            "js/form.js",
            "pkg/coopsim_sim_bg.wasm",
            "pkg/katex/fonts/KaTeX_Main-Regular.woff2",
            "pkg/licenses/panda.LICENSE",
        ] {
            assert!(is_page_file(yes), "{yes}");
        }
        for no in [
            "",
            "tests/e2e.mjs",
            "tests/harness.js",
            "bench/page.js",
            "node_modules/katex/dist/katex.min.js",
            "pkg/node_modules/x.js",
            "package.json",
            "pkg/coopsim_sim.d.ts",
            "pkg/licenses/other.txt",
            ".hidden.js",
            "js/.hidden.js",
            "../db.js",
            "js/../../db.js",
            "%2e%2e/db.js",
            "js//form.js",
            "js/",
            ".js",
            "LICENSE",
            "js\\..\\db.js",
        ] {
            assert!(!is_page_file(no), "{no}");
        }
    }
}
