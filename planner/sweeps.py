"""Sweeps: the lambda(r_s) sensitivity curve (paper figures 4 and 9), start-location sweeps,
Newton convergence records (figures 10 and 11), and many planning problems at once, on
local processes or a Dask cluster."""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path as FilePath

import numpy as np

from .charts import make_chart
from .errors import OptionError, PlannerError
from .problem import Problem
from .result import PlanResult
from .shooting import FastOptions, IntegratorOptions, _newton, _Solve, integrator_for, shoot
from .terrain import mapped


@dataclass
class SensitivityCurve:
    """Terminal miss q(s_f) - q_goal against the initial costate, on the first point in
    increasing s, for winding 0 of the goal (add 2 pi k for the others)."""

    lambda0: np.ndarray
    miss: np.ndarray                # NaN where infeasible
    length: np.ndarray
    feasible: np.ndarray
    left_band_at: np.ndarray        # s where the costate left its band (NaN: it did not)
    roots: list[dict] = field(default_factory=list)
    local_minima: list[float] = field(default_factory=list)

    def to_dict(self) -> dict:
        nan_to_none = lambda a: [None if not math.isfinite(v) else float(v)  # noqa: E731
                                 for v in np.asarray(a, float)]
        return {"lambda0": nan_to_none(self.lambda0), "miss": nan_to_none(self.miss),
                "length": nan_to_none(self.length),
                "feasible": [bool(v) for v in self.feasible], "roots": self.roots,
                "left_band_at": nan_to_none(self.left_band_at),
                "local_minima": [float(v) for v in self.local_minima]}


def sensitivity_curve(problem: Problem, lambdas: Iterable[float], *,
                      windings: tuple[int, ...] = (-1, 0, 1),
                      integrator: IntegratorOptions | None = None,
                      tol: float = 1e-10) -> SensitivityCurve:
    """Integrate every initial costate in one mapped CasADi call (the integrator's
    ``map``), then refine every sign change of the miss, per winding, to the planner's
    tolerance with the safeguarded Newton."""
    lambdas = np.asarray(list(lambdas), float)
    integ = integrator_for(problem.formulation, integrator)
    (s0, q0), (s1, q1) = problem.forward
    base = q0 + problem.turns((0,))[0]
    A0 = float(problem.formulation.metric(s0, q0, problem.chart.params)[0])
    inside = lambdas**2 < A0 * (1 - 1e-10)
    n = lambdas.size
    q_end, length, band = (np.full(n, np.nan) for _ in range(3))
    left = np.full(n, np.nan)
    F = integ.function(False, integ.options.fixed_steps(s1 - s0), integ.max_step(problem))
    idx = np.nonzero(inside)[0]
    if idx.size:
        x0 = np.vstack([np.full(idx.size, q0), lambdas[idx], np.zeros((2, idx.size))])
        p = np.tile(np.r_[s0, s1 - s0, problem.chart.params, 0.0][:, None], (1, idx.size))
        try:
            xs = mapped(F, idx.size)(x0, p).full()     # all at once
            xs = xs.reshape(4, idx.size, -1)
            integ.integrations += idx.size
            m = xs.shape[2]
            tau = np.linspace(0, 1, m) if integ.options.method == "euler" else \
                np.linspace(0, 1, m + 1)[1:]
            for c, k in enumerate(idx):
                q_end[k], length[k], band[k] = xs[0, c, -1], xs[2, c, -1], xs[3, c, -1]
                if xs[3, c, -1] > 0:
                    left[k] = s0 + (s1 - s0) * tau[int(np.argmax(xs[3, c] > 0))]
        except RuntimeError:                             # one failure fails the batch
            for k in idx:
                t = integ.run(problem, float(lambdas[k]))
                q_end[k], length[k] = (t.q_end, t.length[-1]) if t.feasible else (np.nan,
                                                                                    np.nan)
                band[k] = 0.0 if t.feasible else 1.0
    feasible = inside & np.isfinite(q_end) & ~(band > 0)
    miss = np.where(feasible, q_end - base, np.nan)
    length = np.where(feasible, length, np.nan)
    curve = SensitivityCurve(lambdas, miss, length, feasible, left)
    job = _Solve(problem, integ)
    period = problem.chart.period or 0.0
    for k in windings if period else (0,):
        target = base + period * k
        for a, b in zip(range(n - 1), range(1, n), strict=True):
            if feasible[a] and feasible[b] and (miss[a] - period * k) * (miss[b] - period * k) < 0:
                ta, tb = (integ.run(problem, float(lambdas[i])) for i in (a, b))
                seed = min((ta, tb), key=lambda t: abs(t.q_end - target))
                traj, why = _newton(job, integ.run(problem, seed.lam0, sensitivity=True),
                                    target, FastOptions(tol=tol), bracket=(ta, tb))
                if not why:
                    turn = {"turn_deg": math.degrees(target - q0)} if period else \
                        {"turn": target - q0}
                    curve.roots.append({**turn, "lambda0": float(traj.lam0),
                                        "length": float(traj.length[-1])})
    a = np.abs(miss)
    for i in range(1, n - 1):
        if np.isfinite(a[i - 1:i + 2]).all() and a[i] < a[i - 1] and a[i] < a[i + 1] and \
                not (miss[i - 1] * miss[i] < 0 or miss[i] * miss[i + 1] < 0):
            curve.local_minima.append(float(lambdas[i]))
    return curve


