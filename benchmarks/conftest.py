"""Benchmarks: ``pytest benchmarks/`` for the full run; PLANNER_BENCH_QUICK=1 for the quick
mode the test suite runs. Each benchmark asserts its accuracy bar and records its figures
in benchmarks/results/<name>.json (quick runs write <name>.quick.json)."""

import json
import os
import platform
import time
from pathlib import Path

import pytest

QUICK = os.environ.get("PLANNER_BENCH_QUICK", "") not in ("", "0")
RESULTS = Path(os.environ.get("PLANNER_BENCH_RESULTS", Path(__file__).parent / "results"))


@pytest.fixture
def record():
    """record(name, dict): write the figures of one benchmark as JSON."""
    def write(name: str, data: dict) -> None:
        RESULTS.mkdir(parents=True, exist_ok=True)
        payload = {"benchmark": name, "quick": QUICK, "date": time.strftime("%Y-%m-%d"),
                   "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                              f"Python {platform.python_version()}", **data}
        suffix = ".quick.json" if QUICK else ".json"
        (RESULTS / f"{name}{suffix}").write_text(json.dumps(payload, indent=1) + "\n")
    return write


def interleaved_timing(calls: dict, rounds: int) -> dict:
    """The least of ``rounds`` timings of each of ``calls`` (name -> callable), one of each
    in turn: this machine's speed changes by up to 1.6x within minutes, and calls timed
    in turn share its phases, where calls timed one after the other had put a ratio of
    1.5 at 3.3."""
    best = {name: float("inf") for name in calls}
    for _ in range(rounds):
        for name, call in calls.items():
            began = time.perf_counter()
            call()
            best[name] = min(best[name], time.perf_counter() - began)
    return best


def warm_timing(fn, runs: int = 2):
    """``fn()`` once to warm its caches, then the result and the least of ``runs`` timed
    calls."""
    fn()
    best, out = float("inf"), None
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best
