"""The unconstrained geodesic, world-frame planning and the second-order report."""

import json
import math

import numpy as np
import pytest

from planner import baselines
from planner.api import plan
from planner.charts import PolarChart, auto_pole
from planner.clairaut import geodesic
from planner.cli import main
from planner.geodesic import collocate_geodesic, plan_geodesic, shoot_geodesic
from planner.lattice import shortest_path
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS, random_dem, scenario_terrain
from planner.shooting import FastOptions, shoot
from planner.terrain import paraboloid


def polar_xy(r, deg):
    return (r * math.cos(math.radians(deg)), r * math.sin(math.radians(deg)))


@pytest.mark.parametrize("case", [((1, 0), (21.5, 45)), ((5, 45), (25, -90))])
def test_geodesic_reproduces_the_polar_result_where_r_monotone(case):
    (r0, t0), (r1, t1) = case
    result = plan_geodesic(paraboloid(), polar_xy(r0, t0), polar_xy(r1, t1))
    assert result.converged and result.formulation == "geodesic", result.message
    ref = geodesic(lambda r: 2 * r, r0, r1, math.radians(t1 - t0))
    assert abs(result.length - ref.length) / ref.length <= 1e-9
    assert result.info["length_rel_diff"] < 1e-6          # collocation agrees with shooting
    # Newton with the variational equations' Jacobian: every step gains a factor > 10.
    misses = [miss for _, miss in result.history]
    assert result.iterations == len(misses) + result.info["collocation_iterations"]
    assert result.solve_time_s == pytest.approx(result.info["timings"]["collocation_s"]
                                                + result.info["timings"]["shooting_s"])
    assert len(misses) <= 6 and all(b < 0.1 * a for a, b in zip(misses, misses[1:], strict=False))


def test_geodesic_solves_the_case_the_polar_chart_cannot():
    terrain = scenario_terrain("forbidden")
    start, goal = polar_xy(5, 45), polar_xy(31, 180)
    grid = baselines.grid_shortest_path(terrain, start, goal, spacing=0.2)
    result = plan_geodesic(terrain, start, goal)               # from the grid graph's path
    assert result.converged, result.message
    r = np.hypot(result.path.x, result.path.y)
    assert np.min(r) < 5 - 1                                  # it dips toward the pole
    spacings = [0.4, 0.2]
    mesh = [baselines.mesh_geodesic(terrain, start, goal, spacing=h).length for h in spacings]
    error = abs(mesh[1] - mesh[0]) * 4 / 3
    assert abs(result.length - baselines.richardson(mesh, spacings)) <= max(error, 1e-6)
    assert result.length < grid.length


def test_geodesic_shooting_needs_a_good_guess_and_says_so():
    bad = shoot_geodesic(paraboloid(), (1.0, 0.0), (15.0, 15.0), heading=math.pi, length=1.0,
                         max_iter=3)
    assert not bad.converged and bad.message


def test_geodesic_collocation_refines_until_its_length_check_passes():
    from planner.collocation import CollocationOptions
    start, goal = (1.0, 0.0), polar_xy(21.5, 45)
    ref = geodesic(lambda r: 2 * r, 1, 21.5, math.radians(45)).length
    coarse = collocate_geodesic(paraboloid(), start, goal,
                                options=CollocationOptions(intervals=25, max_refinements=0))
    assert not coarse.converged and "length check" in coarse.message
    assert coarse.info["quadrature_rel_error"] > 1e-10
    refined = collocate_geodesic(paraboloid(), start, goal,
                                 options=CollocationOptions(intervals=25))
    assert refined.converged, refined.message
    assert refined.info["refinements"] >= 1 and refined.info["intervals"] > 25
    assert refined.info["quadrature_rel_error"] <= 1e-10
    assert abs(refined.length - ref) / ref < 1e-9


