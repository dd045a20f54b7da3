#!/usr/bin/env bash
# Measures several instances on one PostgreSQL database (numbers for BENCHMARKS.md):
#  1. submit-to-start latency on an idle 3-instance cluster (50 jobs, one every 150 ms,
#     from the jobs' own created_at/started_at): median and p99;
#  2. a 256-run sweep: 1 instance with 1 worker, then 2 and 3 instances with 1 worker
#     each, all on PostgreSQL, and 1 instance on SQLite beside them (submit to done);
#  3. GET /v1/jobs/{id} under load (wrk, 1 thread, 8 connections, 10 s) with two
#     simulations running, on PostgreSQL and on SQLite.
# Starts its own PostgreSQL (scripts/pg.sh). Needs wrk and a release build.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${COOPSIM_TEST_DATABASE_URL:-}" ]; then exec bash scripts/pg.sh bash "$0" "$@"; fi
BIN=${BIN:-${CARGO_TARGET_DIR:-target}/release/coopsim}
[ -x "$BIN" ] || cargo build --release -p coopsim
command -v wrk >/dev/null || { echo "wrk is missing: apt-get install -y wrk" >&2; exit 1; }
ADMIN=$COOPSIM_TEST_DATABASE_URL
SERVER=${ADMIN%/*}
TMP=$(mktemp -d)
PIDS=()
trap 'kill ${PIDS[@]:-} 2>/dev/null || true; rm -rf "$TMP"' EXIT
# A fresh database (its name from the clock: newdb runs in a subshell).
newdb() { local name="bench_$$_$(date +%s%N)"
  python3 - "$ADMIN" "$name" "$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1)" <<'PY' >/dev/null
import subprocess, sys, re
url, name, pgbin = sys.argv[1], sys.argv[2], sys.argv[3]
m = re.match(r"postgres://([^@]+)@([^:/]+):(\d+)/", url)
user, host, port = m.groups()
subprocess.run(["createdb", "-h", host, "-p", port, "-U", user, name], check=True,
               env={"PATH": pgbin + ":/usr/bin:/bin"})
PY
  echo "$SERVER/$name"; }
start() { # port workers database-args...
  local port=$1 workers=$2; shift 2
  COOPSIM_LOG=warn "$BIN" serve --addr "127.0.0.1:$port" --workers "$workers" "$@" 2>"$TMP/log-$port" &
  PIDS+=($!)
  for _ in $(seq 100); do curl -sf "http://127.0.0.1:$port/healthz" >/dev/null && return; sleep 0.1; done
  echo "server did not start" >&2; cat "$TMP/log-$port" >&2; exit 1
}
stop_all() { kill "${PIDS[@]}" 2>/dev/null || true; wait "${PIDS[@]}" 2>/dev/null || true; PIDS=(); }
submit() { curl -sf -X POST "http://127.0.0.1:$1/v1/jobs" -H 'content-type: application/json' -d "$2" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])'; }
wait_done() { curl -sfN "http://127.0.0.1:$1/v1/jobs/$2/events" >/dev/null; }

SECTIONS=${SECTIONS:-123}
if [[ $SECTIONS == *1* ]]; then
echo "== 1. submit -> start on an idle cluster of 3 instances (PostgreSQL, LISTEN/NOTIFY)"
DB=$(newdb)
for p in 18401 18402 18403; do start $p 1 --database-url "$DB"; done
IDS=()
for i in $(seq 50); do
  PORT=$((18401 + i % 3))
  ID=$(submit $PORT '{"preset":"consistent","overrides":{"/sim/duration":0.05}}')
  wait_done $PORT "$ID"; IDS+=("$ID"); sleep 0.15
done
curl -sf "http://127.0.0.1:18401/v1/jobs?limit=50" | python3 -c '
import json, sys
from datetime import datetime
def ms(s): return datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp() * 1000
lat = sorted(ms(j["started_at"]) - ms(j["created_at"]) for j in json.load(sys.stdin)["jobs"])
print(f"jobs {len(lat)}: median {lat[len(lat)//2]:.0f} ms, p99 {lat[min(len(lat)-1, int(len(lat)*0.99))]:.0f} ms, max {lat[-1]:.0f} ms")'
stop_all
fi

SWEEP=$(python3 -c '
import json
masses = [2.5 + 0.002 * i for i in range(256)]
print(json.dumps({"sweep": {"base": {"preset": "object_mass_error", "overrides": {"/sim/duration": 4, "/sim/record_dt": 0.1}},
      "grid": [{"path": "/controller/gravity_compensation/object_mass", "values": masses}]}}))')
sweep() { # label ports...
  local label=$1; shift
  local t0; t0=$(date +%s.%N)
  local id; id=$(submit "$1" "$SWEEP")
  wait_done "$1" "$id"
  local t1; t1=$(date +%s.%N)
  local runs=""
  for p in "$@"; do runs+=" $(curl -sf "http://127.0.0.1:$p/metrics" | awk '/^coopsim_runs_total /{print $2}')"; done
  echo "$label: $(curl -sf "http://127.0.0.1:$1/v1/jobs/$id/result?series=false" | python3 -c 'import json,sys; r=json.load(sys.stdin); print(len(r["rows"]), "rows,", r["succeeded"], "succeeded")'), submit to done $(python3 -c "print(round($t1-$t0, 2))") s, runs per instance:$runs"
}
if [[ $SECTIONS == *2* ]]; then
echo "== 2. 256-run sweep (4 s simulated per run, 1 worker per instance), ${ROUNDS:-1} round(s)"
for round in $(seq "${ROUNDS:-1}"); do
  start 18411 1 --db "$TMP/solo-$round.db"; sweep "round $round: SQLite, 1 instance" 18411; stop_all
  for n in 1 2 3; do
    DB=$(newdb); PORTS=()
    for i in $(seq "$n"); do start $((18420 + i)) 1 --database-url "$DB"; PORTS+=($((18420 + i))); done
    sweep "round $round: PostgreSQL, $n instance(s)" "${PORTS[@]}"; stop_all
  done
done
fi

if [[ $SECTIONS == *3* ]]; then
echo "== 3. GET /v1/jobs/{id} under load (2 workers busy simulating)"
load() { # label port
  local id; id=$(submit "$2" '{"preset":"consistent","overrides":{"/sim/duration":1}}'); wait_done "$2" "$id"
  for _ in 1 2; do submit "$2" '{"preset":"inconsistent_pd","overrides":{"/sim/duration":3000,"/sim/record_dt":1}}' >/dev/null; done
  sleep 0.5
  echo "-- $1"
  wrk -t1 -c8 -d10s --latency "http://127.0.0.1:$2/v1/jobs/$id" | grep -E "Requests/sec|50%|99%|Latency"
}
start 18431 2 --db "$TMP/load.db"; load "SQLite" 18431; stop_all
DB=$(newdb); start 18432 2 --database-url "$DB"; load "PostgreSQL" 18432; stop_all
fi
