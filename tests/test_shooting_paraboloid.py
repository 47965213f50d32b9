"""Shooting on the paraboloid against the exact geodesics of Clairaut's relation."""

import math

import numpy as np
import pytest
from conftest import PAPER_CASES, polar_point, recorded_passes

from planner.api import plan
from planner.charts import PolarChart
from planner.clairaut import geodesic, geodesic_of_constant
from planner.collocation import direct_starts
from planner.errors import OptionError
from planner.integrator import ExtremalIntegrator, IntegratorOptions
from planner.paper import PaperOptions
from planner.problem import Formulation, Problem
from planner.result import DirectStart
from planner.scenarios import random_dem, scenario_terrain
from planner.shooting import FastOptions, shoot


def paraboloid_slope(r):
    return 2 * r


def check_against_clairaut(result, start, goal):
    assert result.converged, result.message
    ref = geodesic(paraboloid_slope, start[0], goal[0], result.info["turn"])
    assert abs(result.length - ref.length) / ref.length <= 1e-9
    costate = result.path.costate
    assert np.ptp(costate) <= 1e-8
    assert np.max(np.abs(np.abs(costate) - abs(ref.c))) <= 1e-8
    assert np.max(np.abs(costate + ref.c)) <= 1e-8          # sign convention: lambda = -c
    assert result.max_abs_dH_du <= 1e-10
    return ref


@pytest.mark.parametrize("case", PAPER_CASES, ids=lambda c: f"{c[0]}->{c[1]}")
@pytest.mark.parametrize("terrain", ["analytic", "bspline"])
def test_fast_mode_matches_clairaut(case, terrain, paraboloid_polar, paraboloid_bspline_polar):
    form = paraboloid_polar if terrain == "analytic" else paraboloid_bspline_polar
    start, goal = (polar_point(p) for p in case)
    result = shoot(Problem(form, start, goal))
    check_against_clairaut(result, start, goal)
    # The returned extremal is the shortest of those found for the three windings, and
    # every found extremal is itself an exact geodesic.
    found = [e for e in result.extremals if e.converged]
    assert result.length == min(e.length for e in found)
    for e in found:
        ref = geodesic(paraboloid_slope, start[0], goal[0], e.turn)
        assert abs(e.length - ref.length) / ref.length <= 1e-9
        assert e.integrations <= 12          # forward-integration equivalents per winding
    assert abs(result.path.x[-1] - goal[0] * math.cos(goal[1])) < 1e-8
    assert abs(result.path.y[-1] - goal[0] * math.sin(goal[1])) < 1e-8


def _recording(asked: list):
    """The collocation warm start, recording the windings it is asked for."""
    def direct(problem, turn, informed, time_limit):
        asked.append(turn)
        yield from direct_starts(problem, turn, informed, time_limit)
    return direct


@pytest.mark.parametrize("case", PAPER_CASES, ids=lambda c: f"{c[0]}->{c[1]}")
def test_on_a_surface_of_revolution_each_extremal_is_one_plain_integration(
        case, paraboloid_polar):
    """Clairaut's predictor is exact where the metric is free of theta: every winding
    that has an r-monotone geodesic hits its goal from it with one plain integration,
    and the grid-graph winding asks the direct solver for no warm start."""
    asked = []
    start, goal = (polar_point(p) for p in case)
    result = shoot(Problem(paraboloid_polar, start, goal), direct=_recording(asked))
    check_against_clairaut(result, start, goal)
    found = [e for e in result.extremals if e.converged]
    assert found and not asked
    assert all(e.integrations == 1 and e.start_source == "clairaut" for e in found)


def test_where_the_metric_depends_on_theta_the_grid_winding_is_warm_started():
    asked = []
    form = Formulation(scenario_terrain("horseshoe"), PolarChart())
    result = shoot(Problem(form, polar_point((1, 0)), polar_point((21.5, 45))),
                   direct=_recording(asked))
    assert result.converged and asked
    assert result.info["start_source"] == "ritz"


