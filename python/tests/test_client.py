"""coopsim.Client against a real `coopsim serve` (started here on a free port with a
temporary SQLite database): submit, progress events, results equal to local runs bit for
bit, cancel, problem responses, labs, reconnection of the event stream."""

import json
import os
import pathlib
import queue
import re
import signal
import socket
import subprocess
import threading
import time

import numpy as np
import pytest

import coopsim
from coopsim.client import ServiceUnreachable

ROOT = pathlib.Path(__file__).resolve().parents[2]

#: The instructor token of the test server (16 to 512 visible ASCII characters).
TOKEN = "python-client-test-instructor-token"

#: How long the server may take to start (a debug build, a cold SQLite file) [s].
START_TIMEOUT = 60.0

#: A job's wait in these tests [s]: a 0.5 s run or a small sweep of a debug build takes a
#: few seconds on this 2-core machine; the bound only turns a hang into a failure.
JOB_TIMEOUT = 120.0

SHORT = {"/sim/duration": 0.5}

#: A run that computes for about half a minute in a release build (3000 s simulated, one
#: sample a second): still running when a test acts on it.
LONG = ("inconsistent_pd", {"/sim/duration": 3000.0, "/sim/record_dt": 1.0})


def without_wall_time(doc):
    """A result or sweep document without its wall times (the only fields that differ
    between two runs of the same scenario)."""
    if isinstance(doc, dict):
        return {k: without_wall_time(v) for k, v in doc.items() if k != "wall_time_s"}
    if isinstance(doc, list):
        return [without_wall_time(v) for v in doc]
    return doc


def canonical(doc) -> str:
    # json.dumps writes each float's shortest round-trip repr (and -0.0 apart from 0.0):
    # equal texts mean equal bits.
    return json.dumps(without_wall_time(doc), sort_keys=True)


