"""What the Python binding costs (BENCHMARKS.md, "Python binding"): medians of repeated,
interleaved runs on this machine.

    target/pyenv/bin/python python/bench/bench_binding.py [--rounds 7]

1. `coopsim.run` of a 5 s preset against the core's own time for the same work: the
   result's `wall_time_s` (the core's clock around the run) plus the scenario's compile,
   timed alone (`Scenario.check()` compiles without running).
2. A user law's overhead per call: a run under a Python law that returns a preallocated
   zero array, against the same run under the built-in zero-torque law (the same
   torques, so the same plant work), divided by the law's calls (4 per RK4 step + 1).
"""

import argparse
import statistics
import time

import numpy as np

import coopsim


def median_time(f, rounds):
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    print(f"coopsim {coopsim.__version__}, {args.rounds} rounds, medians")
    for name in ["inconsistent_pd", "panda_pair"]:
        s = coopsim.Scenario.preset(name).with_overrides({"/sim/duration": 5.0})
        coopsim.run(s)  # warm-up
        py, core = [], []
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            s.check()
            compile_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            r = coopsim.run(s)
            py.append(time.perf_counter() - t0)
            core.append(r.summary["wall_time_s"] + compile_s)
        mp, mc = statistics.median(py), statistics.median(core)
        print(f"{name:16s} run 5 s: python {mp * 1e3:8.2f} ms, core {mc * 1e3:8.2f} ms, ratio {mp / mc:.3f}")

    s = coopsim.Scenario.preset("consistent").with_overrides(
        {"/sim/duration": 1.0, "/controller/law": "zero_torque"})
    zeros = np.zeros(12)
    calls = [0]

    def law(ctx):
        calls[0] += 1
        return zeros

    coopsim.run(s, controller=law)
    per_run = calls[0]
    built_in, py = [], []
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        coopsim.run(s)
        built_in.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        coopsim.run(s, controller=law)
        py.append(time.perf_counter() - t0)
    mb, mp = statistics.median(built_in), statistics.median(py)
    print(f"python law: {per_run} calls a run; built-in {mb * 1e3:.2f} ms, python {mp * 1e3:.2f} ms; "
          f"overhead {(mp - mb) / per_run * 1e6:.2f} us a call (incl. the law's own Python call)")


if __name__ == "__main__":
    main()
