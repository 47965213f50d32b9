"""The one-call entry point: build the problem from world points (or chart coordinates)
and solve it with the method, formulation and search asked for."""

from __future__ import annotations

from .charts import auto_pole, make_chart
from .collocation import CollocationOptions, collocate, direct_starts
from .errors import OptionError, deadline_of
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
        result = shoot(problem, shooting, integrator=integrator, time_limit=time_limit,
                       direct=direct_starts)
    return _described(result, terrain, time_limit)


def _described(result: PlanResult, terrain: Terrain, time_limit: float | None) -> PlanResult:
    """``result`` with the terrain's name, CRS and units and the time limit it had."""
    result.info["terrain"] = terrain.frame()
    if time_limit is not None:
        result.info["time_limit_s"] = time_limit
    return result
