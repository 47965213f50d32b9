"""The one-call entry point: build the problem and solve it."""

from __future__ import annotations

from .charts import make_chart
from .errors import OptionError
from .problem import Formulation, Problem
from .result import PlanResult
from .shooting import FastOptions, IntegratorOptions, PaperOptions, shoot
from .terrain import Terrain


def plan(terrain: Terrain, start: tuple[float, float], goal: tuple[float, float], *,
         formulation: str = "polar", pole: tuple[float, float] = (0.0, 0.0),
         method: str = "shooting", mode: str = "fast",
         integrator: IntegratorOptions | None = None, fast: FastOptions | None = None,
         paper: PaperOptions | None = None) -> PlanResult:
    """Plan the shortest path on ``terrain`` from ``start`` to ``goal``.

    Parameters
    ----------
    terrain : Terrain
        For example ``planner.terrain.paraboloid()`` or a B-spline fit.
    start, goal : (float, float)
        Points in chart coordinates: (r, theta in radians) about ``pole`` for the polar
        formulation, (x, y) for the cartesian one.
    formulation : {"polar", "cartesian"}
    method : {"shooting"}
    mode : {"fast", "paper"}
        See :func:`planner.shooting.shoot`.

    Returns
    -------
    PlanResult
    """
    if method != "shooting":
        raise OptionError(f"method must be 'shooting', got {method!r}")
    problem = Problem(Formulation(terrain, make_chart(formulation, pole)), start, goal)
    return shoot(problem, mode=mode, integrator=integrator, fast=fast, paper=paper)
