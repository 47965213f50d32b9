"""Writes the notebooks from their cells here (outputs are not kept in git):

    python notebooks/build.py
"""

from pathlib import Path

import nbformat as nbf

HERE = Path(__file__).parent

SENSITIVITY = [
    ("md", """# Sensitivity of the terminal state to the initial costate

The paper's figures 4 and 9, recomputed with `planner.sensitivity`: the miss
theta(r_f) - theta* (or y(x_f) - y* in the cartesian chart) against lambda(s_start), the
costates that leave their feasible band, the roots, and local minima of |miss|."""),
    ("code", """import math
import numpy as np
import matplotlib.pyplot as plt
from planner.charts import CartesianChart, PolarChart
from planner.problem import Formulation, Problem
from planner.scenarios import horseshoe
from planner.sensitivity import costate_curve, sensitivity_curve, start_sweep
from planner.shooting import FastOptions
from planner.terrain import paraboloid
from planner.plotting import plot_sensitivity"""),
    ("md", """## Figure 4: the cartesian paraboloid, (0, 0) to (20, 20)

The paper reports a local minimum near lambda = 0.01 and no solution beyond 0.048
(negative discriminant). Our costate convention is H = L + lambda p, so the sign is the
paper's mirror image, and the feasible band is |lambda(x_s)| < sqrt(A) = 1 at the origin."""),
    ("code", """cart = Problem(Formulation(paraboloid(), CartesianChart()), (0.0, 0.0), (20.0, 20.0))
curve = sensitivity_curve(cart, np.linspace(-0.9999, 0.9999, 201))
fig = plot_sensitivity(curve)
print(f"{curve.feasible.sum()} of {curve.lambda0.size} feasible; roots: {curve.roots}")
print("local minima of |miss| at", curve.local_minima)"""),
    ("md", """## Figure 4 on the horseshoe, (1, 0) to (33, 180 deg)"""),
    ("code", """hs = Formulation(horseshoe(), PolarChart())
polar = Problem(hs, (1.0, 0.0), (33.0, math.pi))
curve = sensitivity_curve(polar, np.linspace(-0.9999, 0.9999, 201))
fig = plot_sensitivity(curve)
print(f"{curve.feasible.sum()} feasible; roots: {[(round(r['turn_deg']), round(r['lambda0'], 6)) for r in curve.roots]}")
print("local minima of |miss| at", curve.local_minima)"""),
    ("md", """## Figure 9: the horseshoe and lambda* against the start location

Starts (r, 0) for r = 1..11 to the goal (33, 180 deg)."""),
    ("code", """X, Y = np.meshgrid(np.linspace(-36, 14, 250), np.linspace(-15, 15, 150))
fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
filled = a.contourf(X, Y, horseshoe()(X, Y), 30, cmap="terrain")
fig.colorbar(filled, ax=a, label="elevation z")
a.plot(np.arange(1, 12), np.zeros(11), "o", color="k", ms=4, label="starts (r_s, 0)")
a.plot(-33.0, 0.0, "s", color="crimson", ms=8, label="goal (33, 180 deg)")
a.set(aspect="equal", xlabel="x", ylabel="y", title="(a) the horseshoe terrain")
a.legend(fontsize=8, loc="lower left")
# (b) as a continuous curve: continuation in r_s (predictor d lambda*/d r_s by the
# implicit function theorem, corrector CasADi's rootfinder), with point solves on top.
curve = costate_curve(horseshoe(), [(float(r), 0.0) for r in np.linspace(1, 11, 41)],
                      (33.0, math.pi))
on = np.array([s == "solved" for s in curve.status])
b.plot(curve.r_s[on], curve.lambda0[on], "-", label="continuation")
rows = start_sweep(horseshoe(), [(float(r), 0.0) for r in range(1, 12)], (33.0, math.pi),
                   FastOptions(warm_start=False))
solved = [r for r in rows if r["converged"]]
unsolved = [r["r_s"] for r in rows if not r["converged"]]
b.plot([r["r_s"] for r in solved], [abs(r["lambda0"]) for r in solved], "o",
       label="point solves, |lambda*|")
b.plot(unsolved, np.zeros(len(unsolved)), "x", color="crimson", ms=8,
       label="no r-monotone extremal")
if curve.end:
    b.axvline(curve.r_s[on][-1], color="0.6", ls=":", label="curve ends")
b.set(xlabel="r_s", ylabel="lambda*(r_s)", title="(b) optimal initial costate")
b.legend(fontsize=8);
print("the curve ends:", curve.end or "it reaches r_s = 11")
for r in rows:
    print(f"r_s = {r['r_s']:4.1f}: lambda* = {r['lambda0']:+.6f}, length {r['length']:.6f}, converged {r['converged']}")
"""),
    ("md", """**What the curves show.** The miss is monotone inside the band between its edges on the
paraboloid, so each winding has one root, and the band edge (|lambda| -> sqrt(A)) is
where the path turns tangent to the level line of the independent variable; past it the
integration is infeasible (the paper's negative discriminant). The paper's lambda*(r_s)
on the horseshoe "increases consistently" from near 0; here lambda* is signed (H = L +
lambda p), so its magnitude is what compares with the paper's figure 9b (the horseshoe is
symmetric about theta = 0, so the point solves return either of two mirror extremals,
+-lambda*). It grows from 0.21 at r_s = 1 to 5.5 at r_s = 6, far from the paper's "not far
away from gamma = 0". The continuation says why it stops near r_s = 6.67: the band margin
along the path goes to zero, the extremal turns tangent to a circle about the pole, and
the r-monotone restriction binds; beyond it (outside the ring) there is no r-monotone
extremal to (33, 180), which the point solves confirm. The horseshoe curve has two roots
per winding (0.206 and 0.766 for -180 deg), two extremals that leave through the opening
differently."""),
]