def coopsim_binary() -> pathlib.Path:
    path = pathlib.Path(os.environ.get("COOPSIM_BIN", ROOT / "target" / "debug" / "coopsim"))
    return path if path.is_absolute() else ROOT / path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """A `coopsim serve` process: its URL, its stderr (kept for failure messages)."""

    def __init__(self, db: pathlib.Path, port: int = 0, workers: int = 2):
        binary = coopsim_binary()
        if not binary.exists():
            pytest.skip(f"the coopsim binary is not built at {binary} (cargo build -p coopsim, or set COOPSIM_BIN)")
        # Only our settings: a COOPSIM_DATABASE_URL or COOPSIM_ADDR of the caller's shell
        # would change which server this is.
        env = {k: v for k, v in os.environ.items() if not k.startswith("COOPSIM_")}
        env.update(COOPSIM_INSTRUCTOR_TOKEN=TOKEN, COOPSIM_LOG="warn")
        self.db, self.workers = db, workers
        self.proc = subprocess.Popen(
            [str(binary), "serve", "--addr", f"127.0.0.1:{port}", "--db", str(db), "--workers", str(workers)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
        self.log: list[str] = []
        found: queue.Queue = queue.Queue()

        def drain():
            for line in self.proc.stderr:
                self.log.append(line)
                m = re.search(r"coopsim serving on (http://\S+)", line)
                if m:
                    found.put(m.group(1))
            found.put(None)

        threading.Thread(target=drain, daemon=True).start()
        try:
            url = found.get(timeout=START_TIMEOUT)
        except queue.Empty:
            url = None
        if url is None:
            self.stop()
            pytest.fail("coopsim serve did not start:\n" + "".join(self.log))
        self.url = url
        self.port = int(url.rsplit(":", 1)[1])

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("serve") / "jobs.db")
    yield s
    s.stop()


@pytest.fixture()
def client(server):
    return coopsim.Client(server.url, timeout=30)


@pytest.fixture()
def instructor(server):
    return coopsim.Client(server.url, token=TOKEN, timeout=60)


# ---------------------------------------------------------------- runs


def test_a_preset_run_equals_the_local_run_bit_for_bit(client):
    job = client.submit_preset("consistent", SHORT, label="python client")
    assert isinstance(job, coopsim.Job) and job.kind == "run"
    assert job.doc["status"] in ("queued", "running", "succeeded")
    seen = []
    final = job.wait(progress=seen.append, timeout=JOB_TIMEOUT)
    assert final["status"] == "succeeded", final
    assert final["label"] == "python client"
    remote = job.result()
    assert isinstance(remote, coopsim.Result)
    local = coopsim.run(coopsim.Scenario.preset("consistent").with_overrides(SHORT))
    assert canonical(remote.to_dict()) == canonical(local.to_dict())
    # The arrays too (the same type as a local run's, not just the same document).
    for name in ("t", "q", "tau", "h_int", "lyapunov"):
        np.testing.assert_array_equal(getattr(remote, name), getattr(local, name))
    assert remote.summary["final"] == local.summary["final"]
    # Without the series: the same summary.
    head = job.result(series=False)
    assert head.summary["final"] == local.summary["final"] and len(head.t) == 0


def test_a_scenario_object_and_dict_are_submitted_as_runs(client):
    s = coopsim.Scenario.preset("consistent").with_overrides({"/sim/duration": 0.2, "/object/mass": 2.5})
    a, b = client.submit(s), client.submit(s.to_dict())
    for job in (a, b):
        assert job.wait(progress=False, timeout=JOB_TIMEOUT)["status"] == "succeeded"
    local = coopsim.run(s)
    assert canonical(a.result().to_dict()) == canonical(local.to_dict())
    assert canonical(b.result().to_dict()) == canonical(local.to_dict())


def test_progress_events_then_cancel_of_a_long_run(client):
    job = client.submit_preset(*LONG)
    progress = []
    for kind, data, _ in job.events():
        assert kind == "progress", (kind, data)
        progress.append(data)
        if data["phase"] == "running" and 0.0 < data["fraction"] < 1.0:
            break
    assert progress, "no progress event"
    fractions = [p["fraction"] for p in progress]
    assert fractions == sorted(fractions), fractions
    p = progress[-1]
    assert p["simulated_duration"] == 3000.0 and 0.0 < p["simulated_time"] < 3000.0
    assert abs(p["fraction"] - p["simulated_time"] / p["simulated_duration"]) < 1e-9
    t0 = time.monotonic()
    job.cancel()
    final = job.wait(progress=False, timeout=JOB_TIMEOUT)
    assert final["status"] == "cancelled", final
    assert time.monotonic() - t0 < 10.0, "the cancelled run did not stop"
    with pytest.raises(coopsim.ProblemError) as e:
        job.result()
    assert e.value.status == 409 and e.value.type == "/problems/conflict"
    assert "cancelled" in e.value.detail
    with pytest.raises(coopsim.ProblemError) as e:
        job.cancel()
    assert e.value.status == 409


def test_wait_feeds_a_bar(client, monkeypatch):
    bars = []

    class Bar:
        def __init__(self, total, desc, unit):
            self.total, self.unit, self.values, self.closed = total, unit, [], False
            bars.append(self)

        def update_to(self, n):
            self.values.append(n)

        def close(self):
            self.closed = True

    monkeypatch.setattr(coopsim.client._progress, "bar", Bar)
    job = client.submit_preset(*LONG)
    # Follow until the run has shown progress, then cancel: the bar has seen it.
    for _, data, _ in job.events():
        if data.get("phase") == "running" and data["fraction"] > 0:
            break
    threading.Timer(0.5, job.cancel).start()
    assert job.wait(progress=True, timeout=JOB_TIMEOUT)["status"] == "cancelled"
    assert len(bars) == 1
    bar = bars[0]
    assert bar.total == 3000.0 and bar.unit == "s" and bar.closed
    assert bar.values and all(0 < v < 3000.0 for v in bar.values)
    assert bar.values == sorted(bar.values)


# ---------------------------------------------------------------- sweeps

SWEEP = {
    "sweep": {
        "base": {"preset": "consistent", "overrides": {"/sim/duration": 0.3}},
        "grid": [{"path": "/object/mass", "values": [1.0, 2.0, 3.5]}],
    }
}


def test_a_sweep_equals_the_local_sweep(client):
    job = client.submit(SWEEP, label="grid")
    assert job.kind == "sweep"
    final = job.wait(progress=False, timeout=JOB_TIMEOUT)
    assert final["status"] == "succeeded", final
    assert final["progress"]["runs_done"] == final["progress"]["runs_total"] == 3
    remote = job.result()
    assert isinstance(remote, coopsim.SweepResult)
    local = coopsim.sweep(SWEEP, progress=False)
    assert remote.runs == local.runs == 3
    assert canonical(remote.rows) == canonical(local.rows)
    assert canonical(remote.to_dict()) == canonical(local.to_dict())
    # submit_sweep takes the inner object too.
    inner = client.submit_sweep(SWEEP["sweep"])
    assert inner.wait(progress=False, timeout=JOB_TIMEOUT)["status"] == "succeeded"
    assert canonical(inner.result().rows) == canonical(local.rows)


# ---------------------------------------------------------------- problems


def test_a_422_carries_its_fields(client):
    with pytest.raises(coopsim.ProblemError) as e:
        client.submit_preset("consistent", {"/object/mass": -1.0})
    p = e.value
    assert p.status == 422 and p.type == "/problems/validation"
    assert p.title and p.detail
    assert p.errors and p.errors[0]["field"] == "/overrides/~1object~1mass", p.errors
    assert "/overrides/~1object~1mass" in str(p)
    # An inline scenario: the pointer goes into it.
    bad = coopsim.Scenario.preset("consistent").to_dict()
    bad["object"]["mass"] = -1.0
    with pytest.raises(coopsim.ProblemError) as e:
        client.submit(bad)
    assert e.value.status == 422 and e.value.errors[0]["field"] == "/scenario/object/mass"
    assert e.value.body["status"] == 422


def test_other_problems(client):
    with pytest.raises(coopsim.ProblemError) as e:
        client.job(999999)
    assert e.value.status == 404 and e.value.type == "/problems/not-found"
    with pytest.raises(coopsim.ProblemError) as e:
        client.preset("no-such-preset")
    assert e.value.status == 404 and "consistent" in e.value.detail
    with pytest.raises(coopsim.ProblemError) as e:
        client.jobs(limit=0)
    assert e.value.status == 400 and e.value.errors[0]["field"].endswith("limit")


def test_connection_refused_names_the_url():
    url = f"http://127.0.0.1:{free_port()}"
    c = coopsim.Client(url, timeout=5)
    t0 = time.monotonic()
    with pytest.raises(ServiceUnreachable) as e:
        c.health()
    assert time.monotonic() - t0 < 5
    assert url in str(e.value) and "refused" in str(e.value) and e.value.url == url
    assert isinstance(e.value, ConnectionError) and isinstance(e.value, coopsim.CoopsimError)


# ---------------------------------------------------------------- listing, catalogue, delete


def test_jobs_health_presets_and_delete(client):
    a = client.submit_preset("consistent", {"/sim/duration": 0.1}, label="to delete")
    a.wait(progress=False, timeout=JOB_TIMEOUT)
    page = client.jobs(limit=2)
    assert len(page) <= 2 and page.limit == 2 and page.offset == 0 and page.total >= 1
    assert page[0].id == a.id and isinstance(page[0], coopsim.Job)  # newest first
    assert all(j.id in {x.id for x in client.jobs(limit=500)} for j in page)
    assert client.jobs(status="succeeded").total >= 1
    h = client.health()
    assert h["status"] == "ok" and h["workers"] == 2
    names = [p["name"] for p in client.presets()]
    assert names == coopsim.presets()
    detail = client.preset("consistent")
    assert coopsim.Scenario(detail["scenario"]) == coopsim.Scenario.preset("consistent")
    a.delete()
    with pytest.raises(coopsim.ProblemError) as e:
        a.status()
    assert e.value.status == 404


# ---------------------------------------------------------------- labs


def test_labs_and_a_variant(client, instructor):
    labs = client.labs()
    assert labs and all("id" in lab and "title" in lab for lab in labs)
    lab_id = labs[0]["id"]
    lab = client.lab(lab_id)
    assert lab["id"] == lab_id
    view = client.lab_variant(lab_id, 12345)
    assert "answers" not in view
    v = view["variant"]
    assert v["lab"] == lab_id and v["seed"] == 12345 and v["steps"]
    coopsim.Scenario(v["steps"][0])  # every step is a scenario this package accepts
    assert client.lab_variant(lab_id, 12345) == view  # a seed is one variant
    # With the instructor token: the answers too.
    full = instructor.lab_variant(lab_id, 12345)
    assert full["variant"] == v and full["answers"]
    # A wrong token: 401 with its problem.
    with pytest.raises(coopsim.ProblemError) as e:
        coopsim.Client(client.url, token="not-the-instructor-token").lab_variant(lab_id, 1)
    assert e.value.status == 401 and e.value.type == "/problems/unauthorized"
    with pytest.raises(ValueError):
        client.lab_variant(lab_id, 1, answers=True)


def test_a_class_job_needs_the_token_and_gives_the_sheet(client, instructor):
    lab_id = client.labs()[0]["id"]
    with pytest.raises(coopsim.ProblemError) as e:
        client.lab_class(lab_id, ["ada", "alan"])
    assert e.value.status == 401
    job = instructor.lab_class(lab_id, ["ada", "alan"], label="class")
    assert job.kind == "class"
    final = job.wait(progress=False, timeout=JOB_TIMEOUT)
    assert final["status"] == "succeeded", final
    sheet = job.result()
    assert sheet["format"] == "coopsim-lab-class-v1"
    assert "ada" in job.series_csv()
    with pytest.raises(coopsim.ProblemError) as e:
        coopsim.Client(client.url).job(job.id).result()
    assert e.value.status == 401


# ---------------------------------------------------------------- a dropping stream


class CuttingProxy:
    """A TCP proxy in front of the server that breaks event streams: `mode="drop"` closes
    each of the first `drops` streams after its first event; `mode="refuse"` closes every
    stream before the answer. Other requests pass. `requests` logs each request line."""

    def __init__(self, port: int, mode: str, drops: int = 0):
        self.upstream, self.mode, self.drops = port, mode, drops
        self.requests: list[str] = []
        self.lock = threading.Lock()
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        threading.Thread(target=self._accept, daemon=True).start()

    def streams(self) -> int:
        with self.lock:
            return sum("/events" in r for r in self.requests)

    def _accept(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(c,), daemon=True).start()

    def _serve(self, c: socket.socket):
        with c:
            head = b""
            while b"\r\n\r\n" not in head:
                chunk = c.recv(65536)
                if not chunk:
                    return
                head += chunk
            line = head.split(b"\r\n", 1)[0].decode()
            with self.lock:
                self.requests.append(line)
                n = sum("/events" in r for r in self.requests)
            is_stream = "/events" in line
            if is_stream and self.mode == "refuse":
                return
            cut = is_stream and self.mode == "drop" and n <= self.drops
            with socket.create_connection(("127.0.0.1", self.upstream)) as s:
                s.sendall(head)
                threading.Thread(target=self._pipe, args=(c, s), daemon=True).start()
                seen = b""
                while True:
                    try:
                        data = s.recv(65536)
                    except OSError:
                        return
                    if not data:
                        return
                    c.sendall(data)
                    seen += data
                    if cut and b"data:" in seen and re.search(rb"data:[^\n]*\n\r?\n", seen):
                        c.shutdown(socket.SHUT_RDWR)
                        return

    @staticmethod
    def _pipe(src: socket.socket, dst: socket.socket):
        try:
            while True:
                data = src.recv(65536)
                if not data:
                    break
                dst.sendall(data)
        except OSError:
            pass

    def close(self):
        self.sock.close()


def wait_in_thread(job, **kw):
    out: dict = {}

    def run():
        try:
            out["doc"] = job.wait(**kw)
        except BaseException as e:  # noqa: BLE001 - handed to the test
            out["error"] = e

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t, out


def until(pred, timeout=JOB_TIMEOUT, what="a condition"):
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def test_wait_reconnects_when_the_stream_drops(server, client):
    proxy = CuttingProxy(server.port, "drop", drops=3)
    try:
        job = coopsim.Client(proxy.url).submit_preset(*LONG)
        seen = []
        t, out = wait_in_thread(job, progress=seen.append, timeout=JOB_TIMEOUT)
        # Three streams cut after one event each, then a fourth that stays.
        until(lambda: proxy.streams() >= 4 and len(seen) >= 4, what="four event streams")
        client.job(job.id).cancel()
        t.join(JOB_TIMEOUT)
        assert out.get("doc", {}).get("status") == "cancelled", out
        assert proxy.streams() == 4, proxy.requests
        fractions = [p["fraction"] for p in seen]
        assert fractions == sorted(fractions)
    finally:
        proxy.close()


def test_wait_polls_when_the_stream_keeps_failing(server, client):
    proxy = CuttingProxy(server.port, "refuse")
    try:
        job = coopsim.Client(proxy.url).submit_preset(*LONG)
        seen = []
        t, out = wait_in_thread(job, progress=seen.append, timeout=JOB_TIMEOUT, poll=0.2)
        polls = lambda: sum(r.startswith(f"GET /v1/jobs/{job.id} ") for r in proxy.requests)  # noqa: E731
        # STREAM_ATTEMPTS refused streams (each followed by one status read), then polling.
        until(lambda: proxy.streams() == coopsim.client.STREAM_ATTEMPTS
              and polls() >= coopsim.client.STREAM_ATTEMPTS + 2, what="polling")
        assert seen, "polling fed no progress"
        client.job(job.id).cancel()
        t.join(JOB_TIMEOUT)
        assert out.get("doc", {}).get("status") == "cancelled", out
        assert proxy.streams() == coopsim.client.STREAM_ATTEMPTS, proxy.requests
    finally:
        proxy.close()
