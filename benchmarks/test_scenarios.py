"""The scenario cases (the paper's figures 12 to 23) against the exact polyhedral geodesic
on ever finer meshes: the planner's polar extremal (fast mode) and the unconstrained
geodesic, each against the meshes' Richardson limit and within the mesh error."""

import math

import pytest
from conftest import QUICK

from planner import baselines
from planner.charts import PolarChart
from planner.collocation import direct_starts
from planner.compare import all_cases
from planner.geodesic import plan_geodesic
from planner.problem import Formulation, Problem
from planner.shooting import shoot

CASES = all_cases(quick=QUICK)
_ROWS: list[dict] = []


@pytest.mark.parametrize("name,case", CASES, ids=[f"{n}-{c.figure}" for n, c in CASES])
def test_scenario_against_mesh_geodesic(name, case, record):
    from planner.scenarios import SCENARIOS
    terrain = SCENARIOS[name].build()
    problem = Problem(Formulation(terrain, PolarChart()), case.start_rad, case.goal_rad)
    start = tuple(float(v) for v in problem.chart.to_world(*problem.start))
    goal = tuple(float(v) for v in problem.chart.to_world(*problem.goal))
    span = math.dist(start, goal)
    polar = shoot(problem, direct=direct_starts)
    geo = plan_geodesic(terrain, start, goal)
    spacings = [span / n for n in ((50, 100) if QUICK else (100, 200, 400))]
    mesh = [baselines.mesh_geodesic(terrain, start, goal, spacing=h).length for h in spacings]
    limit = baselines.richardson(mesh, spacings)
    # The h^2 extrapolation is trusted to a third of the finest mesh's last change; the
    # quick run's coarse meshes are not yet in that regime: its whole last change.
    error = abs(mesh[-1] - mesh[-2]) / (1 if QUICK else 3)
    _ROWS.append({"case": f"{name} {case.figure} {case.start}->{case.goal}",
                  "mesh_limit": limit, "mesh_error": error,
                  "geodesic": geo.length, "geodesic_converged": geo.converged,
                  "geodesic_rel_diff": (geo.length - limit) / limit,
                  "polar_fast": polar.length if polar.converged else math.nan,
                  "polar_rel_diff": (polar.length - limit) / limit if polar.converged
                  else math.nan,
                  "polar_minus_geodesic_rel": (polar.length - geo.length) / geo.length
                  if polar.converged else math.nan})
    record("scenarios", {"rows": _ROWS})
    assert geo.converged, geo.message
    assert abs(geo.length - limit) <= max(error, 1e-9 * limit)
    if polar.converged:              # a local optimum among r-monotone paths: never shorter
        assert polar.length >= geo.length * (1 - 1e-9)
