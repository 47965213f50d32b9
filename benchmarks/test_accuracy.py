"""Accuracy against exact references: Clairaut geodesics on surfaces of revolution."""

import math
import zlib

import casadi as ca
import numpy as np
import pytest
from conftest import QUICK

from planner.charts import PolarChart
from planner.clairaut import geodesic
from planner.collocation import CollocationOptions, collocate
from planner.geodesic import plan_geodesic
from planner.problem import Formulation, Problem
from planner.shooting import FastOptions, shoot
from planner.terrain import from_function, sample, sampled_terrain

PROFILES = {
    # name: (g(r^2) with casadi, g'(r))
    "paraboloid": (lambda r2: r2, lambda r: 2 * r),
    "quarter-paraboloid": (lambda r2: 0.25 * r2, lambda r: 0.5 * r),
    "gaussian-hill": (lambda r2: 30 * ca.exp(-r2 / 50),
                      lambda r: -30 * r / 25 * math.exp(-(r**2) / 50)),
}
PAIRS = 5 if QUICK else 50


def random_cases(dg, n, seed):
    """Seeded start/goal pairs that have an r-monotone geodesic, with their references."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        r0, r1 = sorted(rng.uniform(1.0, 25.0, 2))
        if r1 - r0 < 2:
            continue
        turn = rng.uniform(-2.5, 2.5)
        try:
            ref = geodesic(dg, r0, r1, turn)
        except ValueError:
            continue
        if rng.random() < 0.5:                       # both directions of travel
            out.append(((r1, turn), (r0, 0.0), ref))
        else:
            out.append(((r0, 0.0), (r1, turn), ref))
    return out


@pytest.mark.parametrize("profile", PROFILES)
def test_surfaces_of_revolution(profile, record):
    g, dg = PROFILES[profile]
    terrain = from_function(lambda x, y: g(x**2 + y**2), (-30, 30, -30, 30), name=profile)
    form = Formulation(terrain, PolarChart())
    shooting_err, colloc_err, costate_err, colloc_costate_err = [], [], [], []
    colloc_failures, geodesic_diff = [], []
    for start, goal, ref in random_cases(dg, PAIRS, seed=zlib.crc32(profile.encode())):
        problem = Problem(form, start, goal)
        result = shoot(problem, options=FastOptions(windings=(0,)))
        assert result.converged, result.message
        shooting_err.append(abs(result.length - ref.length) / ref.length)
        costate_err.append(float(np.max(np.abs(np.abs(result.path.costate) - abs(ref.c)))))
        direct = collocate(problem, CollocationOptions(windings=(0,)))
        if not direct.converged:         # said so by the solver; recorded, not hidden
            colloc_failures.append({"start": start, "goal": goal, "message": direct.message})
        colloc_err.append(abs(direct.length - ref.length) / ref.length)
        colloc = direct.path.extra["collocation_point"] > 0
        colloc_costate_err.append(float(np.max(np.abs(np.abs(direct.path.costate[colloc])
                                                      - abs(ref.c)))))
        # The unconstrained geodesic between the same world points (from the grid path).
        geo = plan_geodesic(terrain, *(tuple(map(float, problem.chart.to_world(*p)))
                                       for p in (start, goal)))
        assert geo.converged, geo.message
        geodesic_diff.append((geo.length - ref.length) / ref.length)
    figures = {"pairs": PAIRS,
               "shooting_rel_length_error": {"max": max(shooting_err),
                                             "median": float(np.median(shooting_err))},
               "shooting_costate_error_max": max(costate_err),
               "collocation_rel_length_error": {"max": max(colloc_err),
                                                "median": float(np.median(colloc_err))},
               "collocation_costate_error_max": max(colloc_costate_err),
               "collocation_not_converged": colloc_failures,
               "geodesic_rel_diff": {"min": min(geodesic_diff), "max": max(geodesic_diff),
                                     "within_1e-9": sum(abs(d) <= 1e-9 for d in geodesic_diff)}}
    record(f"accuracy_{profile}", figures)
    assert max(shooting_err) <= 1e-9
    assert max(colloc_err) <= 1e-7
    assert len(colloc_failures) <= PAIRS // 10       # rare, and only on the dH/du check
    assert all("dH/du" in f["message"] for f in colloc_failures)
    # Never longer than the r-monotone geodesic; shorter only where another geodesic is.
    assert max(geodesic_diff) <= 1e-9


@pytest.mark.parametrize("profile", ["paraboloid", "gaussian-hill"])
def test_bspline_fit_error_and_its_path_error(profile, record):
    g, dg = PROFILES[profile]
    exact = from_function(lambda x, y: g(x**2 + y**2), (-30, 30, -30, 30))
    start, goal = (2.0, 0.0), (20.0, 1.0)
    ref = geodesic(dg, 2.0, 20.0, 1.0)
    rows = []
    for n in ((31, 61) if QUICK else (31, 61, 121, 241)):
        axis = np.linspace(-30, 30, n)
        spline = sampled_terrain(axis, axis, sample(exact, axis, axis), knot_spacing=1)
        probe = np.random.default_rng(0).uniform(-25, 25, (2, 2000))
        fit_error = float(np.max(np.abs(spline(*probe) - exact(*probe))))
        result = shoot(Problem(Formulation(spline, PolarChart()), start, goal),
                       options=FastOptions(windings=(0,)))
        assert result.converged
        rows.append({"samples": n, "spacing": 60 / (n - 1), "max_fit_error": fit_error,
                     "rel_length_error": abs(result.length - ref.length) / ref.length})
    record(f"bspline_{profile}", {"rows": rows})
    if profile == "paraboloid":          # cubic splines reproduce quadratics exactly
        assert all(r["max_fit_error"] < 1e-9 and r["rel_length_error"] < 1e-9 for r in rows)
    else:                                # refining reduces both errors (fit: h^4)
        assert rows[-1]["max_fit_error"] < 0.2 * rows[0]["max_fit_error"]
        assert rows[-1]["rel_length_error"] < rows[0]["rel_length_error"]
