"""CasADi's rootfinder in the shooting: the solution as a differentiable Function, and the
value-function check of the costate (issue 14)."""

import math
import time

import numpy as np
import pytest
from conftest import recorded_passes

from planner.charts import PolarChart
from planner.clairaut import geodesic
from planner.errors import SolverFailure
from planner.integrator import integrator_for, value_gradient_check
from planner.paper import PaperOptions
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS, scenario_terrain
from planner.shooting import shoot, solution_function
from planner.terrain import paraboloid


def _problem(terrain, start, goal):
    return Problem(Formulation(terrain, PolarChart()), (start[0], math.radians(start[1])),
                   (goal[0], math.radians(goal[1])))


@pytest.mark.parametrize("start, goal", [((1, 0), (21.5, 45)), ((5, 45), (25, 270)),
                                         ((21.5, 45), (1, 0))])
def test_the_value_gradient_at_the_goal_is_clairauts_constant(start, goal):
    problem = _problem(paraboloid(), start, goal)
    solution = solution_function(problem)
    (r0, t0), (r1, t1) = problem.start, problem.goal
    lam0, length = (float(v) for v in solution([r0, t0], [r1, t1]))
    result = shoot(problem)
    assert length == pytest.approx(result.length, rel=1e-12)
    # On z = r^2 the geodesic's Clairaut constant c = r^2 dtheta/dl (planner.clairaut's
    # quadrature, independent of the shooting); the length grows by c per radian the goal
    # moves on along the turn (issue 14: dL*/dtheta_f = c).
    lo, hi = sorted((r0, r1))
    turn = result.info["turn"] if r1 > r0 else -result.info["turn"]
    exact = geodesic(lambda r: 2 * r, lo, hi, turn)
    jac = solution.jacobian()(start=[r0, t0], goal=[r1, t1])
    d_goal = np.asarray(jac["jac_length_goal"]).ravel()
    d_start = np.asarray(jac["jac_length_start"]).ravel()
    # turn is from start to goal in the problem's order, so its sign is the side on which
    # moving the goal lengthens the path.
    assert d_goal[1] == pytest.approx(math.copysign(exact.c, turn), rel=1e-9)
    assert d_start[1] == pytest.approx(-d_goal[1], rel=1e-9)       # c is conserved
    assert lam0 == pytest.approx(float(result.path.costate[0]), abs=1e-10)


def test_the_implicit_derivative_matches_independent_solves():
    # Independent reference: two more shooting solves with the goal moved, central
    # difference of their lengths (each converged to 1e-10 in the end angle).
    problem = _problem(scenario_terrain("horseshoe"), (1, 0), (21.5, 45))
    solution = solution_function(problem)
    (r0, t0), (r1, t1) = problem.start, problem.goal
    jac = solution.jacobian()(start=[r0, t0], goal=[r1, t1])
    d_goal = np.asarray(jac["jac_length_goal"]).ravel()
    h = 1e-4
    for k, (dr, dt) in enumerate(((h, 0), (0, h))):
        ahead = shoot(Problem(problem.formulation, problem.start, (r1 + dr, t1 + dt)))
        behind = shoot(Problem(problem.formulation, problem.start, (r1 - dr, t1 - dt)))
        assert ahead.converged and behind.converged
        central = (ahead.length - behind.length) / (2 * h)
        assert d_goal[k] == pytest.approx(central, rel=1e-6, abs=1e-7)


@pytest.mark.parametrize("name, start, goal, bar", [
    ("paraboloid", (1, 0), (21.5, 90), 1e-8), ("horseshoe", (1, 0), (21.5, 45), 1e-8),
    # Solved in reverse (the goal has the smaller r): the path's ends swap.
    ("horseshoe", (21.5, 45), (1, 0), 1e-8),
    ("haro-1", (5, 0), (45, 0), 1e-8), ("haro-3", (5, 0), (45, 0), 1e-8),
    # Next to 100-high mobility walls; with reverse-mode (adjoint) derivatives this was
    # 1.2e-7 (shooting.FORWARD_DERIVATIVES).
    ("forbidden", (5, 45), (31, 100), 1e-8)])
