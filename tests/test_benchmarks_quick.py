"""The benchmarks in quick mode, so that they never rot (the full run: pytest benchmarks/),
in a subprocess beside the suite (``background``, tests/conftest.py)."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _quick_benchmarks(workdir: Path) -> tuple[list[str], dict[str, str]]:
    env = {**os.environ, "PLANNER_BENCH_QUICK": "1", "PLANNER_BENCH_RESULTS": str(workdir)}
    return [sys.executable, "-m", "pytest", str(ROOT / "benchmarks"), "-q", "--rootdir",
            str(ROOT), "-p", "no:cacheprovider", "--benchmark-disable"], env


@pytest.mark.background(command=_quick_benchmarks)
def test_benchmarks_quick_mode(background):
    run = background(900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    written = sorted(p.name for p in run.workdir.glob("*.quick.json"))
    assert "speed_shooting.quick.json" in written and "speed_peers.quick.json" in written
    assert len(written) >= 7
