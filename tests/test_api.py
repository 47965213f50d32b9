"""planner.plan: one entry point for every formulation, from world points or chart
coordinates."""

import math
import re
import time

import casadi as ca
import numpy as np
import pytest
from conftest import bvp_geodesic_length

import planner
from planner.charts import auto_pole, make_chart
from planner.clairaut import geodesic as clairaut_geodesic
from planner.errors import OptionError
from planner.lattice import ROUTE_EXCESS, ROUTE_PLATEAU, shortest_path
from planner.result import PlanResult
from planner.scenarios import random_dem
from planner.shooting import FastOptions
from planner.terrain import from_function, paraboloid

START, GOAL = (1.0, 0.5), (15.0, 14.0)


def test_world_points_equal_the_chart_coordinates_about_the_automatic_pole():
    terrain = paraboloid()
    world = planner.plan(terrain, START, GOAL, time_limit=60)
    chart = make_chart("polar", auto_pole(START, GOAL))
    by_chart = planner.plan(terrain, chart_start=tuple(map(float, chart.to_chart(*START))),
                            chart_goal=tuple(map(float, chart.to_chart(*GOAL))),
                            pole=auto_pole(START, GOAL))
    assert world.converged and by_chart.converged
    assert world.length == pytest.approx(by_chart.length, rel=1e-12)
    # The ends to the terminal tolerance, 1e-10 rad at r of about 40 about this pole.
    assert (world.path.x[0], world.path.y[0]) == pytest.approx(START, abs=1e-9)
    assert (world.path.x[-1], world.path.y[-1]) == pytest.approx(GOAL, abs=1e-8)
    assert world.info["time_limit_s"] == 60 and "time_limit_s" not in by_chart.info


def test_every_formulation_and_search_from_the_same_world_points():
    terrain = paraboloid()
    polar = planner.plan(terrain, START, GOAL)
    results = {"cartesian": planner.plan(terrain, START, GOAL, formulation="cartesian"),
               "geodesic": planner.plan(terrain, START, GOAL, formulation="geodesic"),
               "collocation": planner.plan(terrain, START, GOAL, method="collocation"),
               "global": planner.plan(terrain, START, GOAL, search="global")}
    assert results["geodesic"].formulation == "geodesic"
    assert results["global"].mode == "global"
    for name, result in results.items():
        assert result.converged, (name, result.message)
        assert result.length == pytest.approx(polar.length, rel=1e-8), name


@pytest.mark.parametrize("kwargs, says", [
    (dict(start=START), "give start and goal"),
    (dict(start=START, goal=GOAL, chart_start=(1.0, 0.0), chart_goal=(2.0, 0.0)), "not both"),
    (dict(), "give start and goal"),
    (dict(chart_start=(1.0, 0.0), chart_goal=(21.5, 0.5), formulation="geodesic"),
     "world points"),
    (dict(start=START, goal=GOAL, formulation="spherical"), "formulation must be"),
    (dict(start=START, goal=GOAL, search="everywhere"), "search must be"),
])
def test_bad_calls_are_one_option_error(kwargs, says):
    with pytest.raises(OptionError, match=says):
        planner.plan(paraboloid(), **kwargs)


def test_chart_coordinates_default_to_the_origin_pole():
    """About the origin, the paraboloid's axis, Clairaut's relation gives the length."""
    result = planner.plan(paraboloid(), chart_start=(1.0, 0.0),
                          chart_goal=(21.5, math.radians(45)))
    exact = clairaut_geodesic(lambda r: 2 * r, 1.0, 21.5, math.radians(45)).length
    assert result.converged and result.length == pytest.approx(exact, rel=1e-10)


def test_the_geodesic_reads_its_own_options():
    """GeodesicOptions reach the geodesic's collocation (20 unrefined intervals stop short
    of the length check, which the default mesh passes) and are checked like the chart
    collocation's shared settings."""
    from planner.geodesic import GeodesicOptions, collocate_geodesic
    coarse = collocate_geodesic(paraboloid(), START, GOAL,
                                options=GeodesicOptions(intervals=20, max_refinements=0))
    assert coarse.info["intervals"] == 20 and not coarse.converged
    assert "length check" in coarse.message
    with pytest.raises(OptionError, match="degree"):
        GeodesicOptions(degree=12)
    result = planner.plan(paraboloid(), START, GOAL, formulation="geodesic",
                          geodesic=GeodesicOptions(intervals=40))
    assert result.converged and result.info["collocation_converged"] is not None


