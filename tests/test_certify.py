"""The one certification layer: what `converged = True` promises, checked on the cases
that broke it (issue 12) and on random narrow ridges."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad, solve_ivp
from scipy.interpolate import CubicHermiteSpline

from planner.api import plan
from planner.certify import MISS_LENGTH_TOL, WorldCurve, certify
from planner.charts import CartesianChart, PolarChart, auto_pole, make_chart
from planner.clairaut import geodesic as clairaut_geodesic
from planner.collocation import CollocationOptions, collocate
from planner.geodesic import plan_geodesic, shoot_geodesic
from planner.integrator import integrator_for
from planner.lattice import informed_start, shortest_path
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS, scenario_terrain
from planner.shooting import FastOptions, shoot
from planner.terrain import from_function, paraboloid

NO_WARM_START = FastOptions(warm_start=False)

HORSESHOE_ACROSS = ((10.6, -7.98), (-13.25, -6.56))
HORSESHOE_ACROSS_LENGTH = 23.9117606782        # geodesic, collocation and RK agree


def world_problem(terrain, start_xy, goal_xy, chart="polar"):
    chart = make_chart(chart, auto_pole(start_xy, goal_xy))
    start = tuple(float(v) for v in chart.to_chart(*start_xy))
    goal = tuple(float(v) for v in chart.to_chart(*goal_xy))
    return Problem(Formulation(terrain, chart), start, goal)


def polyline(result):
    p = result.path
    return float(np.sum(np.sqrt(np.diff(p.x) ** 2 + np.diff(p.y) ** 2 + np.diff(p.z) ** 2)))


def test_the_ridge_the_integrator_stepped_over_is_now_seen():
    problem = world_problem(scenario_terrain("horseshoe"), *HORSESHOE_ACROSS)
    result = shoot(problem)
    assert result.converged, result.message
    assert result.length == pytest.approx(HORSESHOE_ACROSS_LENGTH, abs=1e-9)
    assert result.length >= polyline(result)


def test_a_length_below_its_own_polyline_is_not_converged():
    # Without the feature-length step bound (feature_scale larger than the domain) CVODES
    # steps over the ridge from flat ground, and only the polyline check can tell.
    blind = from_function(lambda x, y: scenario_terrain("horseshoe").function(x, y),
                          (-40, 40, -40, 40), name="horseshoe_blind", feature_scale=1e3)
    problem = world_problem(blind, *HORSESHOE_ACROSS)
    result = shoot(problem, FastOptions(windings=(0,), informed=False, warm_start=False))
    straight = result.extremals[0]
    assert not straight.converged
    assert "below the 3D polyline" in straight.message
    assert not (result.converged and result.length < 23.9)


def test_a_terrain_with_a_step_is_not_converged():
    step = from_function(lambda x, y: ca.if_else(x > 10, 50, 0), (-30, 30, -30, 30),
                         name="step")
    problem = Problem(Formulation(step, CartesianChart()), (0.0, 0.0), (19.0, 3.5))
    for result in (shoot(problem), collocate(problem, CollocationOptions(windings=(0,)))):
        assert not result.converged
        assert "not smooth" in result.message and "jumps by 50" in result.message
        assert result.length is None or math.isnan(result.length)
    # The grid-graph path's surface length misses the step its chords climb, so it is no
    # real path's length: it prunes nothing (it would have pruned the only winding), and
    # no path is held to be longer than it.
    informed = informed_start(problem)
    lattice = informed.lattice
    assert lattice.surface_length < 0.5 * lattice.length and lattice.real_length is None
    assert informed.length is None and shoot(problem).info["grid_length"] is None


def test_a_kink_is_not_smooth_either():
    roof = from_function(lambda x, y: 3 * ca.fabs(x - 10), (-30, 30, -30, 30), name="roof")
    problem = Problem(Formulation(roof, CartesianChart()), (0.0, 0.0), (19.0, 3.5))
    result = shoot(problem, options=FastOptions(windings=(0,)))
    assert not result.converged and "kink" in result.message


def test_the_certificate_reports_every_figure():
    problem = world_problem(scenario_terrain("paraboloid"), (3, 4), (-10, 12))
    result = shoot(problem)
    info = result.info
    assert result.converged
    assert info["length_check_rel_diff"] < 1e-9
    assert info["polyline_length"] <= result.length
    assert info["grid_length"] >= result.length              # a real path: an upper bound
    assert info["start_source"] in ("straight", "clairaut", "grid", "collocation", "scan")
    data = result.to_dict()
    assert all("start_source" in e for e in data["extremals"])


@pytest.mark.parametrize("name,length", [("haro-1", 43.264229), ("haro-3", 47.459851)])
def test_collocation_goes_around_the_obstacles(name, length):
    case = SCENARIOS[name].cases[0]
    problem = Problem(Formulation(SCENARIOS[name].build(), PolarChart()), case.start_rad,
                      case.goal_rad)
    direct = collocate(problem)
    assert direct.converged, direct.message
    assert direct.info["conjugate_point"] is None
    assert direct.length == pytest.approx(length, abs=1e-6)
    saddles = [e for e in direct.extremals if e.conjugate_point is not None]
    assert saddles and not any(e.converged for e in saddles)
    assert direct.length == pytest.approx(shoot(problem).length, rel=1e-9)


def test_jacobi_equation_agrees_with_the_family_of_extremals():
    """The certificate's conjugate point (J'' + K J = 0 along the path alone) against the
    zero of d theta / d lambda(r_s) of the shooting's variational equations."""
    case = SCENARIOS["haro-1"].cases[0]
    problem = Problem(Formulation(SCENARIOS["haro-1"].build(), PolarChart()), case.start_rad,
                      case.goal_rad)
    # Without the grid start the straight-line predictor finds the saddle over the obstacle.
    result = shoot(problem, options=FastOptions(informed=False))
    saddle = next(e for e in result.extremals if e.conjugate_point is not None)
    traj = integrator_for(problem.formulation).run(problem, saddle.lambda0, sensitivity=True)
    S = traj.dq_dlam0
    k = int(np.nonzero(np.sign(S[2:]) == -np.sign(S[1]))[0][0]) + 2
    family = traj.s[k - 1] + (traj.s[k] - traj.s[k - 1]) * S[k - 1] / (S[k - 1] - S[k])
    assert saddle.conjugate_point == pytest.approx(family, rel=2e-3)


