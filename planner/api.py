"""The one-call entry point: build the problem from world points (or chart coordinates)
and solve it with the method, formulation and search asked for."""

from __future__ import annotations

import math

import numpy as np

from .certify import LENGTH_TIE
from .charts import auto_pole, make_chart
from .collocation import CollocationOptions, collocate, direct_starts
from .errors import OptionError, deadline_of, seconds_left
from .geodesic import GeodesicOptions, plan_geodesic
from .integrator import IntegratorOptions
from .problem import Formulation, Problem
from .result import PlanResult
from .search import plan_global
from .shooting import ShootingOptions, shoot
from .terrain import Point, Terrain
from .verification import with_value_gradient

FORMULATIONS = ("polar", "cartesian", "geodesic")
METHODS = ("shooting", "collocation")
SEARCHES = ("local", "global")
#: A path whose independent variable falls back by at most this fraction of its range
#: is monotone in it (rounding of the chart map).
MONOTONE_SLACK = 1e-9
#: The geodesic a default plan is held against (:func:`_held_against_the_geodesic`) has
#: this many times the plan's own solve time, at least HOLD_LEAST_S seconds, within the
#: time limit: on one horseshoe DEM pair whose plan bound on an unresolved mesh in 4 s,
#: the geodesic formulation ran 105 s and failed.
HOLD_TIME_FACTOR = 2.0
HOLD_LEAST_S = 2.0


def plan(terrain: Terrain, start: Point | None = None, goal: Point | None = None, *,
         chart_start: Point | None = None, chart_goal: Point | None = None,
         formulation: str = "polar", pole: Point | None = None,
         method: str = "shooting", search: str = "local",
         shooting: ShootingOptions | None = None,
         integrator: IntegratorOptions | None = None,
         collocation: CollocationOptions | None = None,
         geodesic: GeodesicOptions | None = None,
         time_limit: float | None = None) -> PlanResult:
    """Plan the shortest path on ``terrain`` from ``start`` to ``goal``.

    Parameters
    ----------
    terrain : Terrain
        For example ``planner.paraboloid()`` or a B-spline fit of a DEM.
    start, goal : (float, float), optional
        World points (x, y), in the terrain's units. Or give ``chart_start`` and
        ``chart_goal`` instead.
    chart_start, chart_goal : (float, float), optional
        Points in chart coordinates: (r, theta in radians) about ``pole`` for the polar
        formulation, (x, y) for the cartesian one.
    formulation : {"polar", "cartesian", "geodesic"}
        The paper's charts (paths monotone in r or in x), or the unconstrained geodesic
        between world points (:func:`planner.geodesic.plan_geodesic`).
    pole : (float, float), optional
        The polar chart's pole. By default, for world points, on the line through start
        and goal, one start-goal distance behind the start
        (:func:`planner.charts.auto_pole`); for chart coordinates the origin.
    method : {"shooting", "collocation"}
        Indirect shooting (:func:`planner.shooting.shoot`) or direct collocation with IPOPT
        (:func:`planner.collocation.collocate`); :func:`planner.verification.cross_check`
        runs both and compares them.
    search : {"local", "global"}
        ``"global"``: also shoot from bent collocations of other homotopy classes
        (:func:`planner.search.plan_global`).
    shooting : FastOptions or planner.paper.PaperOptions, optional
        The shooting strategy and its settings (fast mode by default).
    integrator, collocation, geodesic : options dataclasses; defaults when None
        (``collocation`` for ``method="collocation"``, ``geodesic`` for the geodesic
        formulation's collocation).
    time_limit : float, optional
        Seconds the solve may take (about: the integration or IPOPT iteration under way
        when it passes finishes); the result says when it was reached, and carries it as
        ``info["time_limit_s"]``.

    Returns
    -------
    PlanResult
        A chart's default plan (shooting, local search) between world points that finds
        no path, or finds the restriction binding only on a mesh that does not resolve
        its path, is held against the geodesic formulation's: status 2 where that path
        reverses the chart's independent variable (the restriction binds), else status 1
        with a message that says it found one the chart could represent.

    Raises
    ------
    OptionError
        For an unknown choice, or unless exactly one of (start, goal) and (chart_start,
        chart_goal) is given.
    """
    for name, value, allowed in (("formulation", formulation, FORMULATIONS),
                                 ("method", method, METHODS), ("search", search, SEARCHES)):
        if value not in allowed:
            raise OptionError(f"{name} must be one of {allowed}, got {value!r}")
    world = start is not None and goal is not None
    chart_points = chart_start is not None and chart_goal is not None
    if world == chart_points or (start is None) != (goal is None) or \
            (chart_start is None) != (chart_goal is None):
        raise OptionError("give start and goal (world points), or chart_start and "
                          "chart_goal (chart coordinates), not both")
    if formulation == "geodesic":
        if not world:
            raise OptionError("the geodesic formulation takes world points start and goal")
        result = plan_geodesic(terrain, start, goal, options=geodesic,
                               time_limit=time_limit)
        return _described(result, terrain, time_limit)
    if pole is None:
        pole = auto_pole(start, goal) if world and formulation == "polar" else (0.0, 0.0)
    chart = make_chart(formulation, pole)
    if world:
        chart_start, chart_goal = (tuple(float(v) for v in chart.to_chart(*p))
                                   for p in (start, goal))
    problem = Problem(Formulation(terrain, chart), chart_start, chart_goal)
    if method == "collocation":
        deadline = deadline_of(time_limit)
        result = with_value_gradient(problem, collocate(problem, collocation,
                                                        time_limit=time_limit), deadline)
    elif search == "global":
        result = plan_global(problem, integrator=integrator, time_limit=time_limit)
    else:
        deadline = deadline_of(time_limit)
        result = shoot(problem, shooting, integrator=integrator, time_limit=time_limit,
                       direct=direct_starts)
        if world and (result.status == 1 or result.info.get("binding_resolved") is False
                      or result.converged and result.info.get("grid_route_binds")):
            _held_against_the_geodesic(result, problem, terrain, start, goal, deadline)
    return _described(result, terrain, time_limit)