def test_the_solve_time_is_the_whole_solve():
    # The default's grid-graph start and its value-function check were once left out of
    # solve_time_s: 0.08 s and 0.1 s of a 0.4 s plan on the horseshoe DEM.
    from planner.scenarios import horseshoe
    terrain = horseshoe()
    start, goal = (-3.0, 2.0), (6.0, -5.0)
    planner.plan(terrain, start, goal)                      # builds the integrators
    began = time.perf_counter()
    result = planner.plan(terrain, start, goal)
    wall = time.perf_counter() - began
    assert result.converged, result.message
    assert result.info["value_gradient_check"] is not None
    assert result.solve_time_s >= 0.8 * wall


def test_a_binding_seen_on_a_mesh_that_does_not_resolve_the_cliff_is_confirmed(cliff):
    # The collocation from the grid-graph path binds on 115 intervals whose quadrature
    # disagrees with the recomputed length by 1.8e-2 (the cliff is 0.3 wide), and Newton
    # from the grid path's slope fails: that binding alone had been the evidence of
    # status 2. The geodesic formulation's path, reversing x by 0.011, now confirms it.
    result = planner.plan(cliff, (6.17, 4.52), (12.43, 11.77), formulation="cartesian")
    assert result.status == 2 and math.isnan(result.length)
    assert result.info["binding_resolved"] is True
    assert "unresolved" in result.message           # what the collocation saw
    assert "the geodesic formulation's path" in result.message
    assert "reverses x by" in result.message and "cannot represent it" in result.message
    assert result.info["geodesic_length"] > math.dist((6.17, 4.52), (12.43, 11.77))


def test_a_binding_on_an_unresolved_mesh_is_withdrawn_where_the_geodesic_is_monotone(
        cliff, monkeypatch):
    # Shooting as it reports a binding seen only on a mesh that does not resolve its path,
    # between points whose shortest path is x-monotone (the default certifies it).
    def binding_unresolved(problem, *args, **kwargs):
        return PlanResult("shooting", problem.chart.name, "fast", False,
                          "no extremal found: the x-monotone restriction binds (unresolved)",
                          info={"restriction_binding": True, "binding_resolved": False})
    start, goal = (1.66, 8.8), (15.35, 3.88)
    certified = planner.plan(cliff, start, goal, formulation="cartesian")
    assert certified.converged, certified.message
    monkeypatch.setattr(planner.api, "shoot", binding_unresolved)
    result = planner.plan(cliff, start, goal, formulation="cartesian")
    assert result.status == 1 and not result.info["restriction_binding"]
    assert "the geodesic formulation finds an x-monotone path" in result.message
    assert "binds" not in result.message
    assert result.info["geodesic_length"] == pytest.approx(certified.length, rel=1e-8)


def test_a_default_plan_that_finds_no_path_is_held_against_the_geodesic(discs_dem):
    # The shortest path reverses r by 0.21 near the goal, within the 3 lattice spacings of
    # zigzag the grid-graph path's reversal test allows (spacing 0.33): the default found
    # no extremal and had said only that (status 1). The geodesic formulation's path,
    # reversing r, shows that the polar restriction binds.
    began = time.perf_counter()
    result = planner.plan(discs_dem, (57.11, 38.83), (24.66, 32.64))
    wall = time.perf_counter() - began
    assert result.status == 2 and not result.converged and math.isnan(result.length)
    assert 0.95 * wall < result.solve_time_s <= wall       # the geodesic's time counted
    assert "the geodesic formulation's path" in result.message
    assert "reverses r by" in result.message and "cannot represent it" in result.message
    assert result.info["geodesic_length"] > math.dist((57.11, 38.83), (24.66, 32.64))
    # The +-360 deg windings' paths are at least 3.3 times the grid-graph path, so none of
    # theirs could be the answer: they are not solved (IPOPT had spent 10.5 s on them, to
    # its iteration limit), though no r-monotone path is found to prune them against.
    far = [e for e in result.extremals if abs(e.turn) > 6]
    assert "no extremal found: pruned" not in result.message      # the failures first
    assert len(far) == 2 and all(e.integrations == 0 and e.start_source == "bound" and
                                 "than which a longer path is no answer" in e.message
                                 for e in far)
    least = re.search(r"at least ([0-9.]+) long", far[0].message)
    assert float(least.group(1)) > 2.9 * result.info["grid_length"]


def _sheared_ridge():
    """A ridge sheared across the line between SHEARED_ENDS, over waves: two routes whose
    extremals differ by 0.44 %, the longer one the grid graph's."""
    return from_function(lambda x, y: 4 * ca.exp(-(x - 0.3 * y) ** 2 / 4)
                         + 2 * ca.cos(0.4 * y) + 0.5 * ca.sin(0.7 * x + 0.2 * y),
                         (-20, 20, -20, 20), name="sheared-ridge")


SHEARED_ENDS = (0.76, -12.34), (6.07, 10.12)


