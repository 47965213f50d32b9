"""The cartesian chart on the paraboloid (paper figure 6), a steep ridge, a ridge narrower
than the lattice and the terrain's feature length, and crossing ridges that a coarse lattice
tunnels under."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import quad

from planner.api import plan
from planner.charts import CartesianChart, PolarChart
from planner.collocation import CollocationOptions, direct_starts
from planner.geodesic import plan_geodesic
from planner.integrator import MAX_OUTPUT_POINTS, IntegratorOptions
from planner.lattice import INFORMED_RESOLUTION, LATTICE_TUNNELLING, resolving_path, shortest_path
from planner.problem import BINDING_MARGIN, Formulation, Problem
from planner.shooting import FastOptions, shoot
from planner.terrain import from_function, paraboloid


@pytest.fixture(scope="module")
def meridian_problem():
    return Problem(Formulation(paraboloid(), CartesianChart()), (0.0, 0.0), (20.0, 20.0))


def test_adaptive_cartesian_finds_the_meridian(meridian_problem):
    # Along y = x the cartesian costate grows like -2x while its band margin A - lambda^2
    # stays 1/2, so relative integration errors of 1e-12 reach y(20) amplified to ~1e-6:
    # the terminal tolerance is set to what the chart allows here: 1e-5 in y (a tolerance
    # relative to Problem.q_unit, the largest end-point coordinate, 20).
    result = shoot(meridian_problem, options=FastOptions(tol=1e-5 / meridian_problem.q_unit),
                   direct=direct_starts)
    assert result.converged, result.message
    assert np.max(np.abs(result.path.state - result.path.s)) < 1e-5
    exact = quad(lambda rho: math.sqrt(1 + 4 * rho**2), 0, 20 * math.sqrt(2), epsabs=0,
                 epsrel=1e-13)[0]
    # The length error is first order in the terminal miss (dL/dy_f = -lambda_f ~ 40): as
    # large as the tolerance lets it be, whatever the start.
    first_order = abs(result.path.costate[-1]) * result.terminal_miss
    assert abs(result.length - exact) <= 1.05 * first_order + 1e-12 * exact
    assert result.terminal_miss <= 1e-5
    assert result.lambda0 == pytest.approx(-1 / math.sqrt(2), abs=1e-6)


def test_default_tolerance_reports_the_limit_instead_of_a_silent_path(meridian_problem):
    result = shoot(meridian_problem)
    if result.converged:
        assert result.terminal_miss <= FastOptions().tol * meridian_problem.q_unit
    else:
        assert result.path is None and "stagnated" in result.message


def test_explicit_euler_with_unit_step_reproduces_figure6(meridian_problem):
    # Starting Newton from the heading of a 24-unit jump, Euler with dx = 1 converges to a
    # discrete extremal that leaps across the valley in its first step: at the origin the
    # gradient vanishes, so the step is charged its planar length only (D1 << D2, fig. 7).
    # The certificate sees it: the discrete length is below the polyline through its own
    # points, so the extremal is reported, and not as converged.
    euler = IntegratorOptions(method="euler", step=1.0)
    result = shoot(meridian_problem, integrator=euler,
                   options=FastOptions(initial_costate=-24 / math.sqrt(577), warm_start=False))
    assert not result.converged and "below the 3D polyline" in result.message
    path = result.path
    assert path.s[1] == pytest.approx(1.0) and path.state[1] > 20
    true_length = path.length_3d()                  # the same polyline on the real surface
    discrete = result.info["candidate_length"]
    assert discrete < 0.1 * true_length
    meridian = shoot(meridian_problem, options=FastOptions(tol=1e-5 / meridian_problem.q_unit))
    assert discrete < meridian.length < true_length


def ridge(x, y):
    """A 10-high, 0.3-wide wall along the ray at 0.4 rad from the origin."""
    return 10 * ca.exp(-((-x * math.sin(0.4) + y * math.cos(0.4)) / 0.3) ** 2)


def test_steep_ridge_extremal_near_the_band_edge():
    # Crossing the wall the path runs nearly tangent to a circle about the pole (band margin
    # ~4e-5): adaptive trial steps overshoot the band and give NaN right-hand sides, which
    # must be retried with smaller steps, not end the integration.
    form = Formulation(from_function(ridge, (-40, 40, -40, 40), name="ridge"), PolarChart())
    result = shoot(Problem(form, (3.0, 0.0), (15.0, 0.8)), options=FastOptions(windings=(0,)))
    assert result.converged, result.message
    assert result.info["min_band_margin"] < 1e-3
    assert result.max_abs_dH_du <= 1e-8
    assert np.max(result.path.z) > 5.0             # it does cross the wall
    assert result.length > 14.0


# A straight ridge z = h exp(-n^2 / (2 sigma^2)) across the plane, n the distance from the
# line x = 20 + y / 10: narrower than the lattice spacing (0.41 between these points) and,
# undeclared, than the terrain's default feature length (0.3). The surface is invariant
# along the ridge, so its geodesics conserve the tangent's component along it (Noether, as
# Clairaut's relation on a surface of revolution), and the shortest length is
# hypot(I, delta m): I the ridge profile's arc length between the points' n, delta m their
# distance along the ridge.
RIDGE_HEIGHT, RIDGE_SLANT = 2.0, 0.1
SLANTED = ((5.0, -10.0), (40.0, 12.0))
ACROSS = ((5.0, 0.0), (45.0, 0.0))


def narrow_ridge(sigma: float, feature_scale: float | None = None):
    def f(x, y):
        return RIDGE_HEIGHT * ca.exp(-((x - 20.0 - RIDGE_SLANT * y) ** 2) / (2 * sigma**2))
    return from_function(f, (-5.0, 60.0, -30.0, 30.0), name="narrow_ridge",
                         feature_scale=feature_scale)


def narrow_ridge_length(sigma: float, start, goal) -> float:
    k = math.hypot(1.0, RIDGE_SLANT)
    n0, n1 = ((x - 20.0 - RIDGE_SLANT * y) / k for x, y in (start, goal))
    m0, m1 = ((RIDGE_SLANT * x + y) / k for x, y in (start, goal))

    def slope(n):
        return RIDGE_HEIGHT * math.exp(-(k * n) ** 2 / (2 * sigma**2)) * (-(k * k) * n / sigma**2)
    profile = quad(lambda n: math.sqrt(1 + slope(n) ** 2), n0, n1, points=[0.0], limit=500,
                   epsabs=1e-13, epsrel=1e-13)[0]
    return math.hypot(profile, m1 - m0)


def test_a_binding_seen_on_a_mesh_that_tunnels_is_tested_by_the_grid_paths_slope():
    # The collocation's first mesh (100 intervals, 0.44 in r each) cannot follow the path
    # over a ridge of width 0.06: its quadrature disagrees with the recomputed length by 8 %,
    # and on its third refinement its costate touched the band edge. That had been taken
    # for the r-monotone restriction binding ("the polar chart cannot represent it"),
    # though the shortest path is r-monotone about this pole. Unconfirmed, the binding
    # now leaves Newton from the grid path's slope to be tried, and it finds the path.
    terrain = narrow_ridge(0.06, feature_scale=0.06)
    result = plan(terrain, *SLANTED)
    assert result.converged, result.message
    assert result.length == pytest.approx(narrow_ridge_length(0.06, *SLANTED), rel=1e-10)
    assert not result.info.get("restriction_binding")


def test_a_collocation_that_tunnels_says_so_and_not_that_the_restriction_binds():
    # The collocation itself, from the straight line: after 4 refinements its quadrature
    # is still 8 % off and its costate on the band edge, which the certificate had
    # reported as the restriction binding (status 2: the chart cannot represent the path).
    terrain = narrow_ridge(0.06, feature_scale=0.06)
    result = plan(terrain, *SLANTED, method="collocation",
                  collocation=CollocationOptions(windings=(0,), informed=False))
    assert not result.converged and result.status == 1
    assert "quadrature tunnelling" in result.message
    assert not result.info["restriction_binding"]
    assert result.info["min_band_margin"] < BINDING_MARGIN        # the margin is reported


def test_the_grid_paths_length_is_an_upper_bound_over_a_ridge_between_its_nodes():
    # With one Gauss rule per lattice segment the grid path's surface length came out 0.28 %
    # below the shortest path over a ridge of width 0.02, and the default's exact extremal
    # was reported as "a shorter path exists".
    sigma = 0.02
    terrain = narrow_ridge(sigma, feature_scale=sigma)
    exact = narrow_ridge_length(sigma, *SLANTED)
    found = shortest_path(terrain, *SLANTED, spacing=math.dist(*SLANTED) / INFORMED_RESOLUTION)
    assert found.surface_length > exact
    assert found.real_length == found.surface_length >= found.length
    result = plan(terrain, *SLANTED)
    assert result.converged, result.message
    assert result.length == pytest.approx(exact, rel=1e-10)


def test_samples_that_do_not_resolve_the_terrain_are_integrated_again_denser():
    # The ridge (width 0.06) is narrower than the feature length the terrain was given (by
    # default 0.3): the extremal's 1025 samples cannot check its length (interpolation
    # error 1.8e-2). Their interpolation error asks for 4 times the points, as many as an
    # integration gives, and on them it is certified.
    terrain = narrow_ridge(0.06)
    result = plan(terrain, *ACROSS)
    assert result.converged, result.message
    assert result.length == pytest.approx(narrow_ridge_length(0.06, *ACROSS), rel=1e-10)
    assert result.path.x.size == MAX_OUTPUT_POINTS


def test_the_geodesic_shoots_from_a_path_that_tunnels_before_refining_it():
    # Every collocation start tunnels through the ridge (its quadrature 9 % off, and after
    # the energy NLP's one split as well). From the smoothed grid path the length NLP had
    # followed, 488 IPOPT iterations to a 69-long path, and its refinement to 778
    # intervals 171 more (81 s), to a start the shooting then took to the geodesic; the
    # shooting from the energy NLP's path gets there alike.
    terrain = narrow_ridge(0.06)
    result = plan_geodesic(terrain, *SLANTED)
    assert result.converged, result.message
    assert result.length == pytest.approx(narrow_ridge_length(0.06, *SLANTED), rel=1e-9)
    assert result.info["collocation_iterations"] < 150      # the split's 84 included
    assert result.info["collocation_quadrature_rel_error"] > 1e-2    # it did tunnel


def test_the_geodesic_shooting_integrates_samples_too_sparse_again_denser():
    # Over a ridge of width 0.02 (the default feature length 0.3) the shooting's 2049
    # samples cannot check its length; on four times as many it is certified.
    terrain = narrow_ridge(0.02)
    result = plan_geodesic(terrain, *SLANTED)
    assert result.converged, result.message
    assert result.length == pytest.approx(narrow_ridge_length(0.02, *SLANTED), rel=1e-9)
    assert result.path.x.size == MAX_OUTPUT_POINTS
    assert result.info["collocation_iterations"] < 100


def crossing_ridges():
    """Two crossing ridges (widths 0.15 and 0.4), a pit and a tilt: a terrain tuned for
    nothing here."""
    def f(x, y):
        r1 = 1.5 * ca.exp(-((0.6 * x + 0.8 * y - 3.0) ** 2) / (2 * 0.15**2))
        r2 = 1.0 * ca.exp(-((0.9 * x - 0.44 * y + 4.0) ** 2) / (2 * 0.4**2))
        pit = -3.0 * ca.exp(-((x - 5) ** 2 + (y + 6) ** 2) / 8.0)
        return r1 + r2 + pit + 0.02 * x
    return from_function(f, (-20.0, 20.0, -20.0, 20.0), name="crossing_ridges",
                         feature_scale=0.15)


CROSSING = ((-12.3, 3.3), (6.0, 2.5))


def test_a_lattice_that_tunnels_under_narrow_ridges_is_solved_again_finer():
    terrain = crossing_ridges()
    spacing = math.dist(*CROSSING) / INFORMED_RESOLUTION
    coarse = shortest_path(terrain, *CROSSING, spacing=spacing)
    assert coarse.tunnelling > 5 * LATTICE_TUNNELLING      # its chords cut under the ridges
    found = resolving_path(terrain, *CROSSING, spacing=spacing)
    assert found.spacing <= spacing / 4
    assert found.tunnelling <= LATTICE_TUNNELLING
    assert found.surface_length < 0.97 * coarse.surface_length
    # Where the lattice resolves the terrain it is the one lattice.
    smooth = paraboloid()
    plain = resolving_path(smooth, (1.0, 0.0), (15.0, 8.0), spacing=0.15)
    assert plain.spacing == 0.15 and plain.tunnelling < LATTICE_TUNNELLING


def test_the_geodesic_from_a_lattice_that_resolves_the_ridges_is_the_shortest_path():
    # From the lattice that tunnelled (its path 21.12 long on the surface) the geodesic
    # formulation had returned a certified extremal of 20.61 after 40 s, while the default
    # found one of 19.69: converged = true, but not the shortest path the planner finds.
    terrain = crossing_ridges()
    default = plan(terrain, *CROSSING)
    geodesic = plan(terrain, *CROSSING, formulation="geodesic")
    assert default.converged and geodesic.converged, (default.message, geodesic.message)
    assert geodesic.length == pytest.approx(default.length, rel=1e-9)
    coarse = shortest_path(terrain, *CROSSING,
                           spacing=math.dist(*CROSSING) / INFORMED_RESOLUTION)
    assert geodesic.length < geodesic.info["grid_length"] < 0.97 * coarse.surface_length
