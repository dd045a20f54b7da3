//! The browser page's files against what the server serves from its folder
//! ([`coopsim_server::web::is_page_file`]): every local file `web/index.html`, its scripts
//! (`app.js`, `labs.js`, the modules under `js/`, `worker.js`, the wasm glue) and its
//! style sheets (KaTeX's fonts) reference is served, and every file of `web/` the server
//! would serve is one the page loads (hardening item 8: only the page is served; the
//! tests, benchmarks, build tools and npm packages beside it are not).

use coopsim_server::web::{NOT_SERVED_DIRS, is_page_file};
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
        .map(|r| normalize(&format!("{dir}{r}")))
        .collect()
}

/// `a/b/../c` as `a/c` (a module's `../` reference, relative to its folder).
fn normalize(path: &str) -> String {
    let mut out: Vec<&str> = Vec::new();
    for segment in path.split('/') {
        match segment {
            "." => {}
            ".." => {
                assert!(out.pop().is_some(), "{path} leaves the web folder");
            }
            s => out.push(s),
        }
    }
    out.join("/")
}

/// Every file below `dir` (as paths relative to `web`) that the server would serve:
/// hidden entries and the folders it never serves are not entered.
fn served_files(web: &Path, dir: &Path, out: &mut BTreeSet<String>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with('.') || NOT_SERVED_DIRS.contains(&name.as_str()) {
            continue;
        }
        if path.is_dir() {
            served_files(web, &path, out);
        } else {
            let rel = path
                .strip_prefix(web)
                .unwrap()
                .to_string_lossy()
                .replace('\\', "/");
            if is_page_file(&rel) {
                out.insert(rel);
            }
        }
    }
}

#[test]
fn the_page_loads_exactly_the_served_files() {
    let web = Path::new(env!("CARGO_MANIFEST_DIR")).join("../web");
    let built = web.join("pkg/coopsim_sim.js").exists();
    let mut served = BTreeSet::new();
    served_files(&web, &web, &mut served);
    let mut loaded = BTreeSet::from(["index.html".to_string()]);
    // Linked from the page through the module's robots() list (a computed URL), and
    // copied into pkg/licenses by scripts/build-web.sh.
    let script = std::fs::read_to_string(web.join("../scripts/build-web.sh")).unwrap();
    assert!(
        script.contains("web/pkg/licenses/"),
        "build-web.sh no longer copies the licenses"
    );
    for robot in ["panda", "ur5"] {
        loaded.insert(format!("pkg/licenses/{robot}.LICENSE"));
    }
    assert!(
        script.contains("web/node_modules/katex/dist/katex.min.css web/pkg/katex/")
            && script.contains("web/node_modules/katex/dist/fonts/KaTeX_* web/pkg/katex/fonts/"),
        "build-web.sh no longer copies KaTeX's style sheet and fonts"
    );
    let mut todo = vec!["index.html".to_string()];
    while let Some(file) = todo.pop() {
        let path = web.join(&file);
        if !path.is_file() {
            // The wasm build (pkg/) is made by scripts/build-web.sh: without it, what its
            // files load cannot be told (checked below only when it is there).
            assert!(
                file.starts_with("pkg/") && !built,
                "{file} is referenced but missing"
            );
            continue;
        }
        // Files that reference nothing (the modules, images, fonts, license texts).
        let leaf = [".wasm", ".svg", ".woff2", ".woff", ".ttf", ".LICENSE"];
        if leaf.iter().any(|ext| file.ends_with(ext)) {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        for r in references(&file, &text) {
            if loaded.insert(r.clone()) {
                todo.push(r);
            }
        }
    }
    let refused: Vec<_> = loaded.iter().filter(|f| !is_page_file(f)).collect();
    assert!(
        refused.is_empty(),
        "the page loads {refused:?}, which the server does not serve (web::is_page_file)"
    );
    // Without the wasm build, pkg/ is neither served nor fully known: only the page's
    // own files are compared.
    let compared = |set: &BTreeSet<String>| -> BTreeSet<String> {
        set.iter()
            .filter(|f| built || !f.starts_with("pkg/"))
            .cloned()
            .collect()
    };
    let (loaded, served) = (compared(&loaded), compared(&served));
    let missing: Vec<_> = loaded.difference(&served).collect();
    let unused: Vec<_> = served.difference(&loaded).collect();
    assert!(
        missing.is_empty() && unused.is_empty(),
        "the page loads {missing:?}, missing from web/; served but not loaded: {unused:?}"
    );
    assert!(
        loaded.contains("js/sim.js") && loaded.contains("worker.js"),
        "the crawl did not reach the page's modules: {loaded:?}"
    );
}