def test_figure16_returns_the_clockwise_extremal(paraboloid_polar, monkeypatch):
    # The anticlockwise (+225 deg) winding is pruned by its crossing bound; solved all the
    # same, its extremal is longer than the clockwise one, and than that bound.
    start, goal = polar_point((5, 45)), polar_point((25, 270))
    problem = Problem(paraboloid_polar, start, goal)
    result = shoot(problem)
    assert result.info["turn"] == pytest.approx(math.radians(-135))
    assert np.all(np.diff(result.path.state) < 0)            # theta decreases: clockwise
    anticlockwise = [e for e in result.extremals if e.turn > 0]
    assert anticlockwise and anticlockwise[0].start_source == "bound"
    monkeypatch.setattr("planner.shooting.pruned", lambda *args: "")
    solved = [e for e in shoot(problem).extremals if e.turn > 0]
    assert solved[0].converged and solved[0].length > result.length
    assert problem.crossing_bound(solved[0].turn, result.length).length < solved[0].length


def test_unreachable_winding_costs_no_crawl_to_the_band_edge(paraboloid_polar, monkeypatch):
    """From r = 1 no r-monotone geodesic turns 450 degrees by r = 21.5 (|c| < 1 bounds it).
    The default prunes it, and the -270 deg winding, by their crossing bounds: one
    integration in all. Solved all the same: the band-edge extremals' turns are
    Clairaut's for c at the band's edge; Newton stops as soon as it heads for the edge
    that falls short. With the grid-graph path no shorter than the certified 90 degree
    extremal, the band is not scanned either: issue 13's 20 integrations for the whole
    solve (44 with the scan, 100 when Newton crawled toward the edge and the edge march
    followed the scan). Without the grid graph the scan runs, and finds no bracket."""
    start, goal = polar_point((1, 0)), polar_point((21.5, 90))
    problem = Problem(paraboloid_polar, start, goal)
    default = shoot(problem)
    assert default.integrations == 1
    assert {round(math.degrees(e.turn)) for e in default.extremals
            if e.start_source == "bound"} == {-270, 450}
    monkeypatch.setattr("planner.shooting.pruned", lambda *args: "")
    result = shoot(problem)
    assert result.length == default.length
    turns = {round(math.degrees(e.turn)): e for e in result.extremals}
    assert not turns[450].converged and math.isnan(turns[450].length)
    assert "Newton heads for the band edge" in turns[450].message
    assert "not scanned" in turns[450].message and "grid-graph path" in turns[450].message
    assert turns[450].integrations <= 6 and result.integrations <= 20
    assert turns[-270].converged and turns[90].converged
    alone = shoot(problem, FastOptions(informed=False))
    scanned = {round(math.degrees(e.turn)): e for e in alone.extremals}[450]
    assert "no initial costate of the band scan or at its edges" in scanned.message
    assert scanned.integrations <= 40 and alone.integrations <= 50
    assert alone.length == pytest.approx(result.length, rel=1e-12)
    with pytest.raises(ValueError):
        geodesic(paraboloid_slope, 1, 21.5, math.radians(450))
    # The band edge: |lambda0| = sqrt(A) (1 - 1e-9) = c with A = r^2 at r = 1.
    largest, smallest = result.info["band_edge_turns"]
    clairaut = geodesic_of_constant(paraboloid_slope, 1, 21.5, 1 - 1e-9).turn
    assert largest == pytest.approx(clairaut, abs=1e-6)
    assert smallest == pytest.approx(-clairaut, abs=1e-6)
    assert largest < math.radians(450)


def test_reversed_problem_has_the_same_length(paraboloid_polar):
    a, b = polar_point((5, 45)), polar_point((25, 270))
    forward = shoot(Problem(paraboloid_polar, a, b))
    backward = shoot(Problem(paraboloid_polar, b, a))
    assert backward.converged
    assert backward.length == pytest.approx(forward.length, rel=1e-11)
    assert backward.path.s[0] == pytest.approx(25) and backward.path.s[-1] == pytest.approx(5)


@pytest.mark.parametrize("case", PAPER_CASES, ids=lambda c: f"{c[0]}->{c[1]}")
def test_paper_mode_converges_and_counts(case, paraboloid_polar):
    start, goal = (polar_point(p) for p in case)
    result = shoot(Problem(paraboloid_polar, start, goal), options=PaperOptions())
    assert result.converged, result.message
    assert result.terminal_miss < 1e-4                       # the paper's epsilon
    ref = geodesic(paraboloid_slope, start[0], goal[0], result.info["turn"])
    # Newton converges quadratically, so the last iterate is far inside epsilon.
    assert abs(result.length - ref.length) / ref.length <= 1e-7
    outer, newton = result.info["outer_iterations"], result.info["newton_iterations"]
    assert outer >= 1 and 1 <= newton <= 100
    assert result.iterations == outer + newton
    # One plain integration per bracketing step, two (with sensitivities) per Newton step
    # but the last, at the root, whose Jacobian is never read.
    assert result.integrations == outer + 2 * newton - 1
    assert result.info["max_abs_quadratic_residual"] < 1e-9
    # The paper's table 5 picks the shorter direction on every paper case.
    fast = shoot(Problem(paraboloid_polar, start, goal))
    assert result.length == pytest.approx(fast.length, rel=1e-7)


