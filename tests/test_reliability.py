"""Determinism, time limits, and bad options: failures are explained, never silent."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from planner.charts import PolarChart
from planner.collocation import CollocationOptions
from planner.errors import DomainError, InfeasibleProblem, OptionError, TerrainError
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS
from planner.shooting import FastOptions, IntegratorOptions, PaperOptions, shoot
from planner.terrain import paraboloid

ROOT = Path(__file__).resolve().parents[1]


def _run(*args):
    out = subprocess.run([sys.executable, "-m", "planner.cli", "plan", *args, "--json", "-"],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    data = json.loads(out.stdout)
    data.pop("solve_time_s")
    return data


@pytest.mark.parametrize("extra", [[], ["--mode", "paper", "--seed", "3"]])
def test_same_input_gives_identical_json_across_processes(extra):
    args = ["--terrain", "horseshoe", "--start", "1,0", "--goal", "21.5,90", *extra]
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
    from planner.shooting import integrator_for
    monkeypatch.setenv("PLANNER_CACHE_DIR", str(tmp_path / "jit"))
    jit = IntegratorOptions(jit=True)
    lengths = []
    for build in ("compiled", "cached"):            # a new formulation: new CasADi graphs
        form = Formulation(paraboloid(), PolarChart())
        problem = Problem(form, (1.0, 0.0), (21.5, math.radians(45)))
        compiled = shoot(problem, integrator=jit)
        integ = integrator_for(form, jit)
        assert integ.jit_active and integ.jit_cached == (build == "cached")
        lengths.append(compiled.length)
        if build == "compiled":
            libraries = sorted(p.name for p in (tmp_path / "jit").iterdir())
    assert sorted(p.name for p in (tmp_path / "jit").iterdir()) == libraries
    assert len(libraries) == 2 and all(n.endswith(".so") for n in libraries)
    plain = shoot(problem)
    assert compiled.converged and lengths == pytest.approx([plain.length] * 2, rel=1e-12)
    for name in libraries:     # a damaged cache is rebuilt (new files: these are loaded)
        (tmp_path / "jit" / name).unlink()
        (tmp_path / "jit" / name).write_bytes(b"not a library")
    script = ("import math; from planner.charts import PolarChart; "
              "from planner.problem import Formulation, Problem; "
              "from planner.shooting import IntegratorOptions, integrator_for, shoot; "
              "from planner.terrain import paraboloid; "
              "f = Formulation(paraboloid(), PolarChart()); o = IntegratorOptions(jit=True); "
              "r = shoot(Problem(f, (1.0, 0.0), (21.5, math.radians(45))), integrator=o); "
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
