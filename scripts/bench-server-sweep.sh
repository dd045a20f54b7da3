#!/usr/bin/env bash
# Throughput of a whole Monte Carlo sweep through the job service (issue 11): a
# `coopsim serve --workers N` on the embedded SQLite store, its workers running every
# run alone (--lanes 1) against SIMD batches (--lanes L); the same sweep as
# scripts/bench-batch.sh. The two tables must be equal (every number; only the wall time
# differs).
#
#   bash scripts/bench-server-sweep.sh                    # 1024 runs, 4 s each, 2 workers
#   RUNS=64 DURATION=1 bash scripts/bench-server-sweep.sh # a quick look
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-1024}
DURATION=${DURATION:-4}
LANES=${LANES:-2}
WORKERS=${WORKERS:-$(nproc)}
BIN=${COOPSIM_BIN:-target/release/coopsim}
if [ -z "${COOPSIM_BIN:-}" ]; then cargo build --release -p coopsim --locked -q; fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for preset in ${PRESETS:-inconsistent_pd panda_pair}; do
  echo "== $preset: $RUNS runs of $DURATION s (RK4, dt 1 ms) on $WORKERS workers"
  for lanes in 1 $LANES; do
    python3 - "$BIN" "$work" "$preset" "$RUNS" "$DURATION" "$WORKERS" "$lanes" <<'PY'
import json, subprocess, sys, time, urllib.request
bin, work, preset, runs, duration, workers, lanes = sys.argv[1:]
perturb = lambda path, lo, hi: {"path": path, "mode": "scale", "distribution": "uniform", "low": lo, "high": hi}
body = {"sweep": {
    "base": {"preset": preset, "overrides": {"/sim/duration": float(duration), "/sim/dt": 0.001,
                                             "/sim/integrator": "rk4", "/sim/record_dt": 0.01}},
    "monte_carlo": {"samples": int(runs), "seed": 11, "perturbations": [
        perturb("/controller/kp_pos/0", 0.8, 1.2), perturb("/controller/kp_pos/1", 0.8, 1.2),
        perturb("/controller/kp_pos/2", 0.8, 1.2), perturb("/controller/kp_ori", 0.8, 1.2),
        {"path": "/controller/gravity_compensation/object_mass", "mode": "add", "distribution": "normal", "mean": 0, "std": 0.2},
        {"path": "/setpoint/p_ad/0", "mode": "add", "distribution": "uniform", "low": -0.01, "high": 0.01},
        {"path": "/setpoint/p_ad/2", "mode": "add", "distribution": "uniform", "low": -0.01, "high": 0.01}]}}}
log = open(f"{work}/{preset}-{lanes}.log", "w+")
server = subprocess.Popen([bin, "serve", "--addr", "127.0.0.1:0", "--workers", workers, "--lanes", lanes,
                           "--db", f"{work}/{preset}-{lanes}.db"], stdout=subprocess.DEVNULL, stderr=log)
try:
    base = None
    while base is None:  # the address it listens on: its first line on stderr
        time.sleep(0.05)
        assert server.poll() is None, open(log.name).read()
        for line in open(log.name):
            if "coopsim serving on " in line:
                base = line.split("coopsim serving on ")[1].split()[0]
    req = urllib.request.Request(f"{base}/v1/jobs", data=json.dumps(body).encode(), headers={"content-type": "application/json"})
    job = json.load(urllib.request.urlopen(req))
    while job["status"] in ("queued", "running"):
        time.sleep(0.2)
        job = json.load(urllib.request.urlopen(f"{base}/v1/jobs/{job['id']}"))
    assert job["status"] == "succeeded", job
    table = json.load(urllib.request.urlopen(f"{base}/v1/jobs/{job['id']}/result"))
    metrics = urllib.request.urlopen(f"{base}/metrics").read().decode()
    batched = next(l.split()[1] for l in metrics.splitlines() if l.startswith("coopsim_batched_runs_total "))
finally:
    server.terminate()
    server.wait()
wall = table.pop("wall_time_s")
json.dump(table, open(f"{work}/{preset}-{lanes}.table.json", "w"), sort_keys=True)
print(f"  lanes {lanes}  {wall:8.2f} s  {int(runs) / wall:7.1f} runs/s  ({batched} runs batched)")
PY
  done
  for lanes in $LANES; do
    if ! cmp -s "$work/$preset-1.table.json" "$work/$preset-$lanes.table.json"; then
      echo "  the tables of --lanes 1 and --lanes $lanes differ" >&2
      exit 1
    fi
  done
  echo "  tables equal row for row"
done