def _held_against_the_geodesic(result: PlanResult, problem: Problem, terrain: Terrain,
                               start: Point, goal: Point, deadline: float) -> None:
    """A chart's default plan between world points that found no path (status 1), or the
    restriction binding on a mesh that does not resolve its path
    (``info["binding_resolved"]`` false), or a path from another route where the grid
    graph's route binds (``info["grid_route_binds"]``), against the geodesic
    formulation's path in the time left. Where that converged and reverses the chart's
    independent variable (and is shorter than the path found), the chart's restriction
    binds (status 2, ``binding_resolved`` true, and the geodesic's length in
    ``info["geodesic_length"]``; the path found stays in ``extremals``); where it
    converged monotone, a path the chart can represent exists, which the message says,
    and an unresolved binding is withdrawn (status 1). On a random DEM pair the straight
    line's basin had given an r-monotone extremal 3.6 % longer than the geodesic, which
    reverses r. The grid-graph path's own reversal test allows the lattice's zigzag (3
    spacings): on random DEMs the shortest path had reversed r by 0.15 to 0.21 within it,
    and the default had said only that it found no extremal. The result's
    ``solve_time_s`` includes the geodesic's, which has HOLD_TIME_FACTOR times the plan's
    (a geodesic stopped by it leaves the result as it was)."""
    allowed = max(HOLD_LEAST_S, HOLD_TIME_FACTOR * result.solve_time_s)
    left = seconds_left(deadline)
    geodesic = plan_geodesic(terrain, start, goal,
                             time_limit=allowed if left is None else min(allowed, left))
    result.solve_time_s += geodesic.solve_time_s
    if not geodesic.converged:
        return
    s, _ = problem.chart.to_chart(geodesic.path.x, geodesic.path.y)
    s = s * np.sign(s[-1] - s[0])
    fallback = np.maximum.accumulate(s) - s
    k = int(np.argmax(fallback))
    result.info["geodesic_length"] = geodesic.length
    label = problem.chart.s_label
    if result.converged and not geodesic.length < result.length * (1 - LENGTH_TIE):
        return
    if fallback[k] <= MONOTONE_SLACK * (np.max(s) - np.min(s)):
        monotone = f"the geodesic formulation finds an {label}-monotone path of " \
                   f"{geodesic.length:.9g}"
        if result.converged:
            result.message = (f"a shorter path exists: {monotone}; "
                              f"{result.message.removeprefix('converged: ')}")
            result.converged, result.length = False, math.nan
        elif result.info.get("restriction_binding"):
            # The binding rested on a mesh that does not resolve its path: withdrawn.
            result.info["restriction_binding"] = False
            result.message = "no extremal found: " + "; ".join(
                [e.message for e in result.extremals] +
                [f"{monotone}, so the binding seen on a mesh that does not resolve the "
                 f"path is not the shortest path's"])
        else:
            result.message += f"; {monotone}"
        return
    evidence = problem.cannot_represent(
        f"the geodesic formulation's path ({geodesic.length:.9g}) reverses {label} by "
        f"{fallback[k]:.3g} near (x, y) = ({geodesic.path.x[k]:.6g}, "
        f"{geodesic.path.y[k]:.6g}), so the shortest path is not {label}-monotone")
    result.info["restriction_binding"] = True
    if "binding_resolved" in result.info or result.converged:   # confirmed by its path
        result.info["binding_resolved"] = True
    result.message = f"{evidence}; {result.message.removeprefix('converged: ')}"
    result.converged, result.length = False, math.nan


def _described(result: PlanResult, terrain: Terrain, time_limit: float | None) -> PlanResult:
    """``result`` with the terrain's name, CRS and units and the time limit it had."""
    result.info["terrain"] = terrain.frame()
    if time_limit is not None:
        result.info["time_limit_s"] = time_limit
    return result
