"""Speed, as ratios measured in one run: against one forward integration of the same
problem, paper mode against fast mode, collocation against shooting, and the peers
(exact mesh geodesic, grid Dijkstra) at matched accuracy."""

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from conftest import QUICK, interleaved_timing

from planner import baselines
from planner.charts import PolarChart
from planner.clairaut import geodesic
from planner.collocation import CollocationOptions, collocate, direct_starts
from planner.integrator import ExtremalIntegrator, IntegratorOptions
from planner.paper import PaperOptions
from planner.problem import Formulation, Problem
from planner.shooting import FastOptions, shoot
from planner.terrain import paraboloid, sample, sampled_terrain

CASES = [((1, 0), (21.5, 45)), ((1, 0), (21.5, 90)), ((1, 180), (21, 180)),
         ((5, 45), (25, 270))]


def _problem(form, case):
    (r0, t0), (r1, t1) = case
    return Problem(form, (r0, math.radians(t0)), (r1, math.radians(t1)))


def _best_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def test_shooting_cost_in_forward_integrations(benchmark, record):
    form = Formulation(paraboloid(), PolarChart())
    integ = ExtremalIntegrator(form, IntegratorOptions())
    rows = []
    for case in CASES:
        problem = _problem(form, case)
        result = shoot(problem, extremal_integrator=integ,           # warm: built once
                       direct=direct_starts)
        one, _ = _best_time(lambda p=problem, r=result: integ.run(p, r.path.costate[0]), 20)
        solve, result = _best_time(lambda p=problem: shoot(p, extremal_integrator=integ,
                                                           direct=direct_starts),
                                   3 if QUICK else 10)
        paper, paper_result = _best_time(
            lambda p=problem: shoot(p, options=PaperOptions(), extremal_integrator=integ), 1)
        direct, _ = _best_time(lambda p=problem: collocate(p, CollocationOptions(
            windings=(0,))), 1)
        found = [e for e in result.extremals if e.converged]
        rows.append({"case": f"{case[0]} -> {case[1]}",
                     "integrations_per_winding_found": [e.integrations for e in found],
                     "integrations_returned_winding": min(
                         found, key=lambda e: e.length).integrations,
                     "integrations": result.integrations,
                     "time_over_one_integration": solve / one,
                     "paper_integrations": paper_result.integrations,
                     "paper_over_fast_time": paper / solve,
                     "collocation_one_winding_over_shooting_time": direct / solve,
                     "one_integration_s": one})
        assert max(e.integrations for e in found) <= 12
    benchmark.pedantic(lambda: shoot(_problem(form, CASES[0]), extremal_integrator=integ,
                                     direct=direct_starts),
                       rounds=3 if QUICK else 20, iterations=1)
    record("speed_shooting", {"rows": rows})
    assert all(r["integrations_returned_winding"] <= 10 for r in rows)
    # Issue 13's bar: the whole solve of (1, 0) -> (21.5, 90 deg), every winding included.
    assert next(r for r in rows if r["case"] == "(1, 0) -> (21.5, 90)")["integrations"] <= 20