def test_the_default_and_the_geodesic_take_the_straight_lines_shorter_extremal():
    """Over a sheared ridge the grid graph's chords prefer a route whose extremal is
    0.44 % longer than the one the straight line leads to, which the collocation method
    finds from it. The default polar plan and the geodesic formulation both return the
    shorter one; scipy's solve_bvp, from each of the two extremals, confirms both as
    geodesics of those lengths. Without the straight line the default returns the
    longer one."""
    terrain = _sheared_ridge()
    start, goal = SHEARED_ENDS
    default = planner.plan(terrain, start, goal)
    geodesic = planner.plan(terrain, start, goal, formulation="geodesic")
    grid_only = planner.plan(terrain, start, goal, shooting=FastOptions(straight_line=False))
    assert default.converged and geodesic.converged and grid_only.converged
    assert default.info["start_source"] == geodesic.info["start_source"] == "straight basin"
    assert grid_only.info["start_source"] == "ritz" and "straight_line" not in grid_only.info
    assert default.info["straight_line"].startswith("a path shorter than the certified one")
    assert default.length == pytest.approx(geodesic.length, rel=1e-10)
    assert grid_only.length > default.length * (1 + 4e-3)
    # The grid start's extremal is reported beside the answer, certified.
    assert any(e.converged and e.length == pytest.approx(grid_only.length, rel=1e-10)
               for e in default.extremals)
    for result in (default, grid_only):
        reference = bvp_geodesic_length(terrain, start, goal, result.path.x[::8],
                                         result.path.y[::8])
        assert result.length == pytest.approx(reference, rel=1e-9)


def _two_hills():
    """Two hills beside the line between TWO_HILLS_ENDS, 3.5 to each side of its middle, a
    low one on it, and a ripple: the grid graph's route runs between the hills, and the
    shortest path goes round one of them."""
    (ax, ay), (bx, by) = TWO_HILLS_ENDS
    d = math.dist((ax, ay), (bx, by))
    nx, ny = -(by - ay) / d, (bx - ax) / d
    mx, my = (ax + bx) / 2, (ay + by) / 2
    hill = [(mx + 3.5 * nx, my + 3.5 * ny, 6, 8), (mx - 3.5 * nx, my - 3.5 * ny, 6, 8),
            (mx, my, 2, 2)]
    return from_function(lambda x, y: sum(h * ca.exp(-((x - cx) ** 2 + (y - cy) ** 2) / w)
                                          for cx, cy, h, w in hill)
                         + 0.3 * ca.sin(0.5 * x) * ca.cos(0.4 * y), (-25, 25, -25, 25),
                         name="two-hills")


TWO_HILLS_ENDS = (-11.0, -7.0), (12.0, 9.5)


def test_the_lattice_names_its_routes_round_either_hill():
    """The lattice's shortest path runs between the two hills; its other routes
    (``planner.lattice.other_routes``) go round each of them, no more than ROUTE_EXCESS
    longer, each its chords' length on the terrain, and are not given unasked."""
    terrain = _two_hills()
    start, goal = TWO_HILLS_ENDS
    spacing = math.dist(start, goal) / 100
    found = shortest_path(terrain, start, goal, spacing=spacing, routes=True)
    d = math.dist(start, goal)
    normal = np.array([start[1] - goal[1], goal[0] - start[0]]) / d

    def offsets(x, y):
        return (np.column_stack([x, y]) - np.array(start)) @ normal

    assert np.max(np.abs(offsets(found.x, found.y))) < 2.5
    sides = [offsets(r.x, r.y) for r in found.routes]
    assert any(o.max() > 5 for o in sides) and any(o.min() < -5 for o in sides)
    for route in found.routes:
        assert found.length < route.length <= found.length * (1 + ROUTE_EXCESS)
        assert route.plateau >= ROUTE_PLATEAU
        assert (route.x[0], route.y[0]) == start and (route.x[-1], route.y[-1]) == goal
        z = np.asarray(terrain(route.x, route.y), float)
        chords = np.sum(np.sqrt(np.diff(route.x) ** 2 + np.diff(route.y) ** 2
                                + np.diff(z) ** 2))
        assert chords == pytest.approx(route.length, rel=1e-12)
    assert shortest_path(terrain, start, goal, spacing=spacing).routes == ()


