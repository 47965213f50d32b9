"""The paper's scenarios: the right local optimum, the baselines, the mesh ground truth."""

import math

import numpy as np
import pytest

from planner import baselines
from planner.api import plan
from planner.certify import LENGTH_TIE
from planner.charts import PolarChart, auto_pole, make_chart
from planner.collocation import collocate
from planner.integrator import IntegratorOptions
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS, forbidden_mobility, scenario_terrain
from planner.search import plan_global
from planner.shooting import FastOptions, shoot
from planner.terrain import from_function
from planner.verification import cross_check


def problem_of(name, index=0, terrain=None):
    sc = SCENARIOS[name]
    case = sc.cases[index]
    form = Formulation(terrain or sc.build(), PolarChart())
    return Problem(form, case.start_rad, case.goal_rad)


def world(problem):
    chart = problem.chart
    return (tuple(float(v) for v in chart.to_world(*problem.start)),
            tuple(float(v) for v in chart.to_world(*problem.goal)))


def test_horseshoe_origin_is_finite():
    terrain = scenario_terrain("horseshoe")
    axis = np.linspace(-10, 10, 41)                  # passes through (0, 0)
    xx, yy = np.meshgrid(axis, axis)
    assert np.all(np.isfinite(terrain(xx, yy)))


def test_horseshoe_leaves_through_the_opening():
    problem = problem_of("horseshoe")
    shooting, direct, comparison = cross_check(problem)
    assert shooting.converged and direct.converged
    assert np.max(shooting.path.z) < 0.25 * 20.0            # well below the ridge
    assert comparison["length_rel_diff"] <= 1e-7
    assert shooting.max_abs_dH_du <= 1e-8


def test_horseshoe_bspline_matches_the_analytic_terrain():
    exact = shoot(problem_of("horseshoe"))
    fitted = shoot(problem_of("horseshoe", terrain=scenario_terrain("horseshoe:bspline")))
    assert fitted.converged
    assert fitted.length == pytest.approx(exact.length, rel=1e-3)


def straight_length(problem):
    (x0, y0), (x1, y1) = world(problem)
    t = np.linspace(0, 1, 4001)
    x, y = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
    z = problem.formulation.terrain(x, y)
    return float(np.sum(np.sqrt(np.diff(x) ** 2 + np.diff(y) ** 2 + np.diff(z) ** 2)))


@pytest.mark.parametrize("name", ["haro-1", "haro-3"])
def test_haro_paths_go_around_not_over(name):
    problem = problem_of(name)
    result = shoot(problem)
    assert result.converged and result.info["conjugate_point"] is None
    assert result.length < 0.5 * straight_length(problem)
    assert np.max(result.path.z) < 5.0
    # The straight-line predictor (without the grid start) finds the saddle over the hill.
    alone = shoot(problem, options=FastOptions(informed=False))
    saddles = [e for e in alone.extremals if e.conjugate_point is not None]
    assert saddles and all(e.length > result.length for e in saddles)
    assert alone.length == pytest.approx(result.length, rel=1e-9)


def test_potential_field_reports_its_local_minimum_on_haro3():
    problem = problem_of("haro-3")
    start, goal = world(problem)
    result = baselines.potential_field(problem.formulation.terrain, start, goal, threshold=5.0)
    assert not result.converged and "local minimum" in result.message
    ok = baselines.potential_field(problem_of("haro-2").formulation.terrain, start, goal,
                                   threshold=5.0)
    assert ok.converged


def test_bug2_and_multires_astar_reach_the_goal_around_obstacles():
    problem = problem_of("haro-1")
    start, goal = world(problem)
    terrain = problem.formulation.terrain
    bug = baselines.bug2(terrain, start, goal, threshold=5.0)
    astar = baselines.multires_astar(terrain, start, goal, spacing=0.25)
    optimal = shoot(problem).length
    for result in (bug, astar):
        assert result.converged, result.message
        assert optimal < result.length < 0.5 * straight_length(problem)
        assert result.path.x[-1] == pytest.approx(goal[0]) and result.path.y[-1] == \
            pytest.approx(goal[1], abs=1e-9)


@pytest.fixture(scope="module")
def forbidden_main():
    problem = problem_of("forbidden", 0)
    return problem, plan_global(problem, amplitudes=())


def test_forbidden_returns_the_best_local_optimum(forbidden_main):
    problem, result = forbidden_main
    assert result.converged, result.message
    assert result.length == min(e.length for e in result.extremals if e.converged)
    assert result.length < 33.0
    mu = np.asarray(forbidden_mobility(result.path.x, result.path.y), float)
    assert np.max(mu) < 0.5                              # never in an intractable region
    again = collocate(problem, guess=result.path)
    assert again.converged
    assert again.length == pytest.approx(result.length, rel=1e-7)


def test_forbidden_paper_case_binds_the_polar_restriction():
    problem = problem_of("forbidden", 1)
    result = plan_global(problem, amplitudes=())
    assert not result.converged and result.path is None
    assert result.info["restriction_binding"]
    assert "binds" in result.message


