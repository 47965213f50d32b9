"""Sensitivity curves, convergence fits, and sweeps serial, on processes and on Dask."""

import json
import math

import numpy as np
import pytest

from planner.charts import PolarChart
from planner.cli import main
from planner.paper import PaperOptions
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS
from planner.sensitivity import convergence_fit, sensitivity_curve
from planner.shooting import shoot
from planner.sweeps import Task, run_tasks
from planner.terrain import paraboloid


@pytest.fixture(scope="module")
def fig12():
    return Problem(Formulation(paraboloid(), PolarChart()), (1.0, 0.0),
                   (21.5, math.radians(45)))


def test_curve_roots_are_the_planners_extremals(fig12, monkeypatch):
    # Every winding solved (the default prunes the two longer ones by their bounds).
    monkeypatch.setattr("planner.shooting.pruned", lambda *args: "")
    curve = sensitivity_curve(fig12, np.linspace(-0.999, 0.999, 121))
    planned = shoot(fig12)
    by_turn = {round(math.degrees(e.turn)): e for e in planned.extremals if e.converged}
    assert {round(r["turn_deg"]) for r in curve.roots} == set(by_turn)
    for root in curve.roots:
        e = by_turn[round(root["turn_deg"])]
        assert root["lambda0"] == pytest.approx(e.lambda0, abs=1e-9)
        assert root["length"] == pytest.approx(e.length, rel=1e-10)
    # Outside the band |lambda| < sqrt(A(r_s)) = 1 nothing is feasible.
    outside = sensitivity_curve(fig12, [-1.2, 1.1])
    assert not outside.feasible.any() and np.isnan(outside.miss).all()


def test_infeasible_costates_say_where_they_left_the_band():
    # From r = 5 toward r = 25 with |lambda| near 5 the path starts nearly tangent.
    problem = Problem(Formulation(SCENARIOS["horseshoe"].build(), PolarChart()),
                      (1.0, 0.0), (33.0, math.pi))
    curve = sensitivity_curve(problem, np.linspace(-0.999, 0.999, 41))
    assert curve.feasible.any()
    left = curve.left_band_at[np.isfinite(curve.left_band_at)]
    assert np.all((left >= 1.0) & (left <= 33.0))


def test_convergence_fit_recovers_quadratic_order(fig12):
    result = shoot(fig12, options=PaperOptions(epsilon=1e-13))
    errors = [abs(m) for _, m in result.history if math.isfinite(m)]
    p, mu = convergence_fit(errors, floor=1e-11, ceiling=0.5)
    assert 1.7 < p < 2.3 and mu < 0.6           # the paper's claim, measured
    e = np.array([1e-1, 1e-2, 1e-4, 1e-8])
    assert convergence_fit(e, floor=1e-12) == pytest.approx((2.0, 1.0), rel=1e-9)


TASKS = [Task("paraboloid", (1, 0), (21.5, 45), points="polar"),
         Task("paraboloid", (5, 45), (25, 270), points="polar"),
         Task("horseshoe", (1, 0), (21.5, 90), points="polar"),
         Task("paraboloid", (3, 0), (3, 10), points="polar")]


def _strip(rows):
    """Rows without timings, as JSON text (NaN == NaN there)."""
    return json.dumps([{k: v for k, v in r.items() if k != "solve_time_s"} for r in rows],
                      sort_keys=True)


def test_processes_give_the_serial_results():
    serial = run_tasks(TASKS, progress=False)
    parallel = run_tasks(TASKS, workers=2, progress=False)
    assert _strip(parallel) == _strip(serial)
    assert json.loads(_strip(serial))[0]["length"] == pytest.approx(462.0589190666)
    assert [r["converged"] for r in serial] == [True, True, True, False]
    assert "same r" in serial[3]["message"]


