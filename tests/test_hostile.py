"""Hostile input (issue 15): names CasADi would refuse, grids too small or complex,
malformed headers, options that would be ignored. Each is one clear error, or it works."""

import subprocess
import sys

import numpy as np
import pytest

from planner.errors import OptionError, TerrainError
from planner.readers import load_terrain, read_grid


def _plan(terrain: str, *extra: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "planner", "plan", "--terrain", terrain,
                           *extra], capture_output=True, text=True, cwd=cwd, timeout=120)


def _grid(path, n: int = 21, z=None) -> None:
    axis = np.linspace(0, 10, n)
    np.savez(path, x=axis, y=axis, z=np.outer(axis, axis) / 10 if z is None else z)


@pytest.mark.parametrize("stem", ["my file", "hügel", "_lead", "null", "a__b", "9lives"])
def test_any_file_stem_is_a_terrain_name(tmp_path, stem):
    _grid(tmp_path / f"{stem}.npz")
    terrain = load_terrain(str(tmp_path / f"{stem}.npz"))
    assert float(terrain(5.0, 5.0)) == pytest.approx(2.5)


@pytest.mark.parametrize("func", ["_f", "null", "f__g"])
def test_any_function_name_is_a_terrain(tmp_path, func):
    (tmp_path / "t.py").write_text(f"def {func}(x, y):\n    return 0.01 * (x**2 + y**2)\n")
    terrain = load_terrain(f"{tmp_path / 't.py'}:{func}")
    assert float(terrain(3.0, 4.0)) == pytest.approx(0.25)


def test_a_grid_too_small_names_the_smallest_it_accepts(tmp_path):
    _grid(tmp_path / "g.npz", n=4)
    with pytest.raises(TerrainError, match=r"4 x 4 samples.*at least 5 x 5"):
        load_terrain(str(tmp_path / "g.npz"))
    _grid(tmp_path / "g5.npz", n=5)
    load_terrain(str(tmp_path / "g5.npz"))                      # and that one is accepted


def test_complex_elevations_are_refused(tmp_path):
    axis = np.linspace(0, 10, 21)
    _grid(tmp_path / "c.npz", z=np.outer(axis, axis) + 1j)
    with pytest.raises(TerrainError, match="complex"):
        read_grid(tmp_path / "c.npz")


ASC = "ncols 6\nnrows 6\nxllcorner 0\nyllcorner 0\ncellsize 1\n" + "\n".join(
    " ".join(f"{0.1 * (i * i + j * j):g}" for i in range(6)) for j in range(6))


def test_asc_with_a_bom_is_read_and_an_unknown_key_is_named(tmp_path):
    (tmp_path / "b.asc").write_bytes(b"\xef\xbb\xbf" + ASC.encode())
    grid = read_grid(tmp_path / "b.asc")
    assert grid.z.shape == (6, 6) and grid.z[-1, 5] == pytest.approx(2.5)   # north row first
    (tmp_path / "k.asc").write_text(ASC.replace("cellsize 1\n", "cellsize 1\nfoo 3\n"))
    with pytest.raises(TerrainError, match=r"unknown \.asc header key 'foo' on line 6"):
        read_grid(tmp_path / "k.asc")


def test_grid_options_given_with_a_scenario_are_refused(tmp_path):
    with pytest.raises(OptionError, match="knot_spacing applies to grid files only"):
        load_terrain("horseshoe", knot_spacing=4)
    run = _plan("horseshoe", "--mobility-height", "5", "--start", "1,0", "--goal", "21.5,45",
                cwd=tmp_path)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.count("\n") == 1 and "mobility_height applies" in run.stderr


def test_hostile_names_plan_from_the_command_line(tmp_path):
    _grid(tmp_path / "my file é.npz")
    run = _plan(str(tmp_path / "my file é.npz"), "--start-xy", "1,1", "--goal-xy", "8,9",
                cwd=tmp_path)
    assert run.returncode == 0 and run.stdout.startswith("converged"), run.stderr


