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


def _script(name: str):
    """A script of benchmarks/, imported."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, RESULTS.parent / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: What a measured figure looks like: seconds, an "x" ratio, an error with a mantissa, a
#: length to four or more decimals, megabytes. Tolerances and bars ("1e-9") are not.
MEASURED = re.compile(r"\d\.\d+ s\b|(?<![-\w])\d(?:\.\d+)?x\b(?!/)|\d\.\d+e-\d+|\d+\.\d{4,}"
                      r"|\d(?:\.\d+)? MB\b")


def test_the_figures_in_the_docs_are_the_benchmarks_own():
    # The README and docs/*.md quote measured figures only in blocks that
    # benchmarks/render.py renders from benchmarks/results and the comparison table (a
    # figure retyped by hand drifts: 4.9e-14 against 6.7e-15 once); a block edited by
    # hand, or a results file changed without `python benchmarks/render.py --docs`, fails.
    render = _script("render")
    assert {d.name for d in render.DOCS} >= {"README.md", "benchmarks.md", "method.md",
                                             "reproduction.md", "reliability.md"}
    names = set()
    for doc in render.DOCS:
        text = doc.read_text()
        assert render.docs_blocks(text) == text, doc.name
        names |= {name for _, name, _, _ in render.BLOCK.findall(text)}
        outside = render.BLOCK.sub("", text)
        assert not MEASURED.findall(outside), (doc.name, MEASURED.findall(outside))
    # Every figure the renderer knows is quoted somewhere, so none is rendered for nobody.
    assert names == {"headlines", "before-after", "peers", *render.FIGURES}


def test_a_rendered_figure_is_the_file_s_number():
    # The rendering reads the files: the worst time-limit overrun and the memory growth
    # as the benchmarks wrote them.
    render = _script("render")
    limits = _result("time_limits")
    worst = max(r["overrun_s"] for v in limits.values() if isinstance(v, dict)
                for r in v["runs"])
    quoted = float(render.FIGURES["time-limit-overrun"]().split()[0])
    assert worst <= quoted < worst + 0.01, (quoted, worst)
    grown = _result("memory")["same_terrain"]["growth_mb"]
    assert render.FIGURES["memory-same-terrain"]() == f"{grown:.1f} MB"
    assert f"<!-- render.py memory-same-terrain -->{grown:.1f} MB<" in README
    coast = _result("coast_mountains")
    geodesic = next(p for p in coast["planners"] if p["planner"] == "geodesic")
    assert f"{geodesic['length_m']:.3f} m" in BENCHMARKS_DOC


def test_every_docs_figure_is_drawn_by_the_figures_script_and_the_readme_shows_two():
    figures = _script("figures")
    docs = Path(__file__).resolve().parents[1] / "docs"
    drawn = set(figures.COMMANDS) | set(figures.COMPARISON)
    from planner.compare import case_figure_name
    for scenario, case in figures.COMPARISON.values():       # cases planner compare draws
        assert case_figure_name(scenario, SCENARIOS[scenario].cases[case]).endswith(".png")
    assert {p.name for p in docs.glob("*.png")} == drawn
    shown = re.findall(r"!\[[^\]]*\]\(docs/([^)]+)\)", README)
    assert len(shown) == 2 and set(shown) <= drawn
    for name in shown:
        assert (docs / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_figures_script_draws_what_it_says(tmp_path):
    # The sensitivity figure, the cheaper of the two commands, drawn afresh.
    figures = _script("figures")
    [path] = figures.write(["sweep_horseshoe.png"], tmp_path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
