"""Memory over many plans (issue 15.8): resident memory after N calls of ``planner.plan``
on one terrain, and on a fresh terrain each call (whose solvers go with it), measured after
garbage collection; with glibc, also after ``malloc_trim`` hands freed memory back (glibc
keeps freed blocks in its arenas, which resident memory counts). 1000 calls in the full
run, 10 in the quick one. Each measurement runs in a fresh process: in the process of the
other benchmarks, what glibc kept of their freed blocks made the untrimmed growth on one
terrain 20.6 MB once, and 2.3 MB alone."""

import ctypes
import gc
import multiprocessing

from conftest import QUICK

import planner
from planner.terrain import paraboloid

CALLS = 10 if QUICK else 1000
#: The growth allowed over CALLS plans, in MiB.
GROWTH_MB = 20.0
START, GOAL = (1.0, 0.0), (21.5, 0.785)


def _resident_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def _trim() -> bool:
    """glibc's malloc_trim(0); False where there is no glibc."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        return False
    return True


def _growth(same_terrain: bool) -> dict:
    """CALLS plans on one terrain (``same_terrain``) or on a fresh one each call."""
    one = paraboloid()

    def make_terrain():
        return one if same_terrain else paraboloid()
    planner.plan(make_terrain(), chart_start=START, chart_goal=GOAL)
    gc.collect()
    _trim()
    before = _resident_mb()
    for _ in range(CALLS):
        planner.plan(make_terrain(), chart_start=START, chart_goal=GOAL)
    gc.collect()
    after = _resident_mb()
    trimmed = _trim()
    return {"calls": CALLS, "growth_mb": after - before,
            "growth_after_trim_mb": _resident_mb() - before if trimmed else None}


def test_memory_stays_flat_over_many_plans(record):
    with multiprocessing.get_context("spawn").Pool(1, maxtasksperchild=1) as pool:
        same, fresh = pool.map(_growth, [True, False], chunksize=1)
    record("memory", {"same_terrain": same, "fresh_terrain_each_call": fresh})
    # Held memory, not what glibc keeps of freed blocks: after malloc_trim where there is
    # one (untrimmed, 10 plans on one terrain once grew 20.2 MB after the other
    # benchmarks in the same process, and 0 once trimmed).
    for run in (same, fresh):
        settled = run["growth_after_trim_mb"]
        assert (run["growth_mb"] if settled is None else settled) < GROWTH_MB, run