def test_paper_mode_reproduces_figure16_suboptimal_root(paraboloid_polar):
    start, goal = polar_point((5, 45)), polar_point((25, 270))
    wrong = shoot(Problem(paraboloid_polar, start, goal), options=PaperOptions(root="upper"))
    right = shoot(Problem(paraboloid_polar, start, goal), options=PaperOptions())
    assert wrong.converged and right.converged
    assert wrong.info["turn"] == pytest.approx(math.radians(225), abs=1e-4)
    assert right.info["turn"] == pytest.approx(math.radians(-135), abs=1e-4)
    assert wrong.length > right.length + 1.0


def test_the_options_type_chooses_the_strategy(paraboloid_polar):
    # As rockit's ocp.method(...): no mode string beside the options that must agree
    # with it (scan_points was read from the fast options in paper mode).
    problem = Problem(paraboloid_polar, (1.0, 0.0), (21.5, math.radians(45)))
    paper = shoot(problem, PaperOptions(seed=3))
    fast = shoot(problem, FastOptions(windings=(0,)))
    assert (paper.mode, fast.mode) == ("paper", "fast")
    assert paper.info["outer_iterations"] > 0 and "outer_iterations" not in fast.info
    assert paper.length == pytest.approx(fast.length, rel=1e-9)
    assert not hasattr(PaperOptions(), "scan_points")
    with pytest.raises(OptionError, match="FastOptions or PaperOptions"):
        shoot(problem, "paper")


def test_paper_mode_is_deterministic_with_seed(paraboloid_polar):
    start, goal = polar_point((1, 0)), polar_point((21.5, 45))
    a = shoot(Problem(paraboloid_polar, start, goal), options=PaperOptions(seed=7))
    b = shoot(Problem(paraboloid_polar, start, goal), options=PaperOptions(seed=7))
    assert a.history == b.history and a.length == b.length


def test_paper_mode_random_restarts_are_seeded(paraboloid_polar):
    # With only 20 bracketing steps from gamma = 0 the bracket (|miss| < zeta) is never
    # reached; the restarts gamma ~ U(0, 1) delta must find it.
    start, goal = polar_point((1, 0)), polar_point((21.5, 45))
    opts = dict(M=20, delta=0.3, max_restarts=40)
    runs = [shoot(Problem(paraboloid_polar, start, goal), PaperOptions(seed=seed, **opts))
            for seed in (1, 1, 2)]
    assert all(r.converged for r in runs)
    assert runs[0].history == runs[1].history
    assert runs[0].history != runs[2].history
    assert any(math.isnan(lam) for lam, _ in runs[0].history)     # a restart is recorded
    assert runs[0].info["outer_iterations"] > 20
    stuck = shoot(Problem(paraboloid_polar, start, goal),
                  PaperOptions(M=20, delta=0.01, max_restarts=2))
    assert not stuck.converged and "no extremal" in stuck.message


def test_sensitivities_in_a_second_pass_leave_the_path_exact(paraboloid_bspline_polar):
    # The variational equations run at their own, looser tolerance: the path must be the
    # one the path's tolerance gives, and d q / d lambda0 within that looser tolerance of
    # the sensitivities held to the path's tolerance.
    problem = Problem(paraboloid_bspline_polar, polar_point((1, 0)), polar_point((21.5, 45)))
    tight = IntegratorOptions(sensitivity_tol=IntegratorOptions().reltol)
    plain = ExtremalIntegrator(paraboloid_bspline_polar, IntegratorOptions()).run(problem, -0.5)
    loose = ExtremalIntegrator(paraboloid_bspline_polar, IntegratorOptions()).run(
        problem, -0.5, sensitivity=True)
    exact = ExtremalIntegrator(paraboloid_bspline_polar, tight).run(problem, -0.5,
                                                                    sensitivity=True)
    assert np.array_equal(loose.q, plain.q) and np.array_equal(loose.length, plain.length)
    scale = np.max(np.abs(exact.dq_dlam0))
    assert 0 < np.max(np.abs(loose.dq_dlam0 - exact.dq_dlam0)) / scale <= 1e-6