def test_plan_refines_the_collocation_only_as_far_as_the_shooting_needs(monkeypatch):
    # The collocation that starts the shooting is refined to WARM_START_QUADRATURE, not
    # to its own (tighter) tolerance; only when the shooting fails from it is it refined on
    # and shot from again.
    from planner import geodesic as module
    from planner.collocation import CollocationOptions
    start, goal = (1.0, 0.0), polar_xy(21.5, 45)
    ref = geodesic(lambda r: 2 * r, 1, 21.5, math.radians(45)).length
    options = CollocationOptions(intervals=25, quadrature_tol=1e-13)
    result = plan_geodesic(paraboloid(), start, goal, options=options)
    assert result.converged and abs(result.length - ref) / ref <= 1e-9, result.message
    first = result.info["collocation_quadrature_rel_error"]
    assert 1e-13 < first <= module.WARM_START_QUADRATURE
    alone = collocate_geodesic(paraboloid(), start, goal, options=options)
    assert alone.info["quadrature_rel_error"] < first          # refined further alone
    calls = []

    def failing_once(*args, **kwargs):
        out = shoot_geodesic(*args, **kwargs)
        calls.append(kwargs["length"])
        if len(calls) == 1:
            out.converged = False
        return out
    monkeypatch.setattr(module, "shoot_geodesic", failing_once)
    again = plan_geodesic(paraboloid(), start, goal, options=options)
    assert again.converged and len(calls) == 2, again.message
    assert again.info["collocation_quadrature_rel_error"] < first
    assert abs(calls[1] - ref) < abs(calls[0] - ref)          # from a better start


def test_auto_pole_makes_the_segment_r_monotone():
    start, goal = (3.0, 4.0), (-10.0, 12.0)
    pole = auto_pole(start, goal)
    t = np.linspace(0, 1, 50)
    r = np.hypot(start[0] + t * (goal[0] - start[0]) - pole[0],
                 start[1] + t * (goal[1] - start[1]) - pole[1])
    assert np.all(np.diff(r) > 0)


def test_world_points_with_automatic_pole_and_second_order_keys(capsys):
    rc = main(["plan", "--terrain", "paraboloid", "--start-xy", "3,4", "--goal-xy", "-10,12",
               "--json", "-"])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0 and data["converged"]
    assert data["path"]["x"][0] == pytest.approx(3) and data["path"]["y"][-1] == pytest.approx(12)
    assert data["legendre_clebsch_min"] > 0 and data["conjugate_point"] is None
    geo = main(["plan", "--terrain", "paraboloid", "--formulation", "geodesic",
                "--start-xy", "3,4", "--goal-xy", "-10,12", "--json", "-"])
    geo_data = json.loads(capsys.readouterr().out)
    assert geo == 0 and geo_data["length"] <= data["length"] * (1 + 1e-9)


def test_conjugate_point_is_flagged_on_the_saddle_over_a_hill():
    sc = SCENARIOS["haro-1"]
    problem = Problem(Formulation(sc.build(), PolarChart()), sc.cases[0].start_rad,
                      sc.cases[0].goal_rad)
    # Without the grid start the straight-line predictor finds the saddle over the hill;
    # the second-order search then finds the minima beside it.
    result = shoot(problem, options=FastOptions(informed=False))
    over = [e for e in result.extremals if e.conjugate_point is not None]
    assert over and 20 < over[0].conjugate_point < 45       # past the hill's centre r = 25
    assert "conjugate point" in over[0].message
    assert result.info["conjugate_point"] is None
    assert result.info["legendre_clebsch_min"] > 0


def test_binding_restriction_is_reported_by_shooting_too():
    # Nearly tangent start: the band margin along the extremal is tiny but positive.
    form = Formulation(paraboloid(), PolarChart())
    result = shoot(Problem(form, (1.0, 0.0), (21.5, math.radians(45))))
    assert result.info["restriction_binding"] is False
    assert result.info["min_band_margin"] > 1e-3


