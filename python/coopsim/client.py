"""A client of the coopsim job service (``coopsim serve``): submit runs and sweeps, follow
them, fetch their results as the same objects a local run returns.

>>> import coopsim
>>> c = coopsim.Client("http://127.0.0.1:8080")
>>> job = c.submit_preset("consistent", {"/sim/duration": 2.0})
>>> job.wait()                      # a bar fed by the job's event stream
>>> r = job.result()                # a coopsim.Result, as coopsim.run(...) returns
>>> r.h_int[-1]

Why only the standard library (``http.client``, no requests/httpx): ``pip install
./python`` must stay one dependency (numpy) on any machine, the client talks only JSON to
one server, and the event stream (Server-Sent Events) is line-based text that
``http.client`` reads line by line as it arrives. ``http.client`` rather than
``urllib.request``: one code path for plain requests and the stream, explicit timeouts,
and no system proxy settings silently routing ``localhost`` through a proxy.

Every request has a timeout (``timeout``, seconds); a server that cannot be reached
raises :class:`ServiceUnreachable` naming the URL; every error response of the service
(an RFC 9457 problem, ``application/problem+json``) raises :class:`coopsim.ProblemError`
with its ``status``, ``type``, ``title``, ``detail`` and ``errors`` (``[{"field":
JSON pointer into the request body, "problem": text}]``).
"""

from __future__ import annotations

import http.client
import json
import os
import socket
import time
import urllib.parse
from typing import Any, Callable, Iterator, Mapping

from . import _native, _progress
from ._errors import CoopsimError, ProblemError
from ._scenario import Scenario

__all__ = ["Client", "Job", "JobList", "ServiceUnreachable", "TERMINAL"]

#: The statuses a job ends in.
TERMINAL = ("succeeded", "failed", "cancelled")

#: Default timeout of one request [s].
DEFAULT_TIMEOUT = 30.0

#: How long an event stream may stay silent before it is taken as dropped [s]: the server
#: sends a keep-alive comment every 15 s.
STREAM_IDLE = 40.0

#: Consecutive failed event-stream attempts (a refused connection, an error answer, a
#: stream that ends with no event) before :meth:`Job.wait` polls the job instead.
STREAM_ATTEMPTS = 5

#: Reconnection delays of the event stream: doubling from BACKOFF_MIN to BACKOFF_MAX [s].
BACKOFF_MIN, BACKOFF_MAX = 0.1, 5.0


class ServiceUnreachable(CoopsimError, ConnectionError):
    """The job service could not be reached (connection refused, name not resolved,
    timed out). ``url`` is the URL that was tried."""

    def __init__(self, message: str, url: str):
        super().__init__(message)
        self.url = url


class JobList(list):
    """A page of jobs (a list of :class:`Job`, newest first) with the page's ``total``
    (jobs matching), ``limit`` and ``offset``."""

    def __init__(self, jobs, total: int, limit: int, offset: int):
        super().__init__(jobs)
        self.total, self.limit, self.offset = total, limit, offset

    def __repr__(self) -> str:
        return f"JobList({list.__repr__(self)}, total={self.total}, limit={self.limit}, offset={self.offset})"


