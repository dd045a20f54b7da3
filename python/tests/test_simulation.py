"""coopsim.Simulation: stepping, state, quantities."""

import numpy as np
import pytest

import coopsim


def test_stepping_follows_the_recorded_run_bit_for_bit():
    s = coopsim.Scenario.preset("force_feedback_sampled").with_overrides({"/sim/duration": 0.3})
    r = coopsim.run(s)
    sim = coopsim.Simulation(s)
    assert sim.t == 0.0
    sim.step(7)
    assert sim.t == pytest.approx(7 * sim.dt, abs=0.0)
    sim.run_until(0.3)
    assert np.array_equal(sim.q, r.to_dict()["summary"]["final"]["q"])
    assert np.array_equal(sim.h_int(), r.final["h_int"])
    assert sim.lyapunov() == r.final["lyapunov"]
    assert np.array_equal(sim.contact_wrenches(), r.final["h"])
    assert np.array_equal(sim.errors(), np.asarray(r.final["ee_errors"]).ravel())


def test_quantities_at_the_state():
    sim = coopsim.Simulation(coopsim.Scenario.preset("panda_pair"))
    n1, n2 = sim.n
    assert sim.mass_matrix().shape == (n1 + n2, n1 + n2)
    J1, J2 = sim.jacobians()
    assert J1.shape == (6, n1) and J2.shape == (6, n2)
    J = sim.jacobian()
    assert np.array_equal(J[:6, :n1], J1) and np.array_equal(J[6:, n1:], J2)
    assert np.all(J[:6, n1:] == 0) and np.all(J[6:, :n1] == 0)
    W, Wp = sim.grasp_matrix(), sim.w_plus()
    assert np.allclose(W @ Wp, np.eye(6), atol=1e-12)
    assert np.allclose(sim.h_int(), sim.v_plus() @ sim.contact_wrenches(), atol=1e-9)
    st = sim.state
    assert set(st) == {"t", "q", "qd", "object"}
    assert abs(np.linalg.norm(st["object"]["orientation"]) - 1) < 1e-12
    ts = sim.taskspace()
    assert np.allclose(ts["p_a"], (np.asarray(ts["p"][0]) + np.asarray(ts["p"][1])) / 2, atol=1e-15)


def test_the_arm_dynamics_hold_at_the_state():
    # (8) for both arms: M qdd + C qd + g = tau - J^T h (h acts on the object, so the arms
    # feel -h); the PUMA presets have no joint friction.
    s = coopsim.Scenario.preset("inconsistent_pd")
    assert all(not any(a.get("friction") or [0]) for a in s.to_dict()["arms"])
    sim = coopsim.Simulation(s)
    sim.step(25)
    lhs = sim.mass_matrix() @ sim.accelerations() + sim.bias()
    rhs = sim.tau - sim.jacobian().T @ sim.contact_wrenches()
    assert np.allclose(lhs, rhs, rtol=0, atol=1e-9 * np.abs(sim.tau).max())


def test_a_failed_simulation_says_so_and_refuses_to_go_on():
    sim = coopsim.Simulation(coopsim.Scenario.preset("consistent"),
                             controller=lambda ctx: np.zeros(sum(ctx.n)) if ctx.t < 0.01 else None)
    with pytest.raises(coopsim.SimulationError):
        sim.run_until(0.1)
    with pytest.raises(RuntimeError, match="failed earlier"):
        sim.step()


def test_a_law_that_refers_to_its_simulation_is_collected():
    # The cycle wrapper -> native simulation -> law -> wrapper is freed by the garbage
    # collector (the native object reports its law through __traverse__).
    import gc
    import weakref

    class Holder:
        pass

    h = Holder()

    def law(ctx, holder=h):  # a default, not a closure cell: `del h` leaves it in place
        return np.zeros(sum(ctx.n)) * len(holder.__dict__)

    h.sim = coopsim.Simulation(coopsim.Scenario.preset("consistent"), controller=law)
    del law
    h.sim.step(2)
    ref = weakref.ref(h)
    del h
    gc.collect()
    assert ref() is None
