"""Determinism, time limits, and bad options: failures are explained, never silent."""

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from planner.charts import PolarChart
from planner.collocation import CollocationOptions
from planner.errors import DomainError, InfeasibleProblem, OptionError, TerrainError
from planner.integrator import IntegratorOptions
from planner.paper import PaperOptions
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS
from planner.shooting import FastOptions, shoot
from planner.terrain import paraboloid

ROOT = Path(__file__).resolve().parents[1]


def _run(*args):
    out = subprocess.run([sys.executable, "-m", "planner.cli", "plan", *args, "--json", "-"],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    data = json.loads(out.stdout)
    data.pop("solve_time_s")              # the documented run-dependent keys
    data.pop("timings", None)
    return data


@pytest.mark.parametrize("args", [
    ["--start", "1,0", "--goal", "21.5,90"],
    ["--start", "1,0", "--goal", "21.5,90", "--mode", "paper", "--seed", "3"],
    ["--formulation", "geodesic", "--start-xy", "1,0", "--goal-xy", "15.2,15.2"]])
def test_same_input_gives_identical_json_across_processes(args):
    args = ["--terrain", "horseshoe", *args]
    assert _run(*args) == _run(*args)


def test_time_limit_ends_as_not_converged():
    sc = SCENARIOS["forbidden"]
    problem = Problem(Formulation(sc.build(), PolarChart()), sc.cases[0].start_rad,
                      sc.cases[0].goal_rad)
    unlimited = shoot(problem)
    assert unlimited.converged, unlimited.message
    result = shoot(problem, time_limit=unlimited.solve_time_s / 10)
    assert not result.converged and "time limit" in result.message
    assert math.isnan(result.length)
    assert result.solve_time_s < 5


def _jacksboro_problem():
    from planner.charts import auto_pole
    from planner.scenarios import jacksboro
    a, b = (3000.0, 3000.0), (26000.0, 28000.0)
    chart = PolarChart(auto_pole(a, b))
    return Problem(Formulation(jacksboro(), chart), chart.to_chart(*a), chart.to_chart(*b))


def test_time_limit_bounds_collocation_the_global_search_and_both():
    # Unlimited, each takes more than twice its limit on Jacksboro, even warm (an AMD EPYC
    # with AVX-512: collocation 0.41 s, the global search 0.77, both 1.1; the global
    # search's default plan alone about 0.5 s, so it has certified nothing at 0.2 s; a
    # limit of 0.5 s had let the collocation converge there). Each stops within the limit
    # plus the integration or IPOPT iteration under way (one integration on this DEM:
    # 0.4 s) and says so.
    from planner.collocation import collocate
    from planner.search import plan_global
    from planner.verification import cross_check
    problem = _jacksboro_problem()
    runs = {"collocation": (0.15, lambda: collocate(problem, time_limit=0.15)),
            "global": (0.2, lambda: plan_global(problem, time_limit=0.2)),
            "both": (0.4, lambda: cross_check(problem, time_limit=0.4)[0])}
    for name, (limit, run) in runs.items():
        t = time.perf_counter()
        result = run()
        elapsed = time.perf_counter() - t
        assert not result.converged and "time limit" in result.message, (name, result.message)
        assert result.info["time_limit_reached"] and math.isnan(result.length), name
        assert elapsed < limit + 1.0, (name, elapsed)


def test_time_limit_bounds_the_geodesic():
    # Its NLPs built by a first run (a build is not interrupted), the geodesic stops at
    # the limit too: IPOPT at its next iteration, the shooting before its next Newton step.
    from planner.geodesic import plan_geodesic
    from planner.scenarios import horseshoe
    terrain, start, goal = horseshoe(), (1.0, 0.0), (15.2, 15.2)
    full = plan_geodesic(terrain, start, goal)
    assert full.converged
    limit = full.solve_time_s / 5          # 0.1 s where the test was last measured
    t = time.perf_counter()
    result = plan_geodesic(terrain, start, goal, time_limit=limit)
    assert time.perf_counter() - t < limit + 0.3
    assert not result.converged and result.info["time_limit_reached"]
    assert "time limit reached" in result.message and result.status == 3


def test_a_refinement_starts_only_when_its_scaled_cost_fits():
    # The last solve took 0.4 s on 100 intervals: on 200 it is expected to take 0.8 s,
    # which fits in the second left; on 300, 1.2 s, which does not.
    from planner.transcription import refinement_fits
    deadline = time.perf_counter() + 1.0
    assert refinement_fits(deadline, 0.4, 100, 200)
    assert not refinement_fits(deadline, 0.4, 100, 300)


def test_geodesic_shooting_integrates_nothing_past_its_deadline():
    from planner.geodesic import LATE_SHOOTING, integrate_geodesic, shoot_geodesic
    from planner.scenarios import horseshoe
    terrain, start, goal = horseshoe(), (1.0, 0.0), (15.2, 15.2)
    result = shoot_geodesic(terrain, start, goal, heading=0.8, length=25.0,
                            deadline=time.perf_counter() - 1.0)
    assert not result.converged and result.message == LATE_SHOOTING
    assert result.history == []
    # The one integration the benchmarks count in: the path from (heading, length).
    states = integrate_geodesic(terrain, start, 0.8, 25.0)
    assert states.shape[0] == 4 and np.all(np.isfinite(states))
    x, y = np.r_[start[0], states[0]], np.r_[start[1], states[1]]
    arc = np.sum(np.sqrt(np.diff(x) ** 2 + np.diff(y) ** 2 + np.diff(terrain(x, y)) ** 2))
    # Unit 3D speed: the length it was given, which its samples' polyline bounds below.
    assert 25.0 * (1 - 2e-4) < arc <= 25.0 * (1 + 1e-12)


def test_the_cli_has_a_default_time_limit_and_reports_it():
    from planner.cli import DEFAULT_TIME_LIMIT
    run = _plan_cli("--json", "-")
    assert run.returncode == 0 and json.loads(run.stdout)["time_limit_s"] == DEFAULT_TIME_LIMIT
    for bad in ("0", "-1", "inf", "nan"):
        run = _plan_cli("--time-limit", bad)
        assert run.returncode == 2 and "--time-limit" in run.stderr
        assert len(run.stderr.strip().splitlines()) == 1, run.stderr


@pytest.mark.parametrize("make", [
    lambda: IntegratorOptions(abstol=-1), lambda: IntegratorOptions(method="magic"),
    lambda: IntegratorOptions(step=0), lambda: FastOptions(tol=0), lambda: FastOptions(max_iter=0),
    lambda: PaperOptions(zeta=-1), lambda: PaperOptions(M=0), lambda: PaperOptions(root="x"),
    lambda: CollocationOptions(intervals=0), lambda: CollocationOptions(degree=0),
    lambda: CollocationOptions(degree=12), lambda: CollocationOptions(scheme="lobatto"),
])
def test_nonsensical_options_are_option_errors(make):
    with pytest.raises(OptionError):
        make()


def test_bad_points_are_specific_errors():
    form = Formulation(paraboloid(), PolarChart())
    with pytest.raises(DomainError, match="pole"):
        Problem(form, (0.0, 0.0), (5.0, 1.0))
    with pytest.raises(DomainError, match="outside"):
        Problem(form, (1.0, 0.0), (500.0, 1.0))
    with pytest.raises(InfeasibleProblem, match="same r"):
        Problem(form, (3.0, 0.0), (3.0, 1.0))
    with pytest.raises(DomainError, match="finite"):
        Problem(form, (math.nan, 0.0), (3.0, 1.0))


def test_python_terrain_that_raises_is_a_terrain_error(tmp_path):
    from planner.readers import load_terrain
    (tmp_path / "bad.py").write_text("def f(x, y):\n    raise ValueError('boom')\n")
    with pytest.raises(TerrainError, match="boom"):
        load_terrain(f"{tmp_path / 'bad.py'}:f")
    (tmp_path / "syntax.py").write_text("def f(x, y) return x\n")
    with pytest.raises(TerrainError, match="cannot import"):
        load_terrain(f"{tmp_path / 'syntax.py'}:f")


def test_a_path_that_leaves_the_domain_says_where():
    import casadi as ca

    from planner.terrain import from_function
    # A hill in the way pushes the path across y = -1, the edge of this narrow domain.
    terrain = from_function(lambda x, y: 30 * ca.exp(-((x - 3) ** 2 + (y - 0.2) ** 2) / 0.5),
                            (-10, 10, -1.0, 1.2))
    result = shoot(Problem(Formulation(terrain, PolarChart()), (1.0, 0.0), (5.0, 0.05)))
    assert not result.converged
    assert "leaves the terrain domain at (x, y) = (" in result.message
    assert result.path is not None and result.path.y.min() < -1.0


def test_jit_gives_the_same_extremal_caches_it_and_falls_back_without_a_compiler(
        tmp_path, monkeypatch):
    from planner.integrator import integrator_for
    monkeypatch.setenv("PLANNER_CACHE_DIR", str(tmp_path / "jit"))
    jit = IntegratorOptions(jit=True)
    # Newton from a costate off the root, so that the sensitivities' right-hand side is
    # compiled too (Clairaut's predictor is exact on the paraboloid: no Newton at all);
    # without the value-function check, which loads that library once more (jit_cached
    # says what the last load did).
    newton = FastOptions(initial_costate=-0.1, windings=(0,), value_gradient=False)
    lengths = []
    for build in ("compiled", "cached"):            # a new formulation: new CasADi graphs
        form = Formulation(paraboloid(), PolarChart())
        problem = Problem(form, (1.0, 0.0), (21.5, math.radians(45)))
        compiled = shoot(problem, newton, integrator=jit)
        integ = integrator_for(form, jit)
        assert integ.jit_active and integ.jit_cached == (build == "cached")
        lengths.append(compiled.length)
        if build == "compiled":
            libraries = sorted(p.name for p in (tmp_path / "jit").glob("*.so"))
    assert sorted(p.name for p in (tmp_path / "jit").glob("*.so")) == libraries
    assert len(libraries) == 2 and all((tmp_path / "jit" / f"{n}.sha256").is_file()
                                       for n in libraries)
    plain = shoot(problem)
    assert compiled.converged and lengths == pytest.approx([plain.length] * 2, rel=1e-12)
    # A damaged cache is rebuilt: one library truncated to half (a later process that
    # loaded it died of SIGBUS), the other replaced by garbage. New files, not the ones
    # this process has mapped.
    first, second = (tmp_path / "jit" / name for name in libraries)
    data = first.read_bytes()
    first.unlink()
    first.write_bytes(data[: len(data) // 2])
    second.unlink()
    second.write_bytes(b"not a library")
    script = ("import math; from planner.charts import PolarChart; "
              "from planner.problem import Formulation, Problem; "
              "from planner.integrator import IntegratorOptions, integrator_for; "
              "from planner.shooting import FastOptions, shoot; "
              "from planner.terrain import paraboloid; "
              "f = Formulation(paraboloid(), PolarChart()); o = IntegratorOptions(jit=True); "
              "r = shoot(Problem(f, (1.0, 0.0), (21.5, math.radians(45))), "
              "FastOptions(initial_costate=-0.1, windings=(0,)), integrator=o); "
              "i = integrator_for(f, o); print(i.jit_active, i.jit_cached, repr(r.length))")
    import subprocess
    import sys
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120)
    active, cached, length = run.stdout.split()
    assert (active, cached) == ("True", "False"), run.stderr[-1000:]
    assert float(length) == pytest.approx(plain.length, rel=1e-12)
    missing = IntegratorOptions(jit=True, compiler="no-such-compiler-here")
    fallback = shoot(problem, integrator=missing)
    assert not integrator_for(form, missing).jit_active
    assert "no-such-compiler-here" in integrator_for(form, missing).jit_error
    assert fallback.converged and fallback.length == pytest.approx(plain.length, rel=1e-12)


def test_every_json_block_is_strict_json(tmp_path):
    # A terrain of 1e300 (x^2 + y^2) overflows everything: the comparison block of
    # --method both once carried NaN, which strict JSON readers refuse.
    f = tmp_path / "huge.py"
    f.write_text("def f(x, y):\n    return 1e300 * (x**2 + y**2)\n")
    out = tmp_path / "both.json"
    run = subprocess.run([sys.executable, "-m", "planner", "plan", "--terrain", f"{f}:f",
                          "--start", "1,0", "--goal", "5,45", "--method", "both", "--json",
                          str(out)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1, run.stderr
    text = out.read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert "NaN" not in text and "Infinity" not in text


def _plan_cli(*extra, stdout=subprocess.PIPE):
    return subprocess.run([sys.executable, "-m", "planner", "plan", "--terrain", "paraboloid",
                           "--start", "1,0", "--goal", "21.5,45", *extra], stdout=stdout,
                          stderr=subprocess.PIPE, text=True, timeout=120)


def test_output_never_destroys_what_is_at_the_path(tmp_path):
    import os
    import stat
    import threading
    real = tmp_path / "real.json"
    real.write_text("old")
    os.chmod(real, 0o640)
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert _plan_cli("--json", str(link)).returncode == 0
    assert link.is_symlink() and json.loads(real.read_text())["converged"]
    assert stat.S_IMODE(real.stat().st_mode) == 0o640               # its mode is kept
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    assert _plan_cli("--json", str(fifo)).returncode == 0
    reader.join(timeout=60)
    assert stat.S_ISFIFO(fifo.stat().st_mode) and json.loads(got[0])["converged"]
    assert _plan_cli("--json", os.devnull).returncode == 0
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)
    new = tmp_path / "new.json"
    assert _plan_cli("--json", str(new)).returncode == 0
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(new.stat().st_mode) == 0o666 & ~umask


@pytest.mark.parametrize("make_target", [
    lambda d: str(d),                                   # an existing directory
    lambda d: str(d / ("a" * 300 + ".json")),           # a name too long for the system
])
def test_a_bad_output_path_is_one_line_before_solving(tmp_path, make_target):
    run = _plan_cli("--json", make_target(tmp_path))
    assert run.returncode == 2 and run.stderr.count("\n") == 1
    assert run.stderr.startswith("planner: error: cannot write")
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*.tmp"))


def test_every_output_is_checked_before_any_is_written(tmp_path):
    # --json ok.json --plot UNWRITABLE wrote ok.json, then failed. /proc takes no files,
    # for root too (whose os.access says every folder is writable).
    ok = tmp_path / "ok.json"
    run = _plan_cli("--json", str(ok), "--plot", "/proc/planner-test.png")
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert run.stderr.startswith("planner: error: cannot write '/proc/planner-test.png'")
    assert not ok.exists() and list(tmp_path.iterdir()) == []


def test_sweep_and_compare_outputs_are_checked_before_solving(tmp_path):
    # sweep --csv DIR failed after all the solving, compare --out FILE was a traceback.
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("start_r,start_theta_deg,goal_r,goal_theta_deg\n1,0,21.5,45\n")
    taken = tmp_path / "taken"
    taken.write_text("keep me")
    runs = {
        "sweep --csv DIR": ["sweep", "--terrain", "paraboloid", "--pairs", str(pairs),
                            "--csv", str(tmp_path)],
        "sweep --plot DIR": ["sweep", "--terrain", "paraboloid", "--start", "1,0",
                             "--goal", "21.5,45", "--lambda", "-1:1:3", "--plot",
                             str(tmp_path / "d.png")],
        "compare --out FILE": ["compare", "--quick", "--out", str(taken)],
    }
    (tmp_path / "d.png").mkdir()
    for what, args in runs.items():
        began = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "planner", *args], capture_output=True,
                             text=True, timeout=120)
        assert run.returncode == 2 and run.stderr.count("\n") == 1, (what, run.stderr)
        assert run.stderr.startswith("planner: error: cannot write"), (what, run.stderr)
        assert time.perf_counter() - began < 15, what          # refused before solving
    assert taken.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.png", "pairs.csv", "taken"]


def test_a_full_stdout_is_one_line():
    with open("/dev/full", "w") as full:
        run = _plan_cli("--json", "-", stdout=full)
    assert run.returncode == 2
    assert run.stderr == "planner: error: cannot write to stdout: No space left on device\n"


def test_domain_edges_are_exact():
    # 1e-7 outside: refused, and the message shows the digits that put it outside;
    # 1e-8 outside (within rounding of the edge): accepted, and its path is not then
    # called a domain exit (both checks use Terrain.edge_tolerance).
    from planner.charts import CartesianChart
    form = Formulation(paraboloid(), CartesianChart())
    with pytest.raises(DomainError, match=r"\(60\.0000001, 0\) is outside"):
        Problem(form, (0.0, 1.0), (60.0000001, 0.0))
    result = shoot(Problem(form, (0.0, 1.0), (60.00000001, 0.0)))
    assert result.converged, result.message


def test_sys_exit_in_a_terrain_module_is_an_error(tmp_path):
    from planner.readers import load_terrain
    module = tmp_path / "quits.py"
    module.write_text("import sys\nsys.exit(3)\n\ndef f(x, y):\n    return x\n")
    with pytest.raises(TerrainError, match=r"calls sys\.exit\(3\)"):
        load_terrain(f"{module}:f")


def test_results_read_as_scipy_optimize_results():
    from planner.api import plan
    from planner.result import STATUS
    terrain = paraboloid()
    ok = plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, math.pi / 4))
    assert (ok.success, ok.status, ok.nit, ok.nfev) == (True, 0, ok.iterations, ok.integrations)
    assert ok.fun == ok.length == ok["length"] and ok.x[0] == ok.lambda0
    assert ok["grid_length"] == ok.info["grid_length"] and "fun" in ok.keys()
    with pytest.raises(KeyError):
        ok["no such key"]
    assert f"fun={ok.length:.12g}" in repr(ok) and "status=0" in repr(ok)
    sc = SCENARIOS["forbidden"]
    binding = plan(sc.build(), chart_start=sc.cases[1].start_rad,
                   chart_goal=sc.cases[1].goal_rad)
    assert (binding.success, binding.status, binding.fun) == (False, 2, None)
    assert "nan" not in repr(binding) and "fun=" not in repr(binding)
    late = shoot(Problem(Formulation(sc.build(), PolarChart()), sc.cases[0].start_rad,
                         sc.cases[0].goal_rad), time_limit=1e-3)
    assert late.status == 3 and set(STATUS) == {0, 1, 2, 3}
