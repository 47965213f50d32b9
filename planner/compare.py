"""The research comparison: every scenario case with every planner, against the exact mesh
geodesic. Used by ``planner compare`` and ``benchmarks/compare_paper.py``.

Its tables are ``compare.csv`` and ``compare.md`` (Markdown); its figures, one per case
(``planner.plotting.plot_comparison``), take the paper's layout: (a) 3D view, (b) contour
map with every planner's path, (c) theta(r) of the optimal-control paths, (d) their dH/du.
"""

from __future__ import annotations

import csv
import io
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import baselines
from .charts import PolarChart
from .collocation import collocate, direct_starts
from .geodesic import plan_geodesic
from .paper import PaperOptions
from .problem import Formulation, Problem
from .result import PlanResult
from .scenarios import SCENARIOS, Case
from .search import plan_global
from .shooting import shoot
from .terrain import Terrain

#: Obstacle threshold (elevation) of the potential field and Bug2, per scenario.
THRESHOLDS = {"horseshoe": 5.0, "forbidden": 20.0, "haro-1": 5.0, "haro-2": 5.0,
              "haro-3": 5.0}
COLUMNS = ["scenario", "figure", "start", "goal", "method", "success", "minimum", "length",
           "rel_diff_mesh", "max_abs_dH_du", "iterations", "integrations", "time_s",
           "message"]


@dataclass
class CaseReport:
    scenario: str
    case: Case
    terrain: Terrain
    results: dict[str, PlanResult]
    mesh_lengths: list[float]
    mesh_spacings: list[float]
    conjugate: dict[str, float | None]

    @property
    def reference(self) -> float:
        """Richardson extrapolation (h^2) of the two finest mesh geodesics."""
        return baselines.richardson(self.mesh_lengths, self.mesh_spacings)

    def rows(self) -> list[dict]:
        out = []
        for method, r in self.results.items():
            out.append({
                "scenario": self.scenario, "figure": self.case.figure,
                "start": f"({self.case.start[0]:g}, {self.case.start[1]:g})",
                "goal": f"({self.case.goal[0]:g}, {self.case.goal[1]:g})", "method": method,
                "success": bool(r.converged),
                "minimum": ("-" if method not in self.conjugate else
                            "yes" if self.conjugate[method] is None else
                            f"no (conjugate point r={self.conjugate[method]:.3g})"),
                "length": r.length if r.converged else math.nan,
                "rel_diff_mesh": (r.length - self.reference) / self.reference
                if r.converged else math.nan,
                "max_abs_dH_du": r.max_abs_dH_du, "iterations": r.iterations,
                "integrations": r.integrations, "time_s": r.solve_time_s,
                "message": r.message})
        return out


def _planners(quick: bool) -> dict[str, Callable[[Problem], PlanResult]]:
    return {
        "shooting-fast": lambda p: shoot(p, direct=direct_starts),
        "shooting-paper": lambda p: shoot(p, PaperOptions(), time_limit=20 if quick else 120),
        "collocation": lambda p: collocate(p),
        "global": lambda p: plan_global(p, amplitudes=() if quick else (-0.6, -0.3, 0.3, 0.6)),
    }