def test_a_terrain_planned_on_is_freed_with_its_solvers():
    # Every solver built for a terrain is held by the terrain (Terrain.cached) and by
    # nothing global: once the terrain goes, so do they (issue 15.8).
    import gc
    import weakref

    import planner
    from planner.terrain import paraboloid
    terrain = paraboloid()
    planner.plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, 0.785))
    planner.plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, 0.785),
                 method="collocation")
    solvers = list(terrain.built.values())
    assert solvers
    alive = weakref.ref(terrain)
    probes = [weakref.ref(s) for s in solvers if type(s).__weakrefoffset__]
    del terrain, solvers
    gc.collect()
    assert alive() is None and all(p() is None for p in probes)


def _interrupted_after(args: list[str], seconds: float, cwd, within: float) -> str:
    """Run ``planner ARGS``, send SIGINT to it alone (as ``kill -INT``) after ``seconds``,
    check that it stops within ``within`` seconds with exit status 130 and the one line,
    and return its standard output."""
    import signal
    import time
    run = subprocess.Popen([sys.executable, "-m", "planner", *args], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, cwd=cwd, start_new_session=True)
    time.sleep(seconds)
    assert run.poll() is None, "finished before the signal: the test needs a longer run"
    sent = time.perf_counter()
    run.send_signal(signal.SIGINT)
    stdout, stderr = run.communicate(timeout=60)
    assert time.perf_counter() - sent < within
    assert run.returncode == 130, stderr[-2000:]
    assert stderr.strip().splitlines()[-1] == "planner: interrupted"
    return stdout


def test_ctrl_c_during_ipopt_stops_at_once_and_writes_nothing(tmp_path):
    # Jacksboro collocation on 3000 intervals runs 6-7 s, about 4 of them in IPOPT; SIGINT
    # 2.5 s in lands there (on the default 100 intervals the whole run now ends within 3
    # s, and the signal had come after it). It used to be absorbed as a solver error: the
    # run went on and wrote its JSON.
    out = tmp_path / "out.json"
    stdout = _interrupted_after(["plan", "--terrain", "jacksboro", "--start-xy", "3000,3000",
                                 "--goal-xy", "26000,28000", "--method", "collocation",
                                 "--intervals", "3000", "--json", str(out)], 2.5, tmp_path,
                                within=1.5)
    assert not out.exists() and stdout == ""


def test_ctrl_c_stops_a_sweep_on_workers_at_once(tmp_path):
    # Pairs around the horseshoe:bspline ring take 0.8-1.8 s (the sweep 11 s with 2
    # workers). SIGINT to the parent alone used to wait for the tasks under way (21 s);
    # the workers now stop with it.
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("start_r,start_theta_deg,goal_r,goal_theta_deg\n"
                     "1,0,33,180\n1,0,30,170\n1,0,33,200\n5,90,33,270\n1,0,30,190\n"
                     "1,0,32,175\n3,0,33,180\n1,0,31,185\n5,90,32,260\n1,0,29,195\n")
    out = tmp_path / "rows.csv"
    _interrupted_after(["sweep", "--terrain", "horseshoe:bspline", "--pairs", str(pairs),
                        "--csv", str(out), "--workers", "2"], 4.0, tmp_path, within=3.0)
    assert not out.exists()


def test_a_tolerance_below_the_integration_is_refused():
    # tol 1e-16 returned the -270 deg extremal of the paraboloid (463.74, miss 0) as
    # converged: below 10 reltol the terminal miss is noise (issue 15.3).
    import math

    from planner.api import plan
    from planner.integrator import IntegratorOptions
    from planner.shooting import FastOptions
    from planner.terrain import paraboloid
    terrain = paraboloid()
    with pytest.raises(OptionError, match=r"tol 1e-16 is below what the integration"):
        plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, math.pi / 2),
             shooting=FastOptions(tol=1e-16))
    tight = plan(terrain, chart_start=(1.0, 0.0), chart_goal=(21.5, math.pi / 2),
                 shooting=FastOptions(tol=1e-15),
                 integrator=IntegratorOptions(abstol=1e-16, reltol=1e-16))
    assert not tight.converged or abs(tight.info["turn"] - math.pi / 2) < 1e-12


