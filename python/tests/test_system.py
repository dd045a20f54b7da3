"""The binding's behaviour as a Python citizen: the GIL, Ctrl-C, memory."""

import os
import subprocess
import sys
import textwrap
import threading
import time

import pytest

import coopsim


def timed_run(scenario):
    t0 = time.perf_counter()
    coopsim.run(scenario)
    return time.perf_counter() - t0


def test_two_threads_run_at_once():
    # A run of about 0.3 s: long enough that thread start-up is noise.
    s = coopsim.Scenario.preset("panda_pair").with_overrides({"/sim/duration": 3.0})
    timed_run(s)  # warm-up
    alone = min(timed_run(s) for _ in range(2))
    times = []
    threads = [threading.Thread(target=lambda: times.append(timed_run(s))) for _ in range(2)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    both = time.perf_counter() - t0
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: two runs cannot overlap")
    # With the GIL held, two runs take 2x one; released, about 1x (the bound).
    assert both < 1.5 * alone, f"two threads {both:.3f} s, one run {alone:.3f} s"


CTRL_C = textwrap.dedent("""
    import os, signal, threading, time, coopsim
    s = coopsim.Scenario.preset("consistent").with_overrides({"/sim/duration": 600.0})
    sent = []
    def interrupt():
        time.sleep(0.5)
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)
    threading.Thread(target=interrupt, daemon=True).start()
    try:
        coopsim.run(s)
        print("not interrupted")
    except KeyboardInterrupt:
        print("latency", time.perf_counter() - sent[0])
    # Nothing left behind: the next call runs normally and no thread is left over.
    r = coopsim.run(s.with_overrides({"/sim/duration": 0.05}))
    print("after", r.final["t"], threading.active_count())
""")

CTRL_C_SWEEP = textwrap.dedent("""
    import os, signal, threading, time, coopsim
    spec = {"sweep": {"base": {"preset": "consistent", "overrides": {"/sim/duration": 30.0}},
                      "grid": [{"path": "/object/mass", "values": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]}]}}
    sent = []
    def interrupt():
        time.sleep(0.5)
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)
    threading.Thread(target=interrupt, daemon=True).start()
    try:
        coopsim.sweep(spec, threads=2, progress=False)
        print("not interrupted")
    except KeyboardInterrupt:
        print("latency", time.perf_counter() - sent[0])
    print("after", threading.active_count())
""")


@pytest.mark.parametrize("script", [CTRL_C, CTRL_C_SWEEP], ids=["run", "sweep"])
def test_ctrl_c_stops_a_long_call_within_0_2_s(script, tmp_path):
    # cwd: not python/, whose coopsim/ source folder would shadow the installed package.
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.strip().splitlines())
    assert "latency" in lines, out.stdout
    assert float(lines["latency"]) < 0.2
    assert lines["after"].split()[-1] == "1"  # only the main thread


def rss_bytes():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc")
def test_a_thousand_runs_do_not_grow_the_process():
    s = coopsim.Scenario.preset("consistent").with_overrides({"/sim/duration": 0.01, "/sim/record_dt": 0.001})
    for _ in range(50):  # warm-up: allocator pools, caches
        coopsim.run(s).q
    before = rss_bytes()
    for _ in range(1000):
        r = coopsim.run(s)
        r.q, r.summary  # touch the arrays and the summary
    grown = rss_bytes() - before
    assert grown < 10 * 2**20, f"grew by {grown / 2**20:.1f} MB"