def test_a_restriction_binding_below_the_lattice_spacing_is_reported_as_binding():
    # World points on the paraboloid whose geodesic overshoots the goal's r about the
    # automatic pole by 0.18, far less than a lattice spacing, so the grid-graph path does
    # not reverse r. The direct solution from it binds at the band edge: the default says
    # the restriction binds (status 2) instead of failing after 6.5 s of Newton near the
    # edge and of straight-line collocations of every winding.
    terrain = scenario_terrain("paraboloid")
    start, goal = (43.0, 11.7), (-12.6, 1.1)
    result = plan(terrain, start, goal)
    assert not result.converged and result.status == 2
    assert result.info["restriction_binding"]
    assert "the r-monotone restriction binds at r = " in result.message
    assert "plan with the geodesic formulation" in result.message
    assert not any("warm start from" in e.message for e in result.extremals)
    assert result.integrations < 200                       # 323 before
    geodesic = plan(terrain, start, goal, formulation="geodesic")
    assert geodesic.converged, geodesic.message
    pole = auto_pole(start, goal)
    r = np.hypot(geodesic.path.x - pole[0], geodesic.path.y - pole[1])
    assert r.max() > r[-1] + 0.1                           # not r-monotone indeed



def test_the_grid_windings_straight_line_solution_on_the_band_edge_is_its_binding():
    """On a horseshoe DEM pair (planner sweep's slowest) the direct solution from the grid
    path came out longer than that path, and the one from the grid winding's straight
    line lay on the band edge: that winding binds (status 2), as the collocation method
    says, not a 51.8-long extremal's samples. Here on the analytic horseshoe, with the
    direct solver's answers given as they were there."""
    from planner.result import DirectStart
    terrain = scenario_terrain("horseshoe")
    start, goal = (-2.765, 13.405), (-0.365, -2.223)
    asked = []

    def direct(problem, turn, informed, time_left):
        asked.append((turn, informed is not None))
        if informed is not None:
            yield DirectStart("collocation", None, "its path is longer than the grid-graph "
                              "path it started from: another extremal")
        else:
            yield DirectStart("collocation", None, "the r-monotone restriction binds at "
                              f"r = 30.7 (winding of {turn:+.3f})", binding=True)

    chart = make_chart("polar", auto_pole(start, goal))
    ends = [tuple(float(v) for v in chart.to_chart(*p)) for p in (start, goal)]
    result = shoot(Problem(Formulation(terrain, chart), *ends), direct=direct)
    assert (0.0, False) in asked and not result.converged
    assert result.status == 2 and result.info["restriction_binding"]
    assert result.message.startswith("the r-monotone restriction binds at r = 30.7 "
                                     "(winding of +0.000) on the grid-graph path's winding")


@pytest.mark.parametrize("name", ["paraboloid", "horseshoe", "haro-2"])
def test_mesh_geodesic_bounds_and_grid_bias(name):
    problem = problem_of(name)
    optimal = shoot(problem)
    assert optimal.converged
    start, goal = world(problem)
    terrain = problem.formulation.terrain
    span = math.dist(start, goal)
    spacings = [span / 100, span / 200]
    mesh = [baselines.mesh_geodesic(terrain, start, goal, spacing=h).length for h in spacings]
    mesh_error = abs(mesh[1] - mesh[0]) * 4 / 3                  # h^2 convergence
    assert optimal.length >= mesh[1] - 2 * mesh_error - 1e-12 * optimal.length
    extrapolated = baselines.richardson(mesh, spacings)
    assert abs(extrapolated - optimal.length) <= max(mesh_error, 1e-9 * optimal.length)
    grid = [baselines.grid_shortest_path(terrain, start, goal, spacing=h).length
            for h in spacings]
    bias = [(g - optimal.length) / optimal.length for g in grid]
    assert all(b > 1e-6 for b in bias)                   # the stencil limits directions
    assert bias[1] > 0.3 * bias[0]                       # and refinement does not remove it


def test_the_global_search_bends_no_guess_where_each_turn_has_one_geodesic(monkeypatch):
    """On the paraboloid about its axis the r-monotone geodesic of a turn is unique
    (Clairaut), and the default certified winding 0's: the bent guesses, all of winding
    0, are reported and not solved. On the horseshoe they are solved."""
    import planner.search as search
    solved = []

    basin = search.basin_of

    def recording(problem, *args, **kwargs):
        solved.append(problem)
        return basin(problem, *args, **kwargs)

    monkeypatch.setattr(search, "basin_of", recording)
    result = plan_global(problem_of("paraboloid"))
    assert result.converged and not solved
    assert result.info["candidates"] == 5
    assert result.length == pytest.approx(shoot(problem_of("paraboloid")).length, rel=1e-12)
    assert plan_global(problem_of("horseshoe")).converged and len(solved) == 4


def _bent_shots(monkeypatch):
    """The global search's shootings from bent guesses' Ritz solutions, as recorded."""
    import planner.search as search
    shots = []
    shoot_from = search.shoot

    def recording(problem, options=None, **kwargs):
        if options is not None and options.initial_source == "bent":
            shots.append(options.initial_costate)
        return shoot_from(problem, options, **kwargs)

    monkeypatch.setattr(search, "shoot", recording)
    return shots


