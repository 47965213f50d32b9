"""Direct collocation against Clairaut's geodesics, its order, its tunnelling guard, and the
cross-check with shooting."""

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from conftest import PAPER_CASES, polar_point

import planner
from planner import collocation
from planner.charts import PolarChart
from planner.clairaut import geodesic
from planner.collocation import (
    CollocationOptions,
    collocate,
    direct_starts,
)
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS, horseshoe, random_dem
from planner.shooting import FastOptions, shoot
from planner.terrain import from_function
from planner.verification import cross_check


@pytest.mark.parametrize("case", PAPER_CASES, ids=lambda c: f"{c[0]}->{c[1]}")
def test_collocation_matches_clairaut_and_shooting(case, paraboloid_polar):
    start, goal = (polar_point(p) for p in case)
    problem = Problem(paraboloid_polar, start, goal)
    shooting, direct, comparison = cross_check(problem)
    assert direct.converged, direct.message
    assert direct.info["intervals"] == 100 and direct.info["degree"] == 3
    ref = geodesic(lambda r: 2 * r, start[0], goal[0], direct.info["turn"])
    assert abs(direct.length - ref.length) / ref.length <= 1e-8
    colloc = direct.path.extra["collocation_point"] > 0
    assert np.max(np.abs(direct.path.costate[colloc] + ref.c)) <= 1e-6
    assert direct.max_abs_dH_du <= 1e-8
    assert shooting.converged
    assert comparison["length_rel_diff"] <= 1e-8
    assert comparison["max_abs_costate_diff"] <= 1e-6
    assert comparison["lambda0_diff"] <= 1e-6
    # The warm-started shooting needs no search: a Newton step or two from the costate.
    assert shooting.integrations <= 6


def test_costate_sign_and_scale_from_multipliers(paraboloid_polar):
    # lambda = lam_g / B_j with IPOPT's f + lam_g' g; a wrong sign or a missing 1/B_j
    # would break -c (which is not symmetric in sign here) by far more than 1e-6.
    start, goal = polar_point((5, 45)), polar_point((25, 270))
    direct = collocate(Problem(paraboloid_polar, start, goal))
    ref = geodesic(lambda r: 2 * r, 5, 25, direct.info["turn"])
    assert ref.c < -0.5
    assert direct.lambda0 == pytest.approx(-ref.c, abs=1e-6)


def hill_problem():
    terrain = from_function(
        lambda x, y: 0.1 * (x**2 + y**2) + 3 * ca.exp(-((x - 4) ** 2 + (y - 3) ** 2) / 4),
        (-30, 30, -30, 30), name="bowl_hill")
    return Problem(Formulation(terrain, PolarChart()), (2.0, 0.0), (10.0, math.radians(60)))


def test_convergence_order_at_least_2d_minus_1():
    problem = hill_problem()
    reference = shoot(problem)
    assert reference.converged
    Ns = np.array([20, 40, 80, 160])
    errors = []
    for N in Ns:
        direct = collocate(problem, CollocationOptions(intervals=int(N), windings=(0,),
                                                       max_refinements=0))
        # Unrefined coarse meshes miss the quadrature check: their length is the
        # candidate's, not a converged result's.
        errors.append(abs(direct.info["candidate_length"] - reference.length)
                      / reference.length)
    order = -np.polyfit(np.log(Ns), np.log(errors), 1)[0]
    assert order >= 2 * 3 - 1, (order, errors)
    assert errors[-1] < 1e-10


def test_radau_option(paraboloid_polar):
    start, goal = polar_point((1, 0)), polar_point((21.5, 45))
    direct = collocate(Problem(paraboloid_polar, start, goal),
                       CollocationOptions(scheme="radau", windings=(0,)))
    assert direct.converged and direct.mode == "radau"
    ref = geodesic(lambda r: 2 * r, 1, 21.5, math.radians(45))
    assert abs(direct.length - ref.length) / ref.length <= 1e-8


@pytest.fixture(scope="module")
def horseshoe_problem():
    return Problem(Formulation(horseshoe(), PolarChart()), (1.0, 0.0), (21.5, math.radians(45)))


def test_horseshoe_collocation_then_warm_started_shooting(horseshoe_problem):
    shooting, direct, comparison = cross_check(
        horseshoe_problem, collocation=CollocationOptions(windings=(0,)))
    assert direct.converged, direct.message
    assert np.max(direct.path.z) < 0.2 * 20                  # out through the opening
    assert shooting.converged and shooting.max_abs_dH_du <= 1e-8
    assert comparison["length_rel_diff"] <= 1e-7


