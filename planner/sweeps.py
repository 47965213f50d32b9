"""Many planning problems at once, on local processes or a Dask cluster, from a CSV of
start and goal pairs to a CSV of results. The sensitivity analyses are
:mod:`planner.sensitivity`."""

from __future__ import annotations

import csv
import io
import math
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import lru_cache, partial
from pathlib import Path

from .charts import make_chart
from .errors import OptionError, PlannerError
from .problem import Formulation, Problem
from .result import PlanResult
from .scenarios import scenario_terrain
from .shooting import shoot
from .terrain import Terrain


@dataclass(frozen=True)
class Task:
    """A picklable planning problem: a terrain specification and polar points in degrees;
    ``time_limit`` (seconds) bounds its solve."""

    terrain: str
    start_r: float
    start_theta_deg: float
    goal_r: float
    goal_theta_deg: float
    method: str = "shooting"
    mode: str = "fast"
    pole: tuple[float, float] = (0.0, 0.0)
    time_limit: float | None = None


TerrainLoader = Callable[[str], Terrain]


@lru_cache(maxsize=16)
def _formulation(load: TerrainLoader, terrain: str, pole: tuple[float, float]):
    """One formulation per terrain and pole in each worker process (CasADi functions and
    integrators are built once and reused across its tasks)."""
    return Formulation(load(terrain), make_chart("polar", pole))


def solve_task(task: Task, load: TerrainLoader = scenario_terrain) -> dict:
    """Solve one task, its terrain from ``load`` (a picklable function of the task's
    terrain specification: scenario names by default, ``planner.readers.load_terrain``
    for files too); errors become rows with converged = False and the message."""
    row = asdict(task)
    row.pop("pole")
    try:
        form = _formulation(load, task.terrain, task.pole)
        problem = Problem(form, (task.start_r, math.radians(task.start_theta_deg)),
                          (task.goal_r, math.radians(task.goal_theta_deg)))
        if task.method == "collocation":
            from .collocation import collocate
            result: PlanResult = collocate(problem, time_limit=task.time_limit)
        else:
            result = shoot(problem, mode=task.mode, time_limit=task.time_limit)
        row.update(length=result.length, lambda0=result.lambda0,
                   converged=result.converged, iterations=result.iterations,
                   integrations=result.integrations, solve_time_s=result.solve_time_s,
                   message=result.message)
    except PlannerError as exc:
        row.update(length=math.nan, lambda0=math.nan, converged=False, iterations=0,
                   integrations=0, solve_time_s=0.0, message=str(exc))
    return row


def run_tasks(tasks: list[Task], *, workers: int = 1, scheduler: str | None = None,
              progress: bool | None = None,
              load: TerrainLoader = scenario_terrain) -> list[dict]:
    """Solve tasks in order: serially, on ``workers`` local processes, or on the Dask
    cluster at ``scheduler`` (an address, or a dask.distributed.Client); each task's
    terrain comes from ``load`` (see :func:`solve_task`)."""
    progress = sys.stderr.isatty() if progress is None else progress
    solve = partial(solve_task, load=load)
    if scheduler is not None:
        try:
            from dask.distributed import Client
        except ImportError:
            raise OptionError("--scheduler needs dask: pip install 'planner[dask]'") from None
        client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        futures = client.map(solve, tasks, pure=False)
        try:
            return client.gather(futures)
        except BaseException:                 # Ctrl-C: the cluster stops these tasks too
            client.cancel(futures)
            raise
    if workers < 1:
        raise OptionError(f"workers must be >= 1, got {workers}")
    workers = min(workers, max(len(tasks), 1))         # never more processes than tasks
    if workers == 1:
        return [solve(t) for t in _bar(tasks, progress)]
    from multiprocessing import Pool
    pool = Pool(workers)
    try:
        rows = list(_bar(pool.imap(solve, tasks, chunksize=1), progress, len(tasks)))
    except BaseException:
        # Ctrl-C (or any failure) stops the workers now, mid-task, instead of waiting for
        # every task under way to finish.
        pool.terminate()
        raise
    finally:
        pool.close()
        pool.join()
    return rows


def _bar(iterable, progress: bool, total: int | None = None):
    if not progress:
        return iterable
    from tqdm import tqdm
    return tqdm(iterable, total=total, desc="problems", unit="problem")


PAIR_COLUMNS = ("start_r", "start_theta_deg", "goal_r", "goal_theta_deg")
OUT_COLUMNS = (*PAIR_COLUMNS, "length", "lambda0", "converged", "iterations", "integrations",
               "solve_time_s", "message")


def read_pairs(path: str | Path, terrain: str, method: str = "shooting",
               time_limit: float | None = None) -> list[Task]:
    """Tasks from a CSV with columns start_r,start_theta_deg,goal_r,goal_theta_deg, each
    with ``time_limit`` (seconds)."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:      # a BOM is accepted
            reader = csv.DictReader(f)
            missing = set(PAIR_COLUMNS) - set(reader.fieldnames or ())
            if missing:
                raise OptionError(f"{path}: missing columns {sorted(missing)}")
            tasks = []
            for line, row in enumerate(reader, start=2):
                if any(row[c] in (None, "") for c in PAIR_COLUMNS):
                    raise OptionError(f"{path}, line {line}: a row needs the four values "
                                      f"{', '.join(PAIR_COLUMNS)}")
                tasks.append(Task(terrain, *(float(row[c]) for c in PAIR_COLUMNS),
                                  method=method, time_limit=time_limit))
            return tasks
    except (OSError, ValueError, csv.Error) as exc:
        raise OptionError(f"{path}: cannot read the pairs ({exc})") from None


def rows_csv(rows: list[dict]) -> str:
    """The rows of :func:`run_tasks` as CSV, columns :data:`OUT_COLUMNS`."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=OUT_COLUMNS, extrasaction="ignore",
                            lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()