class Client:
    """A client of one coopsim job service.

    Args:
        url: the server, e.g. ``"http://127.0.0.1:8080"`` (a path prefix is kept, for a
            server behind a reverse proxy).
        token: the instructor token (``coopsim serve --instructor-token``), sent as
            ``Authorization: Bearer TOKEN`` on the routes that give answers (labs'
            answers, class jobs and their sheets, cancelling or deleting class jobs).
        timeout: timeout of each request [s] (waiting for a job has its own).
    """

    def __init__(self, url: str, token: str | None = None, timeout: float = DEFAULT_TIMEOUT):
        parts = urllib.parse.urlsplit(url if "://" in url else f"http://{url}")
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"url: expected http://HOST[:PORT], got {url!r}")
        self.url = urllib.parse.urlunsplit((parts.scheme, parts.netloc, parts.path.rstrip("/"), "", ""))
        self.token = token
        self.timeout = float(timeout)
        self._scheme, self._netloc = parts.scheme, parts.netloc
        self._prefix = parts.path.rstrip("/")

    def __repr__(self) -> str:
        return f"Client({self.url!r}{', token=...' if self.token else ''})"

    # ------------------------------------------------------------ plumbing

    def _connection(self, timeout: float) -> http.client.HTTPConnection:
        cls = http.client.HTTPSConnection if self._scheme == "https" else http.client.HTTPConnection
        return cls(self._netloc, timeout=timeout)

    def _headers(self, auth: bool, body: bool, accept: str) -> dict:
        h = {"Accept": accept, "User-Agent": f"coopsim-python/{_native.__version__}"}
        if body:
            h["Content-Type"] = "application/json"
        if auth and self.token:
            h["Authorization"] = f"Bearer {self.token}"
        return h

    def _unreachable(self, method: str, path: str, e: BaseException) -> ServiceUnreachable:
        if isinstance(e, ConnectionRefusedError):
            why = "connection refused (is `coopsim serve` running there?)"
        elif isinstance(e, (socket.timeout, TimeoutError)):
            why = f"no answer within {self.timeout:g} s"
        elif isinstance(e, socket.gaierror):
            why = f"the host name does not resolve ({e})"
        else:
            why = f"{type(e).__name__}: {e}"
        err = ServiceUnreachable(f"cannot reach the coopsim job service at {self.url} ({method} {path}): {why}", self.url)
        err.__cause__ = e
        return err

    def request(self, method: str, path: str, body: Any = None, query: Mapping | None = None,
                auth: bool = True, accept: str = "application/json", timeout: float | None = None):
        """One request: returns ``(status, headers, body bytes)`` of a 2xx answer, raises
        :class:`ProblemError` for any other, :class:`ServiceUnreachable` when there is no
        answer. ``body`` is sent as JSON; ``query`` values that are None are left out."""
        target = self._prefix + path
        if query:
            q = {k: (str(v).lower() if isinstance(v, bool) else v) for k, v in query.items() if v is not None}
            if q:
                target += "?" + urllib.parse.urlencode(q)
        data = None
        if body is not None:
            data = json.dumps(body, allow_nan=False).encode()
        conn = self._connection(self.timeout if timeout is None else timeout)
        try:
            conn.request(method, target, body=data, headers=self._headers(auth, data is not None, accept))
            resp = conn.getresponse()
            raw = resp.read()
            status, headers = resp.status, resp.headers
        except (OSError, http.client.HTTPException) as e:
            raise self._unreachable(method, path, e) from None
        finally:
            conn.close()
        if not 200 <= status < 300:
            raise _problem(status, headers, raw)
        return status, headers, raw

    def _json(self, method: str, path: str, body: Any = None, query: Mapping | None = None, auth: bool = True):
        _, _, raw = self.request(method, path, body, query, auth)
        return json.loads(raw) if raw else None

    # ------------------------------------------------------------ jobs

    def submit(self, what, label: str | None = None, overrides: Mapping[str, Any] | None = None) -> "Job":
        """Submits a job and returns it (queued).

        Args:
            what: a :class:`coopsim.Scenario` or a scenario dict (a run); a preset name
                (a run of it, with ``overrides``); a sweep ``{"sweep": {...}}`` (as for
                :func:`coopsim.sweep`); or a whole request body (``{"scenario": ...}``,
                ``{"preset": ..., "overrides": ...}``).
            label: a free label shown in job listings (at most 200 characters).
            overrides: with a preset name: fields replaced by JSON pointer, e.g.
                ``{"/sim/duration": 2.0}``.

        Raises:
            ProblemError: 422 with ``errors`` naming each bad field as a JSON pointer
                into the request (``/scenario/object/mass``, ``/overrides/~1sim~1dt``,
                ``/sweep/...``); 429 when the queue is full (``retry_after``).
        """
        if isinstance(what, str):
            return self.submit_preset(what, overrides, label)
        if overrides is not None:
            raise TypeError("overrides go with a preset name: submit(name, overrides=...)")
        if isinstance(what, Scenario):
            body = {"scenario": what.to_dict()}
        elif isinstance(what, Mapping):
            keys = set(what)
            if keys & {"sweep", "scenario", "preset"} and "arms" not in keys:
                body = dict(what)
            else:
                body = {"scenario": dict(what)}
        else:
            raise TypeError(f"submit: a Scenario, a scenario or request dict, or a preset name, got {type(what).__name__}")
        if label is not None:
            body["label"] = label
        return self._submit("/v1/jobs", body)

    def submit_preset(self, name: str, overrides: Mapping[str, Any] | None = None, label: str | None = None) -> "Job":
        """Submits a run of the preset ``name`` with ``overrides`` (JSON pointer ->
        value, e.g. ``{"/object/mass": 3.0}``)."""
        body: dict = {"preset": name}
        if overrides:
            body["overrides"] = dict(overrides)
        if label is not None:
            body["label"] = label
        return self._submit("/v1/jobs", body)

    def submit_sweep(self, spec: Mapping[str, Any], label: str | None = None) -> "Job":
        """Submits a sweep: ``{"sweep": {...}}`` or the sweep object itself (``base``,
        ``grid`` or ``monte_carlo``)."""
        body = dict(spec) if "sweep" in spec else {"sweep": dict(spec)}
        if label is not None:
            body["label"] = label
        return self._submit("/v1/jobs", body)

    def _submit(self, path: str, body: dict) -> "Job":
        doc = self._json("POST", path, body)
        return Job(self, doc)

    def job(self, id: int) -> "Job":
        """The job ``id`` (its status read now)."""
        return Job(self, self._json("GET", f"/v1/jobs/{int(id)}"))

    def jobs(self, limit: int = 50, offset: int = 0, status: str | None = None) -> JobList:
        """A page of jobs, newest first (``status``: only jobs with it, e.g. ``"running"``)."""
        page = self._json("GET", "/v1/jobs", query={"limit": limit, "offset": offset, "status": status})
        return JobList([Job(self, j) for j in page["jobs"]], page["total"], page["limit"], page["offset"])

    # ------------------------------------------------------------ catalogue, labs, health

    def presets(self) -> list[dict]:
        """The server's presets: ``[{"name", "title", "description", "duration"}]``."""
        return self._json("GET", "/v1/presets")

    def preset(self, name: str) -> dict:
        """One preset with its full ``scenario`` (a dict; ``Scenario(d["scenario"])``)."""
        return self._json("GET", f"/v1/presets/{_segment(name)}")

    def scenario_schema(self) -> dict:
        """The JSON Schema (2020-12) of scenario format v1."""
        _, _, raw = self.request("GET", "/v1/schema/scenario", accept="application/schema+json, application/json")
        return json.loads(raw)

    def labs(self) -> list[dict]:
        """The teaching labs: ``[{"id", "title", "minutes", "goals", ...}]``."""
        return self._json("GET", "/v1/labs")

    def lab(self, id: str) -> dict:
        """One lab (format ``coopsim-lab-v1``)."""
        return self._json("GET", f"/v1/labs/{_segment(id)}")

    def lab_variant(self, id: str, seed: int, answers: bool | None = None) -> dict:
        """A student's variant of lab ``id``: ``{"variant": {"values", "steps", ...}}``,
        with ``"answers"`` when ``answers`` (default: when the client has a token; the
        server computes them, which takes up to a few seconds)."""
        want = self.token is not None if answers is None else answers
        if want and not self.token:
            raise ValueError("answers need the instructor token: Client(url, token=...)")
        return self._json("GET", f"/v1/labs/{_segment(id)}/variants/{int(seed)}", auth=want)

    def lab_class(self, id: str, students, label: str | None = None) -> "Job":
        """Runs lab ``id`` for a class (instructor token needed): one job whose result
        is the instructor sheet (``job.result()``: a dict of format
        ``coopsim-lab-class-v1``; ``job.series_csv()``: the CSV ``coopsim lab grade``
        reads)."""
        body: dict = {"students": [str(s) for s in students]}
        if label is not None:
            body["label"] = label
        return self._submit(f"/v1/labs/{_segment(id)}/class", body)

    def health(self) -> dict:
        """``GET /healthz``: ``{"status": "ok", "queued", "workers", ...}`` (a 503 raises
        :class:`ProblemError`)."""
        return self._json("GET", "/healthz")


