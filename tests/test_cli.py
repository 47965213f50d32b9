"""The command line: the JSON contract, the figure, and one-line errors."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from planner.cli import main

ROOT = Path(__file__).resolve().parents[1]

CONTRACT = {"method", "formulation", "mode", "converged", "message", "length", "lambda0",
            "max_abs_dH_du", "iterations", "integrations", "solve_time_s", "extremals", "path"}
PATH_KEYS = {"s", "state", "x", "y", "z", "costate", "dH_du"}


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "planner.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)


def test_plan_writes_the_json_contract_and_the_figure(tmp_path):
    out, png = tmp_path / "sub" / "fig12.json", tmp_path / "fig12.png"
    rc = main(["plan", "--terrain", "paraboloid", "--start", "1,0", "--goal", "21.5,45",
               "--json", str(out), "--plot", str(png)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert CONTRACT <= set(data)
    assert PATH_KEYS <= set(data["path"])
    assert data["method"] == "shooting" and data["formulation"] == "polar"
    assert data["mode"] == "fast" and data["converged"] is True
    assert {"turn_deg", "length", "lambda0"} <= set(data["extremals"][0])
    assert sorted(round(e["turn_deg"]) for e in data["extremals"]) == [-315, 45, 405]
    n = len(data["path"]["s"])
    assert all(len(data["path"][k]) == n for k in PATH_KEYS)
    assert data["path"]["state"][-1] == pytest.approx(math.radians(45))   # radians
    assert data["length"] == pytest.approx(462.0589190666, rel=1e-9)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000


def test_json_to_stdout_and_cartesian(capsys):
    rc = main(["plan", "--terrain", "paraboloid", "--formulation", "cartesian",
               "--start-xy", "0,0", "--goal-xy", "20,20", "--json", "-"])
    data = json.loads(capsys.readouterr().out)
    assert data["formulation"] == "cartesian"
    assert rc == (0 if data["converged"] else 1)
    assert data["converged"] or data["message"]


def test_paper_mode_and_world_points(capsys):
    rc = main(["plan", "--terrain", "paraboloid", "--start-xy", "5,0", "--goal", "25,270",
               "--mode", "paper", "--json", "-"])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0 and data["mode"] == "paper" and data["converged"]
    assert data["outer_iterations"] + data["newton_iterations"] == data["iterations"]


def test_python_function_terrain(tmp_path):
    module = tmp_path / "bowl.py"
    module.write_text("def bowl(x, y):\n    return 0.25 * (x**2 + y**2)\n")
    result = run_cli("plan", "--terrain", f"{module}:bowl", "--start", "2,0", "--goal",
                     "10,60", "--json", str(tmp_path / "o.json"))
    assert result.returncode == 0, result.stderr
    assert json.loads((tmp_path / "o.json").read_text())["converged"]


@pytest.mark.parametrize("args, message", [
    (["--terrain", "nowhere", "--start", "1,0", "--goal", "2,0"], "unknown terrain"),
    (["--terrain", "paraboloid", "--start", "1,0"], "--goal"),
    (["--terrain", "paraboloid", "--start", "0,0", "--goal", "2,10"], "pole"),
    (["--terrain", "paraboloid", "--start", "3,0", "--goal", "3,40"], "same r"),
    (["--terrain", "paraboloid", "--start", "1,0", "--goal", "99,40"], "outside"),
    (["--terrain", "paraboloid", "--start", "1;0", "--goal", "2,40"], "two numbers"),
    (["--terrain", "paraboloid", "--start", "1,0", "--goal", "2,40", "--mode", "slow"],
     "invalid choice"),
    (["--terrain", "missing.py:f", "--start", "1,0", "--goal", "2,40"], "does not exist"),
    (["--terrain", "paraboloid", "--formulation", "cartesian", "--start", "1,0",
      "--goal", "2,40"], "cartesian"),
    (["--terrain", "paraboloid", "--formulation", "geodesic", "--start-xy", "3,4",
      "--goal-xy", "3,4"], "same point"),
    (["--terrain", "paraboloid", "--formulation", "geodesic", "--start-xy", "3,4",
      "--goal-xy", "300,4"], "outside"),
    # A step that would need 2e10 fixed steps (153 GiB), a negative seed, a negative
    # mobility height: one line each, not a traceback or a silent acceptance.
    (["--terrain", "paraboloid", "--start", "1,0", "--goal", "21.5,45", "--integrator",
      "rk", "--step", "1e-9"], "fixed steps"),
    (["--terrain", "paraboloid", "--start", "1,0", "--goal", "21.5,45", "--mode", "paper",
      "--seed", "-5"], "seed"),
    (["--terrain", "paraboloid", "--start", "1,0", "--goal", "21.5,45",
      "--mobility-height", "-3"], "mobility-height"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    out = tmp_path / "never.json"
    result = run_cli("plan", *args, "--json", str(out))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("planner: error:"), result.stderr
    assert message in lines[0]
    assert "Traceback" not in result.stderr
    assert not out.exists()


def test_readme_python_example_runs():
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert blocks, "README has no python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    assert namespace["result"].converged


def test_method_both_writes_both_results_and_the_comparison(capsys):
    rc = main(["plan", "--terrain", "paraboloid", "--start", "5,45", "--goal", "25,270",
               "--method", "both", "--json", "-"])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert set(data) == {"shooting", "collocation", "comparison"}
    assert data["collocation"]["method"] == "collocation"
    assert data["collocation"]["intervals"] == 100 and data["collocation"]["degree"] == 3
    assert CONTRACT <= set(data["collocation"]) and CONTRACT <= set(data["shooting"])
    assert set(data["comparison"]) == {"length_rel_diff", "lambda0_diff",
                                       "max_abs_costate_diff", "max_abs_dH_du_shooting",
                                       "max_abs_dH_du_collocation"}
    assert data["comparison"]["length_rel_diff"] < 1e-8


def test_method_collocation_reports_ipopt_iterations(capsys):
    rc = main(["plan", "--terrain", "paraboloid", "--start", "1,0", "--goal", "21.5,45",
               "--method", "collocation", "--intervals", "40", "--json", "-"])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0 and data["method"] == "collocation" and data["iterations"] > 0
    assert data["intervals"] >= 40 and data["integrations"] == 0


def test_bad_collocation_options_are_user_errors():
    result = run_cli("plan", "--terrain", "paraboloid", "--start", "1,0", "--goal", "21.5,45",
                     "--method", "collocation", "--degree", "12")
    assert result.returncode == 2 and "degree" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_the_command_line_imports_matplotlib_only_to_draw():
    # pyplot is 0.7 s of the command line's start (2.4 s with it), which a plan without a
    # figure, or a bad argument's one error line, does not need.
    loaded = subprocess.run(
        [sys.executable, "-c", "import sys, planner.cli; "
         "print(sorted({m.split('.')[0] for m in sys.modules} & {'matplotlib'}))"],
        capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert loaded.returncode == 0, loaded.stderr
    assert loaded.stdout.strip() == "[]"
