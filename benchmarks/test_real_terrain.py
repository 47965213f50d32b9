"""Real terrain: the two DEMs matplotlib ships, the Jacksboro fault (31 km from start to
goal) and the Coast Mountains north of Vancouver (74 km), in metres. The unconstrained
geodesic (collocation, then geodesic shooting) and the polar planner with the automatic
pole (fast mode; the global search in the full run) against exact polyhedral geodesics on
ever finer meshes. And two random DEMs nobody tuned for, the default against the geodesic
formulation on seeded pairs."""

import math
import time

import numpy as np
import pytest
from conftest import QUICK
from scipy.spatial import cKDTree

from planner import baselines
from planner.api import plan
from planner.charts import auto_pole, make_chart
from planner.collocation import direct_starts
from planner.geodesic import plan_geodesic
from planner.problem import Formulation, Problem
from planner.scenarios import RANDOM_DEM_SIDE, coast_mountains, jacksboro, random_dem
from planner.search import plan_global
from planner.shooting import shoot

START, GOAL = (4000.0, 5000.0), (26000.0, 27000.0)
#: The real DEMs matplotlib ships: terrain, start, goal, the grid graph's spacing and the
#: mesh geodesics' spacings (quick run, full run), metres.
DEMS = {
    "jacksboro": (jacksboro, START, GOAL, 200, (200, 100), (200, 100, 50, 25)),
    "coast_mountains": (coast_mountains, (10000.0, 10000.0), (65000.0, 60000.0), 500,
                        (1000, 500), (1000, 500, 250, 125)),
}


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


@pytest.mark.parametrize("name", DEMS)
def test_real_dem(record, name):
    build, start, goal, grid_h, quick_h, full_h = DEMS[name]
    terrain = build()
    grid, grid_s = _timed(lambda: baselines.grid_shortest_path(terrain, start, goal,
                                                               spacing=grid_h))
    geo, geo_s = _timed(lambda: plan_geodesic(terrain, start, goal,
                                              guess=(grid.path.x, grid.path.y)))
    chart = make_chart("polar", auto_pole(start, goal))
    problem = Problem(Formulation(terrain, chart), chart.to_chart(*start),
                      chart.to_chart(*goal))
    fast, fast_s = _timed(lambda: shoot(problem, direct=direct_starts))
    rows = {"grid_graph": (grid.length, grid_s), "geodesic": (geo.length, geo_s),
            "polar_fast": (fast.length, fast_s)}
    if not QUICK:
        best, best_s = _timed(lambda: plan_global(problem))
        rows["polar_global"] = (best.length, best_s)
    mesh = []
    for h in quick_h if QUICK else full_h:
        m, m_s = _timed(lambda h=h: baselines.mesh_geodesic(terrain, start, goal, spacing=h))
        mesh.append({"spacing_m": h, "length_m": m.length, "time_s": m_s})
    record(name, {
        "start": start, "goal": goal, "crs": terrain.crs,
        "planners": [{"planner": k, "length_m": v[0], "time_s": v[1],
                      "rel_diff_geodesic": (v[0] - geo.length) / geo.length}
                     for k, v in rows.items()],
        "geodesic_message": geo.message,
        "collocation_shooting_rel_diff": geo.info["length_rel_diff"],
        "mesh_geodesic": mesh})
    assert geo.converged and (geo.method, geo.mode) == ("geodesic", "indirect"), geo.message
    assert geo.info["length_rel_diff"] < 1e-9
    # The mesh geodesic converges from below; the planner lies above the finest one by
    # less than that mesh's last change (its error bound for any order >= 1).
    lengths = [m["length_m"] for m in mesh]
    assert lengths == sorted(lengths)
    assert lengths[-1] < geo.length < lengths[-1] + (lengths[-1] - lengths[-2])
    # Every r-monotone extremal is a path the geodesic competes with: none is shorter.
    assert fast.converged and fast.length > geo.length * (1 - 1e-9)
    if not QUICK:
        assert abs(rows["polar_global"][0] - geo.length) / geo.length < 1e-9