class Job:
    """A job of the service. ``job.id``; ``job.doc`` is the Job document as last read
    (``status``, ``progress``, ``error``, timestamps, links); :meth:`status` reads it
    again."""

    def __init__(self, client: Client, doc: dict):
        self.client = client
        self.doc = doc
        self.id = int(doc["id"])
        self.kind = doc.get("kind", "run")

    def __repr__(self) -> str:
        name = self.doc.get("label") or self.doc.get("name")
        return f"Job(id={self.id}, kind={self.kind!r}, status={self.doc.get('status')!r}, name={name!r})"

    @property
    def _path(self) -> str:
        return f"/v1/jobs/{self.id}"

    def status(self) -> dict:
        """The Job document now: ``{"id", "kind", "status", "progress": {"phase",
        "fraction", "simulated_time", "simulated_duration", "runs_done", "runs_total"},
        "error", "created_at", ...}``."""
        self.doc = self.client._json("GET", self._path)
        return self.doc

    @property
    def done(self) -> bool:
        """Whether the job had ended when last read (see :meth:`status`)."""
        return self.doc.get("status") in TERMINAL

    def cancel(self) -> dict:
        """Cancels the job (a queued one at once, a running one within 100 ms); returns
        the Job document. A job that has ended raises ProblemError 409."""
        self.doc = self.client._json("POST", f"{self._path}/cancel", {})
        return self.doc

    def delete(self) -> None:
        """Deletes the job and its result (cancelling it first if it has not ended)."""
        self.client.request("DELETE", self._path)

    def result(self, series: bool = True):
        """The result of a job that succeeded: a run's as :class:`coopsim.Result` (the
        same type and bits as :func:`coopsim.run`; ``series=False`` leaves out the time
        series), a sweep's as :class:`coopsim.SweepResult`, a class's instructor sheet as
        a dict. A job that has not succeeded raises ProblemError 409 (its detail says
        why)."""
        from ._run import Result, SweepResult

        _, _, raw = self.client.request("GET", f"{self._path}/result", query=None if series else {"series": False})
        text = raw.decode()
        if self.kind == "run":
            return Result(_native.result_from_json(text))
        doc = json.loads(text)
        if doc.get("format") == "coopsim-sweep-v1":
            return SweepResult(doc)
        if doc.get("format") == "coopsim-result-v1":
            return Result(_native.result_from_json(text))
        return doc

    def series_csv(self) -> str:
        """The result as CSV: a run's series, a sweep's table, a class's sheet."""
        _, _, raw = self.client.request("GET", f"{self._path}/series.csv", accept="text/csv")
        return raw.decode()

    def plot(self, kind: str = "internal-forces", width: int | None = None, height: int | None = None,
             parameter: int | None = None) -> str:
        """A plot of the result as SVG text: runs ``abs-errors``, ``rel-errors``,
        ``internal-forces``, ``lyapunov``; sweeps any summary column (e.g. ``h_int_0``)
        against parameter ``parameter``; classes ``answers``."""
        kind = kind[:-4] if kind.endswith(".svg") else kind
        _, _, raw = self.client.request(
            "GET", f"{self._path}/plots/{_segment(kind)}.svg",
            query={"width": width, "height": height, "parameter": parameter}, accept="image/svg+xml")
        return raw.decode()

    # ------------------------------------------------------------ following

    def events(self, last_event_id: str | None = None, idle: float = STREAM_IDLE) -> Iterator[tuple[str, dict, str | None]]:
        """One connection to the job's event stream: yields ``(event, data, id)``:
        ``("progress", Progress, id)`` while it runs, then ``("status", Job, id)`` once it
        has ended. Ends when the server closes the stream; raises
        :class:`ServiceUnreachable` when it drops or stays silent for ``idle`` seconds,
        :class:`ProblemError` for an error answer (404: no such job)."""
        c = self.client
        path = f"{self._path}/events"
        conn = c._connection(min(c.timeout, idle))
        headers = c._headers(False, False, "text/event-stream")
        headers["Cache-Control"] = "no-cache"
        if last_event_id is not None:
            headers["Last-Event-ID"] = last_event_id
        try:
            try:
                conn.request("GET", c._prefix + path, headers=headers)
                resp = conn.getresponse()
            except (OSError, http.client.HTTPException) as e:
                raise c._unreachable("GET", path, e) from None
            if resp.status != 200:
                raise _problem(resp.status, resp.headers, resp.read())
            if conn.sock is not None:
                conn.sock.settimeout(idle)
            yield from _sse(resp, lambda e: c._unreachable("GET", path, e))
        finally:
            conn.close()

    def wait(self, progress=True, timeout: float | None = None, poll: float = 0.5) -> dict:
        """Waits for the job to end and returns its final Job document (look at
        ``["status"]``: ``succeeded``, ``failed`` with ``["error"]``, or ``cancelled``).

        Follows the job's event stream (Server-Sent Events); when the stream drops it
        reconnects (with ``Last-Event-ID`` when the server numbers its events), after
        BACKOFF_MIN, doubling to BACKOFF_MAX seconds; after STREAM_ATTEMPTS failed
        attempts in a row it polls ``GET /v1/jobs/{id}`` every ``poll`` seconds instead.

        Args:
            progress: True for a bar (simulated seconds of a run; runs done of a sweep or
                class), False for none, or a callable ``f(progress_dict)`` called with
                each Progress.
            timeout: give up after this many seconds (TimeoutError; the job goes on).
        """
        deadline = None if timeout is None else time.monotonic() + float(timeout)
        follow = _Follower(progress, self.kind)
        try:
            if self.done:
                return self.status()
            failures, delay, last_id = 0, BACKOFF_MIN, None
            while failures < STREAM_ATTEMPTS:
                remaining = _remaining(deadline, self)
                got_event = False
                try:
                    for kind, data, eid in self.events(last_id, idle=min(STREAM_IDLE, remaining)):
                        got_event = True
                        if eid is not None:
                            last_id = eid
                        if kind == "progress":
                            follow(data)
                        elif kind == "status":
                            self.doc = data
                            follow(data.get("progress") or {}, final=data.get("status"))
                            return data
                        _remaining(deadline, self)
                except ServiceUnreachable:
                    pass
                except ProblemError as e:
                    if e.status in (400, 401, 403, 404, 410):
                        raise
                if got_event:
                    failures, delay = 0, BACKOFF_MIN
                else:
                    failures += 1
                # The stream ended without the job's end (a restart, a dropped
                # connection): the job may have ended meanwhile.
                doc = self.status()
                if doc["status"] in TERMINAL:
                    follow(doc.get("progress") or {}, final=doc["status"])
                    return doc
                time.sleep(min(delay, _remaining(deadline, self)))
                delay = min(2 * delay, BACKOFF_MAX)
            while True:  # the stream keeps failing: poll
                doc = self.status()
                follow(doc.get("progress") or {}, final=doc["status"] if doc["status"] in TERMINAL else None)
                if doc["status"] in TERMINAL:
                    return doc
                time.sleep(min(poll, _remaining(deadline, self)))
        finally:
            follow.close()