def test_every_shooting_result_reports_its_value_gradient_check(name, start, goal, bar):
    result = shoot(_problem(scenario_terrain(name), start, goal))
    assert result.converged, result.message
    assert result.info["value_gradient_check"] <= bar
    # On the paraboloid Clairaut's predictor ends on the goal: no Newton iteration at all.
    assert result.info.get("rootfinder_iterations", 0) >= (name != "paraboloid")


@pytest.mark.parametrize("start, goal, counts", [
    ((1, 0), (21.5, 45), (95, 3)), ((1, 0), (21.5, 90), (220, 3)),
    ((1, 180), (21, 180), (1, 1)), ((5, 45), (25, 270), (669, 3))])
def test_paper_mode_counts_on_the_figures_are_those_of_the_hand_written_newton(
        start, goal, counts):
    # (bracketing steps, Newton iterations) of figures 12, 13, 14 and 16 as the
    # hand-written Newton-Raphson recorded them before the rootfinder replaced it.
    result = shoot(_problem(paraboloid(), start, goal), PaperOptions())
    assert result.converged, result.message
    outer, newton = counts
    assert (result.info["outer_iterations"], result.info["newton_iterations"]) == counts
    # A Newton iteration integrates the path and its sensitivity, but not at the root,
    # whose Jacobian is never read.
    assert result.integrations == outer + 2 * newton - 1


def test_the_rootfinder_integrates_no_sensitivity_at_the_root():
    problem = _problem(paraboloid(), (1, 0), (21.5, 45))
    integ = integrator_for(problem.formulation)
    target = problem.forward[0][1] + math.radians(45)
    exact = -geodesic(lambda r: 2 * r, 1.0, 21.5, math.radians(45)).c  # Clairaut's
    root, _, ok = integ.solve_root(problem, exact + 1e-6, target, tol=1e-10, max_iter=10)
    assert ok
    counted = integ.integrations
    again, records, ok = integ.solve_root(problem, root.lam0, target, tol=1e-10, max_iter=10)
    assert ok and len(records) == 1 and again.lam0 == root.lam0
    assert integ.integrations - counted == 1        # the residual only


def test_paper_mode_newton_is_the_rootfinder():
    problem = _problem(paraboloid(), (1, 0), (21.5, 45))
    result = shoot(problem, options=PaperOptions())
    assert result.converged, result.message
    assert result.info["rootfinder_iterations"] >= 1
    assert result.info["newton_iterations"] == result.info["rootfinder_iterations"]
    assert result.info["value_gradient_check"] <= 1e-8


def test_a_winding_without_an_extremal_has_no_solution_function():
    problem = _problem(scenario_terrain("horseshoe"), (1, 0), (21.5, 45))
    with pytest.raises(SolverFailure, match="winding 1"):
        solution_function(problem, winding=1)


@pytest.mark.parametrize("name, start, goal", [("horseshoe", (1, 0), (21.5, 45)),
                                               ("haro-1", (5, 0), (45, 0))])
def test_collocation_costates_pass_the_value_gradient_check(name, start, goal):
    from planner.api import plan
    result = plan(scenario_terrain(name), chart_start=(start[0], math.radians(start[1])),
                  chart_goal=(goal[0], math.radians(goal[1])), method="collocation")
    assert result.converged, result.message
    assert result.info["value_gradient_check"] <= 1e-6