def _segment_distance(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    w = np.clip(np.einsum("ij,ij->i", pts - a, d) /
                np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
    return np.linalg.norm(pts - a - w[:, None] * d, axis=1)


def _largest_gap(x: np.ndarray, y: np.ndarray, ref_x: np.ndarray, ref_y: np.ndarray) -> float:
    """The largest plan distance from a point of (x, y) to the polyline (ref_x, ref_y): the
    reference resampled every metre, the nearest vertex found by a k-d tree, the exact
    distance to its two segments."""
    t = np.r_[0, np.cumsum(np.hypot(np.diff(ref_x), np.diff(ref_y)))]
    u = np.linspace(0, t[-1], int(t[-1]) + 2)
    ref = np.column_stack([np.interp(u, t, ref_x), np.interp(u, t, ref_y)])
    pts = np.column_stack([x, y])
    _, k = cKDTree(ref).query(pts)
    before, after = np.maximum(k - 1, 0), np.minimum(k + 1, len(ref) - 1)
    return float(np.max(np.minimum(_segment_distance(pts, ref[before], ref[k]),
                                   _segment_distance(pts, ref[k], ref[after]))))


def _random_pairs(terrain, count: int, seed: int = 12, least: float = 10000.0):
    """``count`` seeded start-goal pairs inside the DEM (5 % in from its edges), at least
    ``least`` metres apart."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = terrain.domain
    mx, my = 0.05 * (x1 - x0), 0.05 * (y1 - y0)
    pairs = []
    while len(pairs) < count:
        a, b = (tuple(float(v) for v in rng.uniform((x0 + mx, y0 + my), (x1 - mx, y1 - my)))
                for _ in range(2))
        if math.dist(a, b) >= least:
            pairs.append((a, b))
    return pairs


def test_jacksboro_default_finds_the_geodesic(record):
    """The default polar plan (automatic pole) returns the geodesic whenever the geodesic
    is r-monotone about that pole, to 1e-8 relative and within 1 m everywhere; where it is
    not, the default reports the restriction binding. The issue's pair in the quick run;
    10 seeded random pairs as well in the full run."""
    terrain = jacksboro()
    pairs = [((3000.0, 3000.0), (26000.0, 28000.0))]
    if not QUICK:
        pairs += _random_pairs(terrain, 10)
    rows = []
    for a, b in pairs:
        pole = auto_pole(a, b)
        chart = make_chart("polar", pole)
        geo, geo_s = _timed(lambda a=a, b=b: plan_geodesic(terrain, a, b))
        # World points: plan() places the pole by auto_pole, as here.
        polar, polar_s = _timed(lambda a=a, b=b: plan(terrain, a, b))
        assert geo.converged, geo.message
        r, _ = chart.to_chart(geo.path.x, geo.path.y)
        monotone = bool(np.all(np.diff(r) > 0))
        row = {"start": a, "goal": b, "geodesic_m": geo.length, "geodesic_s": geo_s,
               "geodesic_r_monotone": monotone, "polar_converged": polar.converged,
               "polar_m": polar.length, "polar_s": polar_s,
               "polar_start_source": polar.info.get("start_source"),
               "restriction_binding": bool(polar.info.get("restriction_binding"))}
        if monotone:
            assert polar.converged, polar.message
            row["rel_diff"] = abs(polar.length - geo.length) / geo.length
            row["largest_gap_m"] = max(
                _largest_gap(polar.path.x, polar.path.y, geo.path.x, geo.path.y),
                _largest_gap(geo.path.x, geo.path.y, polar.path.x, polar.path.y))
            assert row["rel_diff"] < 1e-8 and row["largest_gap_m"] < 1.0, row
        else:
            assert not polar.converged and row["restriction_binding"], (row, polar.message)
        if not QUICK and not rows:
            # The pair warm (its NLPs and integrators built by the calls above):
            # issue 13 asks for at most 2 s each.
            row["geodesic_warm_s"] = min(_timed(lambda a=a, b=b: plan_geodesic(terrain, a, b))[1]
                                         for _ in range(3))
            row["polar_warm_s"] = min(_timed(lambda a=a, b=b: plan(terrain, a, b))[1]
                                      for _ in range(3))
        rows.append(row)
    record("jacksboro_pairs", {"pairs": rows})


#: The random DEMs (:func:`planner.scenarios.random_dem`): seed, smoothing (samples) and
#: relief; relief about +-15 and +-12 over 64 x 64, the second twice as rough.
RANDOM_DEMS = {"smooth": (3, 3.0, 40.0), "rough": (5, 2.0, 20.0)}
#: Seeded pairs per random DEM, inside its sixteenth margin (the quick run: one pair of
#: the rough one).
RANDOM_PAIRS = 10


def test_random_dems_default_against_the_geodesic(record):
    """The polar default and the geodesic formulation on seeded random pairs of the random
    DEMs. Where both converge they agree, to 1e-8 (an answer that comes from a collocation
    is good to about 1e-9); where the default reports the polar restriction binding, the
    geodesic's path, where it converged, reverses r about the default's pole; a result
    that did not converge carries no length."""
    rows = []
    for name, (seed, smoothing, relief) in RANDOM_DEMS.items():
        if QUICK and name != "rough":
            continue
        terrain = random_dem(seed, smoothing, relief)
        rng = np.random.default_rng(seed)
        margin = RANDOM_DEM_SIDE / 16
        for _ in range(1 if QUICK else RANDOM_PAIRS):
            a, b = (tuple(float(v) for v in rng.uniform(margin, RANDOM_DEM_SIDE - margin,
                                                         2).round(2)) for _ in range(2))
            polar, polar_s = _timed(lambda t=terrain, a=a, b=b: plan(t, a, b))
            geo, geo_s = _timed(lambda t=terrain, a=a, b=b: plan(t, a, b, formulation="geodesic"))
            row = {"dem": name, "start": a, "goal": b, "default_status": polar.status,
                   "default_m": polar.length, "default_s": polar_s,
                   "default_start_source": polar.info.get("start_source"),
                   "geodesic_converged": bool(geo.converged), "geodesic_m": geo.length,
                   "geodesic_s": geo_s, "geodesic_r_reversal": None, "rel_diff": None}
            for result in (polar, geo):
                assert result.converged or math.isnan(result.length), result.message
            if geo.converged:
                r, _ = make_chart("polar", auto_pole(a, b)).to_chart(geo.path.x, geo.path.y)
                row["geodesic_r_reversal"] = float(np.max(np.maximum.accumulate(r) - r))
            if polar.converged and geo.converged:
                row["rel_diff"] = (polar.length - geo.length) / geo.length
                assert abs(row["rel_diff"]) < 1e-8, row
            if polar.status == 2 and geo.converged:
                assert row["geodesic_r_reversal"] > 0, row
            rows.append(row)
    diffs = [abs(r["rel_diff"]) for r in rows if r["rel_diff"] is not None]
    record("random_dems", {
        "rows": rows,
        "pairs": len(rows),
        "default_converged": sum(r["default_status"] == 0 for r in rows),
        "default_binding": sum(r["default_status"] == 2 for r in rows),
        "geodesic_converged": sum(r["geodesic_converged"] for r in rows),
        "both_converged": len(diffs),
        "largest_rel_diff": max(diffs, default=None)})