def test_jacksboro_dem_in_metres():
    from matplotlib import cbook

    from planner.scenarios import jacksboro, jacksboro_grid
    grid = jacksboro_grid()
    with cbook.get_sample_data("jacksboro_fault_dem.npz") as data:
        raw = np.asarray(data["elevation"], float)
        assert data["ymin"] > data["ymax"]                  # the file's quirk
    assert grid.z.shape == raw.shape == (344, 403)
    assert np.array_equal(grid.z[-1], raw[0])               # row 0 of the file is north
    # 0.336 deg of longitude at 36.59 N and 0.287 deg of latitude, in metres.
    assert grid.x[-1] - grid.x[0] == pytest.approx(402 * 0.00083333 * 111195 * 0.80295,
                                                    rel=2e-3)
    assert grid.y[-1] - grid.y[0] == pytest.approx(343 * 0.00083333 * 111195, rel=2e-3)
    terrain = jacksboro()
    start, goal = (4000.0, 5000.0), (26000.0, 27000.0)
    grid_path = baselines.grid_shortest_path(terrain, start, goal, spacing=200)
    result = plan_geodesic(terrain, start, goal, guess=(grid_path.path.x, grid_path.path.y))
    # Collocation passes its own length check after refinement, and geodesic shooting from
    # it converges over 31 km of real terrain to the same length.
    assert result.converged, result.message
    assert (result.method, result.mode) == ("geodesic", "indirect")
    assert result.info["collocation_converged"]
    assert result.info["length_rel_diff"] < 1e-9
    # The shooting starts from the collocation's tangent at the start (from the chord to
    # its second sample, the first miss had been 279 m and Newton took four iterations).
    misses = [miss for _, miss in result.history]
    assert misses[0] < 1e-4 * math.dist(start, goal) and len(misses) <= 3
    # The exact polyhedral geodesic converges from below, more slowly than h^2 on this
    # rough surface: the planner lies above the finest mesh by less than the last change.
    mesh = [baselines.mesh_geodesic(terrain, start, goal, spacing=h).length for h in (100, 50)]
    assert mesh[0] < mesh[1] < result.length < mesh[1] + (mesh[1] - mesh[0])
    assert result.length < grid_path.length


