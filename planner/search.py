"""Global search for the best certified extremal.

Local methods converge to the extremal nearest their initial guess: on symmetric obstacles
the straight line is a saddle, and between intractable regions there are many local
optima. ``plan_global`` starts from several globally informed guesses and certifies each
candidate by shooting (first order: terminal miss and dH/du; second order: no conjugate
point), returning the shortest and reporting every extremal found:

1. fast shooting on every winding (its own band scan when the shortest has a conjugate
   point);
2. the grid-graph shortest path (16-connected Dijkstra on elevation samples), mapped to
   the chart, as the initial guess of a collocation, then shooting from its costate;
3. collocations from the straight chart line bent sideways (a sine bump of several
   amplitudes, both ways), each followed by shooting: other homotopy classes.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .baselines import grid_shortest_path
from .collocation import CollocationOptions, collocate
from .problem import Problem, wrap_angle
from .result import Extremal, Path, PlanResult
from .shooting import FastOptions, IntegratorOptions, shoot


def _chart_path(problem: Problem, x: np.ndarray, y: np.ndarray) -> Path | None:
    """A world polyline as q(s) in the chart, made monotone in s (user order)."""
    s, q = problem.chart.to_chart(x, y)
    if problem.chart.period:
        q = np.unwrap(q)
        q = q - q[0] + problem.start[1]
    order = 1 if problem.goal[0] > problem.start[0] else -1
    s_mono = order * np.maximum.accumulate(order * s)
    keep = np.r_[True, order * np.diff(s_mono) > 1e-9 * max(1.0, abs(s_mono[-1]))]
    if keep.sum() < 3:
        return None
    s_mono, q = s_mono[keep], q[keep]
    nan = np.full(s_mono.shape, np.nan)
    return Path(s_mono, q, x[keep], y[keep], nan, nan, nan, nan)


def _bent_guesses(problem: Problem, amplitudes: tuple[float, ...]) -> list[Path]:
    """The straight chart line of winding 0 plus a * sin(pi t), t in [0, 1]."""
    (s0, q0), (s1, q1) = problem.start, problem.goal
    turn = float(wrap_angle(q1 - q0)) if problem.chart.period else q1 - q0
    t = np.linspace(0, 1, 201)
    s = s0 + t * (s1 - s0)
    out = []
    for a in amplitudes:
        q = q0 + turn * t + a * np.sin(np.pi * t)
        nan = np.full(s.shape, np.nan)
        out.append(Path(s, q, nan, nan, nan, nan, nan, nan))
    return out


def plan_global(problem: Problem, *, grid_spacing: float | None = None,
                amplitudes: tuple[float, ...] = (-0.6, -0.3, 0.3, 0.6),
                collocation: CollocationOptions | None = None,
                integrator: IntegratorOptions | None = None) -> PlanResult:
    """The shortest certified extremal over several globally informed starts.

    ``amplitudes`` are the sideways bends of the straight-line guesses, in units of the
    state (radians in polar); ``grid_spacing`` defaults to 1/160 of the start-goal span.
    """
    t0 = time.perf_counter()
    collocation = collocation or CollocationOptions(mesh="steep")
    found: list[tuple[str, PlanResult]] = [("shooting", shoot(problem, integrator=integrator,
                                                              warm_start=False))]
    x0, y0 = problem.chart.to_world(*problem.start)
    x1, y1 = problem.chart.to_world(*problem.goal)
    span = math.hypot(x1 - x0, y1 - y0)
    spacing = grid_spacing or span / 160
    grid = grid_shortest_path(problem.formulation.terrain, (float(x0), float(y0)),
                              (float(x1), float(y1)), spacing=spacing)
    guesses = []
    if grid.converged:
        guess = _chart_path(problem, grid.path.x, grid.path.y)
        if guess is not None:
            guesses.append(("grid-graph guess", guess))
    guesses += [(f"bent guess {a:+g}", g) for a, g in
                zip(amplitudes, _bent_guesses(problem, amplitudes), strict=True)]
    iterations = found[0][1].iterations
    integrations = found[0][1].integrations
    binding = []
    for label, guess in guesses:
        direct = collocate(problem, collocation, guess=guess)
        iterations += direct.iterations
        if direct.info.get("restriction_binding"):
            binding.append(f"{label} -> collocation: {direct.message}")
        if direct.path is None or not np.isfinite(direct.lambda0):
            continue
        costate = direct.path.costate
        first = float(costate[-1] if problem.reversed else costate[0])
        (_, qa), (_, qb) = problem.forward
        winding = 0
        if problem.chart.period:
            winding = round((direct.info["turn"] - float(wrap_angle(qb - qa))) / (2 * np.pi))
        warm = shoot(problem, integrator=integrator, warm_start=False,
                     fast=FastOptions(windings=(winding,), initial_costate=first))
        iterations += warm.iterations
        integrations += warm.integrations
        found.append((f"{label} -> collocation -> shooting", warm))
    return _best(problem, found, grid, iterations, integrations, time.perf_counter() - t0,
                 binding)


def _best(problem: Problem, found, grid: PlanResult, iterations: int, integrations: int,
          elapsed: float, binding: list[str]) -> PlanResult:
    extremals: list[Extremal] = []
    candidates = []
    for label, result in found:
        for e in result.extremals:
            if e.converged and all(abs(e.length - k.length) > 1e-9 * e.length
                                   for k in extremals if k.converged):
                extremals.append(Extremal(e.turn, e.length, e.lambda0, True,
                                          f"{label}: {e.message}", e.integrations,
                                          e.conjugate_point))
        if result.converged:
            candidates.append(result)
    if not candidates:
        reasons = "; ".join(f"{label}: {r.message}" for label, r in found)
        message = f"no certified extremal: {reasons}"
        if binding:
            message = f"no interior extremal: {binding[0]}"
        out = PlanResult("shooting", problem.chart.name, "global", False, message,
                         iterations=iterations, integrations=integrations,
                         solve_time_s=elapsed, extremals=extremals)
        out.info["grid_graph_length"] = grid.length
        out.info["restriction_binding"] = bool(binding)
        return out
    best = min(candidates, key=lambda r: (r.info.get("conjugate_point") is not None, r.length))
    best.mode = "global"
    best.extremals = sorted(extremals, key=lambda e: e.length)
    best.iterations, best.integrations, best.solve_time_s = iterations, integrations, elapsed
    best.info["grid_graph_length"] = grid.length
    best.info["candidates"] = len(found)
    return best