def run_case(name: str, case: Case, *, quick: bool = False) -> CaseReport:
    sc = SCENARIOS[name]
    terrain = sc.build()
    problem = Problem(Formulation(terrain, PolarChart()), case.start_rad, case.goal_rad)
    start = tuple(float(v) for v in problem.chart.to_world(*problem.start))
    goal = tuple(float(v) for v in problem.chart.to_world(*problem.goal))
    results = {label: run(problem) for label, run in _planners(quick).items()}
    span = math.dist(start, goal)
    grid_h = span / (100 if quick else 200)
    results["grid-8"] = baselines.grid_shortest_path(terrain, start, goal, spacing=grid_h,
                                                     connectivity=8)
    results["grid-16"] = baselines.grid_shortest_path(terrain, start, goal, spacing=grid_h)
    results["geodesic"] = plan_geodesic(terrain, start, goal)
    results["multires-astar"] = baselines.multires_astar(terrain, start, goal,
                                                         spacing=2 * grid_h)
    threshold = THRESHOLDS.get(name, math.inf)
    results["potential-field"] = baselines.potential_field(terrain, start, goal,
                                                           threshold=threshold,
                                                           spacing=grid_h)
    results["bug2"] = baselines.bug2(terrain, start, goal, threshold=threshold,
                                     step=span / 400)
    spacings = [span / n for n in ((50, 100) if quick else (100, 200, 400))]
    meshes = [baselines.mesh_geodesic(terrain, start, goal, spacing=h) for h in spacings]
    results["mesh-geodesic"] = meshes[-1]
    conjugate = {k: r.info.get("conjugate_point") for k, r in results.items()
                 if r.formulation == "polar" and r.path is not None}
    return CaseReport(name, case, terrain, results, [m.length for m in meshes], spacings,
                      conjugate)


def all_cases(quick: bool = False) -> list[tuple[str, Case]]:
    cases = [(name, case) for name, sc in SCENARIOS.items() for case in sc.cases]
    if quick:
        keep = {("paraboloid", "12"), ("horseshoe", "17"), ("haro-1", "22/23")}
        cases = [(n, c) for n, c in cases if (n, c.figure) in keep]
    return cases


def run_comparison(*, quick: bool = False, progress: bool | None = None) -> list[CaseReport]:
    """Run every case (three with ``quick``), a tqdm bar on a terminal; the tables are
    :func:`csv_text` and :func:`markdown_table`, and ``planner.output.write_comparison``
    writes them with the figures."""
    cases = all_cases(quick)
    progress = sys.stderr.isatty() if progress is None else progress
    iterator = cases
    if progress:
        from tqdm import tqdm
        iterator = tqdm(cases, desc="cases", unit="case")
    return [run_case(name, case, quick=quick) for name, case in iterator]


def figure_name(report: CaseReport) -> str:
    """File name of a case's figure."""
    return case_figure_name(report.scenario, report.case)


def case_figure_name(scenario: str, case) -> str:
    """File name of the figure of ``case`` (a scenario's case) of ``scenario``."""
    return (f"{scenario}_{case.start[0]:g}_{case.start[1]:g}_to_"
            f"{case.goal[0]:g}_{case.goal[1]:g}.png")


def csv_text(reports: list[CaseReport]) -> str:
    """Every row of every report as CSV, columns :data:`COLUMNS`."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(row for r in reports for row in r.rows())
    return buffer.getvalue()


def markdown_table(reports: list[CaseReport]) -> str:
    lines = ["| scenario | fig. | start -> goal | method | ok | minimum | length | vs mesh | "
             "max abs dH/du | iter. | integr. | time (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for report in reports:
        for row in report.rows():
            lines.append(
                f"| {row['scenario']} | {row['figure']} | {row['start']} -> {row['goal']} | "
                f"{row['method']} | {'yes' if row['success'] else 'no'} | {row['minimum']} | "
                f"{_num(row['length'], '.6f')} | {_num(row['rel_diff_mesh'], '+.1e')} | "
                f"{_num(row['max_abs_dH_du'], '.0e')} | {row['iterations']} | "
                f"{row['integrations']} | {row['time_s']:.2f} |")
    lines.append("")
    lines.append("`vs mesh` is (length - L*) / L*, with L* the Richardson extrapolation of "
                 "the two finest exact mesh geodesics (potpourri3d), which are unconstrained: "
                 "an r-monotone optimum can only be longer, up to mesh error.")
    return "\n".join(lines) + "\n"


def _num(v: float, fmt: str) -> str:
    return "-" if v is None or not np.isfinite(v) else format(v, fmt)