def test_dask_local_cluster_gives_the_serial_results():
    distributed = pytest.importorskip("dask.distributed")
    serial = run_tasks(TASKS, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = run_tasks(TASKS, scheduler=client)
    assert _strip(remote) == _strip(serial)


def test_pairs_in_memory_and_in_world_points(tmp_path, capsys):
    # An in-memory terrain (the API) on two processes, handed to each once; world points
    # (x, y) from a CSV with every formulation.
    from planner.sweeps import run_pairs
    terrain = SCENARIOS["horseshoe"].build()
    pairs = [(1.0, 0.0, 21.5 * math.cos(math.pi / 4), 21.5 * math.sin(math.pi / 4)),
             (1.0, 0.0, 0.0, 21.5), (3.0, 0.0, 3.0, 0.5)]
    serial = run_pairs(terrain, pairs, pole=(0.0, 0.0), progress=False)
    parallel = run_pairs(terrain, pairs, pole=(0.0, 0.0), workers=2, progress=False)
    assert _strip(parallel) == _strip(serial)
    polar = run_tasks([Task("horseshoe", (1, 0), (21.5, 45), points="polar"),
                       Task("horseshoe", (1, 0), (21.5, 90), points="polar")], progress=False)
    for world, chart in zip(serial, polar, strict=False):
        assert world["length"] == pytest.approx(chart["length"], rel=1e-9)
    assert serial[2]["length"] is None and len(serial[2]["message"]) <= 200
    assert set(serial[0]) == {"start_x", "start_y", "goal_x", "goal_y", "length", "lambda0",
                              "converged", "status", "iterations", "integrations",
                              "solve_time_s", "message"}
    csv_in = tmp_path / "world.csv"
    csv_in.write_text("start_x,start_y,goal_x,goal_y\n-9,-7.5,8.5,9\n")
    out = tmp_path / "out.csv"
    lengths = {}
    for formulation in ("polar", "cartesian", "geodesic"):
        assert main(["sweep", "--terrain", "horseshoe", "--pairs", str(csv_in), "--csv",
                     str(out), "--formulation", formulation]) == 0, formulation
        header, row = (line.split(",") for line in out.read_text().splitlines())
        lengths[formulation] = float(dict(zip(header, row, strict=False))["length"])
    assert lengths["polar"] == pytest.approx(lengths["geodesic"], rel=1e-9)
    assert lengths["cartesian"] == pytest.approx(lengths["geodesic"], rel=1e-9)
    assert main(["sweep", "--terrain", "horseshoe", "--start", "1,0", "--goal", "21.5,45",
                 "--lambda", "-1:1:3", "--pole", "1,1"]) == 2
    assert "--pole applies to --pairs only" in capsys.readouterr().err


def test_sweep_cli_contract(tmp_path, capsys):
    rc = main(["sweep", "--terrain", "paraboloid", "--start", "1,0", "--goal", "21.5,45",
               "--lambda", "-0.999:0.999:81", "--json", "-"])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert {"lambda0", "miss", "length", "feasible", "roots"} <= set(data)
    assert len(data["lambda0"]) == len(data["miss"]) == len(data["feasible"]) == 81
    assert all((m is None) == (not f) for m, f in zip(data["miss"], data["feasible"],
                                                       strict=True))
    assert {"turn_deg", "lambda0", "length"} <= set(data["roots"][0])
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("start_r,start_theta_deg,goal_r,goal_theta_deg\n1,0,21.5,45\n"
                     "5,45,25,270\n")
    out = tmp_path / "out.csv"
    assert main(["sweep", "--terrain", "paraboloid", "--pairs", str(pairs), "--csv",
                 str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0].startswith("start_r,start_theta_deg,goal_r,goal_theta_deg,length,")
    assert {"converged", "iterations", "solve_time_s", "message"} <= set(lines[0].split(","))
    assert len(lines) == 3 and lines[1].startswith("1.0,0.0,21.5,45.0,462.05891906")


def test_a_short_pairs_row_is_one_line(tmp_path, capsys):
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("start_r,start_theta_deg,goal_r,goal_theta_deg\n1,0,21.5,45\n1,0,21.5\n")
    assert main(["sweep", "--terrain", "paraboloid", "--pairs", str(pairs), "--csv",
                 str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "line 3: a row needs the four values" in err
    assert not (tmp_path / "out.csv").exists()


def test_pairs_with_a_bom_and_more_workers_than_tasks(tmp_path, capsys):
    pairs = tmp_path / "pairs.csv"
    pairs.write_bytes(b"\xef\xbb\xbfstart_r,start_theta_deg,goal_r,goal_theta_deg\n"
                      b"1,0,21.5,45\n")
    out = tmp_path / "out.csv"
    # 50 workers for one task: capped at one process (no pool is even started).
    assert main(["sweep", "--terrain", "paraboloid", "--pairs", str(pairs), "--csv", str(out),
                 "--workers", "50"]) == 0
    assert out.read_text().splitlines()[1].startswith("1.0,0.0,21.5,45.0,462.05891906")


def test_pairs_exit_1_when_a_row_fails_and_still_write_every_row(tmp_path, capsys):
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("start_r,start_theta_deg,goal_r,goal_theta_deg\n1,0,21.5,45\n"
                     "5,45,31,180\n")                     # the second binds: no path
    out = tmp_path / "out.csv"
    assert main(["sweep", "--terrain", "forbidden", "--pairs", str(pairs), "--csv",
                 str(out)]) == 1
    lines = out.read_text().splitlines()
    assert len(lines) == 3 and ",True," in lines[1] and ",False," in lines[2]
    assert "1 of 2 converged" in capsys.readouterr().out


def test_each_pair_has_a_time_limit(tmp_path):
    from planner.sweeps import read_pairs, run_tasks
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("start_r,start_theta_deg,goal_r,goal_theta_deg\n5,45,31,100\n")
    tasks = read_pairs(pairs, "forbidden", time_limit=1e-3)
    assert tasks[0].time_limit == 1e-3
    row = run_tasks(tasks)[0]
    assert not row["converged"] and "time limit" in row["message"]
    assert main(["sweep", "--terrain", "forbidden", "--pairs", str(pairs), "--csv",
                 str(tmp_path / "o.csv"), "--time-limit", "0"]) == 2


def test_sweep_pairs_on_a_grid_file(tmp_path):
    """A terrain file reaches the workers through the CLI's loader (planner.readers): the
    B-spline of paraboloid samples gives the paraboloid's figure-12 length."""
    import numpy as np

    from planner.cli import main
    axis = np.linspace(-30, 30, 61)
    np.savez(tmp_path / "bowl.npz", x=axis, y=axis, z=axis[None, :] ** 2 + axis[:, None] ** 2)
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("start_r,start_theta_deg,goal_r,goal_theta_deg\n1,0,21.5,45\n")
    out = tmp_path / "out.csv"
    assert main(["sweep", "--terrain", str(tmp_path / "bowl.npz"), "--pairs", str(pairs),
                 "--csv", str(out), "-q"]) == 0
    row = out.read_text().splitlines()[1].split(",")
    from planner.clairaut import geodesic
    exact = geodesic(lambda r: 2 * r, 1.0, 21.5, np.radians(45)).length
    assert abs(float(row[4]) - exact) < 1e-6 * exact
