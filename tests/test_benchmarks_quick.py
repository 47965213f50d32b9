"""The benchmarks in quick mode, so that they never rot (the full run: pytest benchmarks/)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_benchmarks_quick_mode(tmp_path):
    env = {**os.environ, "PLANNER_BENCH_QUICK": "1", "PLANNER_BENCH_RESULTS": str(tmp_path)}
    run = subprocess.run([sys.executable, "-m", "pytest", "benchmarks", "-q",
                          "-p", "no:cacheprovider", "--benchmark-disable"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    written = sorted(p.name for p in tmp_path.glob("*.quick.json"))
    assert "speed_shooting.quick.json" in written and "speed_peers.quick.json" in written
    assert len(written) >= 7
