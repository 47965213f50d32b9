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