def test_peers_at_matched_accuracy(record):
    """Time to reach a relative length error, on (1, 0) -> (21.5, 45 deg)."""
    terrain = paraboloid()
    start = (1.0, 0.0)
    goal = (21.5 * math.cos(math.pi / 4), 21.5 * math.sin(math.pi / 4))
    exact = geodesic(lambda r: 2 * r, 1.0, 21.5, math.pi / 4).length
    form = Formulation(terrain, PolarChart())
    problem = Problem(form, (1.0, 0.0), (21.5, math.pi / 4))
    integ = ExtremalIntegrator(form, IntegratorOptions())
    shoot(problem, extremal_integrator=integ)
    # The mesh geodesic is one homotopy class and has no global start: the peer of the
    # local solve of one winding (the default adds the grid-graph start, timed apart).
    # The value-gradient certificate (about 10 integrations' worth) adds nothing to the
    # accuracy compared here; its cost is recorded beside.
    one_winding = FastOptions(windings=(0,), informed=False, value_gradient=False)
    ours_t, ours = _best_time(lambda: shoot(problem, extremal_integrator=integ,
                                            options=one_winding), 5)
    certified_t, _ = _best_time(lambda: shoot(problem, extremal_integrator=integ, options=replace(
        one_winding, value_gradient=True)), 5)
    informed_t, _ = _best_time(lambda: shoot(problem, extremal_integrator=integ,
                                             options=FastOptions(windings=(0,))), 5)
    ours_err = abs(ours.length - exact) / exact
    spacings = [0.8, 0.4, 0.2] if QUICK else [0.8, 0.4, 0.2, 0.1, 0.05]
    mesh, grid = [], []
    for h in spacings:
        t, m = _best_time(lambda h=h: baselines.mesh_geodesic(terrain, start, goal, spacing=h), 1)
        mesh.append((h, t, abs(m.length - exact) / exact, m.info["vertices"]))
        t, g = _best_time(lambda h=h: baselines.grid_shortest_path(terrain, start, goal,
                                                                    spacing=h), 1)
        grid.append((h, t, abs(g.length - exact) / exact))
    # Mesh: error ~ C h^2, time ~ T h^-q; fit both on the finest points and extrapolate.
    hs, ts, es = (np.array([m[i] for m in mesh]) for i in range(3))
    p_err = np.polyfit(np.log(hs[-3:]), np.log(es[-3:]), 1)
    p_time = np.polyfit(np.log(hs[-3:]), np.log(ts[-3:]), 1)
    ratios = {}
    for target in (1e-4, 1e-6, 1e-8):
        h_needed = math.exp((math.log(target) - p_err[1]) / p_err[0])
        measured = [m for m in mesh if m[2] <= target]
        t_mesh = measured[0][1] if measured else math.exp(np.polyval(p_time, math.log(h_needed)))
        ratios[f"{target:g}"] = {"mesh_time_s": t_mesh, "extrapolated": not measured,
                                 "mesh_spacing_needed": h_needed,
                                 "mesh_over_planner_time": t_mesh / ours_t,
                                 "grid16_reaches": any(g[2] <= target for g in grid)}
    record("speed_peers", {"planner_time_s": ours_t, "planner_rel_error": ours_err,
                           "planner_with_value_gradient_check_s": certified_t,
                           "planner_with_grid_start_time_s": informed_t,
                           "mesh": [dict(zip(("spacing", "time_s", "rel_error", "vertices"),
                                             m, strict=True)) for m in mesh],
                           "grid16": [dict(zip(("spacing", "time_s", "rel_error"), g,
                                               strict=True)) for g in grid],
                           "mesh_error_order": p_err[0], "at_accuracy": ratios})
    assert ours_err <= 1e-10
    assert 1.5 < p_err[0] < 2.5                                    # mesh converges as h^2
    assert min(g[2] for g in grid) > 1e-6                          # grid stalls at its bias
    # The goal is 1000x at 1e-8; the quick run extrapolates from coarse meshes only, whose
    # time grows more slowly than the fine ones', so it is held to a lower bar.
    assert ratios["1e-08"]["mesh_over_planner_time"] >= (100 if QUICK else 1000)
    # At 1e-6 the quick run extrapolates too (measured 18 to 25 across runs on 2 loaded
    # cores, the planner's solve including its certification, about 9 ms); the full run
    # measures the mesh there.
    assert ratios["1e-06"]["mesh_over_planner_time"] >= (10 if QUICK else 20)