def _remaining(deadline: float | None, job: Job) -> float:
    if deadline is None:
        return STREAM_IDLE
    left = deadline - time.monotonic()
    if left <= 0:
        raise TimeoutError(f"job {job.id} has not ended in time (last seen {job.doc.get('status')})")
    return left


class _Follower:
    """Feeds a bar or a callback with a job's progress."""

    def __init__(self, progress, kind: str):
        self.progress, self.kind = progress, kind
        self.bar = None
        self.last = None

    def __call__(self, p: Mapping, final: str | None = None):
        if not p:
            return
        if callable(self.progress):
            self.progress(dict(p))
            return
        if self.progress is not True:
            return
        runs = int(p.get("runs_total") or 0)
        if self.kind == "run" or runs <= 1:
            total, done, unit = float(p.get("simulated_duration") or 0.0), float(p.get("simulated_time") or 0.0), "s"
        else:
            total, done, unit = runs, int(p.get("runs_done") or 0), "runs"
        if self.bar is None:
            if final is not None:
                return  # ended before any progress: no bar to show
            self.bar = _progress.bar(total, f"job {self.kind}", unit)
        if final == "succeeded":
            done = total
        if done != self.last:  # progress events repeat a value while a run starts
            self.last = done
            self.bar.update_to(done)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _sse(resp, unreachable: Callable[[BaseException], Exception]):
    """The events of a text/event-stream response (the WHATWG format: ``event:``,
    ``data:`` (joined with newlines), ``id:``, comments ``:``, a blank line ends one)."""
    event, data, eid = "message", [], None
    while True:
        try:
            line = resp.readline()
        except (OSError, http.client.HTTPException) as e:
            raise unreachable(e) from None
        if not line:
            return  # the server closed the stream
        line = line.decode("utf-8", "replace").rstrip("\r\n")
        if not line:
            if data:
                text = "\n".join(data)
                try:
                    payload = json.loads(text)
                except ValueError:
                    payload = {"text": text}
                yield event, payload, eid
            event, data = "message", []
            continue
        if line.startswith(":"):
            continue
        field, _, value = line.partition(":")
        value = value[1:] if value.startswith(" ") else value
        if field == "event":
            event = value
        elif field == "data":
            data.append(value)
        elif field == "id":
            eid = value


def _problem(status: int, headers, raw: bytes) -> ProblemError:
    """A ProblemError from an error answer (its problem document, or its text)."""
    body: Any
    try:
        body = json.loads(raw) if raw else {}
    except ValueError:
        body = raw.decode("utf-8", "replace")
    if isinstance(body, dict):
        body.setdefault("status", status)
        if not body.get("title"):
            body["title"] = http.client.responses.get(status, "")
    e = ProblemError(status, body)
    retry = headers.get("Retry-After") if headers is not None else None
    e.retry_after = int(retry) if retry and retry.isdigit() else None
    return e


def _segment(s: str) -> str:
    return urllib.parse.quote(str(s), safe="")


def from_env(token: str | None = None) -> Client:
    """A client of ``$COOPSIM_URL`` (default ``http://127.0.0.1:8080``), with the token
    of ``$COOPSIM_INSTRUCTOR_TOKEN`` when ``token`` is not given."""
    return Client(os.environ.get("COOPSIM_URL", "http://127.0.0.1:8080"),
                  token if token is not None else os.environ.get("COOPSIM_INSTRUCTOR_TOKEN"))