def test_an_extremal_the_path_pass_rejects_gets_no_sensitivity_pass():
    """With sensitivities an extremal is integrated in two passes, the path's first: one
    that fails there (CVODES' step limit by the horseshoe's ridge) or leaves the band is
    not integrated again with its sensitivity, whose pass takes longer to fail."""
    form = Formulation(scenario_terrain("horseshoe"), PolarChart())
    problem = Problem(form, (1.0, 0.0), (21.5, math.radians(135)))
    integ = ExtremalIntegrator(form, IntegratorOptions())
    passes = recorded_passes(integ)
    failed = integ.run(problem, 0.2375, sensitivity=True)
    assert not failed.feasible and passes == [False]
    passes.clear()
    found = integ.run(problem, 0.2198, sensitivity=True)
    assert found.feasible and passes == [False, True] and found.dq_dlam0 is not None


def test_a_plain_start_is_not_integrated_again_for_its_sensitivity():
    """A predictor's extremal, integrated plainly first, is handed to the sensitivity run,
    which makes only the sensitivity pass: the same trajectory as both passes, one
    integration fewer. An infeasible or another costate's path is not taken."""
    form = Formulation(scenario_terrain("horseshoe"), PolarChart())
    problem = Problem(form, (1.0, 0.0), (21.5, math.radians(135)))
    integ = ExtremalIntegrator(form, IntegratorOptions())
    plain = integ.run(problem, 0.2198)
    both = integ.run(problem, 0.2198, sensitivity=True)
    passes = recorded_passes(integ)
    counted = integ.integrations
    handed = integ.run(problem, 0.2198, sensitivity=True, path=plain)
    assert passes == [True] and integ.integrations == counted + 1
    for a, b in ((handed.q, both.q), (handed.lam, both.lam), (handed.length, both.length),
                 (handed.dq_dlam0, both.dq_dlam0)):
        assert np.array_equal(a, b)
    passes.clear()
    integ.run(problem, 0.2199, sensitivity=True, path=plain)
    failed = integ.run(problem, 0.2375)
    integ.run(problem, 0.2375, sensitivity=True, path=failed)
    assert passes == [False, True, False, False]


def test_newton_that_crawls_toward_costates_it_cannot_integrate_stops(monkeypatch):
    """Horseshoe (1, 0) -> (21.5, 105 deg): the other winding's extremals from the straight
    line end short of its target where they can no longer be integrated, and each Newton
    step, pointing past the last costate it could not integrate, was cut shorter (120
    integrations). Once two steps in a row were cut to a quarter without halving the miss,
    Newton says it crawls; the answer is the unconstrained geodesic's. (The default prunes
    that winding by its crossing bound, planner.problem.Problem.crossing_bound: here it is
    solved all the same.)"""
    from planner.geodesic import plan_geodesic
    monkeypatch.setattr("planner.shooting.pruned", lambda *args: "")
    terrain, chart = scenario_terrain("horseshoe"), PolarChart()
    result = plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, math.radians(105)))
    geodesic = plan_geodesic(terrain, *(tuple(float(v) for v in chart.to_world(*p))
                                        for p in ((1.0, 0.0), (21.5, math.radians(105)))))
    assert result.converged and result.length == pytest.approx(geodesic.length, rel=1e-10)
    crawled = [e for e in result.extremals if e.message.startswith("Newton crawls toward")]
    assert len(crawled) == 1 and crawled[0].integrations <= 30


def test_newton_whose_root_cannot_be_integrated_hands_over_to_the_collocation():
    """A random DEM pair whose shortest path nearly touches the polar chart's band edge
    (margin 3e-5): the extremals within 1e-9 of the root's costate either fail to integrate
    at the path's tolerance or scatter their end angles by 1e-5, and Newton's steps there
    were cut for 21 iterations (171 integrations), then from each of the collocation
    ladder's three later costates for 36 to 40 more: 296 integrations, 7 s, before the
    collocation's certified path. Three cut steps inside the region of quadratic
    convergence now end Newton, and the ladder is solved on without it."""
    from planner.geodesic import plan_geodesic
    terrain = random_dem(88, 2.5, 25.0)
    start, goal = (35.85, 32.61), (40.05, 54.87)
    result = plan(terrain, start, goal)
    assert result.converged and result.extremals[0].start_source == "collocation"
    assert result.integrations <= 60
    geodesic = plan_geodesic(terrain, start, goal)
    assert result.length == pytest.approx(geodesic.length, rel=1e-10)


