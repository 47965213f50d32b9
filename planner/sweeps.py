"""Many planning problems at once, serially, on local processes or on a Dask cluster: from
a CSV of start and goal pairs to a CSV of results (:func:`read_pairs`, :func:`run_tasks`,
:func:`rows_csv`), or from an in-memory terrain and an array of pairs
(:func:`run_pairs`). Each problem is solved by :func:`planner.api.plan`. The sensitivity
analyses are :mod:`planner.sensitivity`."""

from __future__ import annotations

import csv
import io
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import lru_cache, partial
from pathlib import Path

import numpy as np

from .api import plan
from .charts import make_chart
from .errors import OptionError, PlannerError
from .scenarios import scenario_terrain
from .shooting import ShootingOptions
from .terrain import Point, Terrain

#: The CSV columns of each way of giving the points: world points (x, y), or polar points
#: (r, theta in degrees) about the pole.
PAIR_COLUMNS = {"world": ("start_x", "start_y", "goal_x", "goal_y"),
                "polar": ("start_r", "start_theta_deg", "goal_r", "goal_theta_deg")}
#: The result columns, after the pair's own.
RESULT_COLUMNS = ("length", "lambda0", "converged", "status", "iterations", "integrations",
                  "solve_time_s", "message")
#: The longest message a row keeps (the first line of the result's message).
MESSAGE_CHARS = 200


@dataclass(frozen=True)
class Task:
    """A picklable planning problem for :func:`planner.api.plan`.

    Attributes
    ----------
    terrain : str or Terrain
        A terrain specification (read by the loader :func:`run_tasks` is given), or a
        terrain.
    start, goal : (float, float)
        World points (x, y) with ``points="world"``; polar points (r, theta in degrees)
        about ``pole`` with ``points="polar"``.
    points : {"world", "polar"}
    formulation, method, shooting :
        As :func:`planner.api.plan`.
    pole : (float, float), optional
        The polar chart's pole; by default placed by :func:`planner.charts.auto_pole` for
        world points, the origin for polar ones.
    time_limit : float, optional
        Seconds the solve may take.
    """

    terrain: str | Terrain
    start: Point
    goal: Point
    points: str = "world"
    formulation: str = "polar"
    method: str = "shooting"
    shooting: ShootingOptions | None = None
    pole: Point | None = None
    time_limit: float | None = None

    def pair(self) -> dict[str, float]:
        """The task's points under their CSV column names."""
        return dict(zip(PAIR_COLUMNS[self.points], (*self.start, *self.goal), strict=True))


TerrainLoader = Callable[[str], Terrain]


@lru_cache(maxsize=16)
def _loaded(load: TerrainLoader, spec: str) -> Terrain:
    """One terrain per specification in each worker process: the CasADi functions and
    integrators it holds are built once and reused across the worker's tasks."""
    return load(spec)


#: The in-memory terrain of a pool's worker processes (set by the pool's initializer, so
#: that it is handed over once per process, not once per task), and the terrain
#: specification of the tasks on it.
_WORKER_TERRAIN: list[Terrain] = []
_IN_MEMORY = "<in-memory terrain>"


def solve_task(task: Task, load: TerrainLoader = scenario_terrain) -> dict:
    """Solve one task, its terrain from ``load`` (a picklable function of the task's
    terrain specification: scenario names by default, ``planner.readers.load_terrain``
    for files too) unless it is a Terrain. Errors become rows with converged = False and
    the message."""
    row: dict = {**task.pair()}
    try:
        terrain = task.terrain if isinstance(task.terrain, Terrain) else \
            _WORKER_TERRAIN[0] if task.terrain == _IN_MEMORY and _WORKER_TERRAIN else \
            _loaded(load, task.terrain)
        options = dict(formulation=task.formulation, method=task.method,
                       shooting=task.shooting, time_limit=task.time_limit)
        if task.points == "polar":
            pole = task.pole or (0.0, 0.0)
            (r0, t0), (r1, t1) = ((r, math.radians(t)) for r, t in (task.start, task.goal))
            if task.formulation == "polar":
                result = plan(terrain, chart_start=(r0, t0), chart_goal=(r1, t1), pole=pole,
                              **options)
            else:
                chart = make_chart("polar", pole)
                result = plan(terrain, *(tuple(float(v) for v in chart.to_world(r, t))
                                         for r, t in ((r0, t0), (r1, t1))), **options)
        else:
            result = plan(terrain, task.start, task.goal, pole=task.pole, **options)
        row.update(length=result.fun, lambda0=result.lambda0, converged=result.converged,
                   status=result.status, iterations=result.iterations,
                   integrations=result.integrations, solve_time_s=result.solve_time_s,
                   message=_short(result.message))
    except PlannerError as exc:
        row.update(length=None, lambda0=math.nan, converged=False, status=1, iterations=0,
                   integrations=0, solve_time_s=0.0, message=_short(str(exc)))
    return row


def _short(message: str) -> str:
    line = message.splitlines()[0] if message else ""
    return line if len(line) <= MESSAGE_CHARS else line[:MESSAGE_CHARS - 3] + "..."


def _hold(terrain: Terrain) -> None:
    _WORKER_TERRAIN[:] = [terrain]


