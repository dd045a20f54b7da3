#!/usr/bin/env bash
# Throughput of a Monte Carlo sweep, each run alone (--lanes 1) against SIMD batches
# (--lanes L), on one core and on all cores, through `coopsim sweep` (issue 11).
#
#   bash scripts/bench-batch.sh                      # 1024 runs, 4 s each, PUMA pair and Panda pair
#   RUNS=64 DURATION=1 bash scripts/bench-batch.sh   # a quick look
#   COOPSIM_BIN=target/release/coopsim LANES="2 4 8" bash scripts/bench-batch.sh
#
# The tables of the two modes must be equal row for row (every number; only the wall
# time differs): checked at the end of each pair.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-1024}
DURATION=${DURATION:-4}
LANES=${LANES:-4}
THREADS=${THREADS:-"1 $(nproc)"}
BIN=${COOPSIM_BIN:-target/release/coopsim}
if [ -z "${COOPSIM_BIN:-}" ]; then cargo build --release -p coopsim --locked -q; fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

sweep() { # preset -> a Monte Carlo sweep of the controller's gains, gravity estimate and set-point
  cat <<JSON
{"sweep": {
  "base": {"preset": "$1", "overrides": {"/sim/duration": $DURATION, "/sim/dt": 0.001, "/sim/integrator": "rk4", "/sim/record_dt": 0.01}},
  "monte_carlo": {"samples": $RUNS, "seed": 11, "perturbations": [
    {"path": "/controller/kp_pos/0", "mode": "scale", "distribution": "uniform", "low": 0.8, "high": 1.2},
    {"path": "/controller/kp_pos/1", "mode": "scale", "distribution": "uniform", "low": 0.8, "high": 1.2},
    {"path": "/controller/kp_pos/2", "mode": "scale", "distribution": "uniform", "low": 0.8, "high": 1.2},
    {"path": "/controller/kp_ori", "mode": "scale", "distribution": "uniform", "low": 0.8, "high": 1.2},
    {"path": "/controller/gravity_compensation/object_mass", "mode": "add", "distribution": "normal", "mean": 0, "std": 0.2},
    {"path": "/setpoint/p_ad/0", "mode": "add", "distribution": "uniform", "low": -0.01, "high": 0.01},
    {"path": "/setpoint/p_ad/2", "mode": "add", "distribution": "uniform", "low": -0.01, "high": 0.01}
  ]}
}}
JSON
}

strip() { python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); d.pop("wall_time_s"); print(json.dumps(d, sort_keys=True))' "$1"; }

for preset in inconsistent_pd panda_pair; do
  sweep "$preset" > "$work/$preset.json"
  echo "== $preset: $RUNS runs of $DURATION s (RK4, dt 1 ms)"
  for threads in $THREADS; do
    base=""
    for lanes in 1 $LANES; do
      out="$work/$preset-$lanes-$threads.out.json"
      "$BIN" sweep "$work/$preset.json" --lanes "$lanes" --threads "$threads" -o "$out" 2> "$work/log"
      s=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["wall_time_s"])' "$out")
      if [ -z "$base" ]; then base=$s; fi
      printf '  threads %s  lanes %s  %8.2f s  %7.1f runs/s  x%.2f\n' "$threads" "$lanes" "$s" \
        "$(python3 -c "print($RUNS/$s)")" "$(python3 -c "print($base/$s)")"
      if [ "$lanes" != 1 ]; then
        if [ "$(strip "$out")" != "$(strip "$work/$preset-1-$threads.out.json")" ]; then
          echo "  the tables of --lanes 1 and --lanes $lanes differ" >&2
          exit 1
        fi
      fi
    done
  done
  echo "  tables equal row for row"
done