def test_a_root_located_to_the_integrations_noise_is_not_sought_again_from_the_ladder():
    """A random DEM pair whose end angle Newton from the Ritz start located to 4.9e-9 rad,
    the integration's noise at its finest tolerance: Newton from the collocation ladder's
    two later costates of the same extremal had wandered off to stall at misses of 0.055
    and 0.12 rad (74 integrations, 4.6 s of 7.3) before the ladder's certified path."""
    result = plan(random_dem(5, 3.0, 20.0), (17.060594192072212, 33.43525695864838),
                  (57.20473277579095, 49.3773255881988))
    assert result.converged and result.extremals[0].start_source == "collocation"
    assert result.integrations <= 12


def test_a_start_outside_the_band_is_no_hit_on_a_winding_of_no_turn():
    # (1, 0) -> (21, 0): winding 0 asks for no turn, and an extremal stopped at its first
    # point "ends" exactly there. Newton once took a direct solver's costate outside the
    # band for a hit, and certified an all-NaN path ("max |dH/du| = nan"). On the
    # horseshoe, whose metric depends on theta, the grid start asks the direct solver.
    form = Formulation(scenario_terrain("horseshoe"), PolarChart())
    problem = Problem(form, (1.0, 0.0), (21.0, 0.0))

    def outside(problem, turn, informed, time_limit):
        yield DirectStart("stub", 10.0, "a costate outside the band (sqrt(A) = 1)")

    result = shoot(problem, FastOptions(windings=(0,)), direct=outside)
    assert result.info["warm_start"] == "stub"
    assert result.converged, result.message                 # from the grid path's slope
    assert all("nan" not in e.message for e in result.extremals)
    assert len(result.extremals) == 1


def test_a_start_found_elsewhere_skips_the_grid_start(paraboloid_polar):
    # The global search shoots from each bent guess's costate with the grid graph's path
    # given only for its length: the grid start (collocation, slope, Newton) once ran again
    # for every bent guess, on the winding the first shoot had already solved.
    from planner.lattice import informed_start
    problem = Problem(paraboloid_polar, polar_point((1, 0)), polar_point((21.5, 45)))
    grid = informed_start(problem)
    bent = FastOptions(windings=(-1,), initial_costate=0.3, initial_source="bent",
                       informed=False, scan=False, value_gradient=False, warm_start=False)
    result = shoot(problem, bent, informed=grid)
    assert [round(math.degrees(e.turn)) for e in result.extremals] == [-315]
    assert result.info["grid_length"] == grid.length


def test_a_start_found_elsewhere_is_integrated_once(paraboloid_polar, monkeypatch):
    """The costate a bent guess's Ritz solution (or a collocation) gives is the one Newton
    starts from: it is integrated with its sensitivity at once, never plainly first (one
    integration in six of a bent guess's shooting had been that)."""
    from planner.shooting import ShootingRun
    runs = []
    run = ShootingRun.run

    def recording(self, lam0, sensitivity=True, **kwargs):
        runs.append((lam0, sensitivity))
        return run(self, lam0, sensitivity, **kwargs)

    monkeypatch.setattr(ShootingRun, "run", recording)
    problem = Problem(paraboloid_polar, polar_point((1, 0)), polar_point((21.5, 45)))
    given = FastOptions(windings=(0,), initial_costate=0.3, initial_source="bent",
                        informed=False, scan=False, value_gradient=False, warm_start=False)
    result = shoot(problem, given)
    assert result.converged and runs[0] == (0.3, True)
    assert all(sensitivity for _, sensitivity in runs)


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_default_plan_on_a_rough_dem_warns_of_nothing():
    # The Clairaut predictor's straight line can leave the band on a rough DEM: its NaN
    # had come with a numpy RuntimeWarning on stderr (the predictor is then not tried).
    terrain = random_dem(5, 2.0, 20.0)
    result = plan(terrain, (8.5, 31.97), (53.67, 41.21))
    assert result.converged or math.isnan(result.length)    # a failure carries no length
