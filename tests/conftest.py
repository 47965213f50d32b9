import math
import shutil
import subprocess
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from planner.charts import PolarChart
from planner.problem import Formulation
from planner.terrain import paraboloid, sample, sampled_terrain

#: The paper's paraboloid cases (polar, degrees): figures 12, 13, 14 and 16.
PAPER_CASES = [((1, 0), (21.5, 45)), ((1, 0), (21.5, 90)), ((1, 180), (21, 180)),
               ((5, 45), (25, 270))]


def polar_point(r_deg):
    r, deg = r_deg
    return (float(r), math.radians(deg))


def recorded_passes(integ) -> list[bool]:
    """The integration passes ``integ`` (an ExtremalIntegrator) makes from now on, each
    True when it carries the sensitivity: its ``function`` wrapped."""
    passes: list[bool] = []
    function = integ.function

    def recording(sensitivity, *args, **kwargs):
        passes.append(sensitivity)
        return function(sensitivity, *args, **kwargs)

    integ.function = recording
    return passes


@pytest.fixture(scope="session")
def paraboloid_polar():
    return Formulation(paraboloid(), PolarChart())


@pytest.fixture(scope="session")
def paraboloid_bspline_polar():
    import numpy as np
    axis = np.linspace(-30, 30, 61)
    exact = paraboloid()
    return Formulation(sampled_terrain(axis, axis, sample(exact, axis, axis),
                                       name="paraboloid_bspline"), PolarChart())


@pytest.fixture(scope="session")
def discs_dem():
    """A random DEM (relief about +-11) with two intractable discs of mobility, 60 high
    with edges 0.8 wide (paper section 1): a terrain nobody tuned for."""
    import casadi as ca

    from planner.scenarios import random_dem
    from planner.terrain import with_mobility

    def mobility(x, y):
        d1 = ca.sqrt((x - 30) ** 2 + (y - 34) ** 2)
        d2 = ca.sqrt((x - 18) ** 2 + (y - 16) ** 2)
        return 1 / (1 + ca.exp((d1 - 7) / 0.8)) + 1 / (1 + ca.exp((d2 - 5) / 0.8))
    return with_mobility(random_dem(7, 3.0, 30.0), mobility, 60.0)


@pytest.fixture(scope="session")
def cliff():
    """A cliff 0.3 wide that winds across the square, z = 4 tanh((x - 10 + 1.5 sin(y/2)) /
    0.3), and a hill beyond it: the x-monotone restriction binds for many pairs across it,
    on meshes that do not resolve the cliff."""
    import casadi as ca

    from planner.terrain import from_function

    return from_function(lambda x, y: 4 * ca.tanh((x - 10 + 1.5 * ca.sin(y / 2)) / 0.3)
                         + 3 * ca.exp(-((x - 14) ** 2 + (y - 8) ** 2) / 4),
                         (0, 20, 0, 20), name="cliff")


def bvp_geodesic_length(terrain, start, goal, x, y) -> float:
    """scipy's solve_bvp on the geodesic equations x'' = -grad f (x'^T H x') /
    (1 + |grad f|^2), from the polyline (x, y), to 1e-6; its length by a 16-point Gauss
    rule on every interval of its mesh."""
    from scipy.integrate import solve_bvp
    seg = np.hypot(np.diff(x), np.diff(y))
    tau, keep = np.unique(np.r_[0, np.cumsum(seg)] / seg.sum(), return_index=True)
    guess = np.vstack([x[keep], y[keep], np.gradient(x[keep], tau), np.gradient(y[keep], tau)])

    def rhs(_, Y):
        _, g, h = terrain.derivatives(Y[0], Y[1])
        u, v = Y[2], Y[3]
        scale = (u * u * h[:, 0] + 2 * u * v * h[:, 1] + v * v * h[:, 2]) / (
            1 + g[:, 0] ** 2 + g[:, 1] ** 2)
        return np.vstack([u, v, -g[:, 0] * scale, -g[:, 1] * scale])

    def bc(a, b):
        return np.array([a[0] - start[0], a[1] - start[1], b[0] - goal[0], b[1] - goal[1]])

    sol = solve_bvp(rhs, bc, tau, guess, tol=1e-6, max_nodes=100_000)
    assert sol.success, sol.message
    nodes, weights = np.polynomial.legendre.leggauss(16)
    a, b = sol.x[:-1, None], sol.x[1:, None]
    Y = sol.sol(((a + b) / 2 + (b - a) / 2 * nodes).ravel())
    _, g, _ = terrain.derivatives(Y[0], Y[1])
    speed = np.sqrt(Y[2] ** 2 + Y[3] ** 2 + (g[:, 0] * Y[2] + g[:, 1] * Y[3]) ** 2)
    return float(np.sum(speed.reshape(a.shape[0], -1) * weights * (b - a) / 2))