def test_scaling_with_bspline_size_and_intervals(record):
    exact = paraboloid()
    problem_of = lambda t: Problem(Formulation(t, PolarChart()), (1.0, 0.0),  # noqa: E731
                                   (21.5, math.pi / 4))
    sizes = (64, 128, 256) if QUICK else (64, 128, 256, 512, 1024)
    bspline = []
    for n in sizes:
        axis = np.linspace(-30, 30, n)
        t0 = time.perf_counter()
        spline = sampled_terrain(axis, axis, sample(exact, axis, axis))
        problem = problem_of(spline)
        shoot(problem, direct=direct_starts)         # builds the integrators
        build = time.perf_counter() - t0
        # The scaling of the search itself; the value-gradient certificate (forward
        # sensitivities held to the path's tolerance, which knots slow down) apart.
        bare = FastOptions(value_gradient=False)
        t, r = _best_time(lambda p=problem, o=bare: shoot(p, options=o, direct=direct_starts),
                          4)                                     # min of 4: CI noise
        checked, _ = _best_time(lambda p=problem: shoot(p, direct=direct_starts), 1)
        bspline.append({"samples": n, "time_s": t, "fit_and_build_s": build,
                        "with_value_gradient_check_s": checked, "converged": r.converged})
    colloc = []
    form_problem = problem_of(exact)
    for N in ((25, 50, 100) if QUICK else (25, 50, 100, 200, 400)):
        t, r = _best_time(lambda N=N: collocate(form_problem, CollocationOptions(
            intervals=N, windings=(0,), max_refinements=0)), 1)
        colloc.append({"intervals": N, "time_s": t, "iterations": r.iterations})
    record("scaling", {"bspline": bspline, "collocation": colloc})
    assert all(b["converged"] for b in bspline)
    # Local support keeps one evaluation's cost flat; what grows is the number of steps and
    # of the Ritz start's nodes, the path crossing more knots (where the bicubic's third
    # derivatives jump). Held: at most half as fast as the samples per axis (measured
    # 64 -> 1024: 3 to 4x, for 16x); over the quick run's 64 -> 256 (2.0 to 2.2x of
    # 0.06 s, for 4x) at most 3/4 as fast, which a cost per evaluation that grew with the
    # table (4x) would still fail.
    grow = sizes[-1] / sizes[0]
    assert bspline[-1]["time_s"] < bspline[0]["time_s"] * grow * (0.75 if QUICK else 0.5)


def test_jit_speedup(record, tmp_path, monkeypatch):
    """The extremal right-hand side compiled with the machine's C compiler, cached on disk:
    per-solve speed-up, and the first solve with compilation and from the cache."""
    from planner.scenarios import horseshoe
    monkeypatch.setenv("PLANNER_CACHE_DIR", str(tmp_path))
    axis = np.linspace(-30, 30, 64)
    spline = sampled_terrain(axis, axis, sample(paraboloid(), axis, axis))
    rows = []
    cases = (("paraboloid", paraboloid, (21.5, math.pi / 4)),
             ("horseshoe", horseshoe, (21.5, math.pi / 4)),
             ("paraboloid B-spline 64^2", lambda: spline, (21.5, math.pi / 4)))
    for name, terrain_of, goal in cases[:1] if QUICK else cases:        # each compiles
        times = {}
        for build in ("plain", "compile", "cache"):       # a new formulation each time
            problem = Problem(Formulation(terrain_of(), PolarChart()), (1.0, 0.0), goal)
            options = IntegratorOptions(jit=build != "plain")
            t0 = time.perf_counter()
            shoot(problem, integrator=options)            # builds (compiles or loads) once
            first = time.perf_counter() - t0
            t, result = _best_time(lambda o=options, p=problem: shoot(p, integrator=o),
                                   2 if QUICK else 5)
            times[build] = (first, t, result.length)
        rows.append({"terrain": name, "solve_s": times["plain"][1],
                     "solve_jit_s": times["cache"][1],
                     "speedup": times["plain"][1] / times["cache"][1],
                     "first_solve_s": times["plain"][0],
                     "first_solve_with_compile_s": times["compile"][0],
                     "first_solve_from_cache_s": times["cache"][0]})
        assert times["cache"][2] == pytest.approx(times["plain"][2], rel=1e-12)
        assert times["cache"][0] < times["compile"][0]
    record("speed_jit", {"rows": rows})


