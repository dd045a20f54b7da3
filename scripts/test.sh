#!/usr/bin/env bash
# Runs every test of the project on a fresh machine: installs what is missing
# (scripts/setup.sh test), then formatting and lints (native and wasm32), the browser
# page's wasm build, the workspace tests (unit, integration, server over TCP, doc; the
# PostgreSQL store and several instances on one database against a real PostgreSQL
# cluster started by scripts/pg.sh), the Python package (scripts/python.sh: pip install
# ./python, pytest, the example notebooks), the
# wasm binding in Chromium (wasm-bindgen-test), schema-driven API testing of the live
# server (schemathesis, scripts/schemathesis.sh) and the end-to-end page test against
# the real server (screenshot: target/e2e/page.png).
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== setup"
bash scripts/setup.sh test
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy (native, and the wasm32 bindings: the page's module and the sweep module)"
cargo clippy --workspace --all-targets --locked -- -D warnings
cargo clippy -p coopsim-sim --all-targets --target wasm32-unknown-unknown --locked -- -D warnings
cargo clippy -p coopsim-sim --lib --target wasm32-unknown-unknown --features sweep-module --locked -- -D warnings
echo "== browser page wasm build (web/pkg)"
bash scripts/build-web.sh
echo "== workspace tests (the PostgreSQL store's on a real server started by scripts/pg.sh)"
bash scripts/pg.sh cargo test --workspace --locked
echo "== Python package (pip install ./python; pytest: runs against the CLI, user laws, the client, the notebooks)"
bash scripts/python.sh target/debug/coopsim
echo "== wasm binding in Chromium (wasm-bindgen-test)"
CHROMEDRIVER=/usr/bin/chromedriver cargo test -p coopsim-sim --target wasm32-unknown-unknown --locked --test wasm_binding
echo "== schema-driven API testing (schemathesis against the live server's /openapi.json)"
bash scripts/schemathesis.sh target/debug/coopsim
echo "== end-to-end page test (headless Chromium against coopsim serve)"
COOPSIM_BIN=target/debug/coopsim node web/tests/e2e.mjs
echo "== end-to-end test of the Labs view (lab 5 for a student id, answers, figures, progress, PDF handout, axe-core)"
COOPSIM_BIN=target/debug/coopsim node web/tests/e2e-labs.mjs
echo "== all tests passed"