# ------------------------------------------------------------ subprocesses beside the suite

#: What a ``@pytest.mark.background(command=...)`` test's subprocess is given: command(workdir,
#: **the test's parameters) -> (argv, environment), run in a fresh temporary workdir.
BackgroundCommand = Callable[..., tuple[list[str], dict[str, str]]]


@dataclass(frozen=True)
class BackgroundRun:
    """A background test's finished subprocess: its return code, its output, and the
    workdir it wrote in."""

    returncode: int
    stdout: str
    stderr: str
    workdir: Path


class BackgroundJobs:
    """The subprocesses of the ``background`` tests (the benchmarks' quick mode, the
    notebooks: a quarter of the suite's time), started as soon as the suite is collected
    and run one after another beside the other tests, on the second core, each
    single-threaded in BLAS; the tests themselves run last and wait for their results.
    The suite had spent about 100 of its 400 s on one core waiting for them."""

    def __init__(self) -> None:
        self.jobs: dict[str, tuple[BackgroundCommand, dict]] = {}
        self.finished: dict[str, BackgroundRun | Exception] = {}
        self.done: dict[str, threading.Event] = {}
        self.running: subprocess.Popen | None = None
        self.stopped = False
        self.lock = threading.Lock()        # no subprocess begins once stopped
        self.root = Path(tempfile.mkdtemp(prefix="planner-background-"))

    def add(self, item: pytest.Item, command: BackgroundCommand) -> None:
        params = item.callspec.params if hasattr(item, "callspec") else {}
        self.jobs[item.nodeid] = (command, params)
        self.done[item.nodeid] = threading.Event()

    def start(self) -> None:
        threading.Thread(target=self._run_all, daemon=True).start()

    def _run_all(self) -> None:
        for number, (nodeid, (command, params)) in enumerate(self.jobs.items()):
            try:
                workdir = self.root / str(number)
                workdir.mkdir()
                argv, env = command(workdir, **params)
                env = {**env, **{name: env.get(name, "1") for name in BLAS_THREADS}}
                with self.lock:
                    if self.stopped:
                        raise RuntimeError("the suite ended before this subprocess began")
                    self.running = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE,
                                                    stderr=subprocess.PIPE, text=True)
                out, err = self.running.communicate()
                self.finished[nodeid] = BackgroundRun(self.running.returncode, out, err,
                                                      workdir)
            except Exception as exc:            # raised in the test that waits for it
                self.finished[nodeid] = exc
            finally:
                self.done[nodeid].set()

    def result(self, nodeid: str, timeout: float) -> BackgroundRun:
        if not self.done[nodeid].wait(timeout):
            raise TimeoutError(f"{nodeid}: its subprocess gave no result in {timeout:g} s")
        found = self.finished[nodeid]
        if isinstance(found, Exception):
            raise found
        return found

    def stop(self) -> None:
        """Kill the subprocess under way (the suite ended, or was interrupted) and remove
        the workdirs."""
        with self.lock:
            self.stopped = True
        if self.running is not None and self.running.poll() is None:
            self.running.kill()
            self.running.wait()
        shutil.rmtree(self.root, ignore_errors=True)


#: The thread counts a background subprocess runs with, unless its command sets them.
BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "background(command=...): the test's subprocess, "
                                       "command(workdir, **params) -> (argv, env), runs "
                                       "beside the suite; the test waits for it, last")
    config.background_jobs = BackgroundJobs()


@pytest.hookimpl(trylast=True)          # after -k and -m have deselected
def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config,
                                  items: list[pytest.Item]) -> None:
    jobs: BackgroundJobs = config.background_jobs
    waiting = [item for item in items if item.get_closest_marker("background")]
    for item in waiting:
        jobs.add(item, item.get_closest_marker("background").kwargs["command"])
    items[:] = [item for item in items if item not in waiting] + waiting
    if waiting and not config.option.collectonly:
        jobs.start()


def pytest_unconfigure(config: pytest.Config) -> None:
    config.background_jobs.stop()


@pytest.fixture
def background(request: pytest.FixtureRequest) -> Callable[[float], BackgroundRun]:
    """background(timeout) -> the :class:`BackgroundRun` of this test's subprocess."""
    jobs: BackgroundJobs = request.config.background_jobs
    return lambda timeout: jobs.result(request.node.nodeid, timeout)