def test_tunnelling_guard_refines_or_reports(horseshoe_problem):
    coarse = CollocationOptions(intervals=20, windings=(0,), max_refinements=0)
    flagged = collocate(horseshoe_problem, coarse)
    assert not flagged.converged and "tunnelling" in flagged.message
    assert flagged.info["quadrature_rel_error"] > 1e-8
    # The reported length is the recomputed one, not the NLP objective.
    assert flagged.length != flagged.info["nlp_objective"]
    refined = collocate(horseshoe_problem, CollocationOptions(intervals=20, windings=(0,)))
    assert refined.converged, refined.message
    assert refined.info["refinements"] >= 1 and refined.info["intervals"] > 20
    fine = shoot(horseshoe_problem, options=FastOptions(windings=(0,)))
    assert refined.length == pytest.approx(fine.length, rel=1e-8)


def test_ipopt_failure_is_not_converged(horseshoe_problem):
    # From the straight line alone: from the grid path's Ritz solution (tried where the
    # grid start fails) IPOPT meets its tolerance within the two iterations.
    result = collocate(horseshoe_problem, CollocationOptions(max_iter=2, windings=(0,),
                                                             informed=False))
    assert not result.converged
    assert result.message == "IPOPT: Maximum_Iterations_Exceeded"


def test_fast_shooting_falls_back_to_collocation(horseshoe_problem):
    # Three Newton iterations from the straight-line predictors are too few, and from
    # the costate of the warm start's coarse collocation enough.
    crippled = FastOptions(max_iter=3, scan_points=2, windings=(0,), informed=False)
    # Shooting calls no other solver by itself; the layer above hands it the collocation.
    assert not shoot(horseshoe_problem, crippled).converged
    switched_off = shoot(horseshoe_problem, replace(crippled, warm_start=False),
                         direct=direct_starts)
    assert not switched_off.converged
    helped = shoot(horseshoe_problem, options=crippled, direct=direct_starts)
    assert helped.converged and helped.info["warm_start"] == "collocation"



def test_collocation_in_metres_on_a_dem_converges():
    # Jacksboro in metres: s ~ 5e4 m, dq/ds ~ 1e-5 rad/m. Unscaled, the Hessian in dq/ds
    # reached 1e12: IPOPT took 38-72 iterations over the refinements, or stopped on
    # Search_Direction_Becomes_Too_Small on a refined mesh; scaled to the unit interval,
    # 13-20.
    from planner.charts import auto_pole
    from planner.lattice import informed_start
    from planner.scenarios import jacksboro
    a, b = (3000.0, 3000.0), (26000.0, 28000.0)
    chart = PolarChart(auto_pole(a, b))
    problem = Problem(Formulation(jacksboro(), chart), chart.to_chart(*a), chart.to_chart(*b))
    informed = informed_start(problem)
    result = collocate(problem, turns=[informed.turn], informed=informed, grid_guess=True)
    assert result.converged, result.message
    assert result.iterations <= 30


def test_a_start_that_reaches_a_certified_path_is_not_solved_again(horseshoe_problem):
    # The grid-graph and straight-line starts of the horseshoe's winding reach the same
    # extremal: the straight start stops after its first solve and says so, and the result
    # is the one the grid start certified.
    result = collocate(horseshoe_problem, CollocationOptions(windings=(0,)))
    assert result.converged, result.message
    by_source = {e.start_source: e for e in result.extremals}
    assert by_source["grid"].converged
    straight = by_source["straight"]
    assert not straight.converged and math.isnan(straight.length)
    assert "lies within 0.001 of the path the grid start certified" in straight.message
    alone = collocate(horseshoe_problem, CollocationOptions(windings=(0,), informed=False))
    assert alone.converged and alone.length == pytest.approx(result.length, rel=1e-9)
    # Where the straight start reaches another extremal (haro-1: the saddle over the top),
    # it is refined and certified on its own.
    haro = SCENARIOS["haro-1"]
    problem = Problem(Formulation(haro.build(), PolarChart()), haro.cases[0].start_rad,
                      haro.cases[0].goal_rad)
    solved = {e.start_source: e for e in collocate(problem).extremals}
    assert solved["straight"].length > 2 * solved["grid"].length
    assert "conjugate point" in solved["straight"].message