def test_newton_steps_outside_the_band_leave_stdout_clean():
    # Paper mode's rootfinder steps beyond the band on this case; CasADi would print the
    # inputs of every nested Function if the integration were attempted there.
    import json
    import subprocess
    import sys
    run = subprocess.run([sys.executable, "-m", "planner.cli", "plan", "--terrain",
                          "paraboloid", "--start", "1,0", "--goal", "21.5,300", "--mode",
                          "paper", "--json", "-"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    data = json.loads(run.stdout)
    assert data["converged"] and data["rootfinder_iterations"] >= 1
    assert "Input 0" not in run.stdout + run.stderr


def test_the_costate_curve_agrees_with_point_solves_and_says_where_it_ends():
    from planner.scenarios import horseshoe
    from planner.sensitivity import costate_curve
    from planner.shooting import FastOptions
    terrain, goal = horseshoe(), (33.0, math.pi)
    r_s = np.linspace(1.0, 6.5, 20)
    curve = costate_curve(terrain, [(r, 0.0) for r in r_s], goal)
    assert curve.status == ["solved"] * 20 and curve.end == ""
    form = Formulation(terrain, PolarChart())
    first = Problem(form, (1.0, 0.0), goal)
    winding = first.winding_of(shoot(first).info["turn"])
    for r, lam in zip(r_s, curve.lambda0, strict=True):
        point = shoot(Problem(form, (float(r), 0.0), goal),
                      options=FastOptions(windings=(winding,), informed=False))
        assert point.converged, point.message
        assert lam == pytest.approx(point.lambda0, abs=1e-9)
    # Past r_s ~ 6.67 the extremal turns tangent to a circle about the pole: the curve
    # ends there and says so, instead of dropping the starts.
    longer = costate_curve(terrain, [(r, 0.0) for r in (6.0, 7.0, 8.0)], goal)
    assert longer.status == ["solved", "binding", "binding"]
    assert "binds at r_s = 6.6" in longer.end
    assert np.all(np.isnan(longer.lambda0[1:]))


def test_sweep_curve_cli_writes_the_json_contract(capsys):
    import json

    from planner.cli import main
    assert main(["sweep", "--terrain", "horseshoe", "--curve", "--start-ray", "1:3:3,0",
                 "--goal", "33,180", "--json", "-"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"r_s", "lambda0", "length", "dlambda_dr_s", "band_margin", "status"} <= set(data)
    assert data["status"] == ["solved"] * 3 and len(data["lambda0"]) == 3
    assert data["lambda0"][0] == pytest.approx(-0.2061090767, abs=1e-9)     # winding 0: +180 deg
    assert main(["sweep", "--terrain", "horseshoe", "--curve", "--start-ray", "1:3",
                 "--goal", "33,180"]) == 2


def test_the_value_function_check_on_a_dem_whose_path_takes_many_steps():
    # A 161^2 fit of a terrain no case was tuned on: its extremal takes more CVODES steps
    # than max_num_steps allows between two output points, and the check's integration
    # must stop at the path's own output points (to the last point alone it ran out of
    # steps and the check was missing).
    import casadi as ca

    from planner import plan
    from planner.terrain import from_function, sample, sampled_terrain

    def f(x, y):
        return (3 * ca.exp(-((x - 2) ** 2 + (y + 1) ** 2) / 4)
                + 1.5 * ca.cos(0.4 * x) * ca.sin(0.3 * y) + 0.02 * x * y
                + 2 / (1 + ((x + 6) ** 2 + (y - 5) ** 2) / 3))

    analytic = from_function(f, (-15, 15, -15, 15), name="untuned")
    axis = np.linspace(-15, 15, 161)
    dem = sampled_terrain(axis, axis, sample(analytic, axis, axis), knot_spacing=1)
    result = plan(dem, (-11.0, -9.0), (10.0, 12.0))
    assert result.converged, result.message
    assert result.info["value_gradient_check"] <= 1e-8
def test_inside_the_integrations_noise_the_rootfinder_keeps_its_slope():
    """Within NOISE_BAND of tol the terminal miss is the integration's noise (held here to
    a loose 1e-7 so that the horseshoe shows it), and Newton meets tol by chance: the
    slope of the first iterate there is taken at the later ones, which need no
    sensitivity pass (36 iterations of a horseshoe DEM winding had each made one)."""
    from planner.integrator import NOISE_BAND, ExtremalIntegrator, IntegratorOptions
    problem = _problem(scenario_terrain("horseshoe"), (1, 0), (21.5, 135))
    loose = IntegratorOptions(abstol=1e-7, reltol=1e-7, sensitivity_tol=1e-7)
    integ = ExtremalIntegrator(problem.formulation, loose)
    passes = recorded_passes(integ)
    tol = 1e-9
    _, records, ok = integ.solve_root(problem, -0.19, problem.forward[0][1] + math.radians(135),
                                      tol=tol, max_iter=12)
    misses = np.abs([miss for _, miss in records])
    in_noise = np.count_nonzero((misses > tol) & (misses <= NOISE_BAND * tol))
    assert ok and in_noise >= 2
    assert passes.count(True) == np.count_nonzero(misses > NOISE_BAND * tol) + 1


def test_the_last_rootfinder_iterate_carries_the_value_checks_derivatives(monkeypatch):
    """Fast mode's rootfinder integrates the variational equations with the path at an
    iterate after one within FINAL_ITERATE_MISS tolerances: their end values are the
    value-function check's own derivatives, which the check of the returned path then
    takes without integrating."""
    from planner import plan
    from planner.integrator import FINAL_ITERATE_MISS, ExtremalIntegrator, flow_parameters
    terrain = scenario_terrain("horseshoe")
    problem = _problem(terrain, (1, 0), (21.5, 45))
    integ = integrator_for(problem.formulation)
    target = problem.forward[0][1] + math.radians(45)
    reference = shoot(problem)
    assert reference.converged, reference.message
    # From 1e-9 off the root: the first iterate misses by more than the tolerance and by
    # less than FINAL_ITERATE_MISS of it, the second carries the variational states.
    root, records, ok = integ.solve_root(problem, reference.lambda0 * (1 + 1e-9), target,
                                         tol=1e-10, max_iter=6, variational=True)
    assert ok and len(records) == 2 and 1e-10 < abs(records[0][1]) <= FINAL_ITERATE_MISS * 1e-10
    assert root.end_sensitivities is not None and root.end_sensitivities.shape == (3, 2)
    own = integ.end_derivatives(problem)(problem.forward[0][1], root.lam0,
                                         flow_parameters(problem))
    np.testing.assert_allclose(root.end_sensitivities, np.asarray(own), rtol=1e-8)
    # A plan whose Newton ends on such an iterate: no check integration of its own.
    calls = []
    derivatives = ExtremalIntegrator.end_derivatives
    monkeypatch.setattr(ExtremalIntegrator, "end_derivatives",
                        lambda self, p: calls.append(p) or derivatives(self, p))
    result = plan(terrain, chart_start=problem.start, chart_goal=problem.goal)
    assert result.converged and result.info["rootfinder_iterations"] >= 2
    assert result.info["value_gradient_check"] <= 1e-8 and not calls


def _variational_iterates(monkeypatch):
    """Record, per rootfinder evaluation, whether it integrated the variational equations."""
    from planner.integrator import ExtremalIntegrator
    flags = []
    function = ExtremalIntegrator.function

    def recording(self, *args, **kwargs):
        flags.append(bool(kwargs.get("variational")))
        return function(self, *args, **kwargs)
    monkeypatch.setattr(ExtremalIntegrator, "function", recording)
    return flags


def test_a_run_without_the_value_check_integrates_no_variational_equations_but_on_a_fit(
        monkeypatch):
    """The variational states serve the value-function check and, on a B-spline fit, the
    knot crossings their error test resolves: a shooting that reports no check (the
    global search's bent guesses) integrates none on an analytic terrain, and still does
    on the horseshoe's DEM; the same answer either way."""
    from planner.collocation import direct_starts
    from planner.shooting import FastOptions
    variational = _variational_iterates(monkeypatch)
    for spec, expected in (("horseshoe", False), ("horseshoe:bspline", True)):
        problem = _problem(scenario_terrain(spec), (1, 0), (21.5, 45))
        checked = shoot(problem, direct=direct_starts)            # as planner.plan
        assert checked.converged and any(variational), spec
        variational.clear()
        unchecked = shoot(problem, FastOptions(value_gradient=False), direct=direct_starts)
        assert unchecked.converged and any(variational) == expected, spec
        assert unchecked.length == pytest.approx(checked.length, rel=1e-10)
        variational.clear()


def test_an_iterate_the_last_step_contracts_to_the_root_carries_the_derivatives(monkeypatch):
    """The expected last iterate is also the one after a step whose contraction (the ratio
    of its miss to the one before) brings the next miss within FINAL_ITERATE_MISS
    tolerances: on forbidden's variant, from 6e-4 off the goal with a chord 0.5 % off the
    slope (the Ritz start's, before the first iterate carried them), the misses are 6e-4,
    then 3e-6, more than that from the goal, and the third iterate, the root, integrates
    the variational equations with the path; the first two do not."""
    from planner import plan
    from planner.integrator import FINAL_ITERATE_MISS
    scenario = SCENARIOS["forbidden"]
    case = next(c for c in scenario.cases if "variant" in c.figure)
    terrain = scenario.build()
    reference = plan(terrain, chart_start=case.start_rad, chart_goal=case.goal_rad)
    problem = Problem(Formulation(terrain, PolarChart()), case.start_rad, case.goal_rad)
    integ = integrator_for(problem.formulation)
    slope = float(integ.run_variational(problem, reference.lambda0).end_sensitivities[0, 1])
    target = problem.forward[0][1] + reference.info["turn"]
    flags = _variational_iterates(monkeypatch)
    root, records, ok = integ.solve_root(problem, reference.lambda0 - 6e-4 / slope, target,
                                         tol=1e-10, max_iter=6, slope=1.005 * slope,
                                         variational=True)
    misses = [abs(miss) for _, miss in records]
    assert ok and len(misses) == 3 and misses[1] > FINAL_ITERATE_MISS * 1e-10
    assert misses[1] * misses[1] / misses[0] <= FINAL_ITERATE_MISS * 1e-10
    assert flags == [False, False, True] and root.end_sensitivities is not None


def test_a_direct_starts_costate_is_integrated_with_its_variational_equations(monkeypatch):
    """A direct solution's costate is expected to be the root: its first iterate carries
    the variational equations, the value-function check's derivatives where it hits (haro-2:
    one integration, no check integration of its own) and an exact Newton step where it
    misses; after a miss within EXACT_STEP_MISS the exact step's iterate carries them too
    (horseshoe 19 misses by 1.5e-5, then hits: two integrations, where the chord from the
    Ritz slope had taken three)."""
    from planner import plan
    from planner.integrator import EXACT_STEP_MISS, ExtremalIntegrator
    calls = []
    derivatives = ExtremalIntegrator.end_derivatives
    monkeypatch.setattr(ExtremalIntegrator, "end_derivatives",
                        lambda self, p: calls.append(p) or derivatives(self, p))
    flags = _variational_iterates(monkeypatch)
    for name, figure, iterates in (("haro-2", "22/23", 1), ("horseshoe", "19", 2)):
        case = next(c for c in SCENARIOS[name].cases if c.figure == figure)
        flags.clear()
        result = plan(SCENARIOS[name].build(), chart_start=case.start_rad,
                      chart_goal=case.goal_rad)
        assert result.converged and result.info["start_source"] == "ritz", name
        misses = [abs(miss) for _, miss in result.history]
        assert len(misses) == iterates == result.integrations, name
        assert flags == [True] * iterates, name
        assert all(1e-10 < m <= EXACT_STEP_MISS for m in misses[:-1]), name
        assert result.info["value_gradient_check"] <= 1e-8 and not calls, name


def test_under_a_time_limit_an_iterate_integrates_them_only_when_they_fit(monkeypatch):
    """An iterate integrates the variational equations (up to VARIATIONAL_INTEGRATIONS
    plain integrations' time) only when the time left covers as much: with less, the
    expected root is integrated plainly, and still before the limit."""
    from planner.integrator import VARIATIONAL_INTEGRATIONS
    terrain = scenario_terrain("horseshoe")
    problem = _problem(terrain, (1, 0), (21.5, 45))
    integ = integrator_for(problem.formulation)
    reference = shoot(problem)
    integ.run(problem, reference.lambda0)              # times a plain integration
    target = problem.forward[0][1] + reference.info["turn"]
    flags = _variational_iterates(monkeypatch)
    for room, expected in ((math.inf, [True]), (0.5 * VARIATIONAL_INTEGRATIONS, [False])):
        flags.clear()
        deadline = time.perf_counter() + room * integ.integration_s
        root, records, ok = integ.solve_root(problem, reference.lambda0, target, tol=1e-10,
                                             max_iter=6, variational=True,
                                             expected_root=True, deadline=deadline)
        assert ok and len(records) == 1 and flags == expected, room
        assert (root.end_sensitivities is not None) == expected[0]


def test_the_global_search_keeps_the_defaults_value_check(monkeypatch):
    """The global search's first shooting is the default's, value-function check included
    (free where the rootfinder's last iterate carried its derivatives): a winner found
    there is not checked again."""
    from planner import plan
    from planner.integrator import ExtremalIntegrator
    from planner.search import plan_global
    terrain = scenario_terrain("horseshoe")
    problem = _problem(terrain, (1, 0), (21.5, 45))
    default = plan(terrain, chart_start=problem.start, chart_goal=problem.goal)
    calls = []
    derivatives = ExtremalIntegrator.end_derivatives
    monkeypatch.setattr(ExtremalIntegrator, "end_derivatives",
                        lambda self, p: calls.append(p) or derivatives(self, p))
    result = plan_global(problem)
    assert result.converged and result.info["value_gradient_check"] <= 1e-8 and not calls
    assert result.info["value_gradient_check"] == default.info["value_gradient_check"]


def test_clairauts_extremal_carries_the_value_checks_derivatives(monkeypatch):
    """Clairaut's predictor is exact on a surface of revolution: its extremal is integrated
    once, with its variational equations, and the value-function check of the returned
    path takes their end values without integrating; the check agrees with the one that
    integrates its own."""
    from planner import plan
    from planner.integrator import ExtremalIntegrator
    terrain = paraboloid()
    calls = []
    derivatives = ExtremalIntegrator.end_derivatives
    monkeypatch.setattr(ExtremalIntegrator, "end_derivatives",
                        lambda self, p: calls.append(p) or derivatives(self, p))
    result = plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, math.radians(45)))
    assert result.converged and result.info["start_source"] == "clairaut"
    assert result.integrations == 1 and not calls
    problem = _problem(terrain, (1, 0), (21.5, 45))
    own = value_gradient_check(problem, integrator_for(problem.formulation), result.path,
                               result.info["turn"], 1e-10, integrated=True)
    assert calls and own <= 1e-12 and result.info["value_gradient_check"] <= 1e-12


def test_newton_on_a_dem_ends_outside_the_plain_integrations_noise():
    """On the horseshoe DEM the plain integration's end angle scatters by 4e-9 rad over
    costates 1e-11 apart, 40 times the 1e-10 tolerance; the variational states' error
    test resolves the knot crossings, and the rootfinder's last iterate meets the
    tolerance (13 integrations measured; 69 when every iterate was plain)."""
    from planner import plan
    result = plan(scenario_terrain("horseshoe:bspline"), chart_start=(1.0, 0.0),
                  chart_goal=(15.0, math.pi))
    assert result.converged, result.message
    assert result.integrations <= 20 and result.info["value_gradient_check"] <= 1e-8


def test_newton_stops_where_the_integration_cannot_meet_the_tolerance(monkeypatch):
    """On a random DEM pair the end angle moves 2000 rad per unit of lambda0, and the
    integrations' noise (1e-9 to 1e-8 rad, 10x finer as well) is above the 1e-10
    tolerance: Newton from the Ritz start stops there, after its chord and the finer
    integrator's tries, instead of polishing again, and the value-function check's
    rootfinder from the collocation's costate stops within VALUE_CHECK_NEWTON_ITERATIONS
    (50 had spent 100 integrations). The collocation's own certified path is the answer,
    as it was: 74 integrations and 11.6 s before, 61 and 7.1 s now."""
    from planner import plan
    from planner.integrator import VALUE_CHECK_NEWTON_ITERATIONS, ExtremalIntegrator
    from planner.scenarios import random_dem
    iterations = []
    solve_root = ExtremalIntegrator.solve_root

    def counted(self, *args, **kwargs):
        traj, iterates, ok = solve_root(self, *args, **kwargs)
        iterations.append(len(iterates))
        return traj, iterates, ok

    monkeypatch.setattr(ExtremalIntegrator, "solve_root", counted)
    result = plan(random_dem(77, 4.0, 30.0), (52.962164908, 9.660836294),
                  (25.798263994, 58.524548772))
    assert result.converged, result.message
    assert result.info["start_source"] == "collocation"
    # The chord and the finer integrator's tries from the Ritz start, then the value
    # check's (before: safeguarded Newton's polish and its finer tries between them).
    assert len(iterations) == 3 and iterations[-1] <= VALUE_CHECK_NEWTON_ITERATIONS