def run_tasks(tasks: Sequence[Task], *, workers: int = 1, scheduler=None,
              progress: bool | None = None,
              load: TerrainLoader = scenario_terrain) -> list[dict]:
    """Solve tasks in order: serially, on ``workers`` local processes (at most one per
    task), or on the Dask cluster at ``scheduler`` (an address, or a
    dask.distributed.Client); each task's terrain comes from ``load`` (see
    :func:`solve_task`). A progress bar shows on a terminal (``progress``), with Dask
    too. Ctrl-C stops the workers at once."""
    progress = sys.stderr.isatty() if progress is None else progress
    solve = partial(solve_task, load=load)
    if scheduler is not None:
        return _on_dask(solve, list(tasks), scheduler, progress)
    if workers < 1:
        raise OptionError(f"workers must be >= 1, got {workers}")
    workers = min(workers, max(len(tasks), 1))         # never more processes than tasks
    if workers == 1:
        return [solve(t) for t in _bar(tasks, progress)]
    # A terrain in memory goes to each worker once, by the pool's initializer.
    held = {id(t.terrain): t.terrain for t in tasks if isinstance(t.terrain, Terrain)}
    if len(held) > 1:
        raise OptionError("tasks on local processes may share one in-memory terrain, "
                          f"got {len(held)}")
    terrain = next(iter(held.values()), None)
    if terrain is not None:
        tasks = [replace(t, terrain=_IN_MEMORY) if t.terrain is terrain else t
                 for t in tasks]
    from multiprocessing import Pool
    pool = Pool(workers, initializer=None if terrain is None else _hold,
                initargs=() if terrain is None else (terrain,))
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


def _on_dask(solve: Callable, tasks: list[Task], scheduler, progress: bool) -> list[dict]:
    try:
        from dask.distributed import Client
        from dask.distributed import progress as dask_progress
    except ImportError:
        raise OptionError("--scheduler needs dask: pip install 'planner[dask]'") from None
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    futures = client.map(solve, tasks, pure=False)
    try:
        if progress:
            dask_progress(futures)
        return client.gather(futures)
    except BaseException:                 # Ctrl-C: the cluster stops these tasks too
        client.cancel(futures)
        raise


def _bar(iterable, progress: bool, total: int | None = None):
    if not progress:
        return iterable
    from tqdm import tqdm
    return tqdm(iterable, total=total, desc="problems", unit="problem")


def run_pairs(terrain: Terrain, pairs, *, points: str = "world", formulation: str = "polar",
              method: str = "shooting", shooting: ShootingOptions | None = None,
              pole: Point | None = None,
              time_limit: float | None = None, workers: int = 1, scheduler=None,
              progress: bool | None = None) -> list[dict]:
    """Plan between many pairs of points on one in-memory terrain.

    Parameters
    ----------
    terrain : Terrain
    pairs : array_like, shape (n, 4)
        Rows (start, goal): ``start_x, start_y, goal_x, goal_y`` for world points, or
        ``start_r, start_theta_deg, goal_r, goal_theta_deg`` with ``points="polar"``.
    points, formulation, method, shooting, pole, time_limit :
        As :class:`Task`.
    workers, scheduler, progress :
        As :func:`run_tasks`.

    Returns
    -------
    list of dict
        One row per pair, in order: the pair's columns, then :data:`RESULT_COLUMNS`
        (``length`` None unless converged).
    """
    array = np.asarray(pairs, float)
    if array.ndim != 2 or array.shape[1] != 4:
        raise OptionError(f"pairs must have shape (n, 4), got {array.shape}")
    if points not in PAIR_COLUMNS:
        raise OptionError(f"points must be one of {tuple(PAIR_COLUMNS)}, got {points!r}")
    tasks = [Task(terrain, (a, b), (c, d), points=points, formulation=formulation,
                  method=method, shooting=shooting, pole=pole, time_limit=time_limit)
             for a, b, c, d in array.tolist()]
    return run_tasks(tasks, workers=workers, scheduler=scheduler, progress=progress)


def read_pairs(path: str | Path, terrain: str, *, formulation: str = "polar",
               method: str = "shooting", shooting: ShootingOptions | None = None,
               pole: Point | None = None,
               time_limit: float | None = None) -> list[Task]:
    """Tasks from a CSV with the columns ``start_x,start_y,goal_x,goal_y`` (world points)
    or ``start_r,start_theta_deg,goal_r,goal_theta_deg`` (polar points about ``pole``),
    each with the options given (as :class:`Task`). A UTF-8 BOM is accepted."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            header = set(reader.fieldnames or ())
            kinds = [k for k, columns in PAIR_COLUMNS.items() if set(columns) <= header]
            if len(kinds) != 1:
                raise OptionError(
                    f"{path}: needs the columns {', '.join(PAIR_COLUMNS['world'])} (world "
                    f"points) or {', '.join(PAIR_COLUMNS['polar'])} (polar points)"
                    + ("; it has both" if kinds else ""))
            columns = PAIR_COLUMNS[kinds[0]]
            tasks = []
            for line, row in enumerate(reader, start=2):
                if any(row[c] in (None, "") for c in columns):
                    raise OptionError(f"{path}, line {line}: a row needs the four values "
                                      f"{', '.join(columns)}")
                a, b, c, d = (float(row[k]) for k in columns)
                tasks.append(Task(terrain, (a, b), (c, d), points=kinds[0],
                                  formulation=formulation, method=method, shooting=shooting,
                                  pole=pole, time_limit=time_limit))
            return tasks
    except (OSError, ValueError, csv.Error) as exc:
        raise OptionError(f"{path}: cannot read the pairs ({exc})") from None


def rows_csv(rows: list[dict]) -> str:
    """The rows of :func:`run_tasks` as CSV: the pairs' columns, then RESULT_COLUMNS."""
    pair = [c for c in rows[0] if c not in RESULT_COLUMNS] if rows else []
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=[*pair, *RESULT_COLUMNS],
                            extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()
