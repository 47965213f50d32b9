"""Figures in the paper's layout: (a) 3D surface with the path, (b) contour map with the
path, start and goal, (c) the state q(s) (theta(r) for polar), (d) dH/du along the path."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from .result import PlanResult
from .terrain import Terrain

#: The path's margin in the figures' window, as a fraction of its larger extent.
WINDOW_MARGIN = 0.15
#: Terrain features (elevation further than this fraction of the relief from its median)
#: within this many path extents of the path are drawn whole.
FEATURE_LEVEL, FEATURE_REACH = 0.1, 1.0


def _window(terrain: Terrain, x: np.ndarray, y: np.ndarray) -> tuple[float, ...]:
    """The box drawn: the path, and the terrain features near it whole (the horseshoe's
    ring and opening, not only the part the path passes), plus a margin, inside the
    terrain's domain."""
    extent = max(np.ptp(x), np.ptp(y), 1e-9)
    xmin, xmax, ymin, ymax = terrain.domain
    near = (max(x.min() - FEATURE_REACH * extent, xmin), min(x.max() + FEATURE_REACH * extent,
                                                              xmax),
            max(y.min() - FEATURE_REACH * extent, ymin), min(y.max() + FEATURE_REACH * extent,
                                                              ymax))
    gx, gy = np.meshgrid(np.linspace(near[0], near[1], 81), np.linspace(near[2], near[3], 81))
    gz = terrain(gx, gy)
    feature = np.abs(gz - np.median(gz)) > FEATURE_LEVEL * max(float(np.ptp(gz)), 1e-300)
    lo_x, hi_x, lo_y, hi_y = x.min(), x.max(), y.min(), y.max()
    if feature.any():
        lo_x, hi_x = min(lo_x, gx[feature].min()), max(hi_x, gx[feature].max())
        lo_y, hi_y = min(lo_y, gy[feature].min()), max(hi_y, gy[feature].max())
    pad = WINDOW_MARGIN * max(hi_x - lo_x, hi_y - lo_y)
    return (max(lo_x - pad, xmin), min(hi_x + pad, xmax),
            max(lo_y - pad, ymin), min(hi_y + pad, ymax))


def _surface(fig: plt.Figure, position: int, gx, gy, gz):
    """The 3D panel: the surface below whatever is drawn on it (matplotlib's own depth
    sorting hid the path under the surface)."""
    ax = fig.add_subplot(2, 2, position, projection="3d", computed_zorder=False)
    ax.plot_surface(gx, gy, gz, cmap="terrain", alpha=0.55, linewidth=0, antialiased=True,
                    zorder=1)
    return ax


def _lift(terrain_z: np.ndarray, gz: np.ndarray) -> np.ndarray:
    """A path's elevation raised by 1 % of the relief, so that it shows above the surface."""
    return terrain_z + 0.01 * max(float(np.ptp(gz)), 1e-12)


def _contour_map(fig: plt.Figure, ax, gx, gy, gz) -> None:
    """Filled elevation with an elevation colourbar, and light labelled contour lines."""
    filled = ax.contourf(gx, gy, gz, levels=20, cmap="terrain", alpha=0.8)
    lines = ax.contour(gx, gy, gz, levels=filled.levels, colors="0.35", linewidths=0.4)
    ax.clabel(lines, lines.levels[::2], fontsize=6, colors="0.3")
    fig.colorbar(filled, ax=ax, label="elevation z", shrink=0.85)


def _legend_below(ax, columns: int = 3, size: int = 8) -> None:
    """The legend under the axes, where it never covers the start or the goal."""
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=columns, fontsize=size,
              frameon=False)


def plot_result(result: PlanResult, terrain: Terrain, title: str = "",
                other: PlanResult | None = None) -> plt.Figure:
    """The four-panel figure of a result with a path; with ``other`` (the collocation of
    ``--method both``), both paths overlaid and panel (d) the difference of their costates
    along s."""
    path = result.path
    if path is None:
        raise ValueError("the result has no path to plot")
    both = other is not None and other.path is not None
    xs = np.r_[path.x, other.path.x] if both else path.x
    ys = np.r_[path.y, other.path.y] if both else path.y
    x0, x1, y0, y1 = _window(terrain, xs, ys)
    gx, gy = np.meshgrid(np.linspace(x0, x1, 120), np.linspace(y0, y1, 120))
    gz = terrain(gx, gy)
    fig = plt.figure(figsize=(11, 9.5))
    ax = _surface(fig, 1, gx, gy, gz)
    ax.plot(path.x, path.y, _lift(path.z, gz), color="crimson", lw=2.5, zorder=10)
    ax.set(xlabel="x", ylabel="y", zlabel="z", title="(a) path on the terrain")
    ax = fig.add_subplot(2, 2, 2)
    _contour_map(fig, ax, gx, gy, gz)
    ax.plot(path.x, path.y, color="crimson", lw=2, label=result.method)
    if both:
        ax.plot(other.path.x, other.path.y, "--", color="navy", lw=1.5, label=other.method)
    ax.plot(path.x[0], path.y[0], "o", color="k", ms=8, label="start")
    ax.plot(path.x[-1], path.y[-1], "s", color="k", ms=8, label="goal")
    ax.set(xlabel="x", ylabel="y", title="(b) contour map", aspect="equal")
    _legend_below(ax, 4 if both else 3)
    polar = result.formulation == "polar"
    ax, axd = fig.add_subplot(2, 2, 3), fig.add_subplot(2, 2, 4)
    if result.formulation in ("polar", "cartesian"):
        state = (lambda v: np.degrees(v)) if polar else (lambda v: v)
        ax.plot(path.s, state(path.state), color="crimson", label=result.method)
        if both:
            ax.plot(other.path.s, state(other.path.state), "--", color="navy",
                    label=other.method)
            ax.legend(fontsize=8)
        ax.set(xlabel="r" if polar else "x", ylabel="theta (deg)" if polar else "y",
               title="(c) " + ("theta(r)" if polar else "y(x)"))
        if both:
            order = np.argsort(other.path.s)
            gap = path.costate - np.interp(path.s, other.path.s[order],
                                           other.path.costate[order])
            axd.plot(path.s, gap, color="purple")
            axd.set(xlabel="r" if polar else "x", ylabel="lambda difference",
                    title=f"(d) costate, {result.method} - {other.method} "
                          f"(max {np.nanmax(np.abs(gap)):.1e})")
        else:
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
    fig.tight_layout(h_pad=3.0)                      # room for the legend under (b)
    return fig