def test_the_mesh_is_refined_until_the_total_length_agrees_and_no_further():
    # Intervals above their share (1e-10 of the length over sqrt(4)) are split while the
    # totals disagree; once they agree the mesh is final, whatever single intervals say.
    from planner.transcription import split_intervals
    edges, dense = np.linspace(0, 1, 5), np.ones(4)
    over = 5e-10 * np.array([1, -1, 1, -1])                    # each above, summing to 0
    assert split_intervals(edges, dense, dense + over, 1e-10, 3) is None
    refined = split_intervals(edges, dense, dense + np.abs(over), 1e-10, 3)
    assert refined is not None and len(refined) > len(edges)
    assert set(edges) <= set(refined)


def test_errors_of_one_sign_below_every_share_still_refine_the_mesh():
    # 400 intervals, each off by 1/3 of its share (1e-10 of the length over sqrt(400)) and
    # all the same way: the total is 6.7 times the tolerance, and the square-root share
    # split none of them (on a rough DEM the geodesic's total had stalled at 1.2e-10
    # through four refinements). The largest are split until those left whole add up to
    # half the tolerance; the split ones get two pieces each.
    from planner.transcription import split_intervals
    n, tol = 400, 1e-10
    edges, dense = np.linspace(0, 1, n + 1), np.full(n, 1 / n)
    share = tol * 1.0 / math.sqrt(n)
    error = share / 3 * np.linspace(0.5, 1.5, n)            # sums to 6.7 tol, one sign
    refined = split_intervals(edges, dense, dense - error, tol, 3)
    whole = np.isin(edges[:-1], refined) & np.isin(edges[1:], refined) & ~np.isin(
        (edges[:-1] + edges[1:]) / 2, refined)
    left = np.sum(error[whole])
    assert left <= 0.5 * tol < left + error[~whole].min()   # no more split than needed
    assert np.all(error[~whole] >= error[whole].max())      # the largest were split
    assert len(refined) == len(edges) + np.count_nonzero(~whole)   # in two pieces each


def test_the_warm_start_solves_a_mesh_only_when_asked(horseshoe_problem):
    terrain = horseshoe()        # a fresh terrain: its cache holds only what is built here
    problem = Problem(Formulation(terrain, PolarChart()), horseshoe_problem.start,
                      horseshoe_problem.goal)
    turn = problem.goal[1] - problem.start[1]
    starts = direct_starts(problem, turn, None, None)
    first = next(starts)
    meshes = [key for key in terrain.built if key[0] == "collocation"]
    assert [key[2] for key in meshes] == [100]              # one NLP built and solved
    assert "on 100 intervals" in first.message
    exact = shoot(problem, FastOptions(windings=(0,))).lambda0
    assert first.lambda0 == pytest.approx(exact, rel=1e-3)  # Newton's basin, not 1e-10
    rest = list(starts)                       # the ladder, to its end
    assert rest[-1].lambda0 is None and rest[-1].message
    assert all(s.lambda0 is not None for s in rest[:-1])


def test_the_warm_start_stops_at_a_path_longer_than_the_grid_graph(horseshoe_problem):
    from planner.lattice import informed_start
    grid = informed_start(horseshoe_problem)
    # The same grid path with a length that any path between the points exceeds: the
    # collocation from it has found "another extremal", and gives no costate.
    short = replace(grid, length=0.5 * grid.length)
    turn = horseshoe_problem.snapped_turn(grid.turn)
    starts = list(direct_starts(horseshoe_problem, turn, short, None))
    assert len(starts) == 1 and starts[0].lambda0 is None
    assert "longer than the grid-graph path" in starts[0].message
    assert next(direct_starts(horseshoe_problem, turn, grid, None)).lambda0 is not None


def test_a_warm_start_that_runs_past_its_iteration_limit_is_stopped(horseshoe_problem,
                                                                   monkeypatch):
    # IPOPT's max_iter is fixed when its NLP is built, and the NLPs are shared with the
    # collocation method: the limit is the iteration callback's. On a random DEM two
    # windings without an extremal had run to IPOPT's 3000 iterations each (30 s).
    monkeypatch.setattr(collocation, "WARM_START_ITERATIONS", 3)
    turn = horseshoe_problem.goal[1] - horseshoe_problem.start[1]
    starts = list(direct_starts(horseshoe_problem, turn, None, None))
    assert len(starts) == 1 and starts[0].lambda0 is None
    assert starts[0].message == "IPOPT: stopped at the iteration limit 3"
    # The same NLP, solved again without the limit, is solved (the limit did not stick).
    monkeypatch.undo()
    assert next(direct_starts(horseshoe_problem, turn, None, None)).lambda0 is not None


