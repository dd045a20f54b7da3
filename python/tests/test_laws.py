"""Your own control law through the core's one Controller interface."""

import json

import numpy as np
import pytest

import coopsim

#: A law written in numpy against the same law built in: the same operations in another
#: order (numpy's matrix products against the core's matrix-free J^T, W^+), so each
#: evaluation differs by a few ulp; the regulated closed loop does not amplify that past
#: this (measured: about 1e-15 rad on q over the run).
SAME_LAW_TOLERANCE = 1e-12


def law_20(ctx):
    """Law (20) with gravity compensation, from the paper: tau = J^T K_p e - K_d qd + g_e,
    g_e = g(q) + J^T W^+ g_o with the object's weight g_o = [-m g0; 0] (SPEC section 5)."""
    law = ctx.law()
    g_o = np.concatenate([-law["object_mass"] * np.asarray(law["g"]), np.zeros(3)])
    J = ctx.jacobian()
    return J.T @ (law["kp"] * ctx.errors + ctx.w_plus() @ g_o) - law["kd"] * ctx.qd + ctx.gravity()


def short(name, duration=1.0):
    return coopsim.Scenario.preset(name).with_overrides({"/sim/duration": duration})


@pytest.mark.parametrize("name", ["consistent", "inconsistent_pd", "panda_pair"])
def test_law_20_in_python_reproduces_the_built_in_run(name):
    s = short(name)
    built_in = coopsim.run(s)
    mine = coopsim.run(s, controller=law_20)
    assert np.max(np.abs(mine.q - built_in.q)) < SAME_LAW_TOLERANCE
    assert np.max(np.abs(mine.h_int - built_in.h_int)) < 1e3 * SAME_LAW_TOLERANCE  # [N]: h ~ 1e2 N
    assert mine.summary["steps"] == built_in.summary["steps"]


def test_a_zero_torque_law_moves_exactly_as_the_built_in_one_and_conserves_energy():
    s = short("consistent").with_overrides({"/controller/law": "zero_torque", "/sim/duration": 0.5})
    built_in = coopsim.run(s)
    mine = coopsim.run(s, controller=lambda ctx: np.zeros(sum(ctx.n)))
    assert np.array_equal(mine.q, built_in.q)
    e_in, e_mine = built_in.summary["energy"], mine.summary["energy"]
    for e in (e_in, e_mine):
        # Passive chain: kinetic + potential changes only by friction (and RK4's error).
        balance = e["final_total"] - e["initial_total"] + e["friction_dissipated"]
        assert abs(balance) < 1e-6 * max(1.0, abs(e["initial_total"]))
        assert e["damping_dissipated"] == 0.0  # no law damps
    assert e_mine == e_in


def test_a_law_that_raises_ends_the_run_naming_the_time():
    def law(ctx):
        if ctx.t > 0.25:
            raise ZeroDivisionError("my bug")
        return law_20(ctx)

    with pytest.raises(coopsim.SimulationError) as e:
        coopsim.run(short("consistent"), controller=law)
    assert 0.25 < e.value.t <= 0.25 + 0.002
    assert "ZeroDivisionError: my bug" in str(e.value)
    assert f"t = {e.value.t:.6f} s" in str(e.value)
    assert isinstance(e.value.__cause__, ZeroDivisionError)


@pytest.mark.parametrize("answer, words", [
    (lambda n: np.zeros(n - 1), "returned 11 torques"),
    (lambda n: np.zeros((n, 1)), "not a 1-D array"),
    (lambda n: np.full(n, np.nan), "non-finite torque NaN at entry 0"),
    (lambda n: "twelve", "not a 1-D array"),
    (lambda n: None, "not a 1-D array"),
])
def test_a_law_with_a_bad_answer_ends_the_run_with_a_clear_error(answer, words):
    with pytest.raises(coopsim.SimulationError) as e:
        coopsim.run(short("consistent", 0.1), controller=lambda ctx: answer(sum(ctx.n)))
    assert words in str(e.value)
    assert e.value.t == 0.0


def test_the_context_is_valid_only_during_the_call():
    kept = []

    def law(ctx):
        kept.append(ctx)
        return np.zeros(sum(ctx.n))

    coopsim.run(short("consistent", 0.01), controller=law)
    with pytest.raises(RuntimeError, match="has returned"):
        kept[0].mass_matrix()


def test_zero_order_hold_samples_every_period_and_holds_in_between():
    s = short("consistent", 0.2)
    dt = s.to_dict()["sim"]["dt"]
    calls = []

    def law(ctx):
        calls.append((ctx.t, ctx.stage))
        return law_20(ctx)

    r = coopsim.run(s, controller=law, controller_dt=10 * dt)
    steps = r.summary["steps"]
    # One sample at every multiple of the period, at a step's start, the last at the end.
    assert [c[1] for c in calls] == [0] * len(calls)
    assert len(calls) == steps // 10 + 1
    assert np.allclose([c[0] for c in calls], np.arange(len(calls)) * 10 * dt, rtol=0, atol=1e-12)
    # Continuous evaluation calls it at every RK4 stage instead.
    calls.clear()
    coopsim.run(s, controller=law)
    assert len(calls) == 4 * steps + 1
    assert {c[1] for c in calls} == {0, 1, 2, 3}
    with pytest.raises(ValueError, match="controller_dt"):
        coopsim.run(s, controller=law, controller_dt=1.5 * dt)


def test_the_context_reports_the_chains_quantities():
    seen = {}

    def law(ctx):
        if ctx.stage == 0 and not seen:
            tau = law_20(ctx)
            seen.update(
                M=ctx.mass_matrix(), W=ctx.grasp_matrix(), Wp=ctx.w_plus(), V=ctx.v(), Vp=ctx.v_plus(),
                h=ctx.contact_wrenches(tau), h_int=ctx.h_int(tau), qdd=ctx.accelerations(tau), tau=tau,
                J=ctx.jacobian(), qd=ctx.qd, ts=ctx.taskspace(),
            )
            return tau
        return law_20(ctx)

    coopsim.run(short("general_grasp", 0.01), controller=law)
    M, W, Wp, V, Vp = seen["M"], seen["W"], seen["Wp"], seen["V"], seen["Vp"]
    assert np.allclose(M, M.T, atol=1e-12) and np.all(np.linalg.eigvalsh(M) > 0)
    assert np.allclose(W @ Wp, np.eye(6), atol=1e-12)       # W W^+ = I
    assert np.allclose(Vp @ V, np.eye(6), atol=1e-12)       # V^+ V = I
    assert np.allclose(W @ V, 0, atol=1e-12)                # W V = 0
    assert np.allclose(seen["h_int"], Vp @ seen["h"], atol=1e-9)
    # Arm dynamics (8): M qdd + C qd + g = tau - J^T h (h acts on the object).
    assert seen["J"].shape == (12, M.shape[0])
    assert np.allclose(seen["J"] @ seen["qd"], np.concatenate(seen["ts"]["v"]), atol=1e-12)
