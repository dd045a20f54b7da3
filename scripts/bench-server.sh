#!/usr/bin/env bash
# Measures the job service (numbers for BENCHMARKS.md):
#  1. GET /v1/jobs/{id} latency and throughput with a simulation running on every worker
#     (wrk, 1 thread, 8 connections, 10 s);
#  2. a 64-run sweep with 1 worker and with 2 workers (speed-up);
#  3. cancel latency: cancel request sent to the job's event stream closing with its
#     final status (the tests assert only a generous bound; the target is 100 ms).
# Needs wrk (apt-get install -y wrk) and a release build (cargo build --release -p coopsim).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${COOPSIM_BIN:-target/release/coopsim}
[ -x "$BIN" ] || cargo build --release -p coopsim
command -v wrk >/dev/null || { echo "wrk is missing: apt-get install -y wrk" >&2; exit 1; }
TMP=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$TMP"' EXIT

start() { # workers port
  COOPSIM_LOG=warn "$BIN" serve --addr "127.0.0.1:$2" --workers "$1" --db "$TMP/db-$1-$2" 2>"$TMP/log-$2" &
  SERVER_PID=$!
  for _ in $(seq 100); do curl -sf "http://127.0.0.1:$2/healthz" >/dev/null && return; sleep 0.1; done
  echo "server did not start" >&2; cat "$TMP/log-$2" >&2; exit 1
}
submit() { curl -sf -X POST "http://127.0.0.1:$1/v1/jobs" -H 'content-type: application/json' -d "$2" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])'; }
status() { curl -sf "http://127.0.0.1:$1/v1/jobs/$2" | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])'; }
# Follows the job's event stream until it ends (no polling: a poller would steal CPU
# from the simulations it measures).
wait_done() { curl -sfN "http://127.0.0.1:$1/v1/jobs/$2/events" >/dev/null; [ "$(status "$1" "$2")" = succeeded ]; }

echo "== 1. GET /v1/jobs/{id} under load (2 workers busy)"
start 2 18181
ID=$(submit 18181 '{"preset":"consistent","overrides":{"/sim/duration":1}}')
wait_done 18181 "$ID"
for _ in 1 2; do submit 18181 '{"preset":"inconsistent_pd","overrides":{"/sim/duration":3000,"/sim/record_dt":1}}' >/dev/null; done
sleep 0.5
curl -s http://127.0.0.1:18181/metrics | grep '^coopsim_jobs{status="running"}'
wrk -t1 -c8 -d10s --latency "http://127.0.0.1:18181/v1/jobs/$ID"
curl -s http://127.0.0.1:18181/metrics | grep '^coopsim_jobs{status="running"}'
kill "$SERVER_PID"; wait "$SERVER_PID" 2>/dev/null || true

echo "== 2. sweep of 64 runs (4 s each at 1 ms RK4)"
SWEEP='{"sweep":{"base":{"preset":"inconsistent_pd","overrides":{"/sim/duration":4}},"grid":[{"path":"/controller/sigma/0","values":[0,0.125,0.25,0.375,0.5,0.625,0.75,0.875]},{"path":"/controller/kp_ori","values":[40,60,80,100,120,140,160,180]}]}}'
for ROUND in 1 2 3; do for W in 1 2; do
  PORT=$((18200 + 10 * ROUND + W))
  start "$W" "$PORT"
  T0=$(date +%s.%N)
  ID=$(submit "$PORT" "$SWEEP")
  wait_done "$PORT" "$ID"
  T1=$(date +%s.%N)
  WALL=$(curl -sf "http://127.0.0.1:$PORT/v1/jobs/$ID/result" | python3 -c 'import json,sys; r=json.load(sys.stdin); print(r["wall_time_s"], r["succeeded"])')
  echo "round $ROUND workers=$W sweep wall_time_s/succeeded: $WALL  (submit to done: $(python3 -c "print(round($T1-$T0,3))") s)"
  kill "$SERVER_PID"; wait "$SERVER_PID" 2>/dev/null || true
done; done

echo "== 3. cancel latency (running job, 1 worker)"
start 1 18300
for ROUND in 1 2 3 4 5; do
  ID=$(submit 18300 '{"preset":"inconsistent_pd","overrides":{"/sim/duration":3000,"/sim/record_dt":1}}')
  until [ "$(status 18300 "$ID")" = running ]; do sleep 0.05; done
  sleep 0.3
  # The stream is open before the cancel is sent; it ends with the final status event.
  curl -sfN "http://127.0.0.1:18300/v1/jobs/$ID/events" >/dev/null &
  STREAM=$!
  sleep 0.2
  T0=$(date +%s.%N)
  curl -sf -X POST "http://127.0.0.1:18300/v1/jobs/$ID/cancel" -H 'content-type: application/json' -d '{}' >/dev/null
  wait "$STREAM"
  T1=$(date +%s.%N)
  echo "round $ROUND: cancel to final status $(python3 -c "print(round(($T1-$T0)*1000,1))") ms ($(status 18300 "$ID"))"
done
kill "$SERVER_PID"; wait "$SERVER_PID" 2>/dev/null || true
