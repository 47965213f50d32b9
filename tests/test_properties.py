"""Property-based tests (hypothesis) of the invariants every correct planner has."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.charts import PolarChart
from planner.clairaut import geodesic
from planner.collocation import CollocationOptions, collocate
from planner.errors import PlannerError
from planner.problem import Formulation, Problem
from planner.readers import read_grid
from planner.shooting import FastOptions, shoot
from planner.terrain import from_function

SLOW = settings(max_examples=6, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])


@SLOW
@given(a=st.floats(0.05, 1.0), b=st.floats(-3.0, 3.0), width=st.floats(2.0, 6.0),
       r0=st.floats(1.0, 4.0), dr=st.floats(3.0, 12.0), turn=st.floats(-1.2, 1.2))
def test_surfaces_of_revolution_match_clairaut(a, b, width, r0, dr, turn):
    def g(r2):
        return a * r2 + b * ca.exp(-r2 / width**2)

    def dg(r):
        return 2 * a * r - 2 * r / width**2 * b * math.exp(-(r**2) / width**2)

    terrain = from_function(lambda x, y: g(x**2 + y**2), (-40, 40, -40, 40))
    try:
        ref = geodesic(dg, r0, r0 + dr, turn)
    except ValueError:
        return                                  # no r-monotone geodesic for this turn
    result = shoot(Problem(Formulation(terrain, PolarChart()), (r0, 0.0), (r0 + dr, turn)),
                   options=FastOptions(windings=(0,)))
    assert result.converged, result.message
    assert abs(result.length - ref.length) / ref.length <= 1e-9


def hills(params):
    def f(x, y):
        z = 0
        for h, cx, cy, w in params:
            z = z + h * ca.exp(-((x - cx) ** 2 + (y - cy) ** 2) / w**2)
        return z
    return f


hill = st.tuples(st.floats(-2.0, 3.0), st.floats(-6, 6), st.floats(-6, 6), st.floats(1.5, 4))


@SLOW
@given(params=st.lists(hill, min_size=1, max_size=3), goal_r=st.floats(6.0, 10.0),
       goal_t=st.floats(-1.0, 1.0))
def test_smooth_terrains_invariants(params, goal_r, goal_t):
    f = hills(params)
    terrain = from_function(f, (-30, 30, -30, 30))
    start, goal = (1.5, 0.2), (goal_r, goal_t)
    form = Formulation(terrain, PolarChart())
    result = shoot(Problem(form, start, goal), options=FastOptions(windings=(0,)))
    if not result.converged:
        return                                   # no r-monotone extremal: nothing to compare
    L = result.length
    # At least the 3D chord between the endpoints.
    p0 = np.array([*PolarChart().to_world(*start), float(terrain(*PolarChart().to_world(*start)))])
    p1 = np.array([*PolarChart().to_world(*goal), float(terrain(*PolarChart().to_world(*goal)))])
    assert L >= np.linalg.norm(p1 - p0) * (1 - 1e-10)       # integration tolerance
    # Reversal.
    back = shoot(Problem(form, goal, start), options=FastOptions(windings=(0,)))
    assert back.converged and back.length == pytest.approx(L, rel=1e-9)
    # A constant added to the terrain changes nothing.
    lifted = from_function(lambda x, y: f(x, y) + 123.0, terrain.domain)
    up = shoot(Problem(Formulation(lifted, PolarChart()), start, goal),
               options=FastOptions(windings=(0,)))
    assert up.converged and up.length == pytest.approx(L, rel=1e-9)
    # Scaling x, y and z by k scales the length by k.
    k = 2.5
    scaled = from_function(lambda x, y: k * f(x / k, y / k), (-75, 75, -75, 75))
    big = shoot(Problem(Formulation(scaled, PolarChart()), (k * start[0], start[1]),
                        (k * goal[0], goal[1])), options=FastOptions(windings=(0,)))
    assert big.converged and big.length == pytest.approx(k * L, rel=1e-9)
    # Collocation agrees.
    direct = collocate(Problem(form, start, goal), CollocationOptions(windings=(0,)))
    if direct.converged:
        assert direct.length == pytest.approx(L, rel=1e-7)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(data=st.binary(max_size=400), suffix=st.sampled_from([".npz", ".asc"]))
def test_grid_readers_raise_only_planner_errors(tmp_path_factory, data, suffix):
    path = tmp_path_factory.mktemp("fuzz") / f"g{suffix}"
    path.write_bytes(data)
    try:
        read_grid(path)
    except PlannerError:
        pass


@settings(max_examples=60, deadline=None, derandomize=True)
@given(cut=st.integers(0, 2000), flip=st.integers(0, 2000), byte=st.integers(0, 255))
def test_mutated_valid_files_raise_only_planner_errors(tmp_path_factory, cut, flip, byte):
    folder = tmp_path_factory.mktemp("mut")
    axis = np.linspace(0, 1, 6)
    np.savez(folder / "g.npz", x=axis, y=axis, z=np.outer(axis, axis))
    (folder / "g.asc").write_text("ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n"
                                  "NODATA_value -9999\n1 2 3\n4 5 6\n")
    for name in ("g.npz", "g.asc"):
        raw = bytearray((folder / name).read_bytes())
        if raw:
            raw[flip % len(raw)] = byte
        (folder / name).write_bytes(bytes(raw[: len(raw) - cut % (len(raw) + 1)]))
        try:
            read_grid(folder / name)
        except PlannerError:
            pass
