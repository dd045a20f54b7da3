"""Writes the example notebooks (nbformat 4) from the cells below, so that their source is
reviewable as Python: `python make_notebooks.py` after an edit. CI executes each one
(python/tests/test_notebooks.py)."""

import json
import pathlib

HERE = pathlib.Path(__file__).parent


def notebook(cells):
    out = []
    for i, (kind, text) in enumerate(cells):
        text = text.strip("\n")
        cell = {"cell_type": kind, "id": f"cell-{i}", "metadata": {}, "source": text.splitlines(keepends=True)}
        if kind == "code":
            cell.update(execution_count=None, outputs=[])
        out.append(cell)
    return {
        "cells": out,
        "metadata": {
            "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
            "language_info": {"name": "python"},
        },
        "nbformat": 4,
        "nbformat_minor": 5,
    }


PANDAS = [
    ("markdown", """
# Two Pandas from URDF: the internal forces of an inconsistent grasp

Two Franka Emika Panda arms (the URDF shipped with coopsim) hold one object. The
relative set-point is moved 5 mm away from the grasp's geometry, so no configuration
reaches both end-effector set-points: under law (20) the arms settle at the equilibrium
(33), (37)-(38) and squeeze the object with h_int,ss = V^+ K_p e_ss (23). We run it, plot
the internal wrench and compare it with the paper's prediction.
"""),
    ("code", """
import numpy as np
import coopsim

base = coopsim.Scenario.preset("panda_pair")
base
"""),
    ("code", """
p_rd = np.asarray(base["setpoint"]["p_rd"])
s = base.with_overrides({
    "/setpoint/p_rd": (p_rd + [0.005, 0.0, 0.0]).tolist(),
    "/sim/duration": 3.0,
})
r = coopsim.run(s)
r
"""),
    ("code", """
final, predicted = np.asarray(r.final["h_int"]), np.asarray(r.prediction["h_int"])
print("h_int at the end   [N, N m]:", np.round(final, 4))
print("h_int predicted (23)       :", np.round(predicted, 4), "(" + r.prediction["method"] + ")")
assert np.allclose(final, predicted, atol=1e-3 * max(1.0, np.abs(predicted).max()))
"""),
    ("code", """
df = r.to_pandas()
df[[f"h_int[{k}]" for k in range(3)]].describe()
"""),
    ("code", """
import matplotlib
matplotlib.use("Agg")
fig = r.plot(["internal_forces", "rel_errors"])
"""),
]

OWN_LAW = [
    ("markdown", """
# Write law (20) yourself

A control law is a function `f(ctx) -> tau`: `ctx` (a `coopsim.LawContext`) holds the
time, the state and the closed chain's quantities; `tau` are the n_1 + n_2 joint torques.
The core integrates the closed chain (8), (9), (12) with them and records everything as
for a built-in law. Here is the paper's law (20) with gravity compensation,

tau = J^T K_p e - K_d qd + g(q) + J^T W^+ g_o,   g_o = [-m g_0; 0],

with e the errors (21), written from the paper and compared with the built-in one.
"""),
    ("code", """
import numpy as np
import coopsim

def law_20(ctx):
    law = ctx.law()                       # the scenario's gains K_p, K_d and the object
    g_o = np.concatenate([-law["object_mass"] * np.asarray(law["g"]), np.zeros(3)])
    J = ctx.jacobian()                    # blockdiag(J_1, J_2), 12 x n
    return J.T @ (law["kp"] * ctx.errors + ctx.w_plus() @ g_o) - law["kd"] * ctx.qd + ctx.gravity()

s = coopsim.Scenario.preset("inconsistent_pd").with_overrides({"/sim/duration": 2.0})
built_in = coopsim.run(s)
mine = coopsim.run(s, controller=law_20)
print("largest joint difference [rad]:", np.abs(mine.q - built_in.q).max())
assert np.abs(mine.q - built_in.q).max() < 1e-12
"""),
    ("markdown", """
The same law as a digital controller: evaluated every 5 ms and held in between
(`controller_dt`), instead of at every Runge-Kutta stage. The internal force now shows
the sample-and-hold ripple.
"""),
    ("code", """
digital = coopsim.run(s, controller=law_20, controller_dt=0.005)
print("final h_int, continuous:", np.round(mine.final["h_int"], 4))
print("final h_int, 5 ms ZOH  :", np.round(digital.final["h_int"], 4))
"""),
    ("code", """
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
fig, ax = plt.subplots(figsize=(8, 3))
ax.plot(mine.t, mine.h_int[:, 0], label="law (20), continuous")
ax.plot(digital.t, digital.h_int[:, 0], label="law (20), 5 ms zero-order hold", ls="--")
ax.set_xlabel("t [s]"); ax.set_ylabel("h_int,x [N]"); ax.legend()
"""),
]

if __name__ == "__main__":
    for name, cells in [("pandas_internal_forces.ipynb", PANDAS), ("own_law.ipynb", OWN_LAW)]:
        (HERE / name).write_text(json.dumps(notebook(cells), indent=1) + "\n")
        print("wrote", name)
