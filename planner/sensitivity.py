"""Sensitivity of the optimal control to its data: the terminal miss against lambda(r_s)
(paper figures 4 and 9), lambda*(r_s) traced by continuation along a ray of starts,
start-location sweeps (figure 9b) and the order and rate of Newton's convergence (figures
10 and 11, eq. 26). Many planning problems at once are :mod:`planner.sweeps`."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .charts import make_chart
from .collocation import direct_starts
from .errors import OptionError
from .integrator import (
    IntegratorOptions,
    integrator_for,
    parametric_solution,
    stderr_silenced,
    winding_offset,
)
from .problem import Formulation, Problem
from .shooting import FastOptions, ShootingOptions, newton_in_bracket, shoot


@dataclass
class SensitivityCurve:
    """Terminal miss q(s_f) - q_goal against the initial costate, on the first point in
    increasing s, for winding 0 of the goal (add 2 pi k for the others)."""

    lambda0: np.ndarray
    miss: np.ndarray                # NaN where infeasible
    length: np.ndarray
    feasible: np.ndarray
    left_band_at: np.ndarray        # s where the costate left its band (NaN: it did not)
    roots: list[dict] = field(default_factory=list)
    local_minima: list[float] = field(default_factory=list)
    #: The chart: "polar" (miss in radians of theta) or "cartesian" (in units of y).
    chart: str = "polar"

    def to_dict(self) -> dict:
        nan_to_none = lambda a: [None if not math.isfinite(v) else float(v)  # noqa: E731
                                 for v in np.asarray(a, float)]
        return {"lambda0": nan_to_none(self.lambda0), "miss": nan_to_none(self.miss),
                "length": nan_to_none(self.length),
                "feasible": [bool(v) for v in self.feasible], "roots": self.roots,
                "left_band_at": nan_to_none(self.left_band_at),
                "local_minima": [float(v) for v in self.local_minima]}


def sensitivity_curve(problem: Problem, lambdas: Iterable[float], *,
                      windings: tuple[int, ...] = (-1, 0, 1),
                      integrator: IntegratorOptions | None = None,
                      tol: float = 1e-10) -> SensitivityCurve:
    """Integrate every initial costate in one mapped CasADi call (the integrator's
    ``map``), then refine every sign change of the miss, per winding, to the planner's
    tolerance with the safeguarded Newton."""
    lambdas = np.asarray(list(lambdas), float)
    integ = integrator_for(problem.formulation, integrator)
    (_, q0), _ = problem.forward
    base = q0 + problem.turns((0,))[0]
    n = lambdas.size
    ends = integ.run_many(problem, lambdas)
    feasible = np.isfinite(ends.q_end) & ~(ends.band > 0)
    miss = np.where(feasible, ends.q_end - base, np.nan)
    length = np.where(feasible, ends.length, np.nan)
    curve = SensitivityCurve(lambdas, miss, length, feasible, ends.left_band_at,
                             chart=problem.chart.name)
    period = problem.chart.period or 0.0
    for k in windings if period else (0,):
        target = base + period * k
        for a, b in zip(range(n - 1), range(1, n), strict=True):
            if feasible[a] and feasible[b] and (miss[a] - period * k) * (miss[b] - period * k) < 0:
                traj, why = newton_in_bracket(problem, integ, float(lambdas[a]),
                                              float(lambdas[b]), target, tol)
                if not why:
                    turn = {"turn_deg": math.degrees(target - q0)} if period else \
                        {"turn": target - q0}
                    curve.roots.append({**turn, "lambda0": float(traj.lam0),
                                        "length": float(traj.length[-1])})
    a = np.abs(miss)
    for i in range(1, n - 1):
        if np.isfinite(a[i - 1:i + 2]).all() and a[i] < a[i - 1] and a[i] < a[i + 1] and \
                not (miss[i - 1] * miss[i] < 0 or miss[i] * miss[i + 1] < 0):
            curve.local_minima.append(float(lambdas[i]))
    return curve


def convergence_fit(errors: Iterable[float], *, floor: float = 1e-9,
                    ceiling: float = 0.1) -> tuple[float, float]:
    """Order p and rate mu of e_{n+1} <= mu e_n^p (paper eq. 26), by least squares on
    log e_{n+1} = log mu + p log e_n over the consecutive errors in (floor, ceiling); the
    floor keeps out the steps that only stir the integration noise (about 1e-10 here)."""
    e = np.abs(np.asarray(list(errors), float))
    pairs = [(a, b) for a, b in zip(e[:-1], e[1:], strict=True)
             if floor < a < ceiling and b > floor]
    if len(pairs) < 2:
        raise ValueError("fewer than two Newton steps in the quadratic phase")
    x, y = np.log([p[0] for p in pairs]), np.log([p[1] for p in pairs])
    p, log_mu = np.polyfit(x, y, 1)
    return float(p), float(math.exp(log_mu))


@dataclass
class CostateCurve:
    """lambda*(r_s) and L*(r_s) traced by continuation along a ray of starts (polar chart,
    the start's angle fixed), one winding.

    ``status[i]`` is "solved", or for the points past the curve's end "fold" (the extremal
    stops depending smoothly on the start: d q(r_f)/d lambda0 -> 0 and d lambda*/d r_s
    grows without bound), "binding" (the band margin 1 - lambda^2 / A along the path falls
    to zero: the path turns tangent to a circle about the pole and the r-monotone
    restriction binds) or "unreached" (no extremal at the first start). ``end`` says where
    and why the curve ends ('' when it reaches the last start)."""

    r_s: np.ndarray
    lambda0: np.ndarray
    length: np.ndarray
    dlambda_dr_s: np.ndarray
    band_margin: np.ndarray
    status: list[str]
    end: str = ""
    continuation_steps: int = 0

    def to_dict(self) -> dict:
        nan_to_none = lambda a: [None if not math.isfinite(v) else float(v)  # noqa: E731
                                 for v in np.asarray(a, float)]
        return {"r_s": nan_to_none(self.r_s), "lambda0": nan_to_none(self.lambda0),
                "length": nan_to_none(self.length),
                "dlambda_dr_s": nan_to_none(self.dlambda_dr_s),
                "band_margin": nan_to_none(self.band_margin), "status": self.status,
                "end": self.end, "continuation_steps": self.continuation_steps}


def costate_curve(terrain, starts: Iterable[tuple[float, float]], goal: tuple[float, float],
                  *, integrator: IntegratorOptions | None = None, tol: float = 1e-10,
                  smallest_step: float = 1e-4) -> CostateCurve:
    """Trace lambda*(r_s) over the polar ``starts`` (r, theta in radians, one theta, r in
    order, all with r_s < r_f) to ``goal`` by continuation.

    The first start is solved by :func:`planner.shooting.shoot`, which fixes the winding.
    Then each step predicts lambda* from d lambda*/d r_s (the implicit function theorem
    through the shooting's rootfinder, :func:`planner.integrator.parametric_solution`) and
    corrects with the same rootfinder; a step whose corrector fails is halved, and a step
    that succeeds lets the next one double, up to the next output point. Below
    ``smallest_step`` (relative to the ray's length) the curve ends, and the end is
    classified as a fold or a binding restriction.
    """
    starts = [tuple(float(v) for v in p) for p in starts]
    if len(starts) < 2 or len({p[1] for p in starts}) != 1:
        raise OptionError("a costate curve needs two or more starts on one ray (one theta)")
    r = np.array([p[0] for p in starts])
    if not (np.all(np.diff(r) > 0) or np.all(np.diff(r) < 0)) or np.any(r >= goal[0]):
        raise OptionError("the starts must be in order of r, all nearer the pole than the "
                          "goal (r_s < r_f)")
    theta = starts[0][1]
    form = Formulation(terrain, make_chart("polar"))
    n = r.size
    out = {k: np.full(n, np.nan) for k in ("lambda0", "length", "dlambda_dr_s",
                                            "band_margin")}
    status = ["unreached"] * n
    first = Problem(form, starts[0], goal)
    result = shoot(first, FastOptions(tol=tol), integrator=integrator,
                   direct=direct_starts)
    if not result.converged:
        return CostateCurve(r, *out.values(), status,
                            end=f"no extremal at r_s = {r[0]:g}: {result.message}")
    integ = integrator_for(form, integrator)
    turn = result.info["turn"]
    solution = parametric_solution(first, integ, tol)
    offset = winding_offset(first, turn)
    start_sym, goal_sym, guess_sym = (ca.MX.sym(n, k) for n, k in
                                      (("start", 2), ("goal", 2), ("guess", 1)))
    lam_sym = solution(start_sym, goal_sym, guess_sym, offset)[0]
    # d lambda*/d r_s alone: one forward direction through the rootfinder (the IFT).
    slope_of = ca.Function("dlambda_dr_s", [start_sym, goal_sym, guess_sym],
                           [ca.jtimes(lam_sym, start_sym, ca.DM([1, 0]))])
    lam = float(result.lambda0)
    span = abs(r[-1] - r[0])
    step = span / (n - 1)
    here = r[0]
    steps = 0
    end = ""

    for i in range(n):
        target = r[i]
        while here != target and not end:
            move = math.copysign(min(step, abs(target - here)), target - here)
            with stderr_silenced():
                slope = float(slope_of([here, theta], list(goal), lam))
            problem = Problem(form, (here + move, theta), goal)
            solved, ok = _corrected(problem, integ, lam + slope * move, turn, tol)
            steps += 1
            if ok:
                here, lam = here + move, solved
                step = min(2 * step, span / (n - 1))
            else:
                step /= 2
                if step < smallest_step * span:
                    kind, end = _curve_end(Problem(form, (here, theta), goal), integ, lam,
                                           here, slope)
        if end:
            status[i:] = [kind] * (n - i)
            break
        problem = Problem(form, (target, theta), goal)
        traj = integ.run(problem, lam)
        with stderr_silenced():
            out["dlambda_dr_s"][i] = float(slope_of([target, theta], list(goal), lam))
        out["lambda0"][i], out["length"][i] = lam, float(traj.length[-1])
        out["band_margin"][i] = _band_margin(problem, traj)
        status[i] = "solved"
    return CostateCurve(r, out["lambda0"], out["length"], out["dlambda_dr_s"],
                        out["band_margin"], status, end, steps)


def _corrected(problem: Problem, integ, guess: float, turn: float,
               tol: float) -> tuple[float, bool]:
    """The rootfinder's lambda* of ``problem`` on the winding ``turn`` from ``guess``."""
    (_, q0), _ = problem.forward
    traj, _, ok = integ.solve_root(problem, guess, q0 + turn, tol=tol, max_iter=20)
    return traj.lam0, ok


def _band_margin(problem: Problem, traj) -> float:
    """The smallest band margin 1 - lambda^2 / A along a trajectory."""
    if not traj.feasible:
        return 0.0
    q = problem.formulation.evaluate_path(traj.s, traj.q, traj.lam, problem.chart.params)
    return float(np.min(q["margin"]))


def _curve_end(problem: Problem, integ, lam: float, r_s: float,
               slope: float) -> tuple[str, str]:
    """Why the continuation cannot go on from ``problem`` (solved at ``lam``): the status
    of the points beyond, and the message."""
    margin = _band_margin(problem, integ.run(problem, lam))
    if margin < 1e-3:
        return "binding", (f"the r-monotone restriction binds at r_s = {r_s:.6g}: the band margin "
                f"along the path falls to {margin:.2e} (the path turns tangent to a circle "
                f"about the pole)")
    return "fold", (f"fold at r_s = {r_s:.6g}: d lambda*/d r_s = {slope:.3g} grows without bound "
            f"and the extremal of this winding stops continuing smoothly")


def start_sweep(terrain, starts: Iterable[tuple[float, float]], goal: tuple[float, float],
                options: ShootingOptions | None = None) -> list[dict]:
    """The optimal initial costate lambda*(r_s) for a family of polar starts (r, theta in
    radians) to one goal (paper figure 9b), each shot with ``options`` (fast mode by
    default, or planner.paper.PaperOptions), with each run's Newton record."""
    form = Formulation(terrain, make_chart("polar"))
    rows = []
    for start in starts:
        result = shoot(Problem(form, start, goal), options, direct=direct_starts)
        rows.append({"r_s": start[0], "theta_s": start[1], "lambda0": result.lambda0,
                     "length": result.length, "converged": result.converged,
                     "iterations": result.iterations, "integrations": result.integrations,
                     "errors": [abs(m) for _, m in result.history if math.isfinite(m)]})
    return rows
