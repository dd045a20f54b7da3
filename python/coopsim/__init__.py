"""coopsim: two robot arms rigidly holding one object under the task-space regulators of
Caccavale, Chiacchio & Chiaverini, "Task-space regulation of cooperative manipulators",
Automatica 36 (2000) 879-887 (equation numbers in the docs are the paper's).

>>> import coopsim
>>> r = coopsim.run(coopsim.Scenario.preset("consistent").with_overrides({"/sim/duration": 0.5}))
>>> r.h_int.shape[1]
6

Runs (:func:`run`), sweeps (:func:`sweep`), stepping and the closed chain's quantities
(:class:`Simulation`), your own control law (``run(s, controller=f)``, ``f(ctx) -> tau``,
``ctx`` a :class:`LawContext`), and a client of the job service (:class:`Client`).
"""

from ._errors import CoopsimError, ProblemError, ScenarioError, SimulationError
from ._native import LawContext, __version__
from ._run import PLOTS, SERIES, Result, Simulation, SweepResult, run, sweep
from ._scenario import Scenario, preset_info, presets
from .client import Client, Job, ServiceUnreachable

__all__ = [
    "Client", "CoopsimError", "Job", "ServiceUnreachable", "LawContext", "PLOTS", "ProblemError", "Result", "SERIES",
    "Scenario", "ScenarioError", "Simulation", "SimulationError", "SweepResult", "__version__",
    "preset_info", "presets", "run", "sweep",
]
