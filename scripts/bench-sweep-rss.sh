#!/usr/bin/env bash
# Peak resident memory of `coopsim serve` running one 4096-run sweep (issue 9, item 2):
# the server's VmHWM (/proc/PID/status) after the sweep, against its VmHWM when idle.
# A sweep used to hold every run's full SimResult until its end; now each run
# contributes only its row, written to the store as the run finishes.
# Usage: bash scripts/bench-sweep-rss.sh [path/to/coopsim]   (default target/release/coopsim)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/coopsim}
[ -x "$BIN" ] || cargo build --release -p coopsim --locked
TMP=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$TMP"' EXIT
PORT=18400
COOPSIM_LOG=warn "$BIN" serve --addr "127.0.0.1:$PORT" --workers 2 --db "$TMP/db" 2>"$TMP/log" &
PID=$!
for _ in $(seq 100); do curl -sf "http://127.0.0.1:$PORT/healthz" >/dev/null && break; sleep 0.1; done
hwm() { awk '/^VmHWM/ {print $2}' "/proc/$PID/status"; }
echo "idle: VmHWM $(hwm) kB"
# 64 x 64 grid of 1 s runs (RK4 at 1 ms, recorded every 10 ms: 101 samples per run).
VALUES=$(python3 -c 'print(",".join(str(round(i/63, 6)) for i in range(64)))')
GAINS=$(python3 -c 'print(",".join(str(40 + 2*i) for i in range(64)))')
SWEEP="{\"sweep\":{\"base\":{\"preset\":\"inconsistent_pd\",\"overrides\":{\"/sim/duration\":1,\"/sim/record_dt\":0.01}},\"grid\":[{\"path\":\"/controller/sigma/0\",\"values\":[$VALUES]},{\"path\":\"/controller/kp_ori\",\"values\":[$GAINS]}]}}"
T0=$(date +%s.%N)
ID=$(curl -sf -X POST "http://127.0.0.1:$PORT/v1/jobs" -H 'content-type: application/json' -d "$SWEEP" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
curl -sfN "http://127.0.0.1:$PORT/v1/jobs/$ID/events" >/dev/null
T1=$(date +%s.%N)
STATUS=$(curl -sf "http://127.0.0.1:$PORT/v1/jobs/$ID" | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])')
ROWS=$(curl -sf "http://127.0.0.1:$PORT/v1/jobs/$ID/result" | python3 -c 'import json,sys; r=json.load(sys.stdin); print(len(r["rows"]), "rows,", r["succeeded"], "succeeded")')
echo "sweep $STATUS: $ROWS in $(python3 -c "print(round($T1-$T0,1))") s; peak VmHWM $(hwm) kB"
