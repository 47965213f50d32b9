"""Time limits (issue 15.2): how far past ``time_limit`` each solver returns, in
integrations on the same terrain, measured in one run.

Each case is solved twice without a limit (the first builds its CasADi functions and
NLPs: a first build is not interrupted, see docs/reliability.md), then under limits of
FRACTIONS of the second run's time. The overrun is the wall time past the limit: the step
under way (an integration, an IPOPT iteration, one check of a certification) and the
assembly of the result in hand (past the limit nothing is certified). Two units are
measured: one plain extremal integration across the terrain (the diagonal of its domain)
and one of the unlimited run's own path (the polar extremal from its initial costate, or
for the geodesic :func:`planner.geodesic.integrate_geodesic` from its initial heading);
the larger is "one integration". Asserted: every run returns within its limit plus
TIMING_NOISE integrations (the promise is one: the step under way; on this machine one
integration's time varies by half within a run). The quick mode runs one case (the
analytic horseshoe) at one limit."""

import math
import time
from functools import partial

from conftest import QUICK

import planner
from planner.charts import PolarChart, auto_pole
from planner.geodesic import integrate_geodesic
from planner.integrator import integrator_for
from planner.problem import Formulation, Problem
from planner.readers import load_terrain

FRACTIONS = (0.4,) if QUICK else (0.15, 0.3, 0.45, 0.6, 0.75, 0.9)
#: The bar, in integrations: one, the step under way, and as much again for the spread
#: of an integration's time within one run.
TIMING_NOISE = 2.0
HORSESHOE_POINTS = dict(chart_start=(1.0, 0.0), chart_goal=(33.0, math.pi))
JACKSBORO_POINTS = ((3000.0, 3000.0), (26000.0, 28000.0))


def _horseshoe_problem(terrain) -> Problem:
    return Problem(Formulation(terrain, PolarChart((0.0, 0.0))),
                   HORSESHOE_POINTS["chart_start"], HORSESHOE_POINTS["chart_goal"])


def _cases() -> dict:
    """name: (terrain, the plan under a limit, the polar problem it solves or None for
    the geodesic)."""
    if QUICK:
        analytic = load_terrain("horseshoe")
        return {"shooting, horseshoe (1,0)->(33,180)":
                (analytic, lambda limit: planner.plan(analytic, **HORSESHOE_POINTS,
                                                      time_limit=limit),
                 _horseshoe_problem(analytic))}
    horseshoe = load_terrain("horseshoe:bspline")
    jacksboro = load_terrain("jacksboro")
    chart = PolarChart(auto_pole(*JACKSBORO_POINTS))
    jacksboro_problem = Problem(Formulation(jacksboro, chart),
                                *(chart.to_chart(*p) for p in JACKSBORO_POINTS))
    return {
        "shooting, horseshoe:bspline (1,0)->(33,180)":
            (horseshoe, lambda limit: planner.plan(horseshoe, **HORSESHOE_POINTS,
                                                   time_limit=limit),
             _horseshoe_problem(horseshoe)),
        "global search, horseshoe:bspline (1,0)->(33,180)":
            (horseshoe, lambda limit: planner.plan(horseshoe, **HORSESHOE_POINTS,
                                                   search="global", time_limit=limit),
             _horseshoe_problem(horseshoe)),
        "collocation, jacksboro":
            (jacksboro, lambda limit: planner.plan(jacksboro, *JACKSBORO_POINTS,
                                                   method="collocation", time_limit=limit),
             jacksboro_problem),
        "geodesic, jacksboro":
            (jacksboro, lambda limit: planner.plan(jacksboro, *JACKSBORO_POINTS,
                                                   formulation="geodesic",
                                                   time_limit=limit), None),
        "polar shooting, jacksboro":
            (jacksboro, lambda limit: planner.plan(jacksboro, *JACKSBORO_POINTS,
                                                   time_limit=limit), jacksboro_problem),
    }


def _path_integration_s(terrain, problem: Problem | None, result) -> float:
    """One plain integration of ``result``'s own path: the polar extremal from its initial
    costate, or the geodesic from its initial heading."""
    if problem is None:
        return _best_of_three(partial(integrate_geodesic, terrain, JACKSBORO_POINTS[0],
                                      result.info["heading0"], result.length))
    return _best_of_three(partial(integrator_for(problem.formulation).run, problem,
                                  problem.first_costate(result.path)))


def _terrain_integration_s(terrain) -> float:
    """One plain extremal integration across the terrain's domain, from the pole at its
    south-west corner along the diagonal: the unit the promise is stated in."""
    x0, x1, y0, y1 = terrain.domain
    span = math.hypot(x1 - x0, y1 - y0)
    problem = Problem(Formulation(terrain, PolarChart((x0, y0))),
                      (0.05 * span, math.pi / 4), (0.65 * span, math.pi / 4))
    return _best_of_three(partial(integrator_for(problem.formulation).run, problem, 0.0))


def _best_of_three(integrate) -> float:
    integrate()
    times = []
    for _ in range(3):
        began = time.perf_counter()
        integrate()
        times.append(time.perf_counter() - began)
    return min(times)


def test_time_limits_hold(record):
    figures, failures = {}, []
    for name, (terrain, solve, problem) in _cases().items():
        solve(None)                       # builds the functions and NLPs it needs
        began = time.perf_counter()
        unlimited = solve(None)
        full = time.perf_counter() - began
        assert unlimited.converged, (name, unlimited.message)
        across = _terrain_integration_s(terrain)
        own = _path_integration_s(terrain, problem, unlimited)
        integration = max(across, own)
        runs = []
        for fraction in FRACTIONS:
            limit = fraction * full
            began = time.perf_counter()
            result = solve(limit)
            elapsed = time.perf_counter() - began
            runs.append({"limit_s": limit, "elapsed_s": elapsed,
                         "overrun_s": max(elapsed - limit, 0.0),
                         "overrun_in_integrations": max(elapsed - limit, 0.0) / integration,
                         "converged": result.converged,
                         "time_limit_reached": bool(result.info.get("time_limit_reached")),
                         "message": result.message})
            # A run stopped by its limit says so, and carries no length.
            if not result.converged:
                assert result.info.get("time_limit_reached"), (name, limit, result.message)
                assert not math.isfinite(result.length) or result.length is None
            if elapsed > limit + TIMING_NOISE * integration:
                failures.append((name, runs[-1]))
        figures[name] = {"unlimited_s": full, "unlimited_converged": unlimited.converged,
                         "one_integration_s": integration, "across_terrain_s": across,
                         "own_path_s": own, "runs": runs}
    record("time_limits", figures)
    assert not failures, failures
