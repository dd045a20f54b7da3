"""Type stubs of the extension module (python/src/lib.rs). Use the documented API of
``coopsim`` (``Scenario``, ``run``, ``sweep``, ``Simulation``); ``LawContext`` is what
your own control law receives."""

from typing import Any, Callable, Optional

import numpy as np
import numpy.typing as npt

__version__: str

F64 = npt.NDArray[np.float64]

def preset_names() -> list[str]: ...
def preset(name: str) -> str: ...
def check_scenario(json: str) -> str: ...
def compile_scenario(json: str) -> None: ...
def apply_overrides(json: str, overrides: str) -> str: ...
def run(
    json: str,
    law: Optional[Callable[["LawContext"], Any]] = None,
    controller_dt: Optional[float] = None,
    progress: Optional[Callable[[float, float], Any]] = None,
) -> "RunResult": ...
def run_sweep(
    json: str,
    lanes: int,
    threads: int,
    max_runs: int = 4096,
    progress: Optional[Callable[[int, int], Any]] = None,
) -> str: ...
def result_from_json(json: str) -> "RunResult": ...
def default_lanes() -> int: ...

class RunResult:
    def json(self, pretty: bool = False) -> str: ...
    def head_json(self) -> str: ...
    def arrays(self) -> dict[str, F64]: ...
    def svg(self, kind: str, width: int = 720, height: int = 360) -> str: ...

class LawContext:
    """What your control law ``f(ctx) -> tau`` sees at one evaluation of the closed loop.

    Valid only during the call. Stacked joint vectors are ``[arm 1; arm 2]`` (n = n_1 +
    n_2 entries); task-space 12-vectors ``[arm 1; arm 2]``, each ``[linear; angular]`` in
    world axes; wrenches act on the object.
    """

    @property
    def t(self) -> float:
        """The evaluation's time [s] (the integrator's stage time)."""
    @property
    def stage(self) -> int:
        """0 at a step's start (the recorded state), 1, 2, ... the integrator's later stages."""
    @property
    def q(self) -> F64:
        """Joint positions (n,) [rad, m]."""
    @property
    def qd(self) -> F64:
        """Joint velocities (n,) [rad/s, m/s]."""
    @property
    def n(self) -> tuple[int, int]:
        """(n_1, n_2)."""
    @property
    def errors(self) -> F64:
        """e = [e_1; e_2] (21) w.r.t. the scenario's set-points (12,): position error [m]
        and the vector part of Q~_i = Q_id Q_i^-1 (signs tracked, SPEC section 6)."""
    def mass_matrix(self) -> F64:
        """M(q) = blockdiag(M_1, M_2) (n, n) of (8) [kg m^2, kg]."""
    def gravity(self) -> F64:
        """g(q) of both arms (n,) [N m, N] (true model)."""
    def bias(self) -> F64:
        """C(q, qd) qd + g(q) of both arms (n,) (viscous friction not included)."""
    def jacobian(self) -> F64:
        """J = blockdiag(J_1, J_2) (12, n): tool geometric Jacobians, world axes."""
    def jacobians(self) -> tuple[F64, F64]:
        """(J_1 (6, n_1), J_2 (6, n_2))."""
    def grasp_matrix(self) -> F64:
        """W (6, 12) (10)."""
    def w_plus(self) -> F64:
        """W^+ = 1/2 [G_1^-1; G_2^-1] (12, 6)."""
    def v(self) -> F64:
        """V = [G_1^-1; -G_2^-1] (12, 6)."""
    def v_plus(self) -> F64:
        """V^+ = 1/2 [G_1, -G_2] (6, 12) (11)."""
    def contact_wrenches(self, tau: npt.ArrayLike) -> F64:
        """h (12,) [N; N m] the torques ``tau`` would give at this state (KKT of (8), (9), (12))."""
    def h_int(self, tau: npt.ArrayLike) -> F64:
        """h_int = V^+ h (6,) for the torques ``tau``."""
    def accelerations(self, tau: npt.ArrayLike) -> F64:
        """Joint accelerations (n,) for the torques ``tau``."""
    def taskspace(self) -> dict[str, Any]:
        """Tool positions ``p`` and signed quaternions ``q`` [w,x,y,z], the absolute and
        relative variables ``p_a, q_a, p_r, q_r`` (1)-(7), ``errors`` (21), ``q_err``, the
        set-points ``p_d, q_d`` and tool twists ``v``."""
    def object_pose(self) -> dict[str, Any]:
        """The object's ``position`` [m], ``orientation`` [w,x,y,z] and ``twist`` (6,)."""
    def lyapunov(self) -> float:
        """V (44) of the scenario's gains at this state [J]."""
    def law(self) -> dict[str, Any]:
        """The scenario's law: ``kp`` (12), ``kd`` (n), ``sigma`` (6),
        ``gravity_compensation``, ``object_mass_estimate``, ``object_mass``, ``g`` (3),
        ``h_int_measured`` (6)."""

class NativeSimulation:
    def __init__(self, json: str, law: Optional[Callable[[LawContext], Any]] = None, controller_dt: Optional[float] = None) -> None: ...
    t: float
    step_count: int
    dt: float
    duration: float
    n: tuple[int, int]
    q: F64
    qd: F64
    tau: F64
    def step(self) -> None: ...
    def run_until(self, t: float) -> None: ...
    def mass_matrix(self) -> F64: ...
    def gravity(self) -> F64: ...
    def bias(self) -> F64: ...
    def jacobian(self) -> F64: ...
    def jacobians(self) -> tuple[F64, F64]: ...
    def grasp_matrix(self) -> F64: ...
    def w_plus(self) -> F64: ...
    def v(self) -> F64: ...
    def v_plus(self) -> F64: ...
    def contact_wrenches(self) -> F64: ...
    def h_int(self) -> F64: ...
    def accelerations(self) -> F64: ...
    def errors(self) -> F64: ...
    def taskspace(self) -> dict[str, Any]: ...
    def object_pose(self) -> dict[str, Any]: ...
    def lyapunov(self) -> float: ...
    def law(self) -> dict[str, Any]: ...
    def law_calls(self) -> int: ...
