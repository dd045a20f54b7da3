"""Runs, sweeps and the stepped simulation."""

from __future__ import annotations

import html
import json
import os
from typing import Any, Callable, Mapping

import numpy as np

from . import _native, _progress
from ._errors import ScenarioError
from ._scenario import Scenario, as_scenario

#: The arrays of a run's series (one row per recorded sample: every ``sim.record_dt`` and
#: the final time), with their shapes; ``N`` samples, ``n = n_1 + n_2`` joints.
SERIES = {
    "t": ("(N,)", "time [s]"),
    "q": ("(N, n)", "joint positions [q_1; q_2] [rad, m]"),
    "tau": ("(N, n)", "applied joint torques [N m, N]"),
    "h_int": ("(N, 6)", "internal wrench V^+ h (11) [N, N m]"),
    "h_ext": ("(N, 6)", "external wrench W h (10) on the object [N, N m]"),
    "abs_pos_err_norm": ("(N,)", "||p_ad - p_a|| [m]"),
    "abs_ori_err_angle": ("(N,)", "angle of Q_ad Q_a^-1 [rad]"),
    "rel_pos_err_norm": ("(N,)", "||p_rd - p_r|| [m]"),
    "rel_ori_err_angle": ("(N,)", "angle of Q_r^-1 Q_rd [rad]"),
    "lyapunov": ("(N,)", "V (44), or V_g (63) under imperfect gravity compensation [J]"),
    "constraint_drift": ("(N, 2)", "grasp drift of arm 2: position [m], orientation [rad]"),
    "object_position": ("(N, 3)", "object centre of mass, world [m]"),
    "object_orientation": ("(N, 4)", "object orientation [w, x, y, z]"),
}

PLOTS = ("abs_errors", "rel_errors", "internal_forces", "lyapunov")


