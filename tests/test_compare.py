"""The research comparison script in its quick mode, so that it never rots."""

import csv
import math

import pytest

from planner.compare import COLUMNS, run_comparison
from planner.output import write_comparison


def test_quick_comparison_writes_table_csv_and_figures(tmp_path):
    reports = run_comparison(quick=True, progress=False)
    write_comparison(reports, tmp_path)
    assert len(reports) == 3
    rows = list(csv.DictReader(open(tmp_path / "compare.csv")))
    assert rows and set(rows[0]) == set(COLUMNS)
    methods = {r["method"] for r in rows}
    assert {"shooting-fast", "shooting-paper", "collocation", "global", "grid-8", "grid-16",
            "multires-astar", "potential-field", "bug2", "mesh-geodesic", "geodesic"} <= methods
    assert len(list(tmp_path.glob("*.png"))) == 3
    table = (tmp_path / "compare.md").read_text()
    assert table.count("\n| ") >= len(rows)
    for report in reports:
        best = report.results["global"]
        assert best.converged
        # Mesh geodesics converge: the two resolutions differ by little.
        a, b = report.mesh_lengths
        assert abs(a - b) / b < 1e-2
        for name in ("grid-8", "grid-16", "multires-astar"):
            assert report.results[name].length > best.length
        # These optima are r-monotone: the unconstrained geodesic is the same path.
        assert report.results["geodesic"].length == pytest.approx(best.length, rel=1e-9)
        if report.scenario == "haro-1":
            assert report.conjugate["shooting-paper"] is not None    # the paper's saddle
            assert report.conjugate["global"] is None
            assert math.isnan(float(next(r for r in rows if r["scenario"] == "haro-1" and
                                         r["method"] == "potential-field")["length"]))
