"""The symbolic formulation against the paper's equations, written out by hand here."""

import math

import casadi as ca
import numpy as np
import pytest

from planner.charts import CartesianChart, PolarChart
from planner.paper import table5_root
from planner.problem import CLOSED_FORM, LOWER_ROOT, UPPER_ROOT, Formulation, Problem
from planner.terrain import from_function, paraboloid


# f(x, y) = sin(x) cos(y) + 0.1 x^2 y, with its partial derivatives by hand.
def f(x, y):
    return ca.sin(x) * ca.cos(y) + 0.1 * x**2 * y


def fx(x, y):
    return math.cos(x) * math.cos(y) + 0.2 * x * y


def fy(x, y):
    return -math.sin(x) * math.sin(y) + 0.1 * x**2


TERRAIN = from_function(f, (-20, 20, -20, 20))
POLE = (0.7, -0.4)


def test_polar_running_cost_is_paper_eq22():
    form = Formulation(TERRAIN, PolarChart(POLE))
    rng = np.random.default_rng(3)
    for r, th, u in zip(rng.uniform(0.5, 8, 20), rng.uniform(-3, 3, 20),
                        rng.uniform(-3, 3, 20), strict=True):
        x, y = POLE[0] + r * math.cos(th), POLE[1] + r * math.sin(th)
        f_r = fx(x, y) * math.cos(th) + fy(x, y) * math.sin(th)
        f_th = (-fx(x, y) * math.sin(th) + fy(x, y) * math.cos(th)) * r
        t = math.tan(u - th)
        eq22 = math.sqrt(t**2 * (1 + f_th**2 / r**2) + 2 / r * f_th * f_r * t + 1 + f_r**2)
        p = t / r                                   # eq. 20: dtheta/dr = tan(u - theta)/r
        ours = float(form.running_cost(r, th, p, POLE))
        assert ours == pytest.approx(eq22, rel=1e-13)


def test_cartesian_running_cost_is_paper_eq10():
    form = Formulation(TERRAIN, CartesianChart())
    rng = np.random.default_rng(4)
    for x, y, u in zip(rng.uniform(-5, 5, 20), rng.uniform(-5, 5, 20), rng.uniform(-1.4, 1.4, 20),
                       strict=True):
        t = math.tan(u)
        eq10 = math.sqrt(1 + t**2 + (fx(x, y) + fy(x, y) * t) ** 2)
        assert float(form.running_cost(x, y, t, [0, 0])) == pytest.approx(eq10, rel=1e-13)


@pytest.mark.parametrize("chart", [PolarChart(POLE), CartesianChart()])
def test_closed_form_control_is_the_stationary_point(chart):
    form = Formulation(TERRAIN, chart)
    s, q, p, lam = (ca.SX.sym(n) for n in "sqpl")
    H = form.hamiltonian(s, q, p, lam, chart.params)
    dH_dp = ca.Function("dHdp", [s, q, p, lam], [ca.jacobian(H, p)])
    d2H = ca.Function("d2H", [s, q, p, lam], [ca.hessian(H, p)[0]])
    rng = np.random.default_rng(5)
    for sv, qv in zip(rng.uniform(1, 6, 10), rng.uniform(-2, 2, 10), strict=True):
        A = float(form.metric(sv, qv, chart.params)[0])
        for frac in (-0.95, -0.3, 0.0, 0.6, 0.99):
            lv = frac * math.sqrt(A)
            pv = float(form.control(sv, qv, lv, chart.params, CLOSED_FORM))
            assert abs(float(dH_dp(sv, qv, pv, lv))) < 1e-11 * max(1.0, abs(pv))
            assert float(d2H(sv, qv, pv, lv)) > 0           # a minimum of H in p
            # The paper's two roots both solve its quadratic; only one is stationary.
            q_path = form.evaluate_path(np.array([sv]), np.array([qv]), np.array([lv]),
                                        chart.params, UPPER_ROOT)
            assert abs(q_path["quadratic_residual"][0]) < 1e-9 * max(1.0, A**2)
            lower = float(form.control(sv, qv, lv, chart.params, LOWER_ROOT))
            upper = float(form.control(sv, qv, lv, chart.params, UPPER_ROOT))
            assert min(abs(pv - lower), abs(pv - upper)) < 1e-9 * max(1.0, abs(pv))


def test_outside_the_band_there_is_no_stationary_control():
    form = Formulation(TERRAIN, PolarChart(POLE))
    A = float(form.metric(3.0, 0.2, POLE)[0])
    assert math.isnan(float(form.control(3.0, 0.2, 1.01 * math.sqrt(A), POLE, CLOSED_FORM)))


@pytest.mark.parametrize("start, goal, expected", [
    (0, 45, UPPER_ROOT), (0, 90, UPPER_ROOT), (0, 135, UPPER_ROOT), (0, 315, LOWER_ROOT),
    (45, 270, LOWER_ROOT), (180, 180, UPPER_ROOT), (100, 200, UPPER_ROOT),
    (200, 100, LOWER_ROOT), (10, 40, UPPER_ROOT), (40, 10, LOWER_ROOT),
])
def test_table5_root_selection(start, goal, expected):
    assert table5_root(math.radians(start), math.radians(goal)) == expected


def test_formulations_of_one_terrain_and_chart_share_their_functions():
    # planner.plan makes a Formulation per call; its functions (and their maps) had been
    # built anew on every plan.
    terrain = paraboloid()
    first, second = Formulation(terrain, PolarChart()), Formulation(terrain, PolarChart((1, 2)))
    assert first.metric is second.metric and first.path_quantities is second.path_quantities
    assert Formulation(terrain, CartesianChart()).metric is not first.metric
    assert Formulation(paraboloid(), PolarChart()).metric is not first.metric


def test_a_metric_free_of_the_angle_is_a_surface_of_revolution_about_the_pole():
    def problem(terrain, chart):
        return Problem(Formulation(terrain, chart), (2.0, 0.1), (9.0, 2.0))
    assert problem(paraboloid(), PolarChart()).metric_free_of_q()
    assert not problem(paraboloid(), PolarChart((1.0, 2.0))).metric_free_of_q()
    assert not problem(from_function(f, (-12, 12, -12, 12)), PolarChart()).metric_free_of_q()
    assert not problem(paraboloid(), CartesianChart()).metric_free_of_q()
