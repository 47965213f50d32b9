"""Independent checks of results: the shooting and collocation cross-check, and the
value-function check of a collocation's multiplier costates."""

from __future__ import annotations

import math

import numpy as np

from .collocation import CollocationOptions, collocate, direct_starts
from .errors import deadline_of, seconds_left
from .integrator import IntegratorOptions, integrator_for, value_gradient_check
from .problem import Problem
from .result import PlanResult
from .shooting import FastOptions, shoot


def compare(problem: Problem, shooting: PlanResult, collocation: PlanResult) -> dict[str, float]:
    """Differences between a shooting and a collocation result of ``problem``. The costate
    difference is taken at every collocation point, with the shooting's costate integrated
    to exactly those points (no interpolation error)."""
    out = {"length_rel_diff": math.nan, "lambda0_diff": math.nan,
           "max_abs_costate_diff": math.nan,
           "max_abs_dH_du_shooting": shooting.max_abs_dH_du,
           "max_abs_dH_du_collocation": collocation.max_abs_dH_du}
    if shooting.path is None or collocation.path is None:
        return out
    colloc = collocation.path.extra["collocation_point"] > 0
    first = problem.first_costate(shooting.path)
    along = integrator_for(problem.formulation).costate_at(
        problem, float(first), collocation.path.s[colloc])
    out.update(length_rel_diff=abs(shooting.length - collocation.length) / shooting.length,
               lambda0_diff=abs(shooting.lambda0 - collocation.lambda0),
               max_abs_costate_diff=float(np.max(np.abs(along
                                                        - collocation.path.costate[colloc]))))
    return out


def with_value_gradient(problem: Problem, result: PlanResult,
                        deadline: float = math.inf) -> PlanResult:
    """``result`` (a converged collocation, say) with ``info["value_gradient_check"]``:
    the derivatives of the optimal length with respect to the start and the goal, by the
    implicit function theorem through the shooting's rootfinder started from the result's
    own first costate, against the result's costate and Hamiltonian at its two ends
    (docs/method.md). None when it did not converge, the rootfinder's integrations fail,
    or it would not end before ``deadline`` (``time.perf_counter()``)."""
    check = None
    if result.converged and result.path is not None:
        check = value_gradient_check(problem, integrator_for(problem.formulation),
                                     result.path, result.info["turn"], 1e-10,
                                     deadline=deadline,
                                     integrated=result.method == "shooting")
    result.info["value_gradient_check"] = check
    return result


def cross_check(problem: Problem, *, collocation: CollocationOptions | None = None,
                integrator: IntegratorOptions | None = None,
                fast: FastOptions | None = None,
                time_limit: float | None = None) -> tuple[PlanResult, PlanResult, dict]:
    """Collocation first, then shooting warm-started from its costate on its winding
    (von Stryk and Bulirsch 1992); returns (shooting, collocation, comparison).
    ``time_limit`` (seconds) bounds both: the shooting gets what the collocation left."""
    deadline = deadline_of(time_limit)
    direct = with_value_gradient(problem, collocate(problem, collocation,
                                                    time_limit=time_limit), deadline)
    fast = fast or FastOptions()
    if direct.path is not None and math.isfinite(direct.lambda0):
        fast = FastOptions(tol=fast.tol, max_iter=fast.max_iter, scan_points=fast.scan_points,
                           windings=(problem.winding_of(direct.info["turn"]),),
                           initial_costate=problem.first_costate(direct.path))
    indirect = shoot(problem, fast, integrator=integrator, time_limit=seconds_left(deadline),
                     direct=direct_starts)
    return indirect, direct, compare(problem, indirect, direct)