def test_what_each_speedup_bought(record, tmp_path, monkeypatch):
    """The integrator choices one at a time, on B-spline terrains (integrators built):
    BDF with the sensitivities at the path's tolerance, then Adams, then the second
    sensitivity pass, then the compiled right-hand side."""
    monkeypatch.setenv("PLANNER_CACHE_DIR", str(tmp_path))
    path_tol = IntegratorOptions().reltol
    steps = [("bdf, coupled tolerances", IntegratorOptions(stiff=True, sensitivity_tol=path_tol)),
             ("adams, coupled tolerances", IntegratorOptions(sensitivity_tol=path_tol)),
             ("adams, second sensitivity pass", IntegratorOptions()),
             ("adams, second pass, jit", IntegratorOptions(jit=True))]
    rows = []
    for n in ((64,) if QUICK else (64, 1024)):
        axis = np.linspace(-30, 30, n)
        spline = sampled_terrain(axis, axis, sample(paraboloid(), axis, axis))
        problem = Problem(Formulation(spline, PolarChart()), (1.0, 0.0), (21.5, math.pi / 4))
        times, lengths = [], []
        for _, options in steps:
            shoot(problem, integrator=options)                    # build (and compile)
            # Two timings even in the quick run: one alone had measured the whole ladder
            # 1.3x where it is 2 to 2.7x (this machine's speed changes within a process).
            t, result = _best_time(lambda o=options, p=problem: shoot(p, integrator=o), 2)
            assert result.converged, result.message
            times.append(t)
            lengths.append(result.length)
        for (label, _), t, before in zip(steps, times, [times[0], *times[:-1]], strict=True):
            rows.append({"samples": n, "step": label, "plan_s": t, "over_previous": before / t,
                         "over_bdf": times[0] / t})
        assert max(lengths) - min(lengths) <= 1e-9 * min(lengths)
    record("speed_steps", {"rows": rows})
    # Adams and the second sensitivity pass each pay on the largest terrain, and the whole
    # ladder 3x (measured 64 -> 1024: see the results). The compiled right-hand side is not
    # held here: with the other windings pruned by their bounds the plan is one integration
    # and the value check, and its gain (speed_jit, per solve) is within one timing's noise
    # (0.95x and 1.2x in two runs). The quick run has only the 64^2 terrain, where the
    # last two steps gain 10-20 %: there only the whole ladder is held, at 1.25x (it
    # measured 1.4 to 1.8x once the plan was one integration; 2.8x when it was nine).
    large = [r for r in rows if r["samples"] == rows[-1]["samples"]]
    if QUICK:
        assert large[-1]["over_bdf"] > 1.25
    else:
        assert all(r["over_previous"] > 1.0 for r in large[1:3])
        assert large[-1]["over_bdf"] > 3.0


def test_bspline_dem_against_the_analytic_terrain(record):
    """The horseshoe as users meet it, a 161^2-sample B-spline DEM, against its analytic
    form: the default plan warm (integrators built), the same case and options, the two
    timed in turn (:func:`conftest.interleaved_timing`: timed one after the other, the
    ratio had come out 3.5 in one run and 2.5 in the last, where in turn it measured 2.2
    for both that run's code and the one before)."""
    from planner.scenarios import scenario_terrain
    rows, plans = {}, {}
    for name in ("horseshoe", "horseshoe:bspline"):
        problem = Problem(Formulation(scenario_terrain(name), PolarChart()), (1.0, 0.0),
                          (21.5, math.pi / 4))
        result = shoot(problem, direct=direct_starts)         # build
        assert result.converged, result.message
        rows[name] = {"integrations": result.integrations, "length": result.length,
                      "start_source": result.info["start_source"]}
        plans[name] = lambda p=problem: shoot(p, direct=direct_starts)
    for name, t in interleaved_timing(plans, 2 if QUICK else 8).items():
        rows[name]["time_s"] = t
    ratio = rows["horseshoe:bspline"]["time_s"] / rows["horseshoe"]["time_s"]
    record("speed_bspline", {"rows": rows, "bspline_over_analytic_time": ratio})
    # The fit's own error, not the planner's, separates the two lengths.
    assert rows["horseshoe:bspline"]["length"] == pytest.approx(rows["horseshoe"]["length"],
                                                                rel=1e-4)
    # Issue 13's bars: the analytic terrain's integrations or fewer (the Ritz start on the
    # knot lines), and within 3x its time (105x before the spline became an SX call,
    # 5.6-7.3x as one casadi.bspline call per derivative, 2.6-3.4x as its piecewise
    # polynomial with the collocation start); the quick run's one timing gets slack.
    assert rows["horseshoe:bspline"]["integrations"] <= rows["horseshoe"]["integrations"]
    assert ratio <= (5 if QUICK else 3)


