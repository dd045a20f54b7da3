//! The browser page's file list ([`coopsim_server::web::page_files`]) against what the
//! page actually loads: every local file `web/index.html`, its scripts (`app.js`,
//! `labs.js`, `worker.js`, the wasm glue) and its style sheets (KaTeX's fonts) reference
//! is on the list, and every file on the list is referenced (hardening item 8: only the
//! page is served).

use coopsim_server::web::page_files;
use std::collections::BTreeSet;
use std::path::Path;

/// The quoted strings after `marker` in `text` (up to the closing quote of the same kind).
fn quoted_after(text: &str, marker: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find(marker) {
        rest = &rest[i + marker.len()..];
        let trimmed = rest.trim_start();
        let Some(q) = trimmed
            .chars()
            .next()
            .filter(|c| ['"', '\'', '`'].contains(c))
        else {
            continue;
        };
        if let Some(end) = trimmed[1..].find(q) {
            out.push(trimmed[1..1 + end].to_string());
        }
    }
    out
}

/// A reference that names a file of the page (not the API, the docs, another site or
/// a computed URL).
fn local_file(r: &str) -> Option<String> {
    let r = r.trim_start_matches("./");
    let dynamic = r.contains("${") || r.contains("://") || r.starts_with('#');
    let api = r.starts_with("v1/") || r.starts_with("/v1/") || r.starts_with("docs");
    (!r.is_empty() && !dynamic && !api && !r.ends_with('/')).then(|| r.to_string())
}

/// The targets of a style sheet's `url(...)` (quoted or not).
fn css_urls(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("url(") {
        rest = &rest[i + 4..];
        if let Some(end) = rest.find(')') {
            out.push(rest[..end].trim().trim_matches(['"', '\'']).to_string());
        }
    }
    out
}

fn references(file: &str, text: &str) -> Vec<String> {
    let dir = Path::new(file).parent().map_or(String::new(), |d| {
        let d = d.to_string_lossy();
        if d.is_empty() {
            d.into_owned()
        } else {
            format!("{d}/")
        }
    });
    let found: Vec<String> = if file.ends_with(".css") {
        css_urls(text)
    } else {
        let markers: &[&str] = if file.ends_with(".html") {
            &["src=", "href="]
        } else {
            &["from ", "import(", "new Worker(", "fetch(", "new URL("]
        };
        markers.iter().flat_map(|m| quoted_after(text, m)).collect()
    };
    found
        .into_iter()
        .filter_map(|r| local_file(&r))
        .map(|r| format!("{dir}{r}"))
        .collect()
}

#[test]
fn the_page_loads_exactly_the_served_files() {
    let web = Path::new(env!("CARGO_MANIFEST_DIR")).join("../web");
    let listed: BTreeSet<String> = page_files().into_iter().collect();
    let mut loaded = BTreeSet::from(["index.html".to_string()]);
    // Linked from the page through the module's robots() list (a computed URL), and
    // copied into pkg/licenses by scripts/build-web.sh.
    for robot in ["panda", "ur5"] {
        let file = format!("pkg/licenses/{robot}.LICENSE");
        let script = std::fs::read_to_string(web.join("../scripts/build-web.sh")).unwrap();
        assert!(
            script.contains("web/pkg/licenses/"),
            "build-web.sh no longer copies the licenses"
        );
        loaded.insert(file);
    }
    let script = std::fs::read_to_string(web.join("../scripts/build-web.sh")).unwrap();
    assert!(
        script.contains("web/node_modules/katex/dist/katex.min.css web/pkg/katex/")
            && script.contains("web/node_modules/katex/dist/fonts/KaTeX_* web/pkg/katex/fonts/"),
        "build-web.sh no longer copies KaTeX's style sheet and fonts"
    );
    let mut todo = vec!["index.html".to_string()];
    while let Some(file) = todo.pop() {
        let path = web.join(&file);
        // KaTeX's style sheet is copied verbatim from the npm package by build-web.sh.
        let source = web.join("node_modules/katex/dist/katex.min.css");
        let text = std::fs::read_to_string(&path).or_else(|e| {
            if file == "pkg/katex/katex.min.css" {
                std::fs::read_to_string(&source)
            } else {
                Err(e)
            }
        });
        let Ok(text) = text else {
            // The wasm build (pkg/) is made by scripts/build-web.sh; without it only
            // the glue's own reference (checked by name below) is unknown.
            assert!(file.starts_with("pkg/"), "{file} is referenced but missing");
            continue;
        };
        if file.ends_with(".wasm") || file.ends_with(".svg") {
            continue;
        }
        for r in references(&file, &text) {
            if loaded.insert(r.clone()) {
                todo.push(r);
            }
        }
    }
    for module in ["pkg", "pkg/sweep"] {
        if !web.join(format!("{module}/coopsim_sim.js")).exists() {
            loaded.insert(format!("{module}/coopsim_sim_bg.wasm"));
        }
    }
    // Neither the built page nor web/node_modules: the fonts cannot be told (their
    // copy is checked by name above).
    if !web.join("pkg/katex/katex.min.css").exists()
        && !web.join("node_modules/katex/dist/katex.min.css").exists()
    {
        loaded.extend(
            listed
                .iter()
                .filter(|f| f.starts_with("pkg/katex/fonts/"))
                .cloned(),
        );
    }
    let unlisted: Vec<_> = loaded.difference(&listed).collect();
    let unused: Vec<_> = listed.difference(&loaded).collect();
    assert!(
        unlisted.is_empty() && unused.is_empty(),
        "the page loads {unlisted:?}, not in web::page_files(); listed but not loaded: {unused:?}"
    );
}
