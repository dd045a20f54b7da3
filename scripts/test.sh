#!/usr/bin/env bash
# Runs every test of the project on a fresh machine: installs what is missing, then
# the workspace tests (unit, integration, doc), the wasm32 build and clippy/fmt checks.
set -euo pipefail
cd "$(dirname "$0")/.."

rustup target add wasm32-unknown-unknown >/dev/null 2>&1 || rustup target add wasm32-unknown-unknown

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== simulation core builds for wasm32-unknown-unknown"
cargo build -p coopsim-sim --target wasm32-unknown-unknown --locked
echo "== workspace tests"
cargo test --workspace --locked
