//! The browser page: only the files the page loads are served from `--web-dir`
//! ([`page_files`]: [`PAGE_FILES`] and the built-in robots' license texts, the one list
//! of them), each with `Cache-Control` and a `Content-Security-Policy`; every other
//! path is a 404 (the folder also holds the page's build tools, tests and
//! `node_modules/`, which are never served).

use axum::Router;
use axum::http::{HeaderName, HeaderValue, header};
use std::path::Path;
use tower_http::services::ServeFile;
use tower_http::set_header::SetResponseHeaderLayer;

/// The files of the browser page, relative to `--web-dir`: what `index.html` loads
/// (`style.css`, `favicon.svg`, `app.js`; for the Labs view `labs.js`, `labs.css` and
/// KaTeX's script and style sheet), what the scripts load (`worker.js`, the wasm glue
/// `pkg/coopsim_sim.js`) and what those load (`pkg/coopsim_sim_bg.wasm`). A file the
/// page starts to load must be added here (`server/tests/page.rs` checks the page's
/// references against this list).
pub const PAGE_FILES: &[&str] = &[
    "index.html",
    "style.css",
    "favicon.svg",
    "app.js",
    "worker.js",
    "pkg/coopsim_sim.js",
    "pkg/coopsim_sim_bg.wasm",
    "pkg/sweep/coopsim_sim.js",
    "pkg/sweep/coopsim_sim_bg.wasm",
    "labs.js",
    "labs.css",
    "pkg/katex/katex.min.js",
    "pkg/katex/katex.min.css",
];

/// The fonts KaTeX's style sheet names (`pkg/katex/fonts/KaTeX_{name}.{woff2,woff,ttf}`,
/// copied from the npm package by `scripts/build-web.sh`; the browser fetches the first
/// format it supports, of the faces an equation uses).
pub const KATEX_FONTS: &[&str] = &[
    "AMS-Regular",
    "Caligraphic-Bold",
    "Caligraphic-Regular",
    "Fraktur-Bold",
    "Fraktur-Regular",
    "Main-Bold",
    "Main-BoldItalic",
    "Main-Italic",
    "Main-Regular",
    "Math-BoldItalic",
    "Math-Italic",
    "SansSerif-Bold",
    "SansSerif-Italic",
    "SansSerif-Regular",
    "Script-Regular",
    "Size1-Regular",
    "Size2-Regular",
    "Size3-Regular",
    "Size4-Regular",
    "Typewriter-Regular",
];

/// The font formats of each of [`KATEX_FONTS`].
pub const KATEX_FONT_FORMATS: &[&str] = &["woff2", "woff", "ttf"];

/// Every file served from `--web-dir`: [`PAGE_FILES`], the license text of each
/// built-in URDF robot (`pkg/licenses/NAME.LICENSE`, copied there by
/// `scripts/build-web.sh` and linked from the page through the module's `robots()`),
/// and KaTeX's fonts ([`KATEX_FONTS`] in each of [`KATEX_FONT_FORMATS`]).
pub fn page_files() -> Vec<String> {
    use coopsim_sim::model::builtin;
    let fonts = KATEX_FONTS.iter().flat_map(|name| {
        KATEX_FONT_FORMATS
            .iter()
            .map(move |ext| format!("pkg/katex/fonts/KaTeX_{name}.{ext}"))
    });
    PAGE_FILES
        .iter()
        .map(|f| f.to_string())
        .chain(
            [builtin::PANDA, builtin::UR5]
                .iter()
                .map(|b| format!("pkg/licenses/{}", b.license_file)),
        )
        .chain(fonts)
        .collect()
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

/// The routes of the page in `dir`: `/` (index.html) and `/{file}` for each of
/// [`page_files`].
pub fn page_routes<S: Clone + Send + Sync + 'static>(dir: &Path) -> Router<S> {
    let mut router = Router::new().route_service("/", ServeFile::new(dir.join("index.html")));
    for file in page_files() {
        router = router.route_service(&format!("/{file}"), ServeFile::new(dir.join(&file)));
    }
    router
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
}