def test_every_formulation_takes_the_route_round_a_hill_that_the_lattice_ranks_second():
    """Between two hills the lattice's shortest path leads every solver to an extremal (and
    the straight line to another) 1.0 % longer than the path round one hill, whose
    lattice route is 5e-4 longer than the shortest. The lattice's other routes
    (``planner.lattice.other_routes``) start it: the default, the cartesian chart, the
    collocation method and the geodesic formulation all return it, and scipy's
    solve_bvp from it confirms its length; without the routes (nor the line) the
    default returns the grid route's extremal."""
    terrain = _two_hills()
    start, goal = TWO_HILLS_ENDS
    results = [planner.plan(terrain, start, goal, **kw) for kw in (
        {}, {"formulation": "cartesian"}, {"method": "collocation"},
        {"formulation": "geodesic"})]
    grid_only = planner.plan(terrain, start, goal, shooting=FastOptions(straight_line=False))
    assert all(r.converged for r in results) and grid_only.converged
    assert {r.info["start_source"] for r in results} == {"route basin"}
    assert all(r.length == pytest.approx(results[0].length, rel=1e-9) for r in results)
    assert any(o.startswith("a path shorter than the certified one")
               for o in results[0].info["grid_routes"])
    assert grid_only.length > results[0].length * (1 + 1e-2)
    reference = bvp_geodesic_length(terrain, start, goal, results[0].path.x[::8],
                                     results[0].path.y[::8])
    assert results[0].length == pytest.approx(reference, rel=1e-9)


def test_a_shorter_straight_basin_whose_extremal_is_not_certified_is_no_answer(monkeypatch):
    """Where the straight line's shorter basin gives no certified extremal (Newton from its
    costate and the direct solver's starts from its cubic both made to fail), a shorter
    path (its Ritz cubic) exists all the same: the chart result is not converged and says
    so, its length null, the grid start's extremal still certified in ``extremals``."""
    from planner import shooting
    real_start, real_warm = shooting._from_direct_start, shooting._warm_newton

    def failing_start(job, start, target, opts):
        if "straight chart line's basin" in start.message:
            return None, "forced to fail"
        return real_start(job, start, target, opts)

    def failing_warm(job, turn, informed, opts, refusal=None, the_runs=True):
        if not the_runs:
            return shooting.WarmStart(None, "forced to fail", "collocation")
        return real_warm(job, turn, informed, opts, refusal)

    monkeypatch.setattr(shooting, "_from_direct_start", failing_start)
    monkeypatch.setattr(shooting, "_warm_newton", failing_warm)
    start, goal = SHEARED_ENDS
    pole = auto_pole(start, goal)
    chart = make_chart("polar", pole)
    result = planner.plan(_sheared_ridge(), chart_start=tuple(map(float, chart.to_chart(*start))),
                          chart_goal=tuple(map(float, chart.to_chart(*goal))), pole=pole)
    assert not result.converged and result.status == 1 and math.isnan(result.length)
    assert result.message.startswith("a shorter path exists: the straight chart line's "
                                     "basin is a path shorter than the certified one")
    assert "not certified" in result.info["straight_line"]
    assert any(e.converged for e in result.extremals)
    assert any(not e.converged and e.start_source == "straight basin"
               and "forced to fail" in e.message for e in result.extremals)


def test_where_the_grid_route_binds_another_route_may_hold_the_shortest_path():
    """On a random DEM pair the grid graph's route has its r-monotone optimum on the band
    edge, and the default had reported the polar chart unable to represent the shortest
    path (and the geodesic formulation, from the grid path, returned one 0.3 % longer that
    reverses r). The straight line's and the lattice's other route's basins, held
    against the grid-graph path, lead to an interior extremal: the default returns it,
    r-monotone, held against the geodesic formulation (``grid_route_binds``), which from
    that route too agrees (scipy's solve_bvp exceeds its mesh on this DEM)."""
    terrain = random_dem(5, 2.0, 20.0)
    start, goal = (32.19, 28.45), (15.38, 22.2)
    result = planner.plan(terrain, start, goal)
    assert result.converged, result.message
    assert result.info["straight_line"].startswith("a path shorter than the grid-graph path")
    assert any("binds" in e.message for e in result.extremals if not e.converged)
    r, _ = make_chart("polar", auto_pole(start, goal)).to_chart(result.path.x, result.path.y)
    assert np.all(np.diff(r) * np.sign(r[-1] - r[0]) >= 0)
    assert result.info["grid_route_binds"]
    assert result.info["geodesic_length"] == pytest.approx(result.length, rel=1e-9)


def test_a_path_from_another_route_where_the_grid_route_binds_is_held_against_the_geodesic():
    """On another pair of that DEM the straight line's basin gives an r-monotone extremal
    where the grid graph's route binds, but the geodesic formulation's path, 3.6 % shorter,
    reverses r: the shortest path is not r-monotone, and the default says so (status 2, no
    length), its r-monotone extremal certified in ``extremals``."""
    terrain = random_dem(5, 2.0, 20.0)
    result = planner.plan(terrain, (52.84, 5.04), (43.62, 4.07))
    assert result.status == 2 and math.isnan(result.length)
    assert result.message.startswith("the geodesic formulation's path")
    assert "reverses r" in result.message and result.info["binding_resolved"]
    monotone = [e for e in result.extremals if e.converged]
    assert monotone and monotone[0].length > result.info["geodesic_length"] * (1 + 3e-2)
