"""The default is the best the project finds: on each of the 13 comparison cases, the polar
default (``planner.plan``) and ``method="collocation"`` each return the shortest certified
extremal that any method of the project finds (within 1e-8), and the global search costs
at most 3x the default. Where no method certifies a path (forbidden's (31, 180), whose
shortest path is not r-monotone), each reports the binding restriction.

The figures before this round (docs/compare.md at e1601b5) are kept in
default_is_best_before.json and shown beside the new ones in docs/benchmarks.md.
Timings are warm (each method run once first), the least of ROUNDS taken in turn (paper
mode's after them, the least of two), ratios in one run."""

import json
from functools import partial
from pathlib import Path

from conftest import QUICK, interleaved_timing, warm_timing

from planner.api import plan
from planner.charts import PolarChart
from planner.compare import all_cases
from planner.paper import PaperOptions
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS
from planner.search import plan_global
from planner.shooting import shoot

TOLERANCE = 1e-8
#: The global search's cost bar, in units of the default's on the same case.
GLOBAL_RATIO = 3.0
BEFORE = Path(__file__).parent / "default_is_best_before.json"
#: Timings of the default, the collocation and the global search taken in turn, the least
#: of ROUNDS each (two had put horseshoe 18's global search at 4.1 times the default,
#: nine at 2.2); QUICK_ROUNDS in the quick run (one had put horseshoe 17's at 3.01 in a
#: slow phase of the machine, where it measures 1.5 to 1.7).
ROUNDS, QUICK_ROUNDS = 5, 3
#: Paper mode's timing: warm, the least of two.
_timed = partial(warm_timing, runs=2)


def _summary(result, elapsed: float) -> dict:
    return {"converged": bool(result.converged),
            "length": result.length if result.converged else None, "time_s": elapsed,
            "start_source": result.info.get("start_source"),
            "conjugate_point": result.info.get("conjugate_point"),
            "restriction_binding": bool(result.info.get("restriction_binding")),
            "message": result.message}


def _runs(terrain, case, problem) -> dict:
    calls = {
        "default": lambda: plan(terrain, chart_start=case.start_rad, chart_goal=case.goal_rad),
        "collocation": lambda: plan(terrain, chart_start=case.start_rad,
                                    chart_goal=case.goal_rad, method="collocation"),
        "global": lambda: plan_global(problem),
    }
    results = {name: call() for name, call in calls.items()}      # warm, and the answers
    times = interleaved_timing(calls, QUICK_ROUNDS if QUICK else ROUNDS)
    runs = {name: (results[name], times[name]) for name in calls}
    if not QUICK:
        runs["paper"] = _timed(lambda: shoot(problem, options=PaperOptions(), time_limit=30))
    return runs


def test_default_and_collocation_return_the_best_certified_path(record):
    before = {(r["scenario"], r["figure"], r["method"]): r
              for r in json.loads(BEFORE.read_text())["rows"]}
    rows = []
    for name, case in all_cases(QUICK):
        terrain = SCENARIOS[name].build()
        problem = Problem(Formulation(terrain, PolarChart()), case.start_rad, case.goal_rad)
        runs = _runs(terrain, case, problem)
        found = [r.length for r, _ in runs.values() if r.converged]
        best = min(found) if found else None
        row = {"scenario": name, "figure": case.figure, "start": case.start,
               "goal": case.goal, "best_length": best,
               "global_over_default": runs["global"][1] / runs["default"][1],
               **{k: _summary(*v) for k, v in runs.items()},
               "before": {m: before.get((name, case.figure, m)) for m in
                          ("default", "collocation", "global")}}
        rows.append(row)
        print(name, case.figure, {k: (v["length"], round(v["time_s"], 3), v["start_source"])
                                  for k, v in row.items() if isinstance(v, dict) and
                                  "time_s" in v}, flush=True)
        for method in ("default", "collocation"):
            result = runs[method][0]
            if best is None:
                assert not result.converged and result.info.get("restriction_binding"), \
                    (name, case, method, result.message)
            else:
                assert result.converged, (name, case, method, result.message)
                assert result.length <= best * (1 + TOLERANCE), (name, case, method, row)
    record("default_is_best", {"rows": rows})
    ratios = [r["global_over_default"] for r in rows]
    assert max(ratios) <= GLOBAL_RATIO, ratios