def test_the_global_search_shoots_once_from_bent_guesses_with_one_discrete_optimum(
        monkeypatch):
    """On horseshoe figure 18 the four bent guesses reach one Ritz optimum, 3.5e-3 rad off
    the extremal it leads to (beyond PATH_MATCH): it is shot from once, not four times,
    and the search returns the default's path."""
    shots = _bent_shots(monkeypatch)
    problem = problem_of("horseshoe", 1)
    result = plan_global(problem)
    assert result.converged and len(shots) == 1
    assert result.length == pytest.approx(shoot(problem).length, rel=LENGTH_TIE)


def test_the_global_search_shoots_from_no_basin_far_longer_than_its_best(monkeypatch):
    """haro-2's basin of the +0.6 guess is a third longer than the default's certified path
    (BASIN_EXCESS: a tenth): its extremal cannot be the shortest, and it is reported as
    not solved, with why, instead of shot from; the search returns the default's path."""
    from planner.search import BASIN_EXCESS
    shots = _bent_shots(monkeypatch)
    problem = problem_of("haro-2")
    default = shoot(problem)
    result = plan_global(problem)
    assert result.converged and not shots
    assert result.length == pytest.approx(default.length, rel=LENGTH_TIE)
    assert [e.length for e in result.extremals] == [result.length]
    import planner.search as search
    monkeypatch.setattr(search, "BASIN_EXCESS", math.inf)
    unpruned = plan_global(problem)
    assert len(shots) == 1 and unpruned.length == result.length
    longer = [e.length for e in unpruned.extremals if e.length > result.length]
    assert longer and min(longer) > result.length * (1 + BASIN_EXCESS)


def test_the_global_search_solves_one_of_each_mirror_pair_of_bent_guesses(monkeypatch):
    """haro-1 and haro-3 (and haro-3's B-spline fit) are symmetric about the line through
    start and goal, haro-2 is not. On haro-3 the guesses bent by -0.6 and -0.3 are
    reported as mirror images and not solved; solved, a mirror guess's extremal is the
    mirror image of its twin's: the opposite initial costate, the same length to 1e-12, q
    mirrored."""
    import planner.search as search
    symmetric = {name: problem_of(name).mirror_symmetric(math.pi)
                 for name in ("haro-1", "haro-2", "haro-3")}
    assert symmetric == {"haro-1": True, "haro-2": False, "haro-3": True}
    problem = problem_of("haro-3")
    shifted = Problem(problem.formulation, problem.start, (problem.goal[0], 1e-9))
    assert not shifted.mirror_symmetric(math.pi)
    # The domain must be its own mirror image; outside it the metric is not compared.
    def hill(domain):
        return Problem(Formulation(from_function(
            lambda x, y: 5 / (1 + ((x - 25) ** 2 + y**2) / 25), domain), PolarChart()),
            (5.0, 0.0), (45.0, 0.0)).mirror_symmetric(math.pi)
    assert hill((-5.0, 60.0, -30.0, 30.0)) and not hill((-5.0, 60.0, -30.0, 31.0))
    # A fit of symmetric samples is symmetric to rounding inside its domain, not outside.
    assert problem_of("haro-3", terrain=scenario_terrain("haro-3:bspline")).mirror_symmetric(
        math.pi)
    solved = []
    basin = search.basin_of
    monkeypatch.setattr(search, "basin_of",
                        lambda p, guess, *a, **k: solved.append(guess) or basin(p, guess, *a, **k))
    result = plan_global(problem)
    assert result.converged and len(solved) == 2 and result.info["candidates"] == 3
    assert all(np.all(q >= 0) for _, q in solved)                   # the +a guesses
    twins = []
    for amplitude in (0.6, -0.6):
        guess = search.bent_guesses(problem, (amplitude,))[0]
        found = search.basin_of(problem, guess, math.inf)
        twins.append(shoot(problem, FastOptions(windings=(0,), initial_costate=found.lambda0,
                                                informed=False, scan=False,
                                                warm_start=False)))
    plus, minus = twins
    assert plus.converged and minus.converged
    assert minus.length == pytest.approx(plus.length, rel=1e-12)
    assert problem.first_costate(minus.path) == pytest.approx(
        -problem.first_costate(plus.path), rel=1e-9)
    assert np.max(np.abs(plus.path.state)) > 0.1              # off the axis: two paths
    assert np.interp(plus.path.s, minus.path.s, -minus.path.state) == pytest.approx(
        plus.path.state, abs=1e-8)
    # The same extremal by another route: the lengths agree to what the two terminal
    # misses allow (dL*/dq_last = -lambda at the goal, 25 here: 1e-12 relative had held
    # by luck) and the length's own integration, at CVODES' relative tolerance (on one
    # machine the two differed by 5.8e-12, the misses' share 5.1e-12).
    other = min((plus, shoot(problem)), key=lambda r: r.length)
    allowed = abs(result.path.costate[-1]) * (result.terminal_miss + other.terminal_miss)
    assert abs(result.length - other.length) <= \
        allowed + IntegratorOptions().reltol * other.length
