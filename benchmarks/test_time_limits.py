"""Time limits (issue 15.2): how far past ``time_limit`` each solver returns, against one
extremal integration on the same terrain, measured in one run.

Each case is solved twice without a limit (the first builds its CasADi functions and
NLPs: a first build is not interrupted, see docs/reliability.md), then under limits of a
fifth, two fifths and three fifths of the second run's time. The overrun is the wall time
past the limit: the integration or IPOPT iteration under way, and the assembly of the
result in hand (past the limit nothing is certified). The quick mode runs one case (the
analytic horseshoe) at one limit."""

import math
import time

from conftest import QUICK

import planner
from planner.charts import PolarChart
from planner.integrator import integrator_for
from planner.problem import Formulation, Problem
from planner.readers import load_terrain

FRACTIONS = (0.4,) if QUICK else (0.2, 0.4, 0.6)
#: What a return may take past the limit beyond the integration under way (with its
#: sensitivities, two plain ones' worth): an IPOPT iteration, or the start-up of an IPOPT
#: solve begun just before the limit (up to 0.2 s on the 600-interval Jacksboro geodesic
#: NLP), and the assembly of the result in hand, sampled but not certified past the limit.
SLACK_S = 0.25

HORSESHOE_POINTS = dict(chart_start=(1.0, 0.0), chart_goal=(33.0, math.pi))
JACKSBORO_POINTS = ((3000.0, 3000.0), (26000.0, 28000.0))


def _cases() -> dict:
    if QUICK:
        analytic = load_terrain("horseshoe")
        return {"shooting, horseshoe (1,0)->(33,180)":
                (analytic, lambda limit: planner.plan(analytic, **HORSESHOE_POINTS,
                                                      time_limit=limit))}
    horseshoe = load_terrain("horseshoe:bspline")
    cases = {"shooting, horseshoe:bspline (1,0)->(33,180)":
             (horseshoe, lambda limit: planner.plan(horseshoe, **HORSESHOE_POINTS,
                                                    time_limit=limit))}
    jacksboro = load_terrain("jacksboro")
    cases.update({
        "global search, horseshoe:bspline (1,0)->(33,180)":
            (horseshoe, lambda limit: planner.plan(horseshoe, **HORSESHOE_POINTS,
                                                   search="global", time_limit=limit)),
        "collocation, jacksboro":
            (jacksboro, lambda limit: planner.plan(jacksboro, *JACKSBORO_POINTS,
                                                   method="collocation", time_limit=limit)),
        "geodesic, jacksboro":
            (jacksboro, lambda limit: planner.plan(jacksboro, *JACKSBORO_POINTS,
                                                   formulation="geodesic",
                                                   time_limit=limit)),
        "polar shooting, jacksboro":
            (jacksboro, lambda limit: planner.plan(jacksboro, *JACKSBORO_POINTS,
                                                   time_limit=limit)),
    })
    return cases


def _one_integration_s(terrain) -> float:
    """One extremal integration (no sensitivities) across the terrain's domain, from the
    pole at its south-west corner: the unit the promise is stated in."""
    x0, x1, y0, y1 = terrain.domain
    chart = PolarChart((x0, y0))
    span = math.hypot(x1 - x0, y1 - y0)
    problem = Problem(Formulation(terrain, chart), (0.05 * span, math.pi / 4),
                      (0.65 * span, math.pi / 4))
    integrator = integrator_for(problem.formulation)
    integrator.run(problem, 0.0)
    began = time.perf_counter()
    integrator.run(problem, 0.0)
    return time.perf_counter() - began


def test_time_limits_hold(record):
    figures, failures = {}, []
    for name, (terrain, solve) in _cases().items():
        solve(None)                       # builds the functions and NLPs it needs
        began = time.perf_counter()
        unlimited = solve(None)
        full = time.perf_counter() - began
        integration = _one_integration_s(terrain)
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
            if elapsed > limit + 2 * integration + SLACK_S:
                failures.append((name, runs[-1]))
        figures[name] = {"unlimited_s": full, "unlimited_converged": unlimited.converged,
                         "one_integration_s": integration, "runs": runs}
    record("time_limits", figures)
    assert not failures, failures
