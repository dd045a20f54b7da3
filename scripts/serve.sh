#!/usr/bin/env bash
# The main job: builds the browser page (web/pkg) and runs the job service with it on
# http://127.0.0.1:8080 (SQLite file coopsim.db in the working directory). Arguments are
# passed to `coopsim serve` (e.g. --addr 0.0.0.0:8080 --workers 2).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build-web.sh
exec cargo run --release --locked -p coopsim -- serve --web-dir web "$@"
