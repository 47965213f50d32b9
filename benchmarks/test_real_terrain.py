"""Real terrain: the Jacksboro fault DEM (matplotlib's sample data, in metres), 31 km from
start to goal. The unconstrained geodesic (collocation, then geodesic shooting) and the
polar planner with the automatic pole (fast mode; the global search in the full run)
against exact polyhedral geodesics on ever finer meshes."""

import time

from conftest import QUICK

from planner import baselines
from planner.charts import auto_pole, make_chart
from planner.geodesic import plan_geodesic
from planner.problem import Formulation, Problem
from planner.scenarios import jacksboro
from planner.search import plan_global
from planner.shooting import shoot

START, GOAL = (4000.0, 5000.0), (26000.0, 27000.0)


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def test_jacksboro(record):
    terrain = jacksboro()
    grid, grid_s = _timed(lambda: baselines.grid_shortest_path(terrain, START, GOAL,
                                                               spacing=200))
    geo, geo_s = _timed(lambda: plan_geodesic(terrain, START, GOAL,
                                              guess=(grid.path.x, grid.path.y)))
    chart = make_chart("polar", auto_pole(START, GOAL))
    problem = Problem(Formulation(terrain, chart), chart.to_chart(*START),
                      chart.to_chart(*GOAL))
    fast, fast_s = _timed(lambda: shoot(problem))
    rows = {"grid_graph": (grid.length, grid_s), "geodesic": (geo.length, geo_s),
            "polar_fast": (fast.length, fast_s)}
    if not QUICK:
        best, best_s = _timed(lambda: plan_global(problem))
        rows["polar_global"] = (best.length, best_s)
    spacings = (200, 100) if QUICK else (200, 100, 50, 25)
    mesh = []
    for h in spacings:
        m, m_s = _timed(lambda h=h: baselines.mesh_geodesic(terrain, START, GOAL, spacing=h))
        mesh.append({"spacing_m": h, "length_m": m.length, "time_s": m_s})
    record("jacksboro", {
        "start": START, "goal": GOAL,
        "planners": [{"planner": k, "length_m": v[0], "time_s": v[1],
                      "rel_diff_geodesic": (v[0] - geo.length) / geo.length}
                     for k, v in rows.items()],
        "geodesic_message": geo.message,
        "collocation_shooting_rel_diff": geo.info["length_rel_diff"],
        "mesh_geodesic": mesh})
    assert geo.converged and geo.method == "shooting", geo.message
    assert geo.info["length_rel_diff"] < 1e-9
    # The mesh geodesic converges from below; the planner lies above the finest one by
    # less than that mesh's last change (its error bound for any order >= 1).
    lengths = [m["length_m"] for m in mesh]
    assert lengths == sorted(lengths)
    assert lengths[-1] < geo.length < lengths[-1] + (lengths[-1] - lengths[-2])
    # Every r-monotone extremal is a path the geodesic competes with: none is shorter.
    assert fast.converged and fast.length > geo.length * (1 - 1e-9)
    if not QUICK:
        assert abs(rows["polar_global"][0] - geo.length) / geo.length < 1e-9