OPTIMAL = ("shooting-fast", "shooting-paper", "collocation", "global")
#: Markers of the comparison's planners, one each.
MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*", "<", ">", "h", "p")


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
    fig = plt.figure(figsize=(12, 10.5))
    # One colour and one marker per planner (eleven planners outrun a ten-colour cycle).
    colors = plt.get_cmap("tab20")(np.linspace(0, 1, 20))[::2].tolist() + \
        plt.get_cmap("tab20")(np.linspace(0, 1, 20))[1::2].tolist()
    style_of = {name: (colors[k % len(colors)], MARKERS[k % len(MARKERS)])
                for k, name in enumerate(paths)}
    ax3 = _surface(fig, 1, gx, gy, gz)
    axc = fig.add_subplot(2, 2, 2)
    _contour_map(fig, axc, gx, gy, gz)
    for name, path in paths.items():
        color, marker = style_of[name]
        ok = results[name].converged
        width = 2.4 if name in OPTIMAL else 1.2
        axc.plot(path.x, path.y, "-" if ok else ":", color=color, lw=width, marker=marker,
                 markevery=max(path.x.size // 8, 1), ms=4,
                 label=f"{name} {results[name].length:.4f}" if ok else f"{name} (failed)")
        if name in OPTIMAL and ok:
            ax3.plot(path.x, path.y, _lift(path.z, gz), color=color, lw=2, zorder=10)
    start, goal = report.case.start_rad, report.case.goal_rad
    for (r, th), marker in ((start, "o"), (goal, "s")):
        axc.plot(r * np.cos(th), r * np.sin(th), marker, color="k", ms=8)
    axc.set(aspect="equal", xlabel="x", ylabel="y", title="(b) contour map, all planners")
    _legend_below(axc, 2, 7)
    ax3.set(xlabel="x", ylabel="y", zlabel="z", title="(a) optimal-control paths")
    axt, axd = fig.add_subplot(2, 2, 3), fig.add_subplot(2, 2, 4)
    for name, path in paths.items():
        if name in OPTIMAL and results[name].converged:
            color, _ = style_of[name]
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
    fig.tight_layout(h_pad=6.0)                      # room for the legend under (b)
    return fig


def plot_sensitivity(curve) -> plt.Figure:
    """Paper figure 4: terminal miss against lambda(s_start), in the chart's units (degrees
    of theta, or units of y), the other windings' targets as reference lines, the roots,
    the local minima of |miss|, and the infeasible costates marked along the bottom."""
    fig, ax = plt.subplots(figsize=(8, 5))
    polar = curve.chart == "polar"
    scale = (lambda v: np.degrees(v)) if polar else (lambda v: np.asarray(v, float))
    lam, miss = curve.lambda0, scale(curve.miss)
    ax.plot(lam, miss, color="navy", lw=1.5, label="miss, winding 0")
    ax.axhline(0, color="k", lw=0.6)
    if polar:                   # winding k ends on the goal where the miss is -360 k deg
        finite = miss[np.isfinite(miss)]
        for k in range(-3, 4):
            if k and finite.size and finite.min() <= -360 * k <= finite.max():
                ax.axhline(-360 * k, color="0.5", lw=0.6, ls="-.")
                ax.text(lam[0], -360 * k, f" winding {k:+d}", fontsize=7, va="bottom",
                        color="0.4")
    bottom = ax.get_ylim()[0]
    bad = ~curve.feasible
    if np.any(bad):
        ax.plot(lam[bad], np.full(bad.sum(), bottom), "|", color="crimson", ms=8,
                label="infeasible (left the band)")
    for k, root in enumerate(curve.roots):
        ax.axvline(root["lambda0"], color="darkgreen", ls="--", lw=1,
                   label="root" if k == 0 else None)
        label = f"{root['turn_deg']:.0f} deg" if "turn_deg" in root else f"{root['turn']:g}"
        ax.annotate(label, (root["lambda0"], 0), xytext=(3, 10 + 11 * (k % 4)),
                    textcoords="offset points", fontsize=8, color="darkgreen")
    for k, m in enumerate(curve.local_minima):
        ax.axvline(m, color="orange", ls=":", lw=1.2,
                   label="local minimum of |miss|" if k == 0 else None)
    ax.set(xlabel="lambda(s_start)",
           ylabel="theta(r_f) - theta* (deg)" if polar else "y(x_f) - y*",
           title="sensitivity of the terminal state to the initial costate")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig
