"""The Ritz method (planner.ritz): against Clairaut's exact geodesic, its derivatives
against differences of its own length and its end slope against CVODES' sensitivities,
and as the default's warm start, its chord steps included."""

import math
from functools import partial

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline

from planner import ritz
from planner.api import plan
from planner.charts import PolarChart, auto_pole
from planner.clairaut import geodesic
from planner.collocation import collocate, direct_starts
from planner.integrator import integrator_for
from planner.lattice import informed_start
from planner.problem import BINDING_MARGIN, Formulation, Problem
from planner.result import DirectStart
from planner.scenarios import scenario_terrain
from planner.shooting import FastOptions, shoot
from planner.terrain import paraboloid


def _straight(problem: Problem, q_goal: float) -> tuple[np.ndarray, np.ndarray]:
    (s0, q0), (s1, _) = problem.forward
    s = np.linspace(s0, s1, 50)
    return s, q0 + (q_goal - q0) * (s - s0) / (s1 - s0)


def test_the_ritz_solution_converges_to_clairauts_geodesic():
    # On the paraboloid the costate is Clairaut's constant -c and the length is exact.
    turn = math.radians(45)
    problem = Problem(Formulation(paraboloid(), PolarChart()), (1.0, 0.0), (21.5, turn))
    exact = geodesic(lambda r: 2 * r, 1.0, 21.5, turn)
    errors = []
    for elements in (50, 100):
        found = ritz.solve(problem, turn, *_straight(problem, turn), elements=elements)
        assert found.converged, found.message
        errors.append((abs(found.lambda0 + exact.c),
                       abs(found.length - exact.length) / exact.length))
    (lam50, len50), (lam100, len100) = errors
    assert lam100 < 1e-8 and len100 < 1e-11
    # Fourth order at least (measured: about h^5 in both).
    assert lam50 / lam100 > 16 and len50 / len100 > 16


def test_the_newton_derivatives_are_those_of_the_discrete_length():
    # The banded gradient and Hessian assembled from CasADi's derivatives of L, against
    # central differences of J itself (only here, to check the assembly: the method
    # never differences anything).
    problem = Problem(Formulation(scenario_terrain("horseshoe"), PolarChart()), (1.0, 0.0),
                      (21.5, math.pi / 4))
    functional = ritz.RitzFunctional(problem, math.pi / 4, elements=6)
    rng = np.random.default_rng(3)
    x = rng.normal(0.3, 0.2, 12)
    at = functional.derivatives(x)
    grad, band = at.gradient, at.band
    hessian = np.zeros((12, 12))
    for k in range(4):                              # upper band: band[3 + i - j, j]
        for j in range(3 - k, 12):
            hessian[j - 3 + k, j] = hessian[j, j - 3 + k] = band[k, j]
    h = 1e-6
    for i in range(12):
        e = np.zeros(12)
        e[i] = h
        diff = (functional.length(x + e) - functional.length(x - e)) / (2 * h)
        assert grad[i] == pytest.approx(diff, rel=1e-6, abs=1e-8)
        column = (functional.derivatives(x + e).gradient
                  - functional.derivatives(x - e).gradient) / (2 * h)
        np.testing.assert_allclose(hessian[:, i], column, rtol=1e-5, atol=1e-6)
    assert np.count_nonzero(np.triu(hessian, 4)) == 0           # a band of 3


def test_the_default_starts_newton_from_the_ritz_costate():
    terrain = scenario_terrain("horseshoe")
    result = plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, math.pi / 4))
    assert result.converged, result.message
    assert result.info["warm_start"] == "ritz" and result.info["start_source"] == "ritz"
    direct = collocate(Problem(Formulation(terrain, PolarChart()), (1.0, 0.0),
                               (21.5, math.pi / 4)))
    assert direct.converged
    assert result.length == pytest.approx(direct.length, rel=1e-9)


def test_a_ritz_costate_on_the_band_edge_is_solved_again_with_elements_split_there(
        monkeypatch):
    # Forbidden's variant: the shortest path leaves the start nearly tangent to the
    # circle r = 5. The costate of uniform elements lies just outside the band there; with
    # the elements about the start split, inside it and within 1e-4 of the extremal's.
    terrain = scenario_terrain("forbidden")
    start, goal = (5.0, math.radians(45)), (31.0, math.radians(100))
    problem = Problem(Formulation(terrain, PolarChart()), start, goal)
    grid = informed_start(problem)
    target = problem.forward[0][1] + problem.snapped_turn(grid.turn)
    uniform = ritz.solve(problem, target, grid.s, grid.q)
    assert uniform.band_margin(problem)[0] < BINDING_MARGIN
    assert "restriction binds" in uniform.binding(problem)
    refined = ritz.solve(problem, target, grid.s, grid.q, refine=True)
    assert refined.converged and not refined.binding(problem)
    assert len(refined.s) > len(uniform.s)
    result = plan(terrain, chart_start=start, chart_goal=goal)
    assert result.converged, result.message
    assert result.info["warm_start"] == "ritz"
    assert refined.lambda0 == pytest.approx(result.lambda0, abs=1e-4)
    # Without the split the Ritz start is refused and the collocation's ladder takes over.
    monkeypatch.setattr(ritz, "at_the_band_edge", lambda problem, found: None)
    handed = plan(terrain, chart_start=start, chart_goal=goal)
    assert handed.converged and handed.info["warm_start"] == "collocation"
    assert handed.length == pytest.approx(result.length, rel=1e-9)
    # The result says why: the refusal's reason rides on the collocation start's message.
    assert "no Ritz start (the r-monotone restriction binds at r = " in \
        handed.info["warm_start_message"]
    assert result.info["warm_start_message"].startswith("Newton on ")

def test_a_ritz_margin_that_falls_with_every_split_is_an_optimum_on_the_band_edge():
    # A horseshoe pair from the ring ridge's flank into the ring: the geodesic arrives at
    # the goal tangent to the circle r = 16.09 about the automatic pole (it overshoots it
    # by 9e-4), so the r-monotone optimum lies on the band edge there. Uniform elements
    # keep its margin at 5.2e-3, each split about that node lowers it 10-fold and more;
    # the default said "no extremal found" after 2.3 s and 343 integrations of Newton
    # near the edge.
    terrain = scenario_terrain("horseshoe")
    start, goal = (-2.433, 5.518), (-2.417, -2.529)
    pole = auto_pole(start, goal)
    problem = Problem(Formulation(terrain, PolarChart(pole)),
                      *(tuple(float(v) for v in PolarChart(pole).to_chart(*p))
                        for p in (start, goal)))
    grid = informed_start(problem)
    target = problem.forward[0][1] + problem.snapped_turn(grid.turn)
    uniform = ritz.solve(problem, target, grid.s, grid.q)
    assert 1e-3 < uniform.band_margin(problem)[0] < 1e-2 and not uniform.binding(problem)
    refined = ritz.solve(problem, target, grid.s, grid.q, refine=True)
    assert refined.to_the_edge and refined.band_margin(problem)[0] < 1e-5
    assert "restriction binds at r = 16.094" in refined.binding(problem)
    result = plan(terrain, start, goal)
    assert not result.converged and result.status == 2
    assert "falling with every split there" in result.message
    assert result.integrations < 100
    geodesic_path = plan(terrain, start, goal, formulation="geodesic").path
    r = np.hypot(geodesic_path.x - pole[0], geodesic_path.y - pole[1])
    assert r.max() > r[-1] + 5e-4                          # not r-monotone indeed


def test_an_interior_extremal_near_the_band_edge_keeps_its_start():
    # Forbidden's pair with a least Ritz margin of 5e-3 at an interior extremal: the
    # further splits about it do not lower the margin 10-fold, and the solution split
    # once about that node (ritz.at_the_band_edge: 130 elements) starts Newton (split
    # everywhere near the edge it had taken 37 integrations, and 760 elements). This
    # extremal's terminal miss is noise of 4e-10 rad at CVODES' 1e-13, four times the
    # shooting's tolerance: where the chord from the Ritz costate stops short of it, it
    # is solved again on the integrator ten times tighter (ShootingRun.root: 9
    # integrations on an AMD EPYC from the uniform costate, 6 from the split's, where
    # Newton had then met the tolerance by chance after 17; 5 where the test was written,
    # the chord meeting it).
    terrain = scenario_terrain("forbidden")
    start, goal = (2.7647301341302457, 9.75115539169135), (12.330304879557136,
                                                           14.978341918074719)
    result = plan(terrain, start, goal)
    assert result.converged, result.message
    assert 1e-3 < result.info["min_band_margin"] < 1e-2
    assert result.info["warm_start_message"] == "Newton on 130 cubic elements, 11 iterations"
    assert result.integrations <= 10


def test_a_costate_near_the_band_edge_is_solved_again_from_its_own_cubic_split_there():
    # Horseshoe 19's path comes within a band margin of 0.04 of the edge: 100 uniform
    # elements miss the goal by 6e-4 rad. Split about that node and started from the
    # uniform solution's cubic (exact on the finer mesh), Newton takes 4 iterations more
    # (8 from the nodes' linear interpolation) and misses it by 1.5e-5: the shooting
    # takes 3 integrations, not 4.
    terrain = scenario_terrain("horseshoe")
    goal = (21.5, 3 * math.pi / 4)
    problem = Problem(Formulation(terrain, PolarChart()), (1.0, 0.0), goal)
    grid = informed_start(problem)
    uniform = ritz.solve(problem, goal[1], grid.s, grid.q)
    assert BINDING_MARGIN < uniform.band_margin(problem)[0] < ritz.NEAR_EDGE_MARGIN
    refined = ritz.solve(problem, goal[1], grid.s, grid.q, refine=True, test_edge=False)
    assert refined.converged and refined.s.size > uniform.s.size
    assert refined.iterations - uniform.iterations <= 5          # 4 measured
    integ = integrator_for(problem.formulation)
    miss = [abs(integ.run(problem, found.lambda0).q_end - goal[1])
            for found in (uniform, refined)]
    assert miss[1] < miss[0] / 10
    result = plan(terrain, chart_start=(1.0, 0.0), chart_goal=goal)
    assert result.converged and result.info["start_source"] == "ritz"
    assert result.integrations <= 3


def test_a_start_near_the_band_edge_is_tested_for_the_edge_only_if_its_chord_fails(
        monkeypatch):
    # Horseshoe 19's Ritz solution has a least band margin of 0.04, below
    # EDGE_SUSPECT_MARGIN: its chord converges, and the splits that test for an optimum on
    # the edge (9.5 ms of its 55) are not made. On the binding pair above the chord fails
    # and the test finds the edge.
    tested = []
    original = ritz.toward_the_edge
    monkeypatch.setattr("planner.ritz.toward_the_edge",
                        lambda *args, **kw: tested.append(args) or original(*args, **kw))
    terrain = scenario_terrain("horseshoe")
    goal = (21.5, 3 * math.pi / 4)
    problem = Problem(Formulation(terrain, PolarChart()), (1.0, 0.0), goal)
    grid = informed_start(problem)
    uniform = ritz.solve(problem, goal[1], grid.s, grid.q, refine=True, test_edge=False)
    assert ritz.edge_suspect(problem, uniform)
    result = plan(terrain, chart_start=(1.0, 0.0), chart_goal=goal)
    assert result.converged and result.info["start_source"] == "ritz"
    assert not tested


def test_the_ritz_end_slope_is_the_integrated_sensitivity():
    # d q_last / d lambda0 by the implicit function theorem on the discrete optimum,
    # against CVODES' variational equations along the extremal from its costate.
    problem = Problem(Formulation(scenario_terrain("horseshoe"), PolarChart()), (1.0, 0.0),
                      (21.5, math.pi / 4))
    grid = informed_start(problem)
    found = ritz.solve(problem, math.pi / 4, grid.s, grid.q)
    integrated = integrator_for(problem.formulation).run(problem, found.lambda0,
                                                         sensitivity=True)
    assert found.end_slope == pytest.approx(integrated.dq_dlam0[-1], rel=1e-5)


def test_chord_steps_from_the_ritz_slope_integrate_no_sensitivity():
    # The horseshoe's grid winding: one plain integration at the Ritz costate, one after
    # a chord step, no sensitivity pass; its other windings are pruned by their bounds.
    terrain = scenario_terrain("horseshoe")
    result = plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, math.pi / 4))
    assert result.converged and result.integrations == 2
    assert result.info["rootfinder_iterations"] == 2


def test_a_start_given_with_its_slope_takes_the_chord():
    # The global search's bent guesses hand their shootings the Ritz costate and its
    # d q_last / d lambda0: Newton takes the chord, no sensitivity pass, to the same root.
    # Horseshoe 19, whose path runs near the band edge: 7 integrations to 5 (measured).
    problem = Problem(Formulation(scenario_terrain("horseshoe"), PolarChart()), (1.0, 0.0),
                      (21.5, 3 * math.pi / 4))
    grid = informed_start(problem)
    found = ritz.solve(problem, 3 * math.pi / 4, grid.s, grid.q, elements=30)
    runs = {}
    for slope in (None, found.end_slope):
        runs[slope is None] = shoot(problem, FastOptions(
            windings=(0,), initial_costate=found.lambda0, initial_slope=slope,
            initial_source="bent", informed=False, scan=False, value_gradient=False))
    chord, newton = runs[False], runs[True]
    assert chord.converged and newton.converged
    assert chord.lambda0 == pytest.approx(newton.lambda0, abs=1e-11)
    assert chord.integrations < newton.integrations
    assert chord.info["rootfinder_iterations"] == chord.integrations


def test_a_bent_guess_is_shot_from_its_basin_solved_on_the_defaults_elements(monkeypatch):
    # haro-2's second extremal (53.05, longer than the grid-graph path): from the
    # 30-element basin's costate (3e-4 rad short) its shooting took 4 integrations of
    # that long path, from the basin solved again on 100 elements 2. (Its basin is a
    # third longer than the default's path: shot from only with the prune of basins
    # beyond BASIN_EXCESS off.)
    import planner.search
    from planner.scenarios import SCENARIOS
    from planner.search import plan_global
    monkeypatch.setattr(planner.search, "BASIN_EXCESS", math.inf)
    case = SCENARIOS["haro-2"].cases[0]
    problem = Problem(Formulation(SCENARIOS["haro-2"].build(), PolarChart()),
                      case.start_rad, case.goal_rad)
    result = plan_global(problem)
    assert result.converged and result.length == pytest.approx(40.0184691, rel=1e-8)
    bent = [e for e in result.extremals if e.message.startswith("bent guess")]
    assert len(bent) == 1 and bent[0].converged
    assert bent[0].length == pytest.approx(53.0524736, rel=1e-8)
    assert bent[0].integrations <= 2


@pytest.mark.parametrize("off", [1.1, 0.9])
def test_a_chord_from_a_slope_off_by_a_tenth_turns_secant(off):
    # The rootfinder from a costate 5e-4 rad short of the goal with d q_last / d lambda0
    # 10 % off: a chord gains only a factor 10 an iteration (8 integrations to 1e-10);
    # the secant of its last two iterates takes over after the first step.
    terrain = scenario_terrain("horseshoe")
    problem = Problem(Formulation(terrain, PolarChart()), (1.0, 0.0), (21.5, math.pi / 4))
    integ = integrator_for(problem.formulation)
    root = plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, math.pi / 4)).lambda0
    slope = integ.run(problem, root, sensitivity=True).dq_dlam0[-1]
    traj, iterates, ok = integ.solve_root(problem, root - 5e-4 / slope, math.pi / 4,
                                          tol=1e-10, max_iter=6, slope=off * slope)
    assert ok
    assert abs(iterates[1][1]) > 1e-5                    # the chord's step, 10 % short
    assert len(iterates) <= 4
    assert traj.lam0 == pytest.approx(root, abs=1e-12)


def test_a_chord_only_start_without_a_slope_starts_no_newton():
    # A chord-only start (one near the band edge, whose edge test waits for its chord)
    # has no chord without its slope: the next start is asked for, not Newton on the
    # integrated sensitivities from it (here the grid path's slope, the only other).
    terrain = scenario_terrain("horseshoe")
    problem = Problem(Formulation(terrain, PolarChart()), (1.0, 0.0), (21.5, math.pi / 4))
    reference = plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, math.pi / 4))

    def slopeless(problem, turn, informed, time_limit):
        yield DirectStart("stub", reference.lambda0, "its costate, no slope", chord_only=True)

    result = shoot(problem, FastOptions(windings=(0,)), direct=slopeless)
    assert result.converged and result.info["start_source"] == "grid"
    assert result.length == pytest.approx(reference.length, rel=1e-10)


@pytest.mark.parametrize("wrong", [10.0, -1.0])
def test_a_wrong_end_slope_costs_integrations_not_the_answer(wrong):
    # A slope ten times too large (the chord crawls) or of the wrong sign (it runs away).
    # Where the first iterate integrates no variational equations (no value check, on an
    # analytic terrain) Newton on the integrated sensitivities takes over and finds the
    # same extremal; where it does (the default), their exact slope replaces the wrong
    # one from the first step, at no cost.
    terrain = scenario_terrain("horseshoe")
    problem = Problem(Formulation(terrain, PolarChart()), (1.0, 0.0), (21.5, math.pi / 4))

    def misled(problem, turn, informed, time_limit):
        for start in direct_starts(problem, turn, informed, time_limit):
            slope = None if start.end_slope is None else start.end_slope * wrong
            yield DirectStart(start.method, start.lambda0, start.message, slope)

    unchecked = FastOptions(value_gradient=False)
    result = shoot(problem, unchecked, direct=misled)
    reference = shoot(problem, unchecked, direct=direct_starts)
    assert result.converged, result.message
    assert result.length == pytest.approx(reference.length, rel=1e-10)
    assert result.integrations > reference.integrations
    default = shoot(problem, direct=misled)
    assert default.converged and default.length == pytest.approx(reference.length, rel=1e-10)
    assert default.integrations == shoot(problem, direct=direct_starts).integrations


def test_nodes_on_the_knot_lines_restore_the_costate_on_a_bspline_dem():
    # Elements that straddle a knot line are cubics across a jump of the path's third
    # derivative: the costate is three orders less accurate than on the analytic
    # terrain until the nodes sit on the lines the path crosses.
    terrain = scenario_terrain("horseshoe:bspline")
    problem = Problem(Formulation(terrain, PolarChart()), (1.0, 0.0), (21.5, math.pi / 4))
    grid = informed_start(problem)
    target = math.pi / 4
    integ = integrator_for(problem.formulation)
    uniform = ritz.solve(problem, target, grid.s, grid.q)
    aligned = ritz.solve(problem, target, grid.s, grid.q, refine=True)
    assert uniform.converged and aligned.converged
    assert len(aligned.s) > len(uniform.s)
    miss = {name: abs(integ.run(problem, found.lambda0).q_end - target)
            for name, found in (("uniform", uniform), ("aligned", aligned))}
    assert miss["uniform"] > 1e-5 and miss["aligned"] < 1e-6
    # Every crossing of a knot line by the aligned path (its cubic Hermite, by scipy) is
    # within 2e-3 of the mean element of a node.
    tx, ty = np.unique(terrain.fit.tx)[1:-1], np.unique(terrain.fit.ty)[1:-1]
    s = np.linspace(aligned.s[0], aligned.s[-1], 200001)
    x, y = problem.chart.to_world(s, CubicHermiteSpline(aligned.s, aligned.q,
                                                        aligned.slope)(s))
    crossed = np.nonzero((np.diff(np.searchsorted(tx, x)) != 0)
                         | (np.diff(np.searchsorted(ty, y)) != 0))[0]
    assert crossed.size > 20
    gap = np.min(np.abs(s[crossed][:, None] - aligned.s[None, :]), axis=1)
    assert np.max(gap) < 2e-3 * np.mean(np.diff(aligned.s)) + (s[1] - s[0])


def test_the_dem_costs_no_more_integrations_than_the_analytic_horseshoe():
    # Issue 13's bar: horseshoe:bspline at the analytic horseshoe's integrations or fewer.
    counts = {name: plan(scenario_terrain(name), chart_start=(1.0, 0.0),
                         chart_goal=(21.5, math.pi / 4)).integrations
              for name in ("horseshoe", "horseshoe:bspline")}
    assert counts["horseshoe:bspline"] <= counts["horseshoe"]


def test_newton_stops_near_its_optimum_once_its_next_iterate_is_a_known_path():
    """From haro-2's guess bent by +0.3 rad (21 Newton iterations, wandering), told the
    converged solution is known: Newton stops once its decrement is below
    NEAR_OPTIMUM_DECREMENT of J, not converged and saying so, on the same path to
    PATH_MATCH. Told nothing is known, it converges as without ``known``."""
    from planner.certify import PATH_MATCH
    from planner.search import bent_guesses
    problem = Problem(Formulation(scenario_terrain("haro-2"), PolarChart()), (5.0, 0.0),
                      (45.0, 0.0))
    s, q = bent_guesses(problem, (0.3,))[0]
    solve = partial(ritz.solve, problem, 0.0, s, q, elements=ritz.BASIN_ELEMENTS)
    full = solve()
    assert full.converged and not full.abandoned
    asked = []

    def known(nodes, q_next):
        asked.append(q_next)
        return bool(np.max(np.abs(q_next - full.q)) < PATH_MATCH)

    stopped = solve(known=known)
    assert stopped.abandoned and not stopped.converged
    assert "known path" in stopped.message and stopped.unsound(1.0)
    assert 3 <= full.iterations - stopped.iterations and len(asked) <= 2
    # Newton's next iterate, which ``known`` was asked about, is nearer the optimum than
    # the iterate it stopped at.
    assert np.max(np.abs(asked[-1] - full.q)) < 0.1 * np.max(np.abs(stopped.q - full.q))
    never = solve(known=lambda nodes, q_next: False)
    assert never.converged and never.iterations == full.iterations
    assert never.lambda0 == full.lambda0


def test_the_last_newton_step_is_carried_through_without_evaluating_again(monkeypatch):
    # Newton's last step (decrement below LAST_STEP_DECREMENT of J) moves J and the first
    # costate by the derivatives it was computed from; evaluating them again at its end
    # (LAST_STEP_DECREMENT = 0) gives the same J and costate to rounding, one evaluation
    # of the derivatives later. Where the costate were not moved along the step it would
    # be off by the step itself (1e-8 here).
    terrain = scenario_terrain("haro-2")
    problem = Problem(Formulation(terrain, PolarChart()), (5.0, 0.0), (45.0, 0.0))
    grid = informed_start(problem)
    evaluations = []
    derivatives = ritz.RitzFunctional.derivatives
    monkeypatch.setattr(ritz.RitzFunctional, "derivatives",
                        lambda self, x: evaluations.append(1) or derivatives(self, x))

    def solved(last_step: float):
        monkeypatch.setattr(ritz, "LAST_STEP_DECREMENT", last_step)
        evaluations.clear()
        found = ritz.solve(problem, 0.0, grid.s, grid.q)
        assert found.converged, found.message
        return found, len(evaluations)

    carried, carried_evaluations = solved(ritz.LAST_STEP_DECREMENT)
    evaluated, evaluated_evaluations = solved(0.0)
    assert carried_evaluations == evaluated_evaluations - 1
    assert carried.iterations == evaluated.iterations
    assert np.array_equal(carried.q, evaluated.q)
    assert abs(carried.lambda0 - evaluated.lambda0) <= 1e-14 * abs(evaluated.lambda0)
    assert abs(carried.length - evaluated.length) <= 1e-15 * evaluated.length


def test_newton_stops_once_its_optimum_cannot_beat_a_length_and_skips_a_long_guess():
    """From haro-2's straight chart line (BASIN_ELEMENTS elements), told to beat a length
    just below its discrete optimum: Newton stops near the optimum, not converged and
    saying so, in fewer iterations; told to beat one above, it converges as without. A
    guess longer than ``longest_start`` is left after its first evaluation."""
    problem = Problem(Formulation(scenario_terrain("haro-2"), PolarChart()), (5.0, 0.0),
                      (45.0, 0.3))
    s, q = problem.chart_line(problem.turns((0,))[0])
    solve = partial(ritz.solve, problem, 0.3, s, q, elements=ritz.BASIN_ELEMENTS)
    full = solve()
    assert full.converged and not full.abandoned and full.iterations >= 3
    beaten = solve(beat=full.length * (1 - 1e-6))
    assert beaten.abandoned and not beaten.converged and "longer than" in beaten.message
    assert beaten.iterations < full.iterations and beaten.length > full.length
    kept = solve(beat=full.length * (1 + 1e-6))
    assert kept.converged and kept.length == full.length
    skipped = solve(longest_start=full.length)
    assert skipped.abandoned and skipped.iterations == 1 and "guess" in skipped.message