def _the_geodesics_length_by_the_collocation(terrain, start, goal):
    """The default plan converges with the warm start's certified collocation as its
    answer, at the geodesic formulation's length."""
    from planner.api import plan
    result = plan(terrain, start, goal)
    assert result.converged, result.message
    assert result.info["start_source"] == "collocation"
    geodesic = plan(terrain, start, goal, formulation="geodesic")
    assert geodesic.converged, geodesic.message
    assert result.length == pytest.approx(geodesic.length, rel=1e-8)


def test_the_default_returns_the_certified_collocation_that_shooting_cannot_follow():
    # The grid graph's route runs nearly tangent to a circle about the pole: every
    # integration from near its costate leaves the band, and the shooting had failed
    # after 39 s, most of it IPOPT's on the two other windings, reporting the polar
    # restriction binding where the geodesic formulation's path is r-monotone. The warm
    # start's collocation of that route, refined and certified, is now the answer, and
    # the other windings are pruned against it.
    from planner.api import plan
    terrain = random_dem(3, 3.0, 40.0)       # relief +-15 over 64 x 64
    start, goal = (32.21, 16.62), (19.07, 46.23)
    result = plan(terrain, start, goal)
    assert result.converged, result.message
    assert result.info["start_source"] == "collocation"
    assert result.info["conjugate_point"] is None
    assert [e.start_source for e in result.extremals].count("bound") == 2
    geodesic = plan(terrain, start, goal, formulation="geodesic")
    assert geodesic.converged, geodesic.message
    assert result.length == pytest.approx(geodesic.length, rel=1e-8)


def test_the_collocation_that_shooting_cannot_follow_starts_from_the_ritz_solution():
    """On a random DEM pair every integration from near the Ritz solution's costate fails
    (CVODES runs out of steps), and the collocation from the grid-graph path reached
    another extremal of the winding, 48.716 against the Ritz solution's 48.2499: certified
    (no conjugate point, shorter than the grid path's 49.167), it had been the answer, 0.97
    % longer than the geodesic formulation's r-monotone path. From the Ritz solution the
    ladder's certified path is that one."""
    _the_geodesics_length_by_the_collocation(random_dem(59, 2.0, 10.0),
                                             (14.115478, 10.606969), (26.528030, 51.669635))




@pytest.mark.parametrize("scheme", ["legendre", "radau"])
def test_the_hessian_given_to_ipopt_is_the_lagrangians(scheme):
    """The Lagrangian's Hessian the transcription gives IPOPT (weighted 2 x 2 blocks of
    L's second derivatives) against CasADi's own Hessian of the NLP's objective, at a
    random point of the horseshoe's NLP: the constraints are linear, so the two agree
    entry by entry (upper triangles)."""
    from planner.collocation import Transcription
    problem = Problem(Formulation(SCENARIOS["horseshoe"].build(), PolarChart()), (1.0, 0.0),
                      (21.5, math.pi / 4))
    nlp = Transcription(problem, 7, CollocationOptions(degree=3, scheme=scheme))
    given, objective = (nlp.solver.get_function(n) for n in ("nlp_hess_l", "nlp_f"))
    x, p = ca.MX.sym("x", given.size1_in(0)), ca.MX.sym("p", given.size1_in(1))
    own = ca.Function("own", [x, p], [ca.triu(ca.hessian(objective(x, p), x)[0])])
    rng = np.random.default_rng(3)
    N = 7
    frac = rng.uniform(0.5, 1.5, N)
    par = np.r_[1.0, 21.5, problem.chart.params, 0.0, math.pi / 4, frac / frac.sum()]
    point = np.r_[rng.uniform(0.1, 0.7, N + 1 + 3 * N), rng.uniform(-1, 1, 3 * N)]
    ours = given(point, par, 0.7, rng.normal(size=given.size1_in(3))).full()
    reference = 0.7 * own(point, par).full()
    assert np.count_nonzero(reference) > 3 * N
    assert np.max(np.abs(ours - reference)) <= 1e-12 * np.max(np.abs(reference))


def test_an_extremal_longer_than_the_grid_path_asks_for_the_next_direct_start(discs_dem):
    # Newton from the collocation's costate reached an extremal of 45.35 where the grid
    # path is 44.04: the warm start had stopped there, the other windings were pruned
    # against it, and the default said "a shorter path exists". The ladder now goes on,
    # and its certified solution is the geodesic formulation's r-monotone path.
    from planner.api import plan
    start, goal = (11.2, 31.96), (37.68, 5.61)
    result = plan(discs_dem, start, goal)
    assert result.converged, result.message
    longer = [e for e in result.extremals if e.converged and e.length > result.length]
    assert longer and min(e.length for e in longer) > result.info["grid_length"]
    geodesic = plan(discs_dem, start, goal, formulation="geodesic")
    assert geodesic.converged, geodesic.message
    assert result.length == pytest.approx(geodesic.length, rel=1e-8)