CONVERGENCE = [
    ("md", """# Convergence of the paper's Newton iterations (figures 10 and 11)

The terminal error at every Newton iteration of the paper's algorithm (`PaperOptions`) for
starts (r, 0), r = 1..11, to (33, 180 deg) on the horseshoe: with gamma = 0 (figure 10) and
with gamma near the optimum (figure 11), and the order p and rate mu of eq. 26
(e_{n+1} <= mu e_n^p) fitted over the quadratic phase. The paper claims p = 2, mu < 0.6."""),
    ("code", """import math
import numpy as np
import matplotlib.pyplot as plt
from planner.scenarios import horseshoe
from matplotlib.ticker import MaxNLocator
from planner.paper import PaperOptions
from planner.shooting import FastOptions
from planner.sensitivity import convergence_fit, start_sweep
starts = [(float(r), 0.0) for r in range(1, 12)]
goal = (33.0, math.pi)
terrain = horseshoe()"""),
    ("code", """# M = 3000 bracketing steps and no restart keep the notebook under two minutes; with the
# paper's M = 10000 and 3 restarts the starts r_s >= 7 still fail (measured: 40000 steps).
budget = dict(epsilon=1e-9, M=3000, max_restarts=0)
cold = start_sweep(terrain, starts, goal, options=PaperOptions(**budget))
# lambda* from the fast mode, for the starts inside the ring where it exists (the fast
# mode finds no r-monotone extremal from r_s >= 7 either: see lambda_sensitivity).
fast = start_sweep(terrain, starts[:6], goal, FastOptions(warm_start=False))
near = [start_sweep(terrain, [start], goal,
                    PaperOptions(**budget, gamma=max(abs(f["lambda0"]) - 0.01, 0)))[0]
        for start, f in zip(starts, fast)]
fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
for ax, rows, title in ((axes[0], cold, "gamma = 0 (fig. 10)"), (axes[1], near, "gamma near optimum (fig. 11)")):
    for r in rows:
        ax.semilogy(range(1, len(r["errors"]) + 1), r["errors"], ".-", label=f"r_s = {r['r_s']:g}")
    ax.set(xlabel="Newton iteration", title=title)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
axes[0].set_ylabel("|theta* - theta(r_f)|")
axes[1].legend(fontsize=7);"""),
    ("code", """print("gamma = 0:")
print(" r_s  converged  Newton  outer+Newton  p      mu")
for r in cold + [None] + near:
    if r is None:
        print("gamma near the optimum:")
        continue
    try:
        p, mu = convergence_fit(r["errors"], floor=1e-11, ceiling=0.5)
    except ValueError:
        p = mu = float("nan")
    print(f"{r['r_s']:4.1f}  {str(r['converged']):9s}  {len(r['errors']):6d}  {r['iterations']:10d}"
          f"  {p:5.2f}  {mu:.3g}")"""),
    ("md", """**Reading it.** From gamma = 0 the paper's bracketing reaches r_s = 1 to 4 after 208 to
2048 steps; r_s = 5 and 6 need more than this notebook's 3000 (3524 and 5535 with the
paper's M = 10000), and from r_s >= 7 no r-monotone extremal is found at all (by either
mode): the paper reports all eleven solved.
Started near the optimum, every start converges in a few Newton iterations (figure 11).
Where the fit has at least two steps in the quadratic phase the order is close to 2, as
the paper claims; the rate mu depends on the scaling of the error (the
paper's mu < 0.6 holds when the errors are below one). Steps that reach the integration's
noise floor (about 1e-10 with the default tolerances) are left out of the fit: below it
Newton only stirs the noise."""),
]


def write(name: str, cells) -> None:
    nb = nbf.v4.new_notebook()
    nb.cells = [nbf.v4.new_markdown_cell(src) if kind == "md" else nbf.v4.new_code_cell(src)
                for kind, src in cells]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    nbf.write(nb, HERE / name)


if __name__ == "__main__":
    write("lambda_sensitivity.ipynb", SENSITIVITY)
    write("convergence.ipynb", CONVERGENCE)