def test_the_fixed_step_integrator_writes_no_casadi_warnings(tmp_path):
    # NaN steps past the band edge are read from the trajectory; CasADi warned for each
    # on stderr (12,887 lines on the horseshoe).
    run = _plan("horseshoe", "--start", "1,0", "--goal", "21.5,45", "--integrator", "rk",
                cwd=tmp_path)
    assert run.returncode == 0 and run.stderr == "", run.stderr[:500]


def _holed_asc(path, nodata=-9999.0):
    """A 12 x 10 plane z = 2 x + 3 y - 1 (cell 2, centres from (1, 1)) with NODATA cells
    in columns 3-5 and rows 2-3 (counted from the south): 6 cells."""
    x, y = 1 + 2 * np.arange(12), 1 + 2 * np.arange(10)
    z = 2 * x[None, :] + 3 * y[:, None] - 1.0
    z[2:4, 3:6] = nodata
    rows = "\n".join(" ".join(f"{v:g}" for v in row) for row in z[::-1])
    path.write_text(f"ncols 12\nnrows 10\nxllcorner 0\nyllcorner 0\ncellsize 2\n"
                    f"NODATA_value {nodata:g}\n{rows}\n")
    return x, y


def test_nodata_is_counted_and_located_or_filled(tmp_path):
    x, y = _holed_asc(tmp_path / "hole.asc")
    with pytest.raises(TerrainError, match=r"6 of 120 cells are NODATA, in x \[7, 11\], "
                                           r"y \[5, 7\]: fill them"):
        read_grid(tmp_path / "hole.asc")
    plane = 2 * x[None, :] + 3 * y[:, None] - 1.0
    linear = read_grid(tmp_path / "hole.asc", fill="linear")
    assert np.max(np.abs(linear.z - plane)) < 1e-9       # linear of a plane is the plane
    nearest = read_grid(tmp_path / "hole.asc", fill="nearest")
    xx, yy = np.meshgrid(x, y)
    valid = np.ones(plane.shape, bool)
    valid[2:4, 3:6] = False
    for j, i in zip(*np.nonzero(~valid), strict=True):   # brute force: the nearest valid
        d = np.hypot(xx - x[i], yy - y[j])
        d[~valid] = np.inf
        assert nearest.z[j, i] in plane[d == d.min()]
    assert np.array_equal(nearest.z[valid], plane[valid])
    with pytest.raises(OptionError, match="fill"):
        read_grid(tmp_path / "hole.asc", fill="cubic")
    with pytest.raises(OptionError, match="grid files only"):
        load_terrain("paraboloid", fill="nearest")


def test_nodata_on_the_command_line(tmp_path):
    _holed_asc(tmp_path / "hole.asc")
    refused = _plan("hole.asc", "--start-xy", "2,2", "--goal-xy", "20,16", cwd=tmp_path)
    assert refused.returncode == 2 and "NODATA" in refused.stderr
    assert "Traceback" not in refused.stderr
    filled = _plan("hole.asc", "--start-xy", "2,2", "--goal-xy", "20,16", "--fill", "linear",
                   cwd=tmp_path)
    assert filled.returncode == 0, filled.stderr


def test_quiet_leaves_out_the_summary_line_only(tmp_path):
    """-q sets the 'planner' logger to WARNING: no summary line on stdout, the JSON still
    written, the exit status unchanged."""
    loud = _plan("paraboloid", "--start", "1,0", "--goal", "21.5,45", cwd=tmp_path)
    quiet = _plan("paraboloid", "--start", "1,0", "--goal", "21.5,45", "-q", "--json",
                  "out.json", cwd=tmp_path)
    assert loud.returncode == quiet.returncode == 0
    assert loud.stdout.startswith("converged: length 462.05891906")
    assert quiet.stdout == "" and quiet.stderr == ""
    assert (tmp_path / "out.json").stat().st_size > 1000