def convergence_fit(errors: Iterable[float], *, floor: float = 1e-9,
                    ceiling: float = 0.1) -> tuple[float, float]:
    """Order p and rate mu of e_{n+1} <= mu e_n^p (paper eq. 26), by least squares on
    log e_{n+1} = log mu + p log e_n over the consecutive errors in (floor, ceiling); the
    floor keeps out the steps that only stir the integration noise (about 1e-10 here)."""
    e = np.abs(np.asarray(list(errors), float))
    pairs = [(a, b) for a, b in zip(e[:-1], e[1:], strict=True)
             if floor < a < ceiling and b > floor]
    if len(pairs) < 2:
        raise ValueError("fewer than two Newton steps in the quadratic phase")
    x, y = np.log([p[0] for p in pairs]), np.log([p[1] for p in pairs])
    p, log_mu = np.polyfit(x, y, 1)
    return float(p), float(math.exp(log_mu))


# ----------------------------------------------------------------------------- many problems

@dataclass(frozen=True)
class Task:
    """A picklable planning problem: a terrain specification and polar points in degrees."""

    terrain: str
    start_r: float
    start_theta_deg: float
    goal_r: float
    goal_theta_deg: float
    method: str = "shooting"
    mode: str = "fast"
    pole: tuple[float, float] = (0.0, 0.0)


@lru_cache(maxsize=16)
def _formulation(terrain: str, pole: tuple[float, float]):
    """One formulation per terrain and pole in each worker process (CasADi functions and
    integrators are built once and reused across its tasks)."""
    from .problem import Formulation
    from .readers import load_terrain
    return Formulation(load_terrain(terrain), make_chart("polar", pole))


def solve_task(task: Task) -> dict:
    """Solve one task; errors become rows with converged = False and the message."""
    row = asdict(task)
    row.pop("pole")
    try:
        form = _formulation(task.terrain, task.pole)
        problem = Problem(form, (task.start_r, math.radians(task.start_theta_deg)),
                          (task.goal_r, math.radians(task.goal_theta_deg)))
        if task.method == "collocation":
            from .collocation import collocate
            result: PlanResult = collocate(problem)
        else:
            result = shoot(problem, mode=task.mode)
        row.update(length=result.length, lambda0=result.lambda0,
                   converged=result.converged, iterations=result.iterations,
                   integrations=result.integrations, solve_time_s=result.solve_time_s,
                   message=result.message)
    except PlannerError as exc:
        row.update(length=math.nan, lambda0=math.nan, converged=False, iterations=0,
                   integrations=0, solve_time_s=0.0, message=str(exc))
    return row


def run_tasks(tasks: list[Task], *, workers: int = 1, scheduler: str | None = None,
              progress: bool | None = None) -> list[dict]:
    """Solve tasks in order: serially, on ``workers`` local processes, or on the Dask
    cluster at ``scheduler`` (an address, or a dask.distributed.Client)."""
    progress = sys.stderr.isatty() if progress is None else progress
    if scheduler is not None:
        try:
            from dask.distributed import Client
        except ImportError:
            raise OptionError("--scheduler needs dask: pip install 'planner[dask]'") from None
        client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        futures = client.map(solve_task, tasks, pure=False)
        return client.gather(futures)
    if workers < 1:
        raise OptionError(f"workers must be >= 1, got {workers}")
    if workers == 1:
        return [solve_task(t) for t in _bar(tasks, progress)]
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(_bar(pool.map(solve_task, tasks, chunksize=1), progress, len(tasks)))


def _bar(iterable, progress: bool, total: int | None = None):
    if not progress:
        return iterable
    from tqdm import tqdm
    return tqdm(iterable, total=total, desc="problems", unit="problem")


PAIR_COLUMNS = ("start_r", "start_theta_deg", "goal_r", "goal_theta_deg")
OUT_COLUMNS = (*PAIR_COLUMNS, "length", "lambda0", "converged", "iterations", "integrations",
               "solve_time_s", "message")


def read_pairs(path: str | FilePath, terrain: str, method: str = "shooting") -> list[Task]:
    """Tasks from a CSV with columns start_r,start_theta_deg,goal_r,goal_theta_deg."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = set(PAIR_COLUMNS) - set(reader.fieldnames or ())
            if missing:
                raise OptionError(f"{path}: missing columns {sorted(missing)}")
            return [Task(terrain, *(float(row[c]) for c in PAIR_COLUMNS), method=method)
                    for row in reader]
    except (OSError, ValueError, csv.Error) as exc:
        raise OptionError(f"{path}: cannot read the pairs ({exc})") from None


def write_rows(path: str | FilePath, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=OUT_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)



def start_sweep(terrain, starts: Iterable[tuple[float, float]], goal: tuple[float, float], *,
                mode: str = "fast", paper: object = None,
                warm_start: bool = True) -> list[dict]:
    """The optimal initial costate lambda*(r_s) for a family of polar starts (r, theta in
    radians) to one goal (paper figure 9b), with each run's Newton record."""
    from .problem import Formulation
    form = Formulation(terrain, make_chart("polar"))
    rows = []
    for start in starts:
        result = shoot(Problem(form, start, goal), mode=mode, paper=paper,
                       warm_start=warm_start)
        rows.append({"r_s": start[0], "theta_s": start[1], "lambda0": result.lambda0,
                     "length": result.length, "converged": result.converged,
                     "iterations": result.iterations, "integrations": result.integrations,
                     "errors": [abs(m) for _, m in result.history if math.isfinite(m)]})
    return rows