class Result:
    """A run's result (format ``coopsim-result-v1``, the same document as ``coopsim run``).

    Series are float64 numpy arrays (see :data:`SERIES` for names and shapes): ``r.t``,
    ``r.q``, ``r.tau``, ``r.h_int``, ``r.lyapunov``, ... ``r.summary`` is the summary dict
    (``final``, ``prediction``, ``energy``, ...), ``r.prediction`` the paper's predicted
    equilibrium (or None), ``r.warnings`` a list of strings.
    """

    def __init__(self, native):
        self._native = native
        self._arrays = None
        head = json.loads(native.head_json())
        self.format = head["format"]
        self.name = head.get("name")
        self.description = head.get("description")
        self.arms = head["arms"]
        self.summary = head["summary"]
        self.warnings = head["warnings"]

    @property
    def prediction(self):
        return self.summary.get("prediction")

    @property
    def final(self) -> dict:
        return self.summary["final"]

    def arrays(self) -> dict[str, np.ndarray]:
        """Every series array, by name."""
        if self._arrays is None:
            self._arrays = dict(self._native.arrays())
            for a in self._arrays.values():
                a.setflags(write=False)
        return self._arrays

    def __getattr__(self, name):
        if name in SERIES:
            return self.arrays()[name]
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(SERIES))

    def to_json(self, pretty: bool = False) -> str:
        """The result document as ``coopsim run`` writes it (``--pretty``)."""
        return self._native.json(pretty)

    def to_dict(self) -> dict:
        return json.loads(self._native.json(False))

    def to_pandas(self):
        """The series as a pandas DataFrame indexed by ``t``: vector columns split into
        ``q[0]``, ``h_int[3]``, ... (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_pandas needs pandas: pip install pandas") from None
        cols = {}
        for name, a in self.arrays().items():
            if name == "t":
                continue
            if a.ndim == 1:
                cols[name] = a
            else:
                for k in range(a.shape[1]):
                    cols[f"{name}[{k}]"] = a[:, k]
        return pd.DataFrame(cols, index=pd.Index(self.t, name="t"))

    def svg(self, kind: str = "internal_forces", width: int = 720, height: int = 360) -> str:
        """One of the core's figures (the page's and the server's) as SVG text: ``kind``
        is one of :data:`PLOTS`."""
        return self._native.svg(kind, width, height)

    def plot(self, kinds=PLOTS, axes=None):
        """Plots the errors, internal forces and Lyapunov function with matplotlib (needs
        matplotlib); returns the figure."""
        try:
            import matplotlib.pyplot as plt
        except ImportError:
            raise ImportError("plot needs matplotlib: pip install matplotlib") from None
        kinds = [kinds] if isinstance(kinds, str) else list(kinds)
        if axes is None:
            fig, axes = plt.subplots(len(kinds), 1, figsize=(8, 2.6 * len(kinds)), sharex=True, squeeze=False)
            axes = axes[:, 0]
        else:
            fig = axes[0].figure
        t = self.t
        for ax, kind in zip(axes, kinds):
            if kind == "abs_errors":
                ax.plot(t, self.abs_pos_err_norm, label="||p_ad - p_a|| [m]")
                ax.plot(t, self.abs_ori_err_angle, label="angle(Q_ad Q_a^-1) [rad]")
                ax.set_title("absolute errors")
            elif kind == "rel_errors":
                ax.plot(t, self.rel_pos_err_norm, label="||p_rd - p_r|| [m]")
                ax.plot(t, self.rel_ori_err_angle, label="angle(Q_r^-1 Q_rd) [rad]")
                ax.set_title("relative errors")
            elif kind == "internal_forces":
                for k, lab in enumerate(["f_x", "f_y", "f_z", "m_x", "m_y", "m_z"]):
                    ax.plot(t, self.h_int[:, k], label=f"h_int {lab}")
                pred = self.prediction
                if pred and pred.get("h_int"):
                    for k, v in enumerate(pred["h_int"]):
                        ax.axhline(v, ls="--", lw=0.8, color=f"C{k}")
                ax.set_title("internal wrench h_int = V^+ h [N, N m] (predicted dashed)")
            elif kind == "lyapunov":
                ax.plot(t, self.lyapunov, label="V [J]")
                ax.set_title("Lyapunov function")
            else:
                raise ValueError(f"kind: unknown plot {kind!r}; one of {', '.join(PLOTS)}")
            ax.legend(fontsize="small", loc="best")
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("t [s]")
        fig.tight_layout()
        return fig

    def _repr_html_(self) -> str:
        f = self.final
        rows = [
            ("final time", f"{f['t']:g} s"),
            ("|p_ad - p_a|", f"{np.linalg.norm(f['abs_pos_err']):.3e} m"),
            ("absolute orientation error", f"{f['abs_ori_err_angle']:.3e} rad"),
            ("|p_rd - p_r|", f"{np.linalg.norm(f['rel_pos_err']):.3e} m"),
            ("relative orientation error", f"{f['rel_ori_err_angle']:.3e} rad"),
            ("h_int", "[" + ", ".join(f"{v:.4g}" for v in f["h_int"]) + "] N, N m"),
            ("Lyapunov V", f"{f['lyapunov']:.6g} J"),
            ("max V increase", f"{self.summary['max_lyapunov_increase']:.3e} J"),
            ("steps", f"{self.summary['steps']} ({self.summary['wall_time_s']:.3f} s wall)"),
        ]
        pred = self.prediction
        if pred:
            rows.append(("predicted h_int (" + html.escape(pred.get("method", "")) + ")",
                         "[" + ", ".join(f"{v:.4g}" for v in pred["h_int"]) + "]"))
        table = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in rows)
        warn = "".join(f"<li>{html.escape(w)}</li>" for w in self.warnings)
        figs = "".join(f"<div style='display:inline-block'>{self.svg(k, 480, 260)}</div>" for k in PLOTS)
        title = html.escape(self.name or "coopsim run")
        return (f"<div><b>{title}</b><table>{table}</table>"
                + (f"<p>warnings:</p><ul>{warn}</ul>" if warn else "") + f"<div>{figs}</div></div>")

    def __repr__(self) -> str:
        f = self.final
        return (f"Result(name={self.name!r}, samples={len(self.t)}, t_final={f['t']:g}, "
                f"h_int={[round(v, 6) for v in f['h_int']]}, warnings={len(self.warnings)})")


Law = Callable[["_native.LawContext"], Any]


def run(scenario, controller: Law | None = None, controller_dt: float | None = None,
        progress=False) -> Result:
    """Runs a scenario to its end and returns its :class:`Result` (bit for bit the
    document ``coopsim run`` writes, but for ``wall_time_s``).

    Args:
        scenario: a :class:`Scenario`, a dict, a file path or a preset name.
        controller: your own control law ``f(ctx) -> tau`` (numpy, n_1 + n_2 torques
            [N m, N]), called with a :class:`LawContext` (the time, the state and the
            closed chain's quantities). Without it the scenario's own law runs.
        controller_dt: with ``controller``: evaluate it every ``controller_dt`` seconds
            (a multiple of ``sim.dt``) with zero-order hold, a digital controller. Without
            it the law is evaluated wherever the integrator evaluates the closed loop (RK4:
            four times a step, at that stage's state and time), as the built-in laws are.
        progress: True for a bar over simulated time, or a callable ``f(t, duration)``.

    Raises:
        ScenarioError: the scenario is invalid (``.field`` names it).
        SimulationError: the run failed (``.t``; a law's exception is its ``__cause__``).
        KeyboardInterrupt: Ctrl-C (the run stops within 0.2 s).
    """
    s = as_scenario(scenario)
    duration = s.to_dict().get("sim", {}).get("duration", 0.0)
    cb, close = _progress.callback(progress, duration, "run", "s")
    try:
        native = _native.run(s.to_json(), controller, controller_dt, cb)
    finally:
        close()
    return Result(native)


class SweepResult:
    """A sweep's table (format ``coopsim-sweep-v1``, as ``coopsim sweep`` writes it):
    ``rows`` (one dict per run: ``index``, ``values``, ``status``, ``error``, ``summary``),
    ``aggregates`` (min, max, mean, std of each scalar column), ``parameters``."""

    def __init__(self, doc: dict):
        self._doc = doc
        self.rows = doc["rows"]
        self.aggregates = doc["aggregates"]
        self.parameters = doc["parameters"]
        self.runs, self.succeeded, self.failed = doc["runs"], doc["succeeded"], doc["failed"]

    def to_dict(self) -> dict:
        return json.loads(json.dumps(self._doc))

    def to_json(self) -> str:
        return json.dumps(self._doc)

    def to_pandas(self):
        """One row per run: the swept values (by parameter path) and every scalar of the
        summary (vectors split as ``h_int[0]``, ...)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_pandas needs pandas: pip install pandas") from None
        names = [p.get("path", str(p)) if isinstance(p, dict) else str(p) for p in self.parameters]
        records = []
        for r in self.rows:
            rec = {"index": r["index"], "status": r["status"], "error": r.get("error")}
            for name, v in zip(names, r.get("values") or []):
                rec[name] = v
            for k, v in _flatten(r.get("summary") or {}):
                rec[k] = v
            records.append(rec)
        return pd.DataFrame.from_records(records).set_index("index")

    def __repr__(self) -> str:
        return f"SweepResult(runs={self.runs}, succeeded={self.succeeded}, failed={self.failed})"


def _flatten(d, prefix=""):
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flatten(v, name + ".")
        elif isinstance(v, list):
            flat = np.asarray(v, dtype=float).ravel() if v and not isinstance(v[0], dict) else []
            for i, x in enumerate(flat):
                yield f"{name}[{i}]", float(x)
        else:
            yield name, v


def sweep(spec, lanes: int | None = None, threads: int | None = None, progress=True,
          max_runs: int = 4096, pandas: bool = False):
    """Runs a sweep (grid or Monte Carlo) as ``coopsim sweep`` does: the same table, through
    the batch path (runs of one model in SIMD lanes).

    Args:
        spec: the sweep: a dict (``{"sweep": {...}}`` as POSTed to the server, or the sweep
            object itself), its JSON text, or a file path.
        lanes: runs per SIMD batch, 1, 2, 4 or 8 (default: the CLI's, 4 with AVX).
        threads: worker threads (default: the machine's cores).
        progress: a bar of runs done (True), nothing (False) or ``f(done, total)``.
        pandas: return ``to_pandas()`` of the table instead.
    """
    if isinstance(spec, Mapping):
        text = json.dumps(spec, allow_nan=False)
    elif isinstance(spec, (str, os.PathLike)) and os.path.exists(os.fspath(spec)):
        with open(os.fspath(spec), encoding="utf-8") as f:
            text = f.read()
    elif isinstance(spec, str):
        text = spec
    else:
        raise TypeError(f"a sweep is a dict, JSON text or a file path, got {type(spec).__name__}")
    lanes = _native.default_lanes() if lanes is None else int(lanes)
    threads = (os.cpu_count() or 1) if threads is None else int(threads)
    cb, close = _progress.callback(progress, None, "sweep", "runs")
    if cb is not None and progress is True:
        bar_state = {}

        def cb(done, total, _bar=bar_state):
            if "b" not in _bar:
                _bar["b"] = _progress.bar(total, "sweep", "runs")
            _bar["b"].update_to(done)

        def close(_bar=bar_state):
            if "b" in _bar:
                _bar["b"].close()
    try:
        doc = json.loads(_native.run_sweep(text, lanes, threads, max_runs, cb))
    finally:
        close()
    table = SweepResult(doc)
    return table.to_pandas() if pandas else table


class Simulation:
    """A scenario compiled once and stepped from Python.

    ``sim.t``, ``sim.state`` (q, qd, object pose and twist), ``sim.step()``,
    ``sim.run_until(t)``; at the current state the closed chain's quantities:
    :meth:`mass_matrix`, :meth:`gravity`, :meth:`jacobians`, :meth:`grasp_matrix`,
    :meth:`w_plus`, :meth:`contact_wrenches`, :meth:`h_int`, :meth:`taskspace`,
    :meth:`lyapunov`. The trajectory is the one :func:`run` records, bit for bit.

    Args:
        scenario: a :class:`Scenario`, dict, file path or preset name.
        controller, controller_dt: your own law, as for :func:`run`.
    """

    def __init__(self, scenario, controller: Law | None = None, controller_dt: float | None = None):
        self.scenario = as_scenario(scenario)
        self._native = _native.NativeSimulation(self.scenario.to_json(), controller, controller_dt)

    t = property(lambda self: self._native.t, doc="Simulated time [s].")
    dt = property(lambda self: self._native.dt, doc="The step [s].")
    duration = property(lambda self: self._native.duration, doc="The scenario's duration [s].")
    n = property(lambda self: self._native.n, doc="Joints of each arm (n_1, n_2).")
    q = property(lambda self: self._native.q, doc="Joint positions (n_1 + n_2,) [rad, m].")
    qd = property(lambda self: self._native.qd, doc="Joint velocities (n_1 + n_2,).")
    tau = property(lambda self: self._native.tau, doc="Torques applied at the current state.")

    @property
    def state(self) -> dict:
        """``{"t", "q", "qd", "object": {"position", "orientation" [w,x,y,z], "twist"}}``."""
        return {"t": self.t, "q": self.q, "qd": self.qd, "object": self._native.object_pose()}

    def step(self, count: int = 1) -> "Simulation":
        """Advances ``count`` steps of ``dt``."""
        for _ in range(int(count)):
            self._native.step()
        return self

    def run_until(self, t: float) -> "Simulation":
        """Steps until the time reaches ``t`` [s] (without the GIL; Ctrl-C stops it)."""
        self._native.run_until(float(t))
        return self

    def mass_matrix(self):
        """M(q) = blockdiag(M_1, M_2) (n, n) (8)."""
        return self._native.mass_matrix()

    def gravity(self):
        """g(q) of both arms (n,) [N m, N] (the true model)."""
        return self._native.gravity()

    def bias(self):
        """C(q, qd) qd + g(q) of both arms (n,) (friction not included)."""
        return self._native.bias()

    def jacobian(self):
        """J = blockdiag(J_1, J_2) (12, n), the tools' geometric Jacobians, world axes."""
        return self._native.jacobian()

    def jacobians(self):
        """(J_1 (6, n_1), J_2 (6, n_2))."""
        return self._native.jacobians()

    def grasp_matrix(self):
        """W (6, 12) (10): h_ext = W h."""
        return self._native.grasp_matrix()

    def w_plus(self):
        """W^+ = 1/2 [G_1^-1; G_2^-1] (12, 6), SPEC's load distribution."""
        return self._native.w_plus()

    def v(self):
        """V = [G_1^-1; -G_2^-1] (12, 6)."""
        return self._native.v()

    def v_plus(self):
        """V^+ = 1/2 [G_1, -G_2] (6, 12) (11): h_int = V^+ h."""
        return self._native.v_plus()

    def contact_wrenches(self):
        """The 12 contact wrenches h on the object at the current state [N; N m]."""
        return self._native.contact_wrenches()

    def h_int(self):
        """h_int = V^+ h (6,) [N, N m]."""
        return self._native.h_int()

    def accelerations(self):
        """Joint accelerations at the current state (n,)."""
        return self._native.accelerations()

    def errors(self):
        """e = [e_1; e_2] (21) (12,)."""
        return self._native.errors()

    def taskspace(self) -> dict:
        """Tool poses, the absolute and relative variables (1)-(7), errors (21), set-points."""
        return self._native.taskspace()

    def lyapunov(self) -> float:
        """V (44) (+ U_g - U_g-hat (63)) at the current state [J]."""
        return self._native.lyapunov()

    def law(self) -> dict:
        """The scenario's law parameters (K_p, K_d, Sigma diagonals, gravity model)."""
        return self._native.law()

    def __repr__(self) -> str:
        return f"Simulation({self.scenario.name!r}, t={self.t:g} of {self.duration:g} s)"
