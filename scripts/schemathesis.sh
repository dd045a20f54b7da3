#!/usr/bin/env bash
# Schema-driven API testing: schemathesis (PyPI) against the live job server's
# /openapi.json, with every check (status codes, content types, response schemas and
# headers, negative data rejected, schema-valid data accepted, ...) and every phase
# (examples, coverage, fuzzing, and the stateful phase that follows the OpenAPI links
# from POST /v1/jobs), a bounded number of examples per operation and a fixed seed.
# Installs schemathesis into target/schemathesis-venv on the first run (about 30 s).
# The one exception to the checks is in scripts/schemathesis.toml.
# Usage: bash scripts/schemathesis.sh [path/to/coopsim]   (default target/debug/coopsim)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
BIN=${1:-target/debug/coopsim}
VERSION=4.32.5
VENV=target/schemathesis-venv
if ! "$VENV/bin/st" --version 2>/dev/null | grep -q "$VERSION"; then
  echo "== installing schemathesis $VERSION into $VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "schemathesis==$VERSION"
fi
[ -x "$BIN" ] || cargo build -p coopsim --locked
TMP=$(mktemp -d)
SERVER_PID=""
cleanup() {
  if [ -n "$SERVER_PID" ]; then kill "$SERVER_PID" 2>/dev/null || true; wait "$SERVER_PID" 2>/dev/null || true; fi
  rm -rf "$TMP"
}
trap cleanup EXIT
# One worker and a short queue keep the jobs the fuzzer submits cheap; a small store.
COOPSIM_LOG=warn "$BIN" serve --addr 127.0.0.1:0 --db "$TMP/db" --workers 1 \
  --queue-limit 20 --max-stored-jobs 200 2>"$TMP/log" &
SERVER_PID=$!
URL=""
for _ in $(seq 100); do
  URL=$(sed -n 's/^coopsim serving on \(http:[^ ]*\).*/\1/p' "$TMP/log" | head -1)
  [ -n "$URL" ] && break
  sleep 0.1
done
[ -n "$URL" ] || { echo "the server did not start:" >&2; cat "$TMP/log" >&2; exit 1; }
# Run from the temporary folder: schemathesis writes its report folder there.
cd "$TMP"
START=$(date +%s)
timeout 600 "$ROOT/$VENV/bin/st" --config-file "$ROOT/scripts/schemathesis.toml" \
  run "$URL/openapi.json" --checks all --phases examples,coverage,fuzzing,stateful \
  --max-examples 25 --seed 1 --request-timeout 20 --no-color
echo "== schemathesis passed in $(( $(date +%s) - START )) s"
