"""docs/json.md lists every key a result of each method writes."""

import re
from pathlib import Path

from planner.api import plan
from planner.charts import PolarChart
from planner.collocation import collocate
from planner.geodesic import plan_geodesic
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS, horseshoe
from planner.search import plan_global

DOC = (Path(__file__).resolve().parents[1] / "docs" / "json.md").read_text()
DOCUMENTED = set(re.findall(r"`([A-Za-z_0-9]+)`", DOC))


def _keys(data: dict) -> set[str]:
    """The top-level keys, the path's and the extremals'."""
    out = set(data) | set(data.get("path") or {})
    for extremal in data["extremals"]:
        out |= set(extremal)
    return out


def test_every_json_key_is_documented():
    terrain = horseshoe()
    start, goal = (1.0, 0.0), (21.5, 0.785398)
    problem = Problem(Formulation(terrain, PolarChart()), start, goal)
    binding = SCENARIOS["forbidden"]
    results = [plan(terrain, start, goal), collocate(problem), plan_global(problem),
               plan_geodesic(terrain, (1.0, 0.0), (15.2, 15.2)),
               plan(binding.build(), chart_start=binding.cases[1].start_rad,
                    chart_goal=binding.cases[1].goal_rad)]
    missing = set()
    for r in results:
        missing |= _keys(r.to_dict()) - DOCUMENTED
    assert not missing, sorted(missing)


RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
BENCHMARKS_DOC = (Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md").read_text()


def _result(name: str) -> dict:
    import json
    return json.loads((RESULTS / f"{name}.json").read_text())


def test_the_reliability_figures_are_the_benchmarks_own():
    # The README's and docs/reliability.md's figures, read back from the files the
    # benchmarks write (a figure retyped by hand drifts: 4.9e-14 against 6.7e-15 once).
    limits = _result("time_limits")
    worst = max(r["overrun_s"] for v in limits.values() if isinstance(v, dict)
                for r in v["runs"])
    memory = _result("memory")["same_terrain"]
    reliability = (Path(__file__).resolve().parents[1] / "docs" / "reliability.md").read_text()
    for text in (" ".join(README.split()), " ".join(reliability.split())):
        quoted = float(re.search(r"within (\d\.\d+) s", text).group(1))
        assert worst <= quoted < worst + 0.01, (quoted, worst)
        grown = float(re.search(r"by (\d+\.\d) MB", text).group(1))
        assert grown == round(memory["growth_mb"], 1)


def test_the_second_dem_figures_are_the_benchmarks_own():
    data = _result("coast_mountains")
    lengths = {p["planner"]: p["length_m"] for p in data["planners"]}
    paragraph = BENCHMARKS_DOC[BENCHMARKS_DOC.index("A second real DEM"):]
    paragraph = paragraph[:paragraph.index("\n- ")]
    assert f"{lengths['geodesic']:.3f} m" in paragraph
    meshes = ", ".join(f"{m['length_m']:.2f}" for m in data["mesh_geodesic"])
    assert meshes in " ".join(paragraph.split())
    worst = max(abs(p["rel_diff_geodesic"]) for p in data["planners"]
                if p["planner"].startswith("polar"))
    quoted = float(re.search(r"to (\d\.\de-\d+);", " ".join(paragraph.split())).group(1))
    assert worst <= quoted < 1.1 * worst + 1e-13
