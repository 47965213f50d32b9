"""The paper's shooting algorithm as published (its figure 8, tables 1 to 5): bracketing
from gamma in steps Delta until the miss is below zeta (at most M steps), Newton-Raphson
(CasADi's rootfinder, at most N iterations) to epsilon, random restarts gamma ~ U(0, 1)
delta from a seeded generator; the root of the paper's quadratic in p selected by table 5
and the acute/obtuse rule. ``shoot(problem, PaperOptions())`` runs it; every extremal it
finds is certified as fast mode's are (:class:`planner.shooting.ShootingRun`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .errors import OptionError
from .integrator import Trajectory
from .problem import LOWER_ROOT, UPPER_ROOT, Problem, wrap_angle
from .shooting import SearchedExtremal, ShootingOptions, ShootingRun


@dataclass(frozen=True)
class PaperOptions(ShootingOptions):
    """The paper's algorithm (its figure 8) and its parameters, by the paper's symbols,
    defaults from its section 5.1; ``value_gradient`` as :class:`ShootingOptions`."""

    mode: ClassVar[str] = "paper"
    #: The paper's Newton-Raphson: every Jacobian a sensitivity pass of its own, as its
    #: figures' iterations and integrations count them.
    variational_newton: ClassVar[bool] = False

    #: gamma: the first initial costate of the bracketing (lambda(r_s) = gamma, increasing).
    gamma: float = 0.0
    #: zeta: the terminal miss |theta* - theta(r_f)| below which a bracketing step hands
    #: over to Newton-Raphson.
    zeta: float = 0.2
    #: epsilon: Newton-Raphson's terminal tolerance on that miss (radians).
    epsilon: float = 1e-4
    #: Delta: the bracketing step in the costate.
    Delta: float = 0.001
    #: M: the most bracketing steps of one run.
    M: int = 10000
    #: N: the most Newton-Raphson iterations from one bracket.
    N: int = 100
    #: delta: a restart draws gamma ~ U(0, 1) delta.
    delta: float = 20.0
    #: Runs after the first, each from a random gamma (the paper restarts until solved).
    max_restarts: int = 3
    #: Seed of the restarts' generator (the same seed gives the same run).
    seed: int = 0
    #: The root of the paper's quadratic in p: "table" (its table 5 and the acute/obtuse
    #: rule), "upper", "lower" or "both".
    root: str = "table"

    def __post_init__(self) -> None:
        if not (self.zeta > 0 and self.epsilon > 0 and self.Delta > 0 and self.delta > 0):
            raise OptionError("zeta, epsilon, Delta and delta must be positive")
        if self.M < 1 or self.N < 1 or self.max_restarts < 0:
            raise OptionError("M >= 1, N >= 1 and max_restarts >= 0 are required")
        if self.root not in ("table", "upper", "lower", "both"):
            raise OptionError(f"root must be table, upper, lower or both, got {self.root!r}")
        if self.seed < 0:
            raise OptionError(f"seed must be a non-negative integer, got {self.seed}")

    @property
    def terminal_tol(self) -> float:
        return self.epsilon

    def terminal_miss(self, problem: Problem, traj: Trajectory, turn: float) -> float:
        return abs(_paper_miss(problem, traj))

    def history_entry(self, lam0: float, miss: float, branch: float) -> tuple[float, float]:
        """The paper's lambda (its quadratic's, of the root's sign) and its miss,
        theta* - theta(r_f)."""
        return -branch * lam0, -miss

    def run(self, job: ShootingRun) -> None:
        _run_paper(job, self)




def table5_root(theta_start: float, theta_goal: float) -> float:
    """The paper's root selection (table 5, and the acute/obtuse rule for start and goal in
    one quadrant): UPPER_ROOT ("+ve", anticlockwise) or LOWER_ROOT ("-ve", clockwise).

    Quadrants are (0, pi/2], (pi/2, pi], (pi, 3pi/2], (3pi/2, 2pi], so that 270 degrees is
    in the third quadrant as in the paper's figure 16 and 0 degrees counts as 360.
    """
    def quadrant(a: float) -> int:
        a = float(np.mod(a, 2 * np.pi)) or 2 * np.pi
        return min(int(math.ceil(a / (np.pi / 2))), 4) - 1

    table = [["=", "+", "-", "-"],
             ["-", "=", "+", "-"],
             ["-", "-", "=", "+"],
             ["+", "+", "-", "="]]
    entry = table[quadrant(theta_start)][quadrant(theta_goal)]
    if entry == "=":
        alpha = float(np.mod(theta_goal - theta_start, 2 * np.pi))
        entry = "+" if alpha < np.pi / 2 else "-"
    return UPPER_ROOT if entry == "+" else LOWER_ROOT


def _paper_branches(problem: Problem, root: str) -> list[float]:
    if root == "upper":
        return [UPPER_ROOT]
    if root == "lower":
        return [LOWER_ROOT]
    if root == "both" or problem.chart.period is None:
        return [UPPER_ROOT, LOWER_ROOT]
    (_, qa), (_, qb) = problem.forward
    return [table5_root(qa, qb)]


def _paper_miss(problem: Problem, traj: Trajectory) -> float:
    """theta*(s_f) - theta(s_f), on the circle for polar (the paper compares angles)."""
    _, (_, q_goal) = problem.forward
    d = q_goal - traj.q_end
    return float(wrap_angle(d)) if problem.chart.period else d


def _paper_search(job: ShootingRun, branch: float, opts: PaperOptions,
                  rng: np.random.Generator) -> tuple[Trajectory | None, str, int]:
    """Figure 8 for one root branch. The paper's lambda enters its quadratic only squared;
    the costate integrated is its signed form -branch * lambda, consistent with the root."""
    outer = 0
    gamma = opts.gamma
    for restart in range(opts.max_restarts + 1):
        lam = gamma
        for _j in range(opts.M):
            outer += 1
            # Each step only asks whether the miss is below zeta (0.2 rad): integrated at
            # the search tolerance (:meth:`ExtremalIntegrator.run`), Newton at the path's.
            traj = job.run(-branch * lam, sensitivity=False, branch=branch, search=True)
            miss = abs(_paper_miss(job.problem, traj)) if traj.feasible else math.inf
            if miss < opts.zeta:
                # The inner Newton-Raphson (to epsilon, at most N iterations) is CasADi's
                # rootfinder, toward the goal angle nearest the bracketed end.
                target = traj.q_end + _paper_miss(job.problem, traj)
                rooted = job.root(-branch * lam, target, opts.epsilon, opts.N, branch)
                if rooted.ok:
                    return rooted.traj, "", outer
            lam += opts.Delta
        gamma = float(rng.uniform(0, 1) * opts.delta)
        if restart < opts.max_restarts:
            job.history.append((math.nan, math.nan))
    return None, (f"paper algorithm found no extremal in {opts.max_restarts + 1} runs of "
                  f"M = {opts.M} bracketing steps"), outer




def _run_paper(job: ShootingRun, opts: PaperOptions) -> None:
    problem, integ = job.problem, job.integrator
    rng = np.random.default_rng(opts.seed)
    job.info["outer_iterations"] = 0
    job.info["newton_iterations"] = 0
    for branch in _paper_branches(problem, opts.root):
        before, newton_before = integ.integrations, job.iterations
        traj, why, n_outer = _paper_search(job, branch, opts, rng)
        job.info["outer_iterations"] += n_outer
        job.info["newton_iterations"] += job.iterations - newton_before
        job.iterations += n_outer
        turn = traj.q_end - problem.forward[0][1] if traj is not None else math.nan
        job.add(SearchedExtremal(turn, traj, why, integ.integrations - before, "paper", branch))
