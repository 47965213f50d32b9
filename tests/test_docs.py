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


def test_the_benchmark_figures_in_the_docs_are_the_benchmarks_own():
    # docs/benchmarks.md quotes figures only in blocks that benchmarks/render.py renders
    # from benchmarks/results; a block edited by hand, or a results file changed without
    # `python benchmarks/render.py --docs`, fails here.
    import importlib.util
    spec = importlib.util.spec_from_file_location("render", RESULTS.parent / "render.py")
    render = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(render)
    blocks = render.BLOCK.findall(BENCHMARKS_DOC)
    assert {name for _, name, _, _ in blocks} == {"headlines", "before-after", "peers"}
    assert render.docs_blocks(BENCHMARKS_DOC) == BENCHMARKS_DOC
    # Outside the blocks, no measured figure: no seconds, no "x" ratios, no errors.
    outside = render.BLOCK.sub("", BENCHMARKS_DOC)
    assert not re.findall(r"\d\.\d+ s\b|\d(?:\.\d+)?x\b|\d\.\de-\d+", outside)
    coast = _result("coast_mountains")
    geodesic = next(p for p in coast["planners"] if p["planner"] == "geodesic")
    assert f"{geodesic['length_m']:.3f} m" in BENCHMARKS_DOC