def test_a_direct_answer_and_the_geodesic_each_refine_to_their_own_tolerance(discs_dem):
    # Both had stopped just short of 1e-10 with the refinements spent on the looser
    # tolerance before (the warm start's 1e-6, the shooting start's 1e-9): 2.2e-10 and
    # 1.05e-10. Each tolerance now has its max_refinements.
    _the_geodesics_length_by_the_collocation(discs_dem, (41.12, 19.42), (11.73, 48.13))


def test_the_collocation_takes_the_straight_lines_shorter_basin_that_ipopt_misses():
    """On a random DEM pair IPOPT certifies one extremal (34.096) from both the grid-graph
    path and the straight chart line; the Ritz method from the straight line reaches
    another basin, whose extremal is 1.2 % shorter. The collocation method solves that
    basin too and returns its path, a geodesic of that length by scipy's solve_bvp; the
    grid start's solution stays certified in ``extremals``. The default plan returns the
    same path."""
    from conftest import bvp_geodesic_length
    terrain = random_dem(314, 2.2, 18.0)
    start, goal = (30.33528910471737, 33.655518296343956), (47.485009427828395,
                                                           55.39833778222039)
    result = planner.plan(terrain, start, goal, method="collocation")
    assert result.converged and result.info["start_source"] == "straight basin"
    assert result.info["straight_line"].startswith("a path shorter than the certified one")
    grid = [e for e in result.extremals if e.start_source == "grid"]
    assert grid and grid[0].converged and grid[0].length > result.length * (1 + 1e-2)
    reference = bvp_geodesic_length(terrain, start, goal, result.path.x[::8],
                                    result.path.y[::8])
    assert result.length == pytest.approx(reference, rel=1e-9)
    # The default reaches it too: Newton's extremal from the basin misses its
    # miss-length test, and the direct solver's ladder from the basin's cubic certifies it.
    default = planner.plan(terrain, start, goal)
    assert default.converged and default.length == pytest.approx(result.length, rel=1e-10)
    assert default.info["straight_line"].startswith("a path shorter than the certified one")


def test_a_grid_start_longer_than_the_grid_path_is_solved_again_from_its_ritz_solution():
    """On a random DEM pair IPOPT from the grid-graph path's corners reaches an extremal
    longer than the grid path (58.38 against 54.94), and the lattice's other route then
    led to a certified 53.18, which the collocation method returned, where the grid
    route's own extremal, the default's, is 53.01. From the grid path's Ritz solution the
    collocation follows that route and returns the default's path (the geodesic
    formulation's too, to 1e-11; scipy's solve_bvp exceeds its mesh from it)."""
    terrain = random_dem(314, 2.2, 18.0)
    start, goal = (31.983298355440017, 11.313288504467796), (51.470647630129214,
                                                           50.13866089084057)
    result = planner.plan(terrain, start, goal, method="collocation")
    default = planner.plan(terrain, start, goal)
    assert result.converged and default.converged
    assert result.info["start_source"] == "ritz"
    assert result.length == pytest.approx(default.length, rel=1e-10)
    assert result.length < result.info["grid_length"]
    grid = [e for e in result.extremals if e.start_source == "grid"]
    assert grid and grid[0].length > result.info["grid_length"]


def test_a_failed_grid_start_is_solved_from_the_grid_paths_ritz_solution_first(monkeypatch):
    """Where the grid start's solution is not certified (made to fail its dH/du test
    here; on a random DEM pair IPOPT from the grid path's corners left the domain), the
    grid route's Ritz solution starts the winding again at once, before the other
    windings' straight starts, which its certified path then prunes (on that pair they
    had taken 40 s), and it is the answer."""
    problem = Problem(Formulation(horseshoe(), PolarChart()), (1.0, 0.0),
                      (21.5, math.radians(45)))
    honest = collocation.collocate(problem)
    real = collocation._certified

    def failing_grid(problem, job, turn, source, sol, refinements, dH_du_tol, grid_length):
        return real(problem, job, turn, source, sol, refinements,
                    0.0 if source == "grid" else dH_du_tol, grid_length)

    monkeypatch.setattr(collocation, "_certified", failing_grid)
    result = collocation.collocate(problem)
    assert result.converged and result.info["start_source"] == "ritz"
    assert result.length == pytest.approx(honest.length, rel=1e-10)
    sources = [e.start_source for e in result.extremals]
    assert sources[:2] == ["grid", "ritz"] and sources.count("bound") == 2