def test_collocation_first_call_and_warm(record):
    """``plan(method="collocation")`` as issue 13 measures it: the first call on a fresh
    terrain (its NLPs built on the way) and warm (best of five), with IPOPT's iterations over
    every start and refinement, on the horseshoe (1, 0) -> (21.5, 45 deg) and haro-1."""
    from planner.api import plan
    from planner.scenarios import SCENARIOS
    rows = {}
    for name, goal in (("horseshoe", (21.5, math.pi / 4)), ("haro-1", (45.0, 0.0))):
        start = (1.0, 0.0) if name == "horseshoe" else (5.0, 0.0)
        terrain = SCENARIOS[name].build()
        first, result = _best_time(lambda t=terrain, g=goal, s=start: plan(
            t, chart_start=s, chart_goal=g, method="collocation"), 1)
        warm, again = _best_time(lambda t=terrain, g=goal, s=start: plan(
            t, chart_start=s, chart_goal=g, method="collocation"), 2 if QUICK else 5)
        assert result.converged and again.converged, result.message
        assert again.length == pytest.approx(result.length, rel=1e-12)
        rows[name] = {"first_call_s": first, "warm_s": warm, "ipopt_iterations": again.iterations,
                      "length": again.length}
    record("speed_collocation", {"rows": rows})
    # Issue 13's iteration bar (its timings are the file's, not an assertion).
    assert rows["horseshoe"]["ipopt_iterations"] <= 60


#: Issue 13's sweep: world pairs drawn uniformly in [-SWEEP_BOX, SWEEP_BOX]^2 of the
#: horseshoe DEM, at least SWEEP_SEPARATION apart, seeded.
SWEEP_BOX, SWEEP_SEPARATION, SWEEP_SEED = 14.0, 5.0, 20261215


def _random_pairs(count: int) -> list[tuple[float, float, float, float]]:
    rng = np.random.default_rng(SWEEP_SEED)
    pairs = []
    while len(pairs) < count:
        a, b = rng.uniform(-SWEEP_BOX, SWEEP_BOX, (2, 2))
        if math.dist(a, b) >= SWEEP_SEPARATION:
            pairs.append((*a.round(3), *b.round(3)))
    return pairs


def test_sweep_of_random_pairs_on_the_bspline_dem(record, tmp_path):
    """``planner sweep --pairs`` as a user runs it (a fresh process, ``--workers 2``) on
    issue 13's 200 seeded random world pairs of horseshoe:bspline, end to end (its goal:
    two minutes). Each row's own solve time says where the time goes."""
    import csv
    import subprocess
    import sys
    count = 1 if QUICK else 200
    pairs_csv, out_csv = tmp_path / "pairs.csv", tmp_path / "out.csv"
    pairs_csv.write_text("start_x,start_y,goal_x,goal_y\n" + "".join(
        ",".join(f"{v:.3f}" for v in p) + "\n" for p in _random_pairs(count)))
    began = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "planner", "sweep", "-q", "--terrain",
                          "horseshoe:bspline", "--pairs", str(pairs_csv), "--workers", "2",
                          "--csv", str(out_csv)], capture_output=True, text=True)
    wall = time.perf_counter() - began
    rows = list(csv.DictReader(out_csv.open()))
    converged = sum(r["converged"] == "True" for r in rows)
    # Exit status 1 says some pair did not converge (each row says why).
    assert run.returncode == (0 if converged == count else 1), run.stderr
    assert len(rows) == count
    solve = sorted((float(r["solve_time_s"]), r) for r in rows)
    slowest = [{k: r[k] for k in ("start_x", "start_y", "goal_x", "goal_y", "converged",
                                  "integrations", "message")} | {"solve_time_s": t}
               for t, r in solve[::-1][:5]]
    record("speed_sweep", {
        "pairs": count, "workers": 2, "wall_s": wall,
        "converged": converged,
        "median_solve_s": float(np.median([t for t, _ in solve])),
        "total_solve_s": float(sum(t for t, _ in solve)),
        "slowest": slowest})
