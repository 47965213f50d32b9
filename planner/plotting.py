"""Figures in the paper's layout: (a) 3D surface with the path, (b) contour map with the
path, start and goal, (c) the state q(s) (theta(r) for polar), (d) dH/du along the path."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from .result import PlanResult
from .terrain import Terrain


def _window(terrain: Terrain, x: np.ndarray, y: np.ndarray) -> tuple[float, ...]:
    """A square-ish box around the path, inside the terrain's domain."""
    pad = 0.15 * max(np.ptp(x), np.ptp(y), 1.0)
    xmin, xmax, ymin, ymax = terrain.domain
    return (max(x.min() - pad, xmin), min(x.max() + pad, xmax),
            max(y.min() - pad, ymin), min(y.max() + pad, ymax))


def plot_result(result: PlanResult, terrain: Terrain, title: str = "") -> plt.Figure:
    """The four-panel figure of a result with a path."""
    path = result.path
    if path is None:
        raise ValueError("the result has no path to plot")
    x0, x1, y0, y1 = _window(terrain, path.x, path.y)
    gx, gy = np.meshgrid(np.linspace(x0, x1, 120), np.linspace(y0, y1, 120))
    gz = terrain(gx, gy)
    fig = plt.figure(figsize=(11, 9))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    ax.plot_surface(gx, gy, gz, cmap="terrain", alpha=0.6, linewidth=0, antialiased=True)
    ax.plot(path.x, path.y, path.z, color="crimson", lw=2.5)
    ax.set(xlabel="x", ylabel="y", zlabel="z", title="(a) path on the terrain")
    ax = fig.add_subplot(2, 2, 2)
    cs = ax.contour(gx, gy, gz, levels=20, cmap="terrain")
    ax.clabel(cs, fontsize=7)
    ax.plot(path.x, path.y, color="crimson", lw=2)
    ax.plot(path.x[0], path.y[0], "o", color="k", ms=8, label="start")
    ax.plot(path.x[-1], path.y[-1], "s", color="k", ms=8, label="goal")
    ax.set(xlabel="x", ylabel="y", title="(b) contour map", aspect="equal")
    ax.legend(loc="best", fontsize=8)
    polar = result.formulation == "polar"
    ax, axd = fig.add_subplot(2, 2, 3), fig.add_subplot(2, 2, 4)
    if result.formulation in ("polar", "cartesian"):
        ax.plot(path.s, np.degrees(path.state) if polar else path.state, color="navy")
        ax.set(xlabel="r" if polar else "x", ylabel="theta (deg)" if polar else "y",
               title="(c) " + ("theta(r)" if polar else "y(x)"))
        axd.plot(path.s, path.dH_du, color="darkgreen")
        axd.set(xlabel="r" if polar else "x", ylabel="dH/du",
                title=f"(d) dH/du (max |dH/du| = {result.max_abs_dH_du:.1e})")
    else:                    # no chart: the elevation profile and the heading
        ax.plot(path.s, path.z, color="navy")
        ax.set(xlabel="arc length", ylabel="z", title="(c) elevation along the path")
        axd.plot(path.s, np.degrees(path.heading), color="darkgreen")
        axd.set(xlabel="arc length", ylabel="heading (deg)", title="(d) heading")
    ax.grid(alpha=0.3)
    axd.grid(alpha=0.3)
    fig.suptitle(title or f"{result.method} ({result.mode}, {result.formulation}): "
                 f"length {result.length:.6f}")
    fig.tight_layout()
    return fig


OPTIMAL = ("shooting-fast", "shooting-paper", "collocation", "global")


def plot_comparison(report) -> plt.Figure:
    """One case of the comparison: every planner's path on the paper's four panels."""
    results = report.results
    paths = {k: r.path for k, r in results.items() if r.path is not None and r.path.x.size > 1}
    xs = np.concatenate([p.x for p in paths.values()])
    ys = np.concatenate([p.y for p in paths.values()])
    terrain = report.terrain
    x0, x1, y0, y1 = _window(terrain, xs, ys)
    gx, gy = np.meshgrid(np.linspace(x0, x1, 140), np.linspace(y0, y1, 140))
    gz = terrain(gx, gy)
    fig = plt.figure(figsize=(12, 9.5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    ax3.plot_surface(gx, gy, gz, cmap="terrain", alpha=0.55, linewidth=0)
    axc = fig.add_subplot(2, 2, 2)
    axc.contour(gx, gy, gz, levels=20, cmap="terrain")
    for (name, path), color in zip(paths.items(), colors * 3, strict=False):
        ok = results[name].converged
        style = "-" if ok else ":"
        width = 2.4 if name in OPTIMAL else 1.2
        axc.plot(path.x, path.y, style, color=color, lw=width,
                 label=f"{name} {results[name].length:.4f}" if ok else f"{name} (failed)")
        if name in OPTIMAL and ok:
            ax3.plot(path.x, path.y, path.z, color=color, lw=2)
    start, goal = report.case.start_rad, report.case.goal_rad
    for (r, th), marker in ((start, "o"), (goal, "s")):
        axc.plot(r * np.cos(th), r * np.sin(th), marker, color="k", ms=8)
    axc.set(aspect="equal", xlabel="x", ylabel="y", title="(b) contour map, all planners")
    axc.legend(fontsize=7, loc="best")
    ax3.set(xlabel="x", ylabel="y", zlabel="z", title="(a) optimal-control paths")
    axt, axd = fig.add_subplot(2, 2, 3), fig.add_subplot(2, 2, 4)
    for (name, path), color in zip(paths.items(), colors * 3, strict=False):
        if name in OPTIMAL and results[name].converged:
            axt.plot(path.s, np.degrees(path.state), color=color, label=name)
            axd.plot(path.s, path.dH_du, ".", ms=2, color=color, label=name)
    axt.set(xlabel="r", ylabel="theta (deg)", title="(c) theta(r)")
    axd.set(xlabel="r", ylabel="dH/du", title="(d) dH/du")
    for ax in (axt, axd):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(f"{report.scenario}, figure {report.case.figure}: {report.case.start} -> "
                 f"{report.case.goal} (r, deg); mesh reference {report.reference:.6f}")
    fig.tight_layout()
    return fig


def plot_sensitivity(curve) -> plt.Figure:
    """Paper figure 4: terminal miss against lambda(r_s), the infeasible costates marked,
    the roots and the local minima of |miss|."""
    fig, ax = plt.subplots(figsize=(8, 5))
    lam, miss = curve.lambda0, curve.miss
    ax.plot(lam, np.degrees(miss), color="navy", lw=1.5, label="miss")
    bad = ~curve.feasible
    if np.any(bad):
        ax.plot(lam[bad], np.zeros(bad.sum()), "x", color="crimson", ms=4,
                label="infeasible (left the band)")
    for root in curve.roots:
        ax.axvline(root["lambda0"], color="darkgreen", ls="--", lw=1)
        label = f" {root['turn_deg']:.0f} deg" if "turn_deg" in root else f" {root['turn']:g}"
        ax.text(root["lambda0"], 0, label, fontsize=8)
    for m in curve.local_minima:
        ax.axvline(m, color="orange", ls=":", lw=1)
    ax.axhline(0, color="k", lw=0.5)
    ax.set(xlabel="lambda(r_s)", ylabel="theta(r_f) - theta* (deg, winding 0)",
           title="sensitivity of the terminal state to the initial costate")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
