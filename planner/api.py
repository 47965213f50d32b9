"""The one-call entry point: build the problem and solve it."""

from __future__ import annotations

from .charts import make_chart
from .collocation import CollocationOptions, collocate
from .errors import OptionError, deadline_of
from .integrator import IntegratorOptions
from .problem import Formulation, Problem
from .result import PlanResult
from .shooting import FastOptions, PaperOptions, shoot
from .terrain import Terrain
from .verification import with_value_gradient


def plan(terrain: Terrain, start: tuple[float, float], goal: tuple[float, float], *,
         formulation: str = "polar", pole: tuple[float, float] = (0.0, 0.0),
         method: str = "shooting", mode: str = "fast",
         integrator: IntegratorOptions | None = None, fast: FastOptions | None = None,
         paper: PaperOptions | None = None,
         collocation: CollocationOptions | None = None,
         time_limit: float | None = None) -> PlanResult:
    """Plan the shortest path on ``terrain`` from ``start`` to ``goal``.

    Parameters
    ----------
    terrain : Terrain
        For example ``planner.terrain.paraboloid()`` or a B-spline fit.
    start, goal : (float, float)
        Points in chart coordinates: (r, theta in radians) about ``pole`` for the polar
        formulation, (x, y) for the cartesian one.
    formulation : {"polar", "cartesian"}
    method : {"shooting", "collocation"}
        Indirect shooting (:func:`planner.shooting.shoot`) or direct collocation with IPOPT
        (:func:`planner.collocation.collocate`); :func:`planner.verification.cross_check`
        runs both and compares them.
    mode : {"fast", "paper"}
        Shooting mode.
    time_limit : float, optional
        Seconds the solve may take (about: the integration or IPOPT iteration under way
        when it passes finishes); the result says when it was reached.

    Returns
    -------
    PlanResult
    """
    if method not in ("shooting", "collocation"):
        raise OptionError(f"method must be 'shooting' or 'collocation', got {method!r}")
    problem = Problem(Formulation(terrain, make_chart(formulation, pole)), start, goal)
    if method == "collocation":
        deadline = deadline_of(time_limit)
        return with_value_gradient(problem, collocate(problem, collocation,
                                                      time_limit=time_limit), deadline)
    return shoot(problem, mode=mode, integrator=integrator, fast=fast, paper=paper,
                 time_limit=time_limit)