def test_the_hermite_on_every_piece_is_the_hermite_at_those_points():
    """The certificate's Gauss points, from the Hermite basis at the fractions of every
    piece at once, against the interpolant evaluated point by point, with left
    derivatives that differ from the right ones (a collocation's mesh points)."""
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.1, 1.0, 12))
    x, y, dx, dy, dxl, dyl = rng.normal(size=(6, t.size))
    curve = WorldCurve(t, x, y, dx, dy, dxl, dyl)
    u = np.array([0.05, 0.3, 0.5, 0.9])
    at_points = curve.at((t[:-1, None] + np.diff(t)[:, None] * u[None, :]).ravel())
    for every, one_by_one in zip(curve.on_every_piece(u), at_points, strict=True):
        assert every.shape == (t.size - 1, u.size)
        np.testing.assert_allclose(every.ravel(), one_by_one, rtol=1e-12, atol=1e-12)


def test_the_certificates_interpolant_is_scipys_cubic_hermite():
    """Every piece's Gauss points at once (a matrix product) and the interpolant at any
    point, against scipy's CubicHermiteSpline through the same samples and derivatives."""
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.1, 1.0, 40))
    x, y, dx, dy = rng.normal(size=(4, t.size))
    curve = WorldCurve(t, x, y, dx, dy)
    splines = [CubicHermiteSpline(t, v, d) for v, d in ((x, dx), (y, dy))]
    u = (np.polynomial.legendre.leggauss(8)[0] + 1) / 2
    points = t[:-1, None] + np.diff(t)[:, None] * u[None, :]
    anywhere = rng.uniform(t[0], t[-1], 100)
    for where, (px, py, pdx, pdy) in ((points, curve.on_every_piece(u)),
                                      (anywhere, curve.at(anywhere))):
        for got, (spline, order) in zip((px, py, pdx, pdy), ((splines[0], 0), (splines[1], 0),
                                                            (splines[0], 1), (splines[1], 1)),
                                        strict=True):
            assert got.shape == where.shape
            np.testing.assert_allclose(got, spline(where, order), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("samples, rel", [(401, 1e-5), (13, 5e-3)])
def test_the_conjugate_point_is_where_scipy_finds_the_jacobi_field_vanish(samples, rel):
    """On the cap z = -c (x^2 + y^2) / 2 the line y = 0 is a geodesic, and the Jacobi field
    J'' + K J = 0 from its first point vanishes again: the certificate's conjugate point
    against solve_ivp's event on the same equation in x (ds/dx = sqrt(1 + c^2 x^2)), and
    quad's arc length to it. On 13 samples the steps are long enough (|K| h^2 up to 0.29)
    for the certificate to take them by cos and sin rather than by its series."""
    c, a = 3.0, 6.0
    cap = from_function(lambda x, y: -c * (x**2 + y**2) / 2, (-10, 10, -10, 10), name="cap")

    def speed(x):
        return math.sqrt(1 + c**2 * x**2)

    def vanished(x, field):
        return field[0] if x > -a + 1e-9 else 1.0
    vanished.terminal, vanished.direction = True, -1
    jacobi = solve_ivp(lambda x, f: [f[1] * speed(x), -c**2 / speed(x) ** 3 * f[0]],
                       (-a, a), [0.0, 1.0], events=vanished, rtol=1e-12, atol=1e-14)
    reference = quad(speed, -a, jacobi.t_events[0][0], epsabs=1e-13)[0]
    t = np.linspace(-a, a, samples)
    cert = certify(cap, WorldCurve(t, t, 0 * t, 1 + 0 * t, 0 * t), 1.0)
    assert cert.conjugate_point == pytest.approx(reference, rel=rel)


def test_certify_rejects_a_claim_shorter_than_the_polyline():
    terrain = scenario_terrain("paraboloid")
    t = np.linspace(0, 1, 51)
    curve = WorldCurve(t, 1 + 4 * t, 2 * t, np.full(t.shape, 4.0), np.full(t.shape, 2.0))
    honest = certify(terrain, curve, 1.0)
    assert not honest.ok and "below the 3D polyline" in honest.message
    exact = certify(terrain, curve, honest.length)
    assert exact.ok, exact.message
    assert exact.length >= exact.polyline_length
    # Past the run's time limit nothing is checked and nothing is converged, so that the
    # limit bounds the run to the step under way (issue 15.2).
    import time

    from planner.certify import TIME_LIMIT_UNCERTIFIED
    late = certify(terrain, curve, honest.length, deadline=time.perf_counter() - 1.0)
    assert not late.ok and late.message == TIME_LIMIT_UNCERTIFIED
    # A certification that cannot be stopped starts only when what the last one on this
    # terrain cost per sample fits before the deadline: 10 s per sample does not fit in
    # 100 s; the record is the complete certification's own measurement.
    cost = terrain.cached(("certification cost",), dict)
    assert 0 < cost["per_sample_s"] < 1e-2
    cost["per_sample_s"] = 10.0
    costly = certify(terrain, curve, honest.length, deadline=time.perf_counter() + 100.0)
    assert not costly.ok and costly.message == TIME_LIMIT_UNCERTIFIED
    assert certify(terrain, curve, honest.length, deadline=time.perf_counter() + 1e4).ok
    assert cost["per_sample_s"] < 1e-2


def test_the_reversing_grid_path_is_reported_at_once():
    case = SCENARIOS["forbidden"].cases[1]
    problem = Problem(Formulation(SCENARIOS["forbidden"].build(), PolarChart()),
                      case.start_rad, case.goal_rad)
    for result in (shoot(problem), collocate(problem)):
        assert not result.converged
        assert result.info["restriction_binding"]
        assert "reverses r" in result.message and "geodesic" in result.message
        assert result.iterations == 0


def test_the_grid_path_joins_the_points_themselves():
    # On flat ground the straight segment is the shortest path. Start and goal 0.046
    # apart in x, less than half the lattice spacing, share one lattice line: the lattice
    # path ran straight in y, shorter than the segment, and the certificate said of the
    # straight extremal "longer than the grid-graph path: a shorter path exists".
    terrain = from_function(lambda x, y: 0 * x, (-20, 20, -20, 20), name="flat")
    start, goal = (8.895, 12.561), (8.849, -0.685)
    found = shortest_path(terrain, start, goal, spacing=math.dist(start, goal) / 100)
    assert (found.x[0], found.y[0], found.x[-1], found.y[-1]) == (*start, *goal)
    assert found.surface_length >= math.dist(start, goal)
    result = plan(terrain, start, goal)
    assert result.converged, result.message
    assert result.length == pytest.approx(math.dist(start, goal), rel=1e-12)
    assert "shorter path exists" not in result.message


def test_a_certified_path_longer_than_the_grid_graph_path_is_not_the_answer():
    # Another geodesic of this horseshoe pair, 29.5997, is a certified extremal but longer
    # than the grid-graph path (28.7100, a real path on the surface): converged = true had
    # been said of it, with "a shorter path exists" in the message. The geodesic's NLP had
    # found it from the smoothed grid-graph path (before its tunnelling energy NLP was
    # split); the shooting reaches it from its initial heading. From the grid-graph path
    # itself: 27.9318.
    terrain = scenario_terrain("horseshoe")
    start, goal = (-9.0, -7.5), (8.5, 9.0)
    lattice = shortest_path(terrain, start, goal, spacing=math.dist(start, goal) / 100)
    longer = shoot_geodesic(terrain, start, goal, heading=0.031065, length=29.6,
                            grid_length=lattice.surface_length)
    assert not longer.converged and longer.status == 1 and math.isnan(longer.length)
    assert longer.message.startswith("a shorter path exists: ")
    assert longer.info["longer_than_grid"]
    assert longer.info["length_check"] > 1.03 * longer.info["grid_length"]
    best = plan_geodesic(terrain, start, goal)
    assert best.converged and not best.info["longer_than_grid"]
    assert best.length < best.info["grid_length"]
    assert best.length == pytest.approx(plan(terrain, start, goal).length, rel=1e-9)


# (offset, half-width, height) in units of (x + 0.3 y) / 20: half-widths from 1/100 of the
# 40-wide domain up.
ridge = st.tuples(st.floats(-0.8, 0.8), st.floats(0.02, 0.1), st.floats(1.0, 20.0))


@settings(max_examples=4, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(ridge, min_size=1, max_size=2))
def test_no_method_claims_less_than_its_own_polyline(ridges):
    """Sums of steep narrow ridges (widths down to 1/100 of the domain) across flat ground,
    start and goal on flat ground: whatever each method returns, converged = True never
    comes with a length below its own output polyline's."""
    def f(x, y):
        z = 0
        for offset, width, height in ridges:
            z = z + height * ca.exp(-(((x + 0.3 * y) / 20 - offset) / width) ** 2)
        return z
    terrain = from_function(f, (-20, 20, -20, 20), name="ridges")
    start, goal = (-18.0, -2.0), (18.0, 3.0)
    few = CollocationOptions(intervals=30, windings=(0,), max_iter=150, informed=False)
    results = [shoot(world_problem(terrain, start, goal), NO_WARM_START),
               shoot(world_problem(terrain, start, goal, "cartesian"), NO_WARM_START),
               collocate(world_problem(terrain, start, goal), few),
               collocate(world_problem(terrain, start, goal, "cartesian"), few),
               plan_geodesic(terrain, start, goal, options=few)]
    for result in results:
        if result.converged:
            assert result.length >= polyline(result) * (1 - 1e-9), result.message
            assert result.info["length_check_rel_diff"] <= 1e-6


def _flat_monotone_minimum(r0, r1, turn, nodes):
    """The shortest r-monotone plane curve from (r0, 0) to (r1, turn), minimised directly
    over theta at r nodes: the length sum sqrt(dr^2 + r_mid^2 dtheta^2) (the midpoint rule
    for the integral of sqrt(1 + r^2 theta'^2) dr) is convex in theta; scipy's Newton-CG
    with its exact gradient and Hessian."""
    from scipy.optimize import minimize
    r = np.linspace(r0, r1, nodes)
    dr, mid = np.diff(r), 0.5 * (r[1:] + r[:-1])

    def parts(inner):
        step = np.diff(np.r_[0.0, inner, turn])
        return step, np.sqrt(dr**2 + (mid * step) ** 2)

    def length(inner):
        return parts(inner)[1].sum()

    def gradient(inner):
        step, element = parts(inner)
        g = mid**2 * step / element
        return g[:-1] - g[1:]

    def hessian_times(inner, v):
        _, element = parts(inner)
        w = (mid * dr) ** 2 / element**3          # second derivative of each element
        dv = np.diff(np.r_[0.0, v, 0.0])
        wd = w * dv
        return wd[:-1] - wd[1:]

    out = minimize(length, np.linspace(0, turn, nodes)[1:-1], jac=gradient,
                   hessp=hessian_times, method="Newton-CG",
                   options={"xtol": 1e-14, "maxiter": 2000})
    return out.fun


@pytest.mark.parametrize("turn_deg", [30, 80, 200, 400])
def test_the_winding_bound_is_the_shortest_monotone_plane_curve(turn_deg):
    flat = from_function(lambda x, y: 0 * x, (-30, 30, -30, 30), name="flat")
    problem = Problem(Formulation(flat, PolarChart()), (2.0, 0.0), (20.0, 0.0))
    turn = math.radians(turn_deg)
    bound = problem.length_bound(turn)
    coarse, fine = (_flat_monotone_minimum(2.0, 20.0, turn, n) for n in (100, 400))
    # The bound is the infimum itself (the taut string): every discrete monotone curve is
    # longer, and refining brings it closer (slowly where the string hugs r = r_min, which
    # an r grid resolves poorly).
    assert bound <= fine * (1 + 1e-9) and fine <= coarse * (1 + 1e-12)
    assert fine - bound <= 0.5 * (coarse - bound) + 1e-9 * bound
    assert fine <= bound * (1 + 5e-3)


def test_no_certified_extremal_is_shorter_than_its_winding_bound():
    terrain = scenario_terrain("paraboloid")
    for start, goal in (((1, 0), (21.5, 90)), ((5, 45), (25, 270)), ((1, 180), (21, 180))):
        problem = Problem(Formulation(terrain, PolarChart()),
                          (start[0], math.radians(start[1])), (goal[0], math.radians(goal[1])))
        result = shoot(problem, options=FastOptions(windings=(-1, 0, 1, 2)))
        certified = [e for e in result.extremals if e.converged]
        assert certified
        for e in certified:
            assert e.length >= problem.length_bound(e.turn) * (1 - 1e-12)


def test_windings_that_cannot_win_are_pruned_and_reported():
    problem = Problem(Formulation(scenario_terrain("horseshoe"), PolarChart()), (1.0, 0.0),
                      (21.5, math.radians(45)))
    for result in (shoot(problem), collocate(problem)):
        assert result.converged, result.message
        pruned = [e for e in result.extremals if e.start_source == "bound"]
        assert {round(math.degrees(e.turn)) for e in pruned} == {-315, 405}
        for e in pruned:
            assert e.integrations == 0 and not e.converged and math.isnan(e.length)
            assert e.message.startswith("pruned:")
            assert problem.length_bound(e.turn) > result.length


def test_a_real_path_that_is_not_certified_still_prunes_the_windings_it_beats():
    # Held to an impossible dH/du, no extremal of the horseshoe is certified; the grid
    # winding's is still a real path between the ends (its length checked), and the -315
    # and 405 deg windings, whose plane bounds exceed it, are not solved.
    problem = Problem(Formulation(scenario_terrain("horseshoe"), PolarChart()), (1.0, 0.0),
                      (21.5, math.radians(45)))
    for result in (shoot(problem, dH_du_tol=1e-300),
                   collocate(problem, dH_du_tol=1e-300)):
        assert not result.converged and "dH/du" in result.message
        real = next(e for e in result.extremals if math.isfinite(e.length))
        pruned = [e for e in result.extremals if e.start_source == "bound"]
        assert {round(math.degrees(e.turn)) for e in pruned} == {-315, 405}
        for e in pruned:
            assert e.integrations == 0 and "uncertified r-monotone path" in e.message
            assert f"{real.length:.9g}" in e.message
            assert problem.length_bound(e.turn) > real.length


def test_windings_that_cannot_beat_the_grid_graph_path_are_pruned_with_nothing_found():
    # The grid-graph path is a real path, and a path longer than it is no answer
    # (Certificate.as_answer): with no path of the chart's class found to prune against,
    # the -315 and 405 deg windings, whose plane bounds exceed the grid path, are still
    # not solved (the shooting's case: test_api's discs pair).
    problem = Problem(Formulation(scenario_terrain("horseshoe"), PolarChart()), (1.0, 0.0),
                      (21.5, math.radians(45)))
    informed = informed_start(problem)
    result = collocate(problem, turns=[math.radians(-315), math.radians(405)],
                       informed=informed)
    assert not result.converged and result.iterations == 0
    assert result.message.startswith("no extremal found: pruned:")
    assert "time limit" not in result.message
    assert len(result.extremals) == 2
    for e in result.extremals:
        assert e.start_source == "bound" and not e.converged
        assert f"the grid-graph path ({informed.length:.9g})" in e.message
        assert problem.length_bound(e.turn) > informed.length


def test_a_collocation_not_certified_near_the_band_edge_spares_the_windings_it_beats():
    # A paraboloid pair whose shortest path runs within 1.4e-6 of the polar chart's band
    # edge about the automatic pole: its collocation misses dH/du (1.8e-6), and the
    # geodesic formulation certifies the same path. IPOPT had then spent 3.4 s of a 4.5 s
    # plan on the +-360 deg windings, 25 % longer by their plane bounds.
    result = plan(paraboloid(), (-25.18277154503391, 39.111578924735596),
                  (24.192070909936035, -28.701729240323225))
    assert result.status == 1 and "finds an r-monotone path of 765.403" in result.message
    pruned = [e for e in result.extremals if e.start_source == "bound"]
    assert {round(math.degrees(e.turn)) for e in pruned} == {-360, 360}
    assert all("uncertified r-monotone path" in e.message for e in pruned)


@pytest.mark.parametrize("r0, r1", [(1.0, 21.5), (4.0, 25.0)])
def test_the_crossing_bound_lies_between_the_plane_bound_and_clairauts_geodesic(r0, r1):
    # On a rippled surface of revolution the shortest r-monotone path of each turn is
    # Clairaut's geodesic (an independent quadrature). Split where they cross a circle,
    # the paths' climbs no longer cancel as the ends' elevations do: the bound is tighter
    # than the plane bound and still below the geodesic.
    ripple = from_function(lambda x, y: 3 * ca.sin(ca.sqrt(x**2 + y**2) / 2),
                           (-30, 30, -30, 30), name="ripple")
    problem = Problem(Formulation(ripple, PolarChart()), (r0, 0.0), (r1, 0.0))
    for degrees in (30, 60, 90):
        turn = math.radians(degrees)
        exact = clairaut_geodesic(lambda r: 1.5 * math.cos(r / 2), r0, r1, turn).length
        crossing = problem.crossing_bound(turn, exact)
        assert problem.length_bound(turn) + 1 < crossing.length < exact
        assert r0 < crossing.circle < r1


def test_the_long_ways_round_the_horseshoe_are_pruned_where_they_cross_the_ring(
        monkeypatch):
    # Horseshoe 19 from inside the ring: the -225 and +495 deg windings must leave
    # through its opening and then turn the long way round. Their plane bounds (23.9,
    # 28.6) are below the certified 32.9; split where they cross r ~ 5.8 they are not.
    problem = Problem(Formulation(scenario_terrain("horseshoe"), PolarChart()), (1.0, 0.0),
                      (21.5, math.radians(135)))
    result = shoot(problem)
    assert result.converged and round(math.degrees(result.info["turn"])) == 135
    pruned = [e for e in result.extremals if e.start_source == "bound"]
    assert {round(math.degrees(e.turn)) for e in pruned} == {-225, 495}
    for e in pruned:
        assert e.integrations == 0 and "where it crosses r = 5.8" in e.message
        assert problem.length_bound(e.turn) < result.length
        assert problem.crossing_bound(e.turn, result.length).length > result.length
    # Solved all the same, the -225 deg winding's extremal is longer than its bound.
    monkeypatch.setattr("planner.shooting.pruned", lambda *args: "")
    unpruned = shoot(problem)
    solved = next(e for e in unpruned.extremals if round(math.degrees(e.turn)) == -225)
    assert math.isfinite(solved.length) and unpruned.integrations > result.integrations
    assert problem.crossing_bound(solved.turn, solved.length).length < solved.length
    assert unpruned.length == result.length


def test_mirror_image_paths_are_returned_the_same_way_by_every_route():
    # The horseshoe is symmetric about the x axis: to (33, 180 deg) the +180 and -180 deg
    # extremals have one length, which two routes round differently (6e-12). Every route
    # returns the winding-0 one (+180 deg, as wrap_angle maps the half turn), not the one
    # its rounding favoured; it had depended on whether a collocation started the search.
    from planner.api import plan
    from planner.certify import LENGTH_TIE, shortest
    from planner.search import plan_global
    terrain = scenario_terrain("horseshoe")
    problem = Problem(Formulation(terrain, PolarChart()), (1.0, 0.0), (33.0, math.pi))
    results = [plan(terrain, chart_start=problem.start, chart_goal=problem.goal),
               shoot(problem), plan_global(problem)]
    assert all(r.converged for r in results)
    assert [r.info["turn"] for r in results] == [math.pi] * 3
    lengths = [r.length for r in results]
    assert max(lengths) - min(lengths) < LENGTH_TIE * min(lengths)
    mirrored = {e.turn: e for e in results[1].extremals if e.converged}
    assert mirrored[math.pi].lambda0 == pytest.approx(-mirrored[-math.pi].lambda0, rel=1e-8)
    # Outside the tie, the shorter wins whatever its turn.
    assert shortest([(1.0, 3.0), (1.0 + 1e-6, 0.0)], lambda c: c[0], lambda c: c[1]) == \
        (1.0, 3.0)
    assert shortest([(1.0 + 1e-12, 3.0), (1.0, -3.0)], lambda c: c[0], lambda c: c[1]) == \
        (1.0 + 1e-12, 3.0)


def test_a_path_whose_samples_thin_out_along_it_is_certified_on_denser_ones():
    """Uniform in r, the shooting's samples of the extremal through the horseshoe DEM's
    narrow opening lie 3.6 apart in arc length where the DEM's feature length is 0.5, and
    its length check failed there (2e-5 against the interpolant's 1.5e-5); integrated
    again on 16 times the output points it passes, and the result is the geodesic."""
    terrain = scenario_terrain("horseshoe:bspline")
    result = plan(terrain, chart_start=(3.0, 0.0), chart_goal=(21.5, math.pi))
    assert result.converged, result.message
    assert result.path.x.size > 257 and result.info["length_check_rel_diff"] < 1e-7
    reference = plan_geodesic(terrain, (3.0, 0.0), (-21.5, 0.0))
    assert reference.converged
    assert result.length == pytest.approx(reference.length, rel=1e-9)


def test_a_length_check_passed_only_at_the_samples_interpolation_error_is_made_again_denser():
    # A ridge 0.14 wide across a plane whose feature length says 50: the shooting's 201
    # samples had passed its length 4.4e-6 from their recomputation, inside their
    # interpolation error (1.9e-5). Integrated again on denser samples it is checked to
    # 1e-6. The surface z = f(x) is developable: the geodesic is the straight line of the
    # unrolled plane, sqrt(U^2 + dy^2), U the arc length of the profile (scipy's quad).
    ridge = from_function(lambda x, y: 0.5 * ca.exp(-(x - 10) ** 2 / 0.02) + 0 * y,
                          (-5, 25, -15, 15), name="narrow_ridge", feature_scale=50.0)
    result = plan(ridge, (0.0, 0.0), (20.0, 2.0))
    assert result.converged, result.message
    assert result.path.x.size > 201 and result.info["length_check_rel_diff"] <= 1e-6

    def slope(x):
        return -100 * (x - 10) * 0.5 * math.exp(-(x - 10) ** 2 / 0.02)
    profile, _ = quad(lambda x: math.sqrt(1 + slope(x) ** 2), 0, 20, points=[10],
                      epsabs=1e-12, epsrel=1e-12, limit=200)
    assert result.length == pytest.approx(math.hypot(profile, 2.0), rel=1e-10)


def test_denser_sampling_is_what_brings_the_samples_within_a_quarter_feature_and_resolves_them():
    from planner.integrator import MAX_OUTPUT_POINTS, SAMPLES_PER_FEATURE
    terrain = scenario_terrain("horseshoe:bspline")
    integ = integrator_for(Formulation(terrain, PolarChart()))
    step = terrain.feature_length / SAMPLES_PER_FEATURE
    assert integ.denser_sampling(np.arange(257) * step) == 1
    # One piece 5 steps long: 8 times the points; 100 steps long: capped at 4097 points.
    assert integ.denser_sampling(np.r_[np.arange(200) * step, 204 * step]) == 8
    arc = np.r_[np.arange(256) * step, 355 * step]
    assert (arc.size - 1) * integ.denser_sampling(arc) + 1 == MAX_OUTPUT_POINTS
    # Samples a quarter feature apart whose interpolation error (falling as h^4) is 1.8e-2:
    # (1.8e-2 / 1e-6)^(1/4) = 11.6, so 16 times the points; 5e-7 needs none.
    assert integ.denser_sampling(np.arange(257) * step, 1.8e-2) == 16
    assert integ.denser_sampling(np.arange(257) * step, 5e-7) == 1


#: Paraboloid points 55 to 56 from its axis, 1.69 rad apart about it, as world points: the
#: polar chart's pole lies 83 behind the start, and |lambda| = 1e4 at the goal, where the
#: slope is 113 (a miss of 1e-10 rad there is 1e-6 on the surface).
STEEP_PAIR = ((42.967, -34.739), (30.142, 47.697))


def _clairaut_length_of_steep_pair() -> float:
    (x0, y0), (x1, y1) = STEEP_PAIR
    turn = math.atan2(y1, x1) - math.atan2(y0, x0)
    return clairaut_geodesic(lambda r: 2 * r, math.hypot(x0, y0), math.hypot(x1, y1),
                             turn).length


@pytest.mark.parametrize("formulation", ["polar", "geodesic"])
def test_a_miss_within_tolerance_does_not_leave_the_length_short_on_steep_ground(formulation):
    # Within its 1e-10 rad terminal tolerance the default had stopped 5.4e-11 rad short of
    # the goal, a path 3.4e-9 of its length shorter than Clairaut's geodesic (2.3e-10 the
    # geodesic formulation, within its 1e-10 of the distance in the plane).
    exact = _clairaut_length_of_steep_pair()
    result = plan(paraboloid(), start=STEEP_PAIR[0], goal=STEEP_PAIR[1],
                  formulation=formulation)
    assert result.converged, result.message
    assert result.info["miss_length_error"] <= MISS_LENGTH_TOL
    assert abs(result.length - exact) / exact < 1e-11
    if formulation == "polar":
        # The grid start's integration and one Newton step from its own slope, the miss
        # asked of it the bound's (the integration's least had cost 6 more on another).
        assert result.integrations == 2


def test_a_miss_that_changes_the_length_more_than_allowed_is_not_converged():
    # Held to 1e-14 of the length, the integration's least miss (1.8e-14 rad, |lambda| 1e4)
    # is not enough: the certificate says so rather than a length it cannot vouch for.
    # (planner.plan would then return the collocation's, whose ends are exact.)
    result = shoot(world_problem(paraboloid(), *STEEP_PAIR),
                   FastOptions(miss_length_tol=1e-14))
    assert not result.converged and math.isnan(result.length)
    assert "changes the length by" in result.message, result.message
    assert result.info["miss_length_error"] > 1e-14