def test_jacksboro_demo_plans_and_draws(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "jacksboro.png"
    run = subprocess.run([sys.executable, str(root / "benchmarks" / "demo_jacksboro.py"),
                          str(out)], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    assert run.returncode == 0, run.stderr[-2000:]
    assert "(converged: terminal miss" in run.stdout and out.stat().st_size > 50_000


def test_geodesic_from_a_rough_grid_path_around_a_steep_bowl():
    # The grid path is 25% longer than the geodesic and zigzags across slopes of 40: the
    # length NLP alone ended in IPOPT restoration here; the energy phase converges.
    r0, r1, turn = 18.846220954084135, 24.13142080040317, -2.3867811677113684
    start, goal = (r0, 0.0), (r1 * math.cos(turn), r1 * math.sin(turn))
    result = plan_geodesic(paraboloid(), start, goal)
    assert result.converged, result.message
    ref = geodesic(lambda r: 2 * r, r0, r1, turn).length
    assert abs(result.length - ref) / ref <= 1e-9


def test_geodesic_starts_again_from_the_smoothed_grid_path_beside_the_horseshoe_ridge():
    # The grid-graph path runs along the ring ridge's outer flank. From its corners the
    # energy NLP crosses the ridge between collocation points (its quadrature 0.38 off),
    # and the plan had failed after 630 IPOPT iterations; that solve is abandoned, and from
    # the path's least-squares spline it is the polar default's path, found independently.
    terrain = scenario_terrain("horseshoe")
    start, goal = (28.7, 7.8), (-8.4, 0.7)
    result = plan_geodesic(terrain, start, goal)
    assert result.converged, result.message
    assert result.info["start_source"] == "smoothed grid"
    assert result.iterations < 300                  # both starts' IPOPT and Newton
    polar = plan(terrain, start, goal)
    assert polar.converged
    assert result.length == pytest.approx(polar.length, rel=1e-9)
    # Where the lattice's own path leads to a geodesic no longer than it, that is kept.
    kept = plan_geodesic(terrain, (1.0, 0.0), (15.2, 15.2))
    assert kept.converged and kept.info["start_source"] == "grid"


def test_a_smoothed_lattice_path_keeps_its_ends_and_loses_its_zigzag():
    terrain = scenario_terrain("horseshoe")
    start, goal = (28.7, 7.8), (-8.4, 0.7)
    lattice = shortest_path(terrain, start, goal, spacing=math.dist(start, goal) / 100)
    x, y = lattice.smoothed()
    assert (x[0], y[0]) == start and (x[-1], y[-1]) == goal
    heading = np.unwrap(np.arctan2(np.diff(y), np.diff(x)))
    raw = np.unwrap(np.arctan2(np.diff(lattice.y), np.diff(lattice.x)))
    # The stencil turns by up to 45 deg at a node; the spline by a fraction of a degree
    # a sample.
    assert np.max(np.abs(np.diff(raw))) > math.radians(15)
    assert np.max(np.abs(np.diff(heading))) < math.radians(5)
    # and it stays within half a lattice spacing of the lattice's polyline
    a = np.column_stack([lattice.x[:-1], lattice.y[:-1]])
    d = np.column_stack([np.diff(lattice.x), np.diff(lattice.y)])
    p = np.column_stack([x, y])[:, None, :]
    u = np.clip(np.sum((p - a) * d, axis=2) / np.sum(d * d, axis=1), 0, 1)
    gap = np.min(np.linalg.norm(p - a - u[..., None] * d, axis=2), axis=1)
    assert np.max(gap) < 0.5 * lattice.spacing


def test_coast_mountains_dem_in_metres():
    # The second real DEM matplotlib ships: 74 km across the Coast Mountains, where the
    # polar default and the geodesic agree and exact mesh geodesics converge up to them.
    from matplotlib import cbook

    from planner.api import plan
    from planner.scenarios import COAST_MOUNTAINS_FROM, coast_mountains, coast_mountains_grid
    grid = coast_mountains_grid()
    with cbook.get_sample_data("topobathy.npz") as data:
        lon, lat = np.asarray(data["longitude"], float), np.asarray(data["latitude"], float)
        raw = np.asarray(data["topo"], float)[np.ix_(lat >= COAST_MOUNTAINS_FROM[1],
                                                     lon >= COAST_MOUNTAINS_FROM[0])]
    assert grid.z.shape == raw.shape == (32, 33) and np.array_equal(grid.z, raw)
    assert grid.units == "metre" and "scale distortion 6.9e-03" in grid.crs
    # 32 steps of 2 arcminutes at 49.65 N, in metres; the rebuilt Mercator latitudes are
    # the file's to its float32 rounding (one unit in the last place is 0.4 m).
    assert grid.x[-1] - grid.x[0] == pytest.approx(32 / 30 * 111195 * math.cos(
        math.radians(49.65)), rel=1e-4)
    lat_file = lat[lat >= COAST_MOUNTAINS_FROM[1]]
    assert np.allclose(grid.y - grid.y[0], (lat_file - lat_file[0]) * 111195.08, atol=1.0)
    terrain = coast_mountains()
    start, goal = (10000.0, 10000.0), (65000.0, 60000.0)
    geodesic = plan_geodesic(terrain, start, goal)
    polar = plan(terrain, start, goal)
    assert geodesic.converged and polar.converged, (geodesic.message, polar.message)
    assert polar.length == pytest.approx(geodesic.length, rel=1e-9)
    mesh = [baselines.mesh_geodesic(terrain, start, goal, spacing=h).length
            for h in (1000, 500)]
    assert mesh[0] < mesh[1] < geodesic.length < mesh[1] + 2 * (mesh[1] - mesh[0])


def test_a_geodesic_integration_that_fails_says_so_and_prints_nothing(capfd):
    # CasADi prints the inputs of a call that fails inside another Function to stderr: the
    # shooting's integrators had been called inside one, and on a rough DEM every Newton
    # iterate whose length had grown past what CVODES could integrate printed 8 lines.
    result = shoot_geodesic(paraboloid(), (1.0, 0.0), (10.0, 5.0), heading=0.3, length=1e9)
    assert not result.converged and math.isnan(result.length)
    assert "integration failed" in result.message
    assert capfd.readouterr().err == ""


def test_the_geodesic_collocation_on_a_rough_dem_refines_to_its_tolerance():
    # On a rough DEM (relief +-12 over 64 x 64) the shooting from the collocation diverges
    # (its first step made the length negative), and the collocation's own total had
    # stalled at 1.2e-10 against its 1e-10 through four refinements: every interval's
    # disagreement below its square-root share, all of one sign. Refined until the
    # intervals left whole add up to half the tolerance, it converges, on the path the
    # polar default certifies.
    terrain = random_dem(5, 2.0, 20.0)
    start, goal = (56.19, 5.31), (48.49, 31.28)
    result = plan_geodesic(terrain, start, goal)
    assert result.converged, result.message
    assert result.info["quadrature_rel_error"] <= 1e-10
    polar = plan(terrain, start, goal)
    assert polar.converged, polar.message
    assert result.length == pytest.approx(polar.length, rel=1e-9)



def test_the_lattice_holds_every_path_shorter_than_its_own():
    # From inside the horseshoe's ring to beyond it. The start-goal box had cut off the
    # way round through the ring's opening: the grid path crossed the ridge, 43.9 long,
    # and the default and the geodesic formulation had both certified an extremal of
    # 43.75. The lattice now covers the ellipse of paths no longer than its own path.
    terrain = scenario_terrain("horseshoe")
    start, goal = (0.942, 1.289), (-8.252, 1.499)
    found = shortest_path(terrain, start, goal, spacing=math.dist(start, goal) / 100)
    assert found.covering_box[1] > 6.4              # past the ring's opening at x = 6.2
    result = plan_geodesic(terrain, start, goal)
    assert result.converged, result.message
    assert found.surface_length < 1.1 * result.length
    spacings = [0.2, 0.1]
    mesh = [baselines.mesh_geodesic(terrain, start, goal, spacing=h).length for h in spacings]
    assert result.length == pytest.approx(baselines.richardson(mesh, spacings), rel=1e-4)
    # The way round reverses r about the default pole: the polar chart cannot take it.
    polar = plan(terrain, start, goal)
    assert polar.status == 2 and math.isnan(polar.length)


def test_an_energy_nlp_that_tunnels_is_solved_again_where_it_disagrees():
    # Across the middle of the horseshoe DEM both grid starts' energy NLPs tunnel on 100
    # intervals (2.3e-1 and 2.2e-1): the formulation had failed after 105 s. The smoothed
    # path's, split where it disagrees, agrees to 3e-7 on 225 intervals.
    start, goal = (-2.433, 5.518), (-2.417, -2.529)
    result = plan_geodesic(scenario_terrain("horseshoe:bspline"), start, goal)
    assert result.converged, result.message
    assert result.info["start_source"] == "smoothed grid"
    assert result.length < result.info["grid_length"]
    assert result.iterations < 200


@pytest.mark.parametrize("start, goal", [((-20.6747, -1.99297), (28.6008, -1.6069)),
                                         ((-13.3304, -23.2542), (30.6097, 22.3747))])
def test_the_geodesic_shootings_jacobian_sees_the_ridge_its_path_sees(start, goal):
    # Across the horseshoe's ring ridge from flat ground. The Jacobian's integration had no
    # step bound: at its loose tolerance it stepped over the ridge, and from the
    # collocation's 7e-8 Newton moved away 25-fold an iteration (a random pair in 140 on
    # the analytic horseshoe and its DEM); the collocation's path was returned instead.
    terrain = scenario_terrain("horseshoe")
    result = plan(terrain, start=start, goal=goal, formulation="geodesic")
    assert result.converged and result.mode == "indirect", result.message
    misses = [miss for _, miss in result.history]
    assert len(misses) <= 2 and misses[-1] < 1e-3 * misses[0]
    polar = plan(terrain, start=start, goal=goal)
    assert polar.converged, polar.message
    assert abs(result.length - polar.length) / polar.length < 1e-11


def test_a_geodesic_shooting_that_does_not_contract_stops_early():
    # From the refined collocation's heading and length on a random DEM, the geodesic's
    # end point misses the goal by 28 on a 52-long path: it moves millions per radian of
    # the heading, and Newton had wandered for 7 iterations (15 from the looser
    # collocation's start) before its length turned negative. Four iterations that do
    # not bring |miss| tenfold below its first now end it; no length is claimed.
    start, goal = (11.75462290432267, 45.83572897832413), (42.466397685616755, 11.88054285630388)
    result = shoot_geodesic(random_dem(59, 2.0, 10.0), start, goal,
                            heading=-0.39290029999783904, length=52.381747328194635)
    assert not result.converged and math.isnan(result.length)
    assert len(result.history) == 4 and "Newton does not contract" in result.message
    assert min(miss for _, miss in result.history) > 0.1 * result.history[0][1]
