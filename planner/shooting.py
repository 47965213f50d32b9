"""Indirect shooting by variation of extremals (paper figures 5 and 8, tables 1 to 4).

The unknown is the initial costate lambda(s_start). One forward integration of state,
costate and accumulated 3D length (a CasADi integrator) gives the terminal state; the
variational equations, integrated alongside when asked, give d q(s) / d lambda(s_start)
exactly (CasADi automatic differentiation of the right-hand side).

``shoot(problem, options)`` runs the strategy its options name, as rockit's
``ocp.method(...)`` does: :class:`FastOptions` (the default, here) or
:class:`planner.paper.PaperOptions` (the paper's algorithm as published). Both record
what they search for on one :class:`ShootingRun`, which certifies every extremal found
(:mod:`planner.certify`) and returns the shortest.

Fast mode: per winding, a predictor for lambda(s_start) from the costate frozen along the
straight chart line (exact on surfaces of revolution) and from the straight line's own
costate, then Newton with exact sensitivities (``casadi.rootfinder`` where the iteration is
safe, :func:`_newton`'s safeguards around it), never leaving the feasible band: a step that
fails is halved, a bracket is bisected, and when Newton fails a scan of the band finds
brackets. Terminal tolerance 1e-10.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import ClassVar

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from . import ritz
from .certify import (
    LENGTH_TIE,
    MISS_LENGTH_TOL,
    CertifiedPath,
    ChartCandidate,
    best,
    certify_chart,
    miss_length_error,
    pruned,
)
from .errors import (
    OptionError,
    SolverFailure,
    deadline_of,
    fits,
    raise_if_interrupted,
    seconds_left,
)
from .integrator import (
    EXACT_STEP_MISS,
    FORWARD_DERIVATIVES,
    NOISE_BAND,
    STALL_ITERATIONS,
    STALL_RATIO,
    ExtremalIntegrator,
    IntegratorOptions,
    Trajectory,
    integrator_for,
    parametric_solution,
    value_gradient_check,
    winding_offset,
)
from .lattice import InformedStart, informed_start
from .problem import (
    BAND_CUSHION,
    CLOSED_FORM,
    Problem,
    batch,
)
from .result import DirectStart, Extremal, PlanResult

# ----------------------------------------------------------------------------- options

#: The tightest terminal tolerance fast mode accepts, in units of CVODES' relative
#: tolerance: below it the terminal miss is integration noise, and Newton "converges" on
#: whichever winding the noise happens to favour (tol 1e-16 returned the -270 deg extremal
#: of the paraboloid, 463.74, when the answer is 462.21).
TOLERANCE_OVER_RELTOL = 10.0


@dataclass(frozen=True)
class ShootingOptions:
    """What a shooting strategy tells :func:`shoot`: its name, its terminal tolerance, how
    its terminal miss and Newton record read, and how it searches (:meth:`run`)."""

    #: The strategy's name: the results' ``mode``.
    mode: ClassVar[str] = ""
    #: Whether the rootfinder's expected last iterates integrate the variational equations
    #: with the path (:data:`planner.integrator.FINAL_ITERATE_MISS`): an exact Newton slope,
    #: and the value-function check's derivatives from the path's own integration (where
    #: the run makes the check, or the terrain is a B-spline fit: :attr:`ShootingRun.variational`).
    variational_newton: ClassVar[bool] = True
    #: Report ``value_gradient_check`` on a converged result (the implicit-function
    #: derivatives of the length, about 10 integrations' worth; docs/method.md).
    value_gradient: bool = True
    #: The most the terminal miss may change the length, relative to it
    #: (:func:`planner.certify.miss_length_error`); None: only the terminal tolerance.
    miss_length_tol: ClassVar[float | None] = None

    def for_problem(self, problem: Problem, integ: ExtremalIntegrator) -> ShootingOptions:
        """These options in the problem's units."""
        return self

    @property
    def terminal_tol(self) -> float:
        """The terminal miss below which an extremal counts as reaching the goal."""
        raise NotImplementedError

    def informed_start(self, problem: Problem,
                       given: InformedStart | None) -> InformedStart | None:
        """The grid-graph start the strategy uses (None: none)."""
        return None

    def terminal_miss(self, problem: Problem, traj: Trajectory, turn: float) -> float:
        """|miss| of ``traj`` toward the goal reached by ``turn``."""
        return abs(traj.q_end - (problem.forward[0][1] + turn))

    def history_entry(self, lam0: float, miss: float, branch: float) -> tuple[float, float]:
        """One Newton iteration as the strategy records it."""
        return lam0, miss

    def run(self, job: ShootingRun) -> None:
        """Search, recording every extremal on ``job``."""
        raise NotImplementedError


@dataclass(frozen=True)
class FastOptions(ShootingOptions):
    """Fast mode: terminal tolerance ``tol`` (radians in polar; relative to
    ``Problem.q_unit``, the largest end-point coordinate, in cartesian), at most ``max_iter``
    Newton iterations per start, ``scan_points`` costates in a band scan, the windings k
    searched (polar), an optional ``initial_costate`` that replaces the predictors (found
    by ``initial_source``), with ``initial_slope`` its d q_last / d lambda0 where the
    method that found it has one (Newton's Jacobian then, as from a direct start:
    :func:`_from_direct_start`), ``informed``: also start from the grid-graph shortest path
    (:mod:`planner.lattice`), whose initial slope predicts the costate of the globally
    shortest winding, ``value_gradient`` (:class:`ShootingOptions`), ``scan``: when a
    winding's predictors fail, look for brackets in a scan of the band (off: only the
    predictors, as when another search has already scanned), and ``warm_start``: when
    ``shoot`` is given a direct solver (``direct=``; :func:`planner.plan` passes the
    collocation's), start the grid-graph winding from its solution of the whole grid-graph
    path, and when no winding converges, solve each by it and shoot again from its
    costates (the direct-then-indirect warm start of von Stryk and Bulirsch), and
    ``straight_line``: once the grid-graph path's winding is certified, also solve that
    winding from the straight chart line and from the lattice's other routes where one's
    Ritz solution is a shorter path (:func:`_basins`)."""

    mode: ClassVar[str] = "fast"

    tol: float = 1e-10
    max_iter: int = 40
    scan_points: int = 32
    windings: tuple[int, ...] = (-1, 0, 1)
    initial_costate: float | None = None
    initial_source: str = "collocation"
    initial_slope: float | None = None
    informed: bool = True
    scan: bool = True
    warm_start: bool = True
    miss_length_tol: float = MISS_LENGTH_TOL
    straight_line: bool = True

    def __post_init__(self) -> None:
        if not self.tol > 0:
            raise OptionError(f"tol must be positive, got {self.tol}")
        if not self.miss_length_tol > 0:
            raise OptionError(f"miss_length_tol must be positive, got "
                              f"{self.miss_length_tol}")
        if self.max_iter < 1 or self.scan_points < 2:
            raise OptionError("max_iter >= 1 and scan_points >= 2 are required")

    def for_problem(self, problem: Problem, integ: ExtremalIntegrator) -> FastOptions:
        """``tol`` in the chart's units; OptionError below what the integration reaches."""
        reach = TOLERANCE_OVER_RELTOL * integ.options.reltol
        if integ.options.method == "cvodes" and self.tol < reach:
            raise OptionError(f"tol {self.tol:g} is below what the integration can reach "
                              f"({TOLERANCE_OVER_RELTOL:g} x its reltol "
                              f"{integ.options.reltol:g}): ask for at least {reach:g}, or "
                              f"tighten IntegratorOptions.reltol")
        return replace(self, tol=self.tol * problem.q_unit)

    @property
    def terminal_tol(self) -> float:
        return self.tol

    @property
    def grid_start(self) -> bool:
        """Whether the grid-graph path starts a winding (:func:`_grid_start`): with
        ``informed`` on, unless a start found elsewhere replaces the predictors (then a
        grid-graph path given only says how long it is)."""
        return self.informed and self.initial_costate is None

    def informed_start(self, problem: Problem,
                       given: InformedStart | None) -> InformedStart | None:
        if given is not None or not self.grid_start:
            return given
        return informed_start(problem)

    def run(self, job: ShootingRun) -> None:
        _run_fast(job, self)


#: Default tolerance of the independent check of stationarity along a returned path.
SHOOTING_DH_DU_TOL = 1e-8

#: A direct solver of one winding, the source of the warm start's costates:
#: ``direct(problem, turn, informed, time_limit)`` solves the extremal of that turn from
#: the whole grid-graph path of ``informed`` when it is given (else from the straight chart
#: line) within ``time_limit`` seconds (None: no limit), and yields initial costates as
#: DirectStart records, better ones later (each asked for only when Newton failed from the
#: last; one without a costate ends them and says why). Where Newton failed from them all
#: it may yield its own solution, certified (a CertifiedPath, by the certification every
#: solver calls), which the grid-graph start then holds as its winding's extremal.
#: Shooting takes it as an argument and does not import a direct method: one solver does
#: not call another, the layer above composes them
#: (:func:`planner.collocation.direct_starts` is the package's).
DirectSolver = Callable[[Problem, float, InformedStart | None, float | None],
                        Iterator[DirectStart | CertifiedPath]]


# ----------------------------------------------------------------------------- fast mode

class _TimeLimit(Exception):
    """The solve ran past its time limit."""


@dataclass
class SearchedExtremal:
    """One extremal searched for: the turn it realises, its trajectory (None when none was
    found) and why not, the integrations its search cost, which start found it, the root
    branch of the control law, and its certificate."""

    turn: float
    traj: Trajectory | None
    why: str
    integrations: float
    start_source: str = ""
    branch: float = CLOSED_FORM
    certified: CertifiedPath | None = None

    def extremal(self) -> Extremal:
        return Extremal(self.turn, math.nan, math.nan, False, self.why,
                        round(self.integrations), None, self.start_source)


#: The most Newton iterations that polish a root's terminal miss (:meth:`ShootingRun._polish`):
#: from within the terminal tolerance one step is the root to the integration's accuracy.
POLISH_ITERATIONS = 4

#: A rootfinder stopped with its least terminal miss within NOISE_BAND of its tolerance
#: (:mod:`planner.integrator`) is solved again on an integrator FINER_TOLERANCE tighter,
#: unless that would be below FINEST_TOLERANCE.
FINER_TOLERANCE = 0.1
FINEST_TOLERANCE = 1e-14


@dataclass(frozen=True)
class Rooted:
    """What :meth:`ShootingRun.root` gives: the trajectory at its last iterate, whether it
    met the tolerance, and whether it stopped short of it within the integration's own
    accuracy (``noise_limited``: its least |miss| within NOISE_BAND of the tolerance, on
    the finer integrator too where there is one and time for it), where further Newton
    steps on the same integrator can only meet the tolerance by chance."""

    traj: Trajectory
    ok: bool
    noise_limited: bool = False


@dataclass
class ShootingRun:
    """One shooting run, whatever its strategy: the problem, the integrator, the options
    (in the problem's units), the direct solver for warm starts (if any), counts, the
    Newton record, the deadline, and every extremal searched for with its certificate."""

    problem: Problem
    integrator: ExtremalIntegrator
    options: ShootingOptions
    dH_du_tol: float = SHOOTING_DH_DU_TOL
    informed: InformedStart | None = None
    direct: DirectSolver | None = None
    iterations: int = 0
    history: list[tuple[float, float]] = field(default_factory=list)
    deadline: float = math.inf
    found: list[SearchedExtremal] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    stop: str = ""
    #: Where the direct solution from the grid-graph path found the chart's restriction
    #: binding ('' when it did not, or was not asked), and whether on a mesh that resolves
    #: its path (``DirectStart.resolved``; where not, the grid path's own slope is still
    #: tried, :func:`_grid_start`).
    binding: str = ""
    binding_resolved: bool = True
    #: Newton's outcome per band-scan bracket (:func:`_bracketed_root`).
    bracketed: dict = field(default_factory=dict)
    #: How many roots Newton located but could not meet the tolerance at: its steps near
    #: one landed among costates whose extremals cannot be integrated (QUADRATIC_CUTS), or
    #: it stalled within the integration's noise. Newton from the later starts of the same
    #: direct solver's ladder is then not tried (:func:`_warm_newton`).
    roots_out_of_reach: int = 0
    #: The basin of the straight chart line or of another route of the lattice that is a
    #: path shorter than the grid start's extremal, whose own extremal was not certified
    #: (:func:`_basins`): the result is not converged.
    uncertified_basin: ritz.Basin | None = None

    @property
    def miss_tol(self) -> float:
        return self.options.terminal_tol

    @property
    def certified(self) -> list[CertifiedPath]:
        return [f.certified for f in self.found if f.certified is not None]

    def add(self, found: SearchedExtremal) -> None:
        """Record an extremal searched for, certified at once when one was found; one that
        was found already (same turn and initial costate) is not listed twice (its cost
        counts in the result's total, the extremal keeps the cost of the search that found
        it first)."""
        if found.traj is not None:
            for known in self.found:
                if known.traj is not None and known.turn == found.turn and abs(
                        known.traj.lam0 - found.traj.lam0) <= 1e-8 * max(1.0, abs(
                            known.traj.lam0)):
                    return
            self._polish(found)
            self._certify(found)
            if found.certified.certificate.wants_denser_samples:
                self._resample(found)
        self.found.append(found)

    def add_direct(self, turn: float, answer: CertifiedPath, integrations: float) -> bool:
        """Record a direct solver's certified solution of ``turn`` (:data:`DirectSolver`),
        found after ``integrations`` of Newton from its starts, held against the
        grid-graph path as the run's own extremals are; whether it certified no longer
        than that path (as :func:`_add_confirmed`)."""
        cert = answer.certificate
        if cert.grid_length is None and self.informed is not None:
            cert.against_grid(self.informed.length)
        answer.candidate.integrations = integrations
        self.found.append(SearchedExtremal(turn, None, "", integrations,
                                           answer.candidate.start_source, certified=answer))
        return cert.ok and not cert.longer_than_grid

    def _certify(self, found: SearchedExtremal) -> None:
        grid = None if self.informed is None else self.informed.length
        found.certified = certify_chart(self.problem, _candidate(self, found),
                                        miss_tol=self.miss_tol, dH_du_tol=self.dH_du_tol,
                                        grid_length=grid, deadline=self.deadline,
                                        miss_length_tol=self.options.miss_length_tol)

    def _polish(self, found: SearchedExtremal) -> None:
        """An extremal within the terminal tolerance whose miss changes its length by more
        than ``options.miss_length_tol`` (:func:`planner.certify.miss_length_error`: where
        |lambda| at the end is large, as about a pole far behind the start on steep
        ground) is solved on from its costate to the miss that would not (rounded down to
        a power of two, so that few rootfinders are built), but not below what the
        integration reaches (TOLERANCE_OVER_RELTOL), when the time left covers it; it
        keeps the smaller miss, whose change of the length the certificate then judges.
        To the integration's least miss instead, a paraboloid pair's Newton had wandered
        in its noise for 6 integrations, where one step meets the bound."""
        tol, traj, problem = self.options.miss_length_tol, found.traj, self.problem
        if tol is None or not traj.feasible:
            return
        miss = self.options.terminal_miss(problem, traj, found.turn)
        length = float(traj.length[-1])
        if miss > self.miss_tol or not miss_length_error(traj.lam[-1], miss, length) > tol:
            return
        aim = max(2.0 ** math.floor(math.log2(tol * length / abs(traj.lam[-1]))),
                  TOLERANCE_OVER_RELTOL * self.integrator.options.reltol * problem.q_unit)
        if aim >= miss or not fits(self.deadline, 2 * self.integrator.integration_s):
            return
        before = self.integrator.integrations
        target = problem.forward[0][1] + found.turn
        # The Newton step from the root's own slope, where its integration carries one
        # (the variational equations'), is the root to second order in the miss.
        slope = traj.dq_dlam0[-1] if traj.dq_dlam0 is not None else math.nan
        exact = math.isfinite(slope) and slope != 0
        start = traj.lam0 - (traj.q_end - target) / slope if exact else traj.lam0
        try:
            rooted = self.root(start, target, aim, POLISH_ITERATIONS,
                               branch=found.branch, slope=slope if exact else None,
                               expected_root=True)
        except _TimeLimit:
            return
        finally:
            found.integrations += self.integrator.integrations - before
        polished = rooted.traj
        if polished.feasible and \
                self.options.terminal_miss(problem, polished, found.turn) < miss:
            found.traj = polished

    def _resample(self, found: SearchedExtremal) -> None:
        """An extremal whose length check failed where its samples lie far apart along it
        (uniform in s, they thin out where the path runs nearly tangent to a level line of
        s: 3.6 apart on one horseshoe DEM path whose terrain's feature length is 0.5), or
        where their interpolation error is too large to check it to LENGTH_CHECK_TOL
        (terrain narrower than its feature length; :attr:`Certificate.wants_denser_samples`),
        is integrated again on denser output points
        (:meth:`~planner.integrator.ExtremalIntegrator.denser_sampling`) and certified
        again, when that integration fits the time left."""
        integ = self.integrator
        estimate = found.certified.certificate.extra.get("length_interpolation_error", 0.0)
        density = integ.denser_sampling(found.traj.length, estimate)
        if density <= 1 or not fits(self.deadline, 2 * integ.integration_s):
            return
        traj = integ.run_variational(self.problem, found.traj.lam0, branch=found.branch,
                                     density=density)
        found.integrations += 1
        if traj.feasible:
            found.traj = traj
            self._certify(found)

    @property
    def variational(self) -> bool:
        """Whether an integration expected to be the last integrates the variational
        equations with the path (``ShootingOptions.variational_newton``): for the
        value-function check's derivatives, and on a B-spline fit, whose knot crossings
        their error test resolves. A run that reports no check on an analytic terrain
        would integrate them for nothing (the global search's bent guesses: 1.3 to 1.9
        times a plain integration)."""
        return self.options.variational_newton and (
            self.options.value_gradient or self.problem.formulation.terrain.fit is not None)

    def remaining(self) -> float | None:
        """Seconds left before the deadline (None without one) for a direct solve started
        from here; raises _TimeLimit when none are."""
        if time.perf_counter() > self.deadline:
            raise _TimeLimit
        return seconds_left(self.deadline)

    def run(self, lam0: float, sensitivity: bool = True, branch: float = CLOSED_FORM,
            search: bool = False, path: Trajectory | None = None,
            variational: bool = False):
        """One integration (:meth:`ExtremalIntegrator.run`, ``path`` as there; with its
        ``variational`` equations :meth:`ExtremalIntegrator.run_variational`). With
        sensitivities it is two passes that cannot be interrupted, so it starts only when
        the time left covers one of them: it ends by the deadline plus one integration."""
        raise_if_interrupted()
        if not fits(self.deadline, self.integrator.integration_s if sensitivity else 0.0):
            raise _TimeLimit
        if variational:
            return self.integrator.run_variational(self.problem, lam0, branch=branch)
        return self.integrator.run(self.problem, lam0, branch=branch, sensitivity=sensitivity,
                                   search=search, path=path)

    def root(self, lam0: float, target: float, tol: float, max_iter: int,
             branch: float = CLOSED_FORM, slope: float | None = None,
             expected_root: bool = False) -> Rooted:
        """Newton by ``casadi.rootfinder`` (:meth:`ExtremalIntegrator.solve_root`, with
        ``slope`` its fixed Jacobian, ``expected_root`` as there) from ``lam0``, its
        iterations and last iterate recorded (:class:`Rooted`). One that stops with its
        least |miss| within NOISE_BAND of ``tol`` has met the integration's own accuracy:
        it is solved again from that iterate on the integrator FINER_TOLERANCE tighter
        (:attr:`finer_integrator`), whose integrations count as the run's, when the time
        left covers as long again."""
        raise_if_interrupted()
        if time.perf_counter() > self.deadline:
            raise _TimeLimit
        began = time.perf_counter()
        variational = self.variational
        traj, iterates, ok = self.integrator.solve_root(
            self.problem, lam0, target, tol=tol, max_iter=max_iter, branch=branch,
            deadline=self.deadline, slope=slope, variational=variational,
            expected_root=expected_root)
        self._record(iterates, branch)
        closest = min(iterates, key=lambda it: abs(it[1]), default=None)
        noisy = closest is not None and abs(closest[1]) <= NOISE_BAND * tol
        # Only when the time left covers as long again (the deadline may have stopped
        # it, and the finer integrator's first build is not interrupted: under a limit
        # it had ended a horseshoe DEM plan 0.15 s late).
        if ok or not noisy or not fits(self.deadline, time.perf_counter() - began):
            return Rooted(traj, ok, noisy and not ok)
        finer = self.finer_integrator
        if finer is None:
            return Rooted(traj, ok, True)
        before = finer.integrations
        again, iterates, ok = finer.solve_root(
            self.problem, closest[0], target, tol=tol, max_iter=max_iter, branch=branch,
            deadline=self.deadline, slope=slope, variational=variational,
            expected_root=True)
        self.integrator.integrations += finer.integrations - before
        self._record(iterates, branch)
        return Rooted(again, True, False) if ok else Rooted(traj, False, True)

    def _record(self, iterates: list[tuple[float, float]], branch: float) -> None:
        self.iterations += len(iterates)
        self.info["rootfinder_iterations"] = self.info.get("rootfinder_iterations", 0) + \
            len(iterates)
        # History in the mode's own terms: the paper's lambda and its miss, target - q_end.
        self.history += [self.options.history_entry(lam, miss, branch)
                         for lam, miss in iterates]

    @cached_property
    def finer_integrator(self) -> ExtremalIntegrator | None:
        """The run's integrator with CVODES' tolerances FINER_TOLERANCE tighter (None for
        the fixed-step methods, and below FINEST_TOLERANCE)."""
        o = self.integrator.options
        if o.method != "cvodes" or min(o.abstol, o.reltol) * FINER_TOLERANCE < \
                FINEST_TOLERANCE:
            return None
        return integrator_for(self.problem.formulation, replace(
            o, abstol=o.abstol * FINER_TOLERANCE, reltol=o.reltol * FINER_TOLERANCE))

    @cached_property
    def band(self) -> float:
        """sqrt(A) at the first point: |lambda0| must stay below it."""
        (s0, q0), _ = self.problem.forward
        A0 = float(self.problem.formulation.metric(s0, q0, self.problem.chart.params)[0])
        return math.sqrt(A0) * (1 - BAND_CUSHION)

    @cached_property
    def band_edges(self) -> list[Trajectory]:
        """The extremals leaving at the two edges of the band, tangent to the level line of
        s (plain integrations): the largest and the smallest turn an extremal from the
        start reaches, while the extremals from the start do not fold over (as on a surface
        of revolution, where the turn is monotone in the costate)."""
        return [self.run(side * self.band, sensitivity=False, search=True)
                for side in (-1.0, 1.0)]

    @cached_property
    def scan(self) -> list[Trajectory]:
        """Plain integrations over the band, denser near its edges (shared by windings),
        at the search tolerance: they only locate brackets, from which Newton starts anew."""
        t = np.linspace(-1, 1, self.options.scan_points + 2)[1:-1]
        return [self.run(float(self.band * math.sin(math.pi / 2 * v)), sensitivity=False,
                         search=True) for v in t]


_GAUSS_64 = np.polynomial.legendre.leggauss(64)


def slope_costate(problem: Problem, slope: float) -> float:
    """The costate lambda = -dL/dp of a path leaving the first point with slope p."""
    (s0, q0), _ = problem.forward
    A0, B0, C0 = (float(v) for v in problem.formulation.metric(s0, q0, problem.chart.params))
    return -(A0 * slope + B0) / math.sqrt(C0 + 2 * B0 * slope + A0 * slope**2)


#: How far (radians) beyond a band-edge extremal's end a target must lie for that edge to
#: count as falling short of it: the edges are integrated at the search tolerance (errors
#: up to 3e-7 rad measured on the horseshoe's band scan at 1e-8).
REACH_MARGIN = 1e-4


def _edge_short_of(job: ShootingRun, side: float, target: float) -> Trajectory | None:
    """The band-edge extremal on ``side`` (the sign of lambda0) when it ends short of
    ``target`` (on the same side of it as every extremal from that side of the band would,
    were the end monotone in lambda0), else None."""
    edge = job.band_edges[0 if side < 0 else 1]
    (_, q0), _ = job.problem.forward
    job.info["band_edge_turns"] = [t.q_end - q0 if t.feasible else None
                                   for t in job.band_edges]
    if not edge.feasible:
        return None
    # lambda0 -> -band turns most anticlockwise, +band most clockwise.
    shortfall = (target - edge.q_end) * -side
    return edge if shortfall > REACH_MARGIN else None


def _predictors(problem: Problem, turn: float) -> list[tuple[float, str]]:
    """Initial costates for a winding, with their sources: the costate frozen along the
    straight chart line (solving int p*(lambda) ds = turn, exact on surfaces of revolution:
    "clairaut") and the costate of the straight line itself at the start ("straight")."""
    form = problem.formulation
    (s0, q0), (s1, _) = problem.forward
    cp = problem.chart.params
    nodes, gauss_weights = _GAUSS_64
    # s = s0 + (s1 - s0) (1 - cos(pi u)) / 2 clusters the nodes at both ends, where the
    # integrand of a costate near the band edge has its 1/sqrt singularity: the cosine's
    # derivative cancels it (Gauss-Legendre in s had missed by up to 2e-5 rad on the
    # paraboloid's other windings).
    u = (nodes + 1) / 2
    s = s0 + (1 - np.cos(np.pi * u)) / 2 * (s1 - s0)
    weights = gauss_weights * np.pi / 2 * np.sin(np.pi * u)
    q = q0 + (s - s0) / (s1 - s0) * turn
    metric = batch(form.metric, s=s, q=q, cp=cp)
    A, B, C = metric["A"], metric["B"], metric["C"]
    D = A * C - B**2
    slope = turn / (s1 - s0)
    out = []
    A_ends = [float(form.metric(s0, q0, cp)[0]), float(form.metric(s1, q0 + turn, cp)[0])]
    bound = math.sqrt(min(A.min(), *A_ends)) * (1 - BAND_CUSHION)

    def excess(lam: float) -> float:
        # NaN (not a warning) where the straight line leaves the band or the terrain's
        # metric degenerates: the predictor is then not tried.
        with np.errstate(invalid="ignore"):
            p = (-B - lam * np.sqrt(D / (A - lam**2))) / A
        return float(np.dot(weights, p) * (s1 - s0) / 2 - turn)

    lo, hi = -bound, bound
    if np.all(np.isfinite([excess(lo), excess(hi)])) and excess(lo) * excess(hi) < 0:
        out.append((brentq(excess, lo, hi, xtol=1e-15, rtol=1e-15), "clairaut"))
    out.append((slope_costate(problem, slope), "straight"))
    return out


#: Halvings of a Newton step that leaves the band before Newton gives up; from a start
#: found elsewhere (the global search's bent guesses), with no band scan to fall back on,
#: fewer: those starts are either good or far off.
STEP_HALVINGS = 12
STEP_HALVINGS_FROM_ELSEWHERE = 3

#: CRAWL_STEPS Newton steps in a row cut to CRAWL_STEP or less to keep their extremals
#: feasible, none of which halved |miss|, followed by a step that points past the costates
#: they could not integrate, end Newton (:func:`_newton`).
CRAWL_STEP = 0.25
CRAWL_STEPS = 2
#: Newton steps cut to CRAWL_STEP or less inside the region of quadratic convergence
#: (|miss| < QUADRATIC_REGION) that end Newton, in a row or not: there the exact step
#: lands among costates whose extremals cannot be integrated, and cut steps converge
#: linearly at best. On one random DEM pair, whose extremal nearly touches the band edge
#: (margin 3e-5), Newton had gone on for 21 such iterations and 171 integrations (5 s)
#: before its stall rule ended it at |miss| = 2e-5; the collocation certified the path.
QUADRATIC_CUTS = 3

#: |miss| below which, after a tenfold decrease, a Newton iterate counts as inside the
#: region of quadratic convergence and CasADi's rootfinder polishes the root.
QUADRATIC_REGION = 1e-3


def _newton(job: ShootingRun, start: Trajectory, target: float, opts: FastOptions,
            bracket: tuple[Trajectory, Trajectory] | None = None,
            halvings: int = STEP_HALVINGS) -> tuple[Trajectory, str]:
    """Safeguarded Newton on miss(lambda0) = q(s_end) - target, a step that leaves the
    feasible band halved up to ``halvings`` times (once it crawls, CRAWL_STEPS, or once
    QUADRATIC_CUTS steps near the root were cut, Newton ends); inside the quadratic region
    (QUADRATIC_REGION) ``casadi.rootfinder`` takes over from the next iterate, and the
    safeguarded loop resumes if it fails outside that region (without it: its iterations
    count against ``opts.max_iter``). Returns the last trajectory and '' on success or the
    reason of failure."""
    traj = start
    lo = hi = None
    if bracket is not None:
        lo, hi = sorted(bracket, key=lambda t: t.lam0)
    best = math.inf
    stalls = 0
    quadratic = False
    polish = True
    blocked: list[float] = []   # costates whose extremal failed or left the band
    crawls = 0                  # steps in a row cut to CRAWL_STEP, |miss| not halved
    cuts_near_root = 0          # steps cut to CRAWL_STEP inside QUADRATIC_REGION
    k = 0                       # iterations spent, the rootfinder's included
    while k < opts.max_iter:
        k += 1
        miss = traj.q_end - target
        job.iterations += 1
        job.history.append((traj.lam0, miss))
        if not traj.feasible:
            # Its "end" is where it stopped (the start itself for a costate outside the
            # band, which a winding of turn 0 would take for a hit).
            return traj, f"the start is not a feasible extremal: {traj.reason}"
        if abs(miss) <= opts.tol:
            return traj, ""
        quadratic = quadratic or (abs(miss) <= 0.1 * best and abs(miss) < QUADRATIC_REGION)
        stalls = stalls + 1 if abs(miss) > STALL_RATIO * best else 0
        best = min(best, abs(miss))
        if stalls >= STALL_ITERATIONS:
            return traj, f"Newton stagnated at |miss| = {abs(miss):.3g}"
        if lo is not None:
            lo, hi = _rebracket(lo, hi, traj, target)
        slope = traj.dq_dlam0[-1] if traj.dq_dlam0 is not None else math.nan
        cand = traj.lam0 - miss / slope if slope != 0 and math.isfinite(slope) else math.nan
        if lo is not None and not (lo.lam0 < cand < hi.lam0):
            cand = 0.5 * (lo.lam0 + hi.lam0)
        if not math.isfinite(cand):
            return traj, "Newton step undefined (zero or non-finite sensitivity)"
        if bracket is None and abs(cand) > 0.5 * job.band and \
                abs(cand) > abs(traj.lam0) and job.problem.chart.period:
            # Heading for the band edge: if the edge's own extremal falls short of the
            # target, Newton would crawl toward it (23 iterations on the paraboloid's
            # unreachable +450 deg winding); the band scan looks between instead.
            edge = _edge_short_of(job, math.copysign(1.0, cand), target)
            if edge is not None:
                return traj, (f"Newton heads for the band edge, whose extremal ends at "
                              f"q = {edge.q_end:.6g}, short of the target {target:.6g}")
        if abs(cand) >= job.band:
            cand = 0.5 * (traj.lam0 + math.copysign(job.band, cand))
        elif quadratic and polish:
            # Inside the region of quadratic convergence: CasADi's rootfinder finishes.
            before = job.iterations
            budget = max(1, opts.max_iter - k)
            # The step to cand is exact (the sensitivities): expected to be the root by
            # the rootfinder's own rule (EXACT_STEP_MISS).
            rooted = job.root(cand, target, opts.tol, budget,
                              expected_root=abs(miss) <= EXACT_STEP_MISS)
            polished, ok = rooted.traj, rooted.ok
            if ok:
                return polished, ""
            left = abs(polished.q_end - target)
            if job.iterations - before >= budget and k + budget >= opts.max_iter:
                return polished, (f"no convergence in {opts.max_iter} Newton iterations "
                                  f"(|miss| = {left:.3g})")
            if polished.feasible and left < QUADRATIC_REGION:
                # Newton from inside the quadratic region stops short of tol: the
                # integration's own accuracy (B-spline DEMs, long paths). The safeguarded
                # steps cannot do better; polishing again from each of them had cost 120
                # iterations on one horseshoe DEM winding.
                job.roots_out_of_reach += 1
                return polished, (f"Newton stalled at |miss| = {left:.3g} > tol "
                                  f"{opts.tol:.3g}, the integration's accuracy")
            k += job.iterations - before
            polish = quadratic = False
        wall = [b for b in blocked if min(traj.lam0, cand) < b < max(traj.lam0, cand)] \
            if crawls >= CRAWL_STEPS else []
        if wall:
            # The steps just taken were cut to a quarter or less by costates they cannot
            # integrate, without halving |miss|, and Newton points past them again: it
            # would crawl toward them (60 integrations, 1.8 s, on one horseshoe DEM
            # winding whose extremals end at q = -3.785, short of its -3.927). After one
            # such step it may not: a straight-line start on the horseshoe converged.
            edge = min(wall, key=lambda b: abs(b - traj.lam0))
            return traj, (f"Newton crawls toward lambda0 = {edge:.6g}, past which the "
                          f"extremal cannot be integrated or leaves the band, at |miss| = "
                          f"{abs(miss):.3g}: the target lies beyond the extremals it reaches")
        trial = _feasible_step(job, traj, cand, halvings, blocked)
        if trial is None:
            return traj, f"every step from lambda0 = {traj.lam0:.6g} left the feasible band"
        cut = abs(trial.lam0 - traj.lam0) <= CRAWL_STEP * abs(cand - traj.lam0)
        crawls = crawls + 1 if cut and abs(trial.q_end - target) > 0.5 * abs(miss) else 0
        cuts_near_root += cut and abs(miss) < QUADRATIC_REGION
        traj = trial
        left = abs(traj.q_end - target)
        if cuts_near_root >= QUADRATIC_CUTS and left > opts.tol:
            why = (f"Newton's steps within |miss| < {QUADRATIC_REGION:g} of the root were "
                   f"cut {cuts_near_root} times to keep the extremal integrable: the root "
                   f"lies among costates whose extremals cannot be integrated (|miss| = "
                   f"{left:.3g})")
            job.roots_out_of_reach += 1
            return traj, why
    return traj, f"no convergence in {opts.max_iter} Newton iterations " \
                 f"(|miss| = {abs(traj.q_end - target):.3g})"


def _feasible_step(job: ShootingRun, traj: Trajectory, cand: float, halvings: int,
                   blocked: list[float]) -> Trajectory | None:
    """The Newton step from ``traj`` to ``cand`` with its sensitivities, halved until its
    extremal stays in the band, ``halvings`` tries at most (None when none stays); the
    costates tried whose extremal is infeasible are appended to ``blocked``.
    Once a step has left the band, each halving is probed first by a plain integration
    at the search tolerance, and integrated with sensitivities only when the probe stays
    in the band: extremals that leave it are the costliest (on a horseshoe DEM pair, 76
    of them with sensitivities took 6.7 s of a 16 s plan)."""
    trial = job.run(cand)
    for _halving in range(halvings - 1):
        if trial.feasible:
            return trial
        blocked.append(cand)
        cand = traj.lam0 + 0.5 * (cand - traj.lam0)
        probe = job.run(cand, sensitivity=False, search=True)
        trial = job.run(cand) if probe.feasible else probe
    if trial.feasible:
        return trial
    blocked.append(cand)
    return None


def newton_in_bracket(problem: Problem, integ: ExtremalIntegrator, lam_a: float,
                      lam_b: float, target: float, tol: float) -> tuple[Trajectory, str]:
    """The safeguarded Newton of fast mode inside the bracket [lam_a, lam_b] of initial
    costates, whose extremals end on either side of q = ``target``, to |miss| <= ``tol``:
    the last trajectory and "" on success, else why not."""
    job = ShootingRun(problem, integ, FastOptions(tol=tol))
    ta, tb = (integ.run(problem, lam) for lam in (lam_a, lam_b))
    seed = min((ta, tb), key=lambda t: abs(t.q_end - target))
    return _newton(job, integ.run(problem, seed.lam0, sensitivity=True), target,
                   FastOptions(tol=tol), bracket=(ta, tb))


def _same_sign(a: float, b: float) -> bool:
    return (a > 0) == (b > 0)


def _rebracket(lo: Trajectory, hi: Trajectory, t: Trajectory, target: float):
    """Shrink the bracket [lo, hi] (opposite misses) with the new point t inside it."""
    if not (lo.lam0 < t.lam0 < hi.lam0):
        return lo, hi
    if _same_sign(t.q_end - target, lo.q_end - target):
        return t, hi
    return lo, t


def _solve_winding(job: ShootingRun, turn: float, opts: FastOptions
                   ) -> tuple[Trajectory | None, str, str]:
    """The extremal realising ``turn``, or None and why not, and which start found it.
    With ``opts.scan`` False (a start found elsewhere, as the global search's bent
    guesses) the band scan is not the fallback, and a Newton step that leaves the band is
    halved only three times."""
    (_, q0), _ = job.problem.forward
    target = q0 + turn
    scan = opts.scan
    reasons = []
    if opts.initial_costate is not None and opts.initial_slope is not None:
        # With its own slope, the chord and its secants first, no sensitivity pass (the
        # global search's bent guesses from their Ritz solutions: from horseshoe 19's
        # 30-element basin 5 integrations where Newton on the sensitivities took 7).
        traj, why = _from_direct_start(job, DirectStart(
            opts.initial_source, opts.initial_costate, "", opts.initial_slope), target, opts)
        if not why:
            return traj, "", opts.initial_source
        reasons.append(why)
        starts = []
    elif opts.initial_costate is not None:
        # A start found elsewhere, the one Newton starts from: integrated with the
        # sensitivity Newton steps by at once (a bent guess's shooting had integrated it
        # plainly first, one integration in six).
        given = job.run(opts.initial_costate)
        starts = [(given, opts.initial_source)] if given.feasible else []
    else:
        starts = _plain_starts(job, _unique(_predictors(job.problem, turn)), target,
                               opts.tol)
    if starts:
        first, source = min(starts, key=lambda ts: abs(ts[0].q_end - target))
        if abs(first.q_end - target) > opts.tol and first.dq_dlam0 is None:
            first = job.run(first.lam0, path=first)    # with the sensitivity to step by
        traj, why = _newton(job, first, target, opts,
                            halvings=STEP_HALVINGS if scan else STEP_HALVINGS_FROM_ELSEWHERE)
        if not why:
            return traj, "", source
        reasons.append(why)
    if not scan:
        return None, "; ".join(reasons) or "no predictor is feasible", ""
    needless = _scan_needless(job, target)
    if needless:
        return None, "; ".join([*reasons, needless]), ""
    # Fallback: brackets from a scan of the band.
    feasible = [t for t in job.scan if t.feasible]
    brackets = [(a, b) for a, b in zip(feasible, feasible[1:], strict=False)
                if (a.q_end - target) * (b.q_end - target) < 0]
    if not brackets and feasible:
        brackets = _edge_brackets(job, feasible, target)
    if not brackets:
        reasons.append("no initial costate of the band scan or at its edges reaches this "
                       "turn")
    for a, b in sorted(brackets, key=lambda ab: min(abs(ab[0].q_end - target),
                                                    abs(ab[1].q_end - target))):
        traj, why = _bracketed_root(job, a, b, target, opts)
        if not why:
            return traj, "", "scan"
        reasons.append(why)
    return None, "; ".join(dict.fromkeys(reasons)), ""


def _plain_starts(job: ShootingRun, guesses: list[tuple[float, str]], target: float,
                  tol: float) -> list[tuple[Trajectory, str]]:
    """The feasible extremals of the initial costates ``guesses`` (value, source), by plain
    integrations (the one Newton starts from is integrated again with its sensitivity),
    up to the first that ends within ``tol`` of ``target``: Clairaut's predictor is
    exact on a surface of revolution, and its extremal needs neither a sensitivity nor
    the other predictor (on the paraboloid each winding had cost four integrations)."""
    starts = []
    for lam, source in guesses:
        traj = job.run(lam, sensitivity=False)
        if traj.feasible:
            starts.append((traj, source))
            if abs(traj.q_end - target) <= tol:
                break
    return starts


def _scan_needless(job: ShootingRun, target: float) -> str:
    """Why the band scan need not look for an extremal toward ``target``, or ''.

    When the band-edge extremal on the target's side ends short of it, an extremal that
    reaches it must fold back past that edge (none does on a surface of revolution, where
    the turn is monotone in the costate); and when an extremal already certified is no
    longer than the grid-graph path, the grid graph, which searches every winding, found
    no shorter path: an extremal of this winding could beat the certified one only by
    less than the grid graph's own error. Both together, the scan's 32 integrations and
    more are not spent (on the paraboloid's unreachable +450 deg winding they were 36 of
    the plan's 44)."""
    grid = job.informed.length if job.informed is not None else None
    if grid is None or not job.problem.chart.period:
        return ""
    confirmed = [c.length for c in job.certified
                 if c.ok and not c.certificate.longer_than_grid]
    edges = [e for e in (_edge_short_of(job, side, target) for side in (-1.0, 1.0))
             if e is not None]
    if not confirmed or not edges:
        return ""
    return (f"not scanned: the band-edge extremal on its side ends at q = "
            f"{edges[0].q_end:.6g}, short of the target {target:.6g}, and the certified "
            f"{min(confirmed):.9g} is no longer than the grid-graph path ({grid:.9g}), "
            f"which searches every winding")


def _all_roots(job: ShootingRun, turn: float, opts: FastOptions) -> list[Trajectory]:
    """Every extremal of a winding that the band scan brackets (one per sign change)."""
    (_, q0), _ = job.problem.forward
    target = q0 + turn
    feasible = [t for t in job.scan if t.feasible]
    found = []
    for a, b in zip(feasible, feasible[1:], strict=False):
        if (a.q_end - target) * (b.q_end - target) < 0:
            traj, why = _bracketed_root(job, a, b, target, opts)
            if not why:
                found.append(traj)
    return found


def _bracketed_root(job: ShootingRun, a: Trajectory, b: Trajectory, target: float,
                    opts: FastOptions) -> tuple[Trajectory, str]:
    """Newton inside the bracket [a, b] toward q = ``target`` from its end nearer it, once
    per bracket, target and options: a winding's scan fallback and the second-order search
    polish the same brackets, to the same outcome (Newton is deterministic), and one that
    stalls at the integration's accuracy had cost its integrations twice (on one
    horseshoe DEM pair, 218 of 609)."""
    key = (target, a.lam0, b.lam0, opts)
    if key not in job.bracketed:
        seed = min((a, b), key=lambda t: abs(t.q_end - target))
        job.bracketed[key] = _newton(job, job.run(seed.lam0), target, opts, bracket=(a, b))
    return job.bracketed[key]


def _edge_brackets(job: ShootingRun, feasible: list[Trajectory], target: float,
                   refinements: int = 14) -> list[tuple[Trajectory, Trajectory]]:
    """Extremals that start nearly tangent to the level line of s sit between the outermost
    scanned costate and the band edge: march toward the edge the scan ends nearer to the
    target at, geometrically, until the miss changes sign."""
    end = min((feasible[0], feasible[-1]), key=lambda t: abs(t.q_end - target))
    side = math.copysign(1.0, end.lam0)
    if job.problem.chart.period and _edge_short_of(job, side, target) is not None:
        return []                   # the edge itself falls short: nothing between
    gap = job.band - abs(end.lam0)
    prev = end
    for k in range(1, refinements + 1):
        t = job.run(side * (job.band - gap * 10.0 ** (-k / 2)), sensitivity=False,
                    search=True)
        if not t.feasible:
            break
        if (prev.q_end - target) * (t.q_end - target) < 0:
            return [tuple(sorted((prev, t), key=lambda v: v.lam0))]
        prev = t
    return []


def _second_order_search(job: ShootingRun, opts: FastOptions) -> None:
    """The other extremals of every winding, from the band scan's brackets."""
    known = [f.traj.lam0 for f in job.found if f.traj is not None]
    for turn in dict.fromkeys(f.turn for f in job.found):
        before = job.integrator.integrations
        for traj in _all_roots(job, turn, opts):
            if all(abs(traj.lam0 - lam) > 1e-8 * max(1.0, abs(lam)) for lam in known):
                known.append(traj.lam0)
                job.add(SearchedExtremal(turn, traj, "", job.integrator.integrations - before,
                                         "scan"))
                before = job.integrator.integrations


def _direct_warm_start(job: ShootingRun, opts: FastOptions, direct: DirectSolver) -> None:
    """Newton from the costate of the direct solution of every winding that has no
    certified extremal, from its straight line: once per winding (a winding can have
    failed from two starts, the grid graph's and the predictors')."""
    tried: dict[float, WarmStart] = {}
    for found in [f for f in job.found if f.certified is None and f.start_source != "bound"
                  or f.certified is not None and not f.certified.ok]:
        before = job.integrator.integrations
        if found.turn not in tried:
            tried[found.turn] = _warm_newton(job, found.turn, None, opts)
        warm = tried[found.turn]
        why = f"{found.why}; warm start from {warm.method}: {warm.failure or 'converged'}"
        if not warm.failure:
            job.add(SearchedExtremal(found.turn, warm.traj, why,
                                     job.integrator.integrations - before, warm.method))
            continue
        found.why = why
        found.integrations += job.integrator.integrations - before


@dataclass
class WarmStart:
    """What Newton from a direct solver's starts gave (:func:`_warm_newton`): the extremal,
    or None and why not (``failure``); the direct method's name; and the direct solution
    itself, certified, where the solver gave one after Newton failed from its starts."""

    traj: Trajectory | None
    failure: str
    method: str
    answer: CertifiedPath | None = None


def _warm_newton(job: ShootingRun, turn: float, informed: InformedStart | None,
                 opts: FastOptions,
                 refusal: Callable[[Trajectory, str], str] | None = None,
                 the_runs: bool = True) -> WarmStart:
    """Newton toward ``turn`` from the direct solver's starts (from ``informed``'s
    grid-graph path when given), each asked for only when Newton failed from the one
    before, or reached an extremal that ``refusal`` (of the extremal and the method: why
    not, '' to take it) refuses (:class:`WarmStart`). A direct solution on the band edge
    of the grid-graph path's winding, from its grid path or from its straight line, is
    the grid winding's binding (``job.binding``): on one horseshoe DEM pair the solution
    from the grid path had come out longer than that path, and the straight line's bound
    at r = 30.7, as the collocation method reports; the result had blamed a 51.8-long
    extremal of the winding, twice the grid path's length, for samples too sparse to
    certify it. Not ``the_runs`` (``informed`` a path other than the run's grid-graph
    path: the straight line's basin), its starts are not the run's warm start in ``info``
    and a binding found from them is not the run's."""
    problem = job.problem
    target = problem.forward[0][1] + turn
    grid_winding = the_runs and (informed is not None or (
        job.informed is not None and job.informed.usable
        and turn == problem.snapped_turn(job.informed.turn)))
    failure, method, answer = "", "direct", None
    out_of_reach = False        # Newton from a start found the root out of its reach
    for start in job.direct(problem, turn, informed, job.remaining()):
        if isinstance(start, CertifiedPath):
            answer = start
            continue
        method = start.method
        if the_runs:
            job.info["warm_start"], job.info["warm_start_message"] = method, start.message
        if start.lambda0 is None:
            if start.binding and grid_winding:
                job.binding, job.binding_resolved = start.message, start.resolved
            return WarmStart(None, f"{failure}; {start.message}" if failure else
                             start.message, method, answer)
        if out_of_reach:
            # The ladder's later costates are the same extremal's, less well resolved than
            # the Ritz solution's or better: Newton from them meets the same costates, or
            # the same noise, or wanders off (on random DEM pairs three collocation starts
            # after the root's unintegrable costates, 115 integrations, and two after a
            # stall at the noise, 74: 4.6 s of 7.3, none converged). From the grid path
            # the ladder goes on for the direct solution itself; from the straight line it
            # gives none.
            if informed is None:
                return WarmStart(None, failure, method)
            continue
        found_before = job.roots_out_of_reach
        traj, why = _from_direct_start(job, start, target, opts)
        out_of_reach = job.roots_out_of_reach > found_before
        if not why and refusal is not None:
            why = refusal(traj, method)
        if not why:
            return WarmStart(traj, "", method)
        failure = f"Newton from its costate ({start.message}): {why}"
    return WarmStart(None, failure or "no start", method, answer)


#: The most chord-and-secant iterations from a direct start's own slope
#: (:func:`_from_direct_start`): a slope 2 % off (horseshoe 19's Ritz start) gains a factor
#: 50 in the first, and the secant of the first two then takes 2 more to 1e-12.
CHORD_ITERATIONS = 6


def _from_direct_start(job: ShootingRun, start: DirectStart, target: float,
                       opts: FastOptions) -> tuple[Trajectory | None, str]:
    """Newton from a direct solution's costate. The costate is expected to be the root: its
    integration carries the variational equations (the value-function check's
    derivatives where it hits, an exact Newton step where not; 384 integrations on the
    regression set's 61 plans against 431, and 0.90 of their time). Without them, or
    past the iterates that carry them, the rootfinder takes the solution's own d q_last
    / d lambda0 (``start.end_slope``) as its Jacobian, then the secant of its last two
    iterates: one plain integration an iteration and no sensitivity pass (the horseshoe
    and its DEM in 2 integrations, where Newton from the collocation's costate had taken
    3 and 5). Where that does not converge in
    CHORD_ITERATIONS, safeguarded Newton on the integrated sensitivities
    (:func:`_newton`), from the chord's last iterate when it lies in the quadratic region
    (QUADRATIC_REGION), else from the costate; unless the start is ``chord_only``."""
    slope, begin = start.end_slope, start.lambda0
    if slope is not None and math.isfinite(slope) and slope != 0:
        rooted = job.root(begin, target, opts.tol, CHORD_ITERATIONS, slope=slope,
                          expected_root=True)
        traj = rooted.traj
        if rooted.ok:
            return traj, ""
        if start.chord_only:
            return None, f"its chord did not converge in {CHORD_ITERATIONS} iterations"
        if rooted.noise_limited and traj.feasible:
            # Located to the integration's accuracy: safeguarded Newton would polish it
            # again on the same integrators (a random DEM pair whose end angle moves 2000
            # rad per unit of lambda0: 35 more integrations, 5 s, before the same verdict).
            job.roots_out_of_reach += 1
            return None, (f"Newton stalled at |miss| = {abs(traj.q_end - target):.3g} > "
                          f"tol {opts.tol:.3g}, the integration's accuracy")
        if traj.feasible and abs(traj.q_end - target) < QUADRATIC_REGION:
            begin = traj.lam0
    elif start.chord_only:
        return None, "no slope for its chord"
    return _newton(job, job.run(begin), target, opts)


def _unique(guesses: list[tuple[float, str]]) -> list[tuple[float, str]]:
    out: list[tuple[float, str]] = []
    for v, source in guesses:
        if all(abs(v - w) > 1e-14 * max(1.0, abs(w)) for w, _ in out):
            out.append((v, source))
    return out


# ----------------------------------------------------------------------------- paper mode

def solution_function(problem: Problem, winding: int = 0, *,
                      integrator: IntegratorOptions | None = None,
                      fast: FastOptions | None = None) -> ca.Function:
    """The optimal solution of one winding as a differentiable CasADi Function.

    Parameters
    ----------
    problem : Problem
        The base problem; its extremal of ``winding`` is solved first (fast mode, that
        winding only) and is the rootfinder's starting point.
    winding : int
        k in turn = wrapped difference + 2 pi k (0 for charts without a period).
    integrator, fast : options; defaults when None (``fast.windings`` is replaced).

    Returns
    -------
    casadi.Function
        ``solution(start, goal) -> (lam0, length)``: lambda at the start and the length of
        the extremal of that winding, start and goal in chart coordinates (polar: r,
        theta in radians) in the problem's order. It solves q(s_last; lambda0) = goal by
        ``casadi.rootfinder`` at every call, and its Jacobian comes from the implicit
        function theorem through CasADi's integrator sensitivities, not from finite
        differences. With H = L + lambda p, d length / d goal = (H, -lambda) and
        d length / d start = (-H, lambda) at the two ends (docs/method.md).

    Raises
    ------
    SolverFailure
        When the base problem's extremal of that winding does not converge.
    """
    fast = replace(fast or FastOptions(), windings=(winding,), informed=False,
                   warm_start=False)
    result = shoot(problem, fast, integrator=integrator)
    if not result.converged:
        raise SolverFailure(f"no extremal of winding {winding} to continue from: "
                            f"{result.message}")
    integ = integrator_for(problem.formulation, integrator)
    solution = parametric_solution(problem, integ, fast.tol)
    start, goal = ca.MX.sym("start", 2), ca.MX.sym("goal", 2)
    return ca.Function("solution", [start, goal],
                       solution(start, goal, problem.first_costate(result.path),
                                winding_offset(problem, result.info["turn"])),
                       ["start", "goal"], ["lam0", "length"], FORWARD_DERIVATIVES)


# ----------------------------------------------------------------------------- entry point

def shoot(problem: Problem, options: ShootingOptions | None = None, *,
          integrator: IntegratorOptions | None = None,
          dH_du_tol: float = SHOOTING_DH_DU_TOL, time_limit: float | None = None,
          extremal_integrator: ExtremalIntegrator | None = None,
          informed: InformedStart | None = None,
          direct: DirectSolver | None = None) -> PlanResult:
    """Solve ``problem`` by indirect shooting.

    Parameters
    ----------
    problem : Problem
        Terrain, chart, start and goal.
    options : FastOptions or planner.paper.PaperOptions, optional
        The strategy and its settings: the safeguarded Newton on every winding
        (:class:`FastOptions`, the default) or the paper's algorithm.
    integrator : IntegratorOptions, optional
    dH_du_tol : float
        Bound on max |dH/du| along the returned path for it to count as converged.
    time_limit : float, optional
        Seconds; past it no further integration starts, and the extremals found so far are
        assessed (converged = False with the reason if none is).
    extremal_integrator : ExtremalIntegrator, optional
        Reuse integrators already built for this formulation.
    informed : InformedStart, optional
        The grid-graph start (fast mode with ``informed``); computed when None.
    direct : DirectSolver, optional
        The direct solver of fast mode's warm starts (``FastOptions.warm_start``), for
        example :func:`planner.collocation.direct_starts`; without it, shooting alone.

    Returns
    -------
    PlanResult
        Every extremal found is certified (:mod:`planner.certify`); the shortest certified
        one is returned. ``converged`` is False, with the reason in ``message``, when none
        is.
    """
    options = options or FastOptions()
    if not isinstance(options, ShootingOptions):
        raise OptionError(f"options must be FastOptions or PaperOptions, got "
                          f"{type(options).__name__}")
    if not dH_du_tol > 0:
        raise OptionError(f"dH_du_tol must be positive, got {dH_du_tol}")
    deadline = deadline_of(time_limit)
    integ = extremal_integrator or integrator_for(problem.formulation, integrator)
    counted_from = integ.integrations
    options = options.for_problem(problem, integ)
    # The solve's time counts the grid-graph start and the value-function check (0.08 s
    # and 0.1 s of a 0.4 s plan on the horseshoe DEM, left out of it before).
    t_start = time.perf_counter()
    job = ShootingRun(problem, integ, options, dH_du_tol=dH_du_tol,
                      informed=options.informed_start(problem, informed), direct=direct,
                      deadline=deadline)
    try:
        options.run(job)
    except _TimeLimit:
        job.info["time_limit_reached"] = True
    result = _assemble(job, integ.integrations - counted_from)
    result.solve_time_s = time.perf_counter() - t_start
    return result


def _run_fast(job: ShootingRun, opts: FastOptions) -> None:
    """The grid-graph start first, then every other winding from the straight-line
    predictors, unless a bound shows it cannot beat the certified length already found
    (:func:`planner.certify.pruned`), then the second-order search and the collocation
    warm start where they are needed."""
    problem, integ, informed = job.problem, job.integrator, job.informed
    if informed is not None and informed.lattice is not None and informed.reversal:
        job.info["restriction_binding"] = True
        job.stop = problem.cannot_represent(informed.reversal)
        return
    if informed is not None and informed.usable and opts.grid_start:
        _grid_start(job, informed, opts)
        if opts.straight_line:
            _basins(job, problem.snapped_turn(informed.turn), informed, opts)
    for turn in problem.turns(opts.windings):
        # A winding the grid start certified is not solved again: its extremal is the one
        # near the grid graph's shortest path, held against the basins of the straight
        # line and the lattice's other routes (_basins), and the straight-line predictors'
        # would be another extremal of it (the global search looks for those). The same
        # answer on the 13 comparison cases; 0.07 s of the horseshoe's 0.26.
        if any(f.turn == turn and f.certified is not None and f.certified.ok
               for f in job.found):
            continue
        # Nor one whose direct solution from the grid-graph path binds (:func:`_grid_start`).
        if job.binding and any(f.turn == turn for f in job.found):
            continue
        why = pruned(problem, turn, job.certified,
                     None if informed is None else informed.length)
        if why:
            job.add(SearchedExtremal(turn, None, why, 0, "bound"))
            continue
        before = integ.integrations
        traj, why, source = _solve_winding(job, turn, opts)
        job.add(SearchedExtremal(turn, traj, why, integ.integrations - before, source))
    if _needs_second_order_search(job):
        _second_order_search(job, opts)
        job.info["second_order_search"] = True
    # Where the grid-graph path's winding binds, the straight lines' direct solutions could
    # only find other windings' extremals, which the grid graph says are longer (5.4 s of
    # IPOPT on one paraboloid pair, for none).
    if opts.warm_start and job.direct is not None and not job.binding and \
            not any(c.ok for c in job.certified):
        _direct_warm_start(job, opts, job.direct)


def _grid_start(job: ShootingRun, informed: InformedStart, opts: FastOptions) -> None:
    """The extremal of the grid-graph path's winding: Clairaut's predictor where it is
    exact (:func:`_exact_predictor`), else Newton from the costates of the
    direct solution from the whole grid-graph path (``opts.warm_start`` and a direct
    solver given), and from the costate of the path's initial slope unless the first
    gave a certified extremal no longer than the grid-graph path (one longer is another
    extremal of the winding: on one horseshoe DEM pair 59.06 against the grid graph's
    32.82, where the slope's was 32.27). The collocation goes first: it costs a few
    integrations' worth, and the initial slope of a lattice path is often too crude for
    Newton (the wrong sign on the horseshoe), whose failing steps near the band edge are
    the most expensive integrations of all. Where Newton failed from every direct start
    and the direct solver gave its own solution certified, no longer than the grid-graph
    path, that is the winding's extremal (:meth:`ShootingRun.add_direct`)."""
    problem = job.problem
    turn = problem.snapped_turn(informed.turn)
    target = problem.forward[0][1] + turn
    if _exact_predictor(job, turn, opts):
        return
    unconfirmed = ""
    began = job.integrator.integrations
    if opts.warm_start and job.direct is not None:
        # An extremal longer than the grid-graph path is another one of the winding (it
        # stays recorded): the direct solver's next start is asked for. On a random DEM
        # with intractable discs, Newton from the Ritz start had reached one of 45.35,
        # where the grid path is 44.04 and the geodesic, r-monotone, 43.16.
        def refusal(traj: Trajectory, method: str) -> str:
            if _add_confirmed(job, SearchedExtremal(
                    turn, traj, "", job.integrator.integrations - began, method)):
                return ""
            than = "" if informed.length is None else \
                f" no longer than the grid-graph path ({informed.length:.9g})"
            return f"its extremal ({traj.length[-1]:.9g}) is not certified{than}"
        warm = _warm_newton(job, turn, informed, opts, refusal)
        why, method = warm.failure, warm.method
        if not why:
            return
        if warm.answer is not None and job.add_direct(
                turn, warm.answer, job.integrator.integrations - began):
            return
        if job.binding and job.binding_resolved:
            # Its r-monotone optimum lies on the band edge: no interior extremal to find,
            # and Newton near the edge had spent 180 integrations on one paraboloid pair.
            job.add(SearchedExtremal(turn, None, why, job.integrator.integrations - began,
                                     method))
            return
        # A binding seen on a mesh that does not resolve the path is tested by the grid
        # path's own slope: over a ridge of width 0.06 its Newton finds the r-monotone
        # extremal in 7 integrations (the result is then no binding: a certified path).
        unconfirmed = why if job.binding else ""
    before = job.integrator.integrations
    first = job.run(slope_costate(problem, informed.slope))
    traj, why = _newton(job, first, target, opts) if first.feasible else (None, first.reason)
    if not why:
        job.add(SearchedExtremal(turn, traj, "", job.integrator.integrations - before,
                                 "grid"))
    elif unconfirmed:
        job.add(SearchedExtremal(turn, None, f"{unconfirmed}; Newton from the grid path's "
                                 f"slope: {why}", job.integrator.integrations - began,
                                 "grid"))


def _basins(job: ShootingRun, turn: float, informed: InformedStart,
            opts: FastOptions) -> None:
    """The basins of the straight chart line and of the lattice's other routes of the
    grid-graph path's winding ``turn``, once that winding has a certified extremal
    (:func:`planner.ritz.shorter_basin`): where one is a shorter path, its extremal is
    solved (Newton from its costate on RITZ_ELEMENTS elements, then the direct solver's
    starts from its cubic, as the grid start's from the grid-graph path), and the shorter
    certified one is the answer; where that extremal is not certified, a shorter path
    exists, and the result is not converged (``uncertified_basin``). Where the winding's
    optimum along the grid graph's route lies on the band edge (``job.binding``), they are
    held against the grid-graph path itself: another route may have an interior extremal
    (on a random DEM pair the lattice's other route leads to an r-monotone path 0.3 %
    shorter than the geodesic formulation's from the grid path, which reverses r, and the
    default had reported the polar chart unable to represent the shortest path); the
    result says so (``info["grid_route_binds"]``), and :func:`planner.plan` holds it
    against the geodesic formulation, whose path may still reverse s and be shorter.
    ``job.info["straight_line"]`` and ``job.info["grid_routes"]`` say where each led."""
    problem = job.problem
    grid = [f.certified for f in job.found if f.turn == turn and f.certified is not None
            and f.certified.ok]
    if grid:
        rival = min(grid, key=lambda c: c.length)
        rival_length, rival_path, rival_name = rival.length, rival.path, "the certified one"
    elif job.binding and informed.length is not None:
        rival_length, rival_path, rival_name = informed.length, None, "the grid-graph path"
        job.info["grid_route_binds"] = True
    else:
        return
    found = ritz.shorter_basin(problem, turn, rival_length, rival_path, informed.lattice,
                               job.deadline, rival_name)
    job.info.update(found.info())
    basin = found.solution
    if basin is None:
        return
    target = problem.forward[0][1] + turn
    before = job.integrator.integrations

    def uncertified(traj: Trajectory, method: str) -> str:
        """Why an extremal Newton reached from the basin is no answer ('' when it
        certifies); it is recorded either way."""
        job.add(SearchedExtremal(turn, traj, "", job.integrator.integrations - before,
                                 found.source))
        return "" if _shorter_found(job, rival_length) else \
            "its extremal is not certified shorter"

    finer = ritz.solve(problem, target, basin.s, basin.q, deadline=job.deadline)
    why = f"Ritz on {ritz.RITZ_ELEMENTS} elements: {finer.message}"
    if finer.converged:
        traj, why = _from_direct_start(job, DirectStart(
            "ritz", finer.lambda0, f"{found.name}'s basin, {len(finer.s) - 1} cubic "
            f"elements", finer.end_slope), target, opts)
        why = why or uncertified(traj, "ritz")
    if why and job.direct is not None:
        # The direct solver's starts from the cubic, each Newton's extremal certified before
        # the next start is asked for; the ladder's own certified solution where none is.
        warm = _warm_newton(job, turn, InformedStart(None, basin.checked_length, basin.s,
                                                     basin.q), opts, uncertified,
                            the_runs=False)
        why = warm.failure
        if why and warm.answer is not None:
            job.add_direct(turn, warm.answer, job.integrator.integrations - before)
    if not _shorter_found(job, rival_length):
        job.add(SearchedExtremal(turn, None, why, job.integrator.integrations - before,
                                 found.source))
        job.info.update(found.info(ritz.UNCERTIFIED))
        job.uncertified_basin = found


def _shorter_found(job: ShootingRun, length: float) -> bool:
    """Whether the run has certified an extremal shorter than ``length`` (LENGTH_TIE)."""
    return any(c.ok and c.length < length * (1 - LENGTH_TIE) for c in job.certified)


def _exact_predictor(job: ShootingRun, turn: float, opts: FastOptions) -> bool:
    """Whether Clairaut's predictor of the grid-graph path's winding, on a metric free of q
    (:meth:`Problem.metric_free_of_q`; elsewhere it is not tried), ends on the goal with no
    Newton step (one plain integration) and certifies no longer than the grid-graph
    path: then it is the winding's extremal (on a surface of revolution the only
    r-monotone geodesic with its turn) and the direct warm start is not solved (on the
    paraboloid the collocation had been a quarter of the plan)."""
    problem = job.problem
    if not problem.metric_free_of_q():
        return False
    target = problem.forward[0][1] + turn
    before = job.integrator.integrations
    clairaut = [lam for lam, source in _predictors(problem, turn) if source == "clairaut"]
    if not clairaut:
        return False
    # Expected to be the answer, it is integrated with its variational equations where
    # the run wants them (ShootingRun.variational), whose end derivatives the
    # value-function check takes: one integration where a plain one and the check's own
    # had been two.
    traj = job.run(clairaut[0], sensitivity=False, variational=job.variational)
    return traj.feasible and abs(traj.q_end - target) <= opts.tol and _add_confirmed(
        job, SearchedExtremal(turn, traj, "", job.integrator.integrations - before,
                              "clairaut"))


def _add_confirmed(job: ShootingRun, found: SearchedExtremal) -> bool:
    """Record and certify ``found``; whether it certified no longer than the grid-graph
    path (the grid start's winding needs no other start then)."""
    job.add(found)
    certified = job.found[-1].certified
    return certified.ok and not certified.certificate.longer_than_grid


def _needs_second_order_search(job: ShootingRun) -> bool:
    """True when the shortest stationary extremal found has a conjugate point (a saddle, as
    the straight-line guess gives on symmetric obstacles)."""
    stationary = [c for c in job.certified
                  if c.ok or c.certificate.conjugate_point is not None]
    return bool(stationary) and \
        min(stationary, key=lambda c: c.length).certificate.conjugate_point is not None


def _assemble(job: ShootingRun, integrations: float) -> PlanResult:
    """The shortest certified extremal, every extremal searched for reported (its
    solve time is the caller's to set)."""
    problem = job.problem
    extremals = [f.extremal() if f.certified is None else f.certified.extremal()
                 for f in job.found]
    # The windings their bounds pruned last: why the others failed is the news.
    why = job.stop or "; ".join(e.message for e in sorted(
        extremals, key=lambda e: e.start_source == "bound"))
    # With no certified path, the grid-graph winding's binding is the reason (status 2),
    # whatever else failed.
    binds = bool(job.binding) and not any(c.ok for c in job.certified)
    note = problem.cannot_represent(
        f"{job.binding} on the grid-graph path's winding, so the shortest path is not "
        f"{problem.chart.s_label}-monotone there") if binds else ""
    if note:
        why = f"{note}; {why}"
    if job.info.get("time_limit_reached"):
        why = f"time limit reached before an extremal converged; {why}".rstrip("; ")
    result = PlanResult("shooting", problem.chart.name, job.options.mode, False,
                        "no extremal found: " + why,
                        iterations=job.iterations, integrations=int(round(integrations)),
                        extremals=extremals, history=job.history,
                        info=job.info)
    if job.informed is not None:
        result.info["grid_length"] = job.informed.length
    chosen = best(job.certified)
    if chosen is not None:
        cert, cand = chosen.certificate, chosen.candidate
        result.converged, result.message = cert.as_answer()
        result.length = cand.length if result.converged else math.nan
        result.path, result.terminal_miss = chosen.path, cand.terminal_miss
        result.lambda0 = float(chosen.path.costate[0])
        result.max_abs_dH_du = chosen.max_abs_dH_du
        result.info.update(turn=cand.turn, start_source=cand.start_source,
                           candidate_length=cand.length, **cert.checks())
        if cand.branch != CLOSED_FORM:
            result.info["max_abs_quadratic_residual"] = float(np.max(np.abs(
                chosen.path.extra["quadratic_residual"])))
        if result.converged and job.options.value_gradient:
            # A direct solver's path (no trajectory) is checked from its first costate.
            traj = next(f.traj for f in job.found if f.certified is chosen)
            result.info["value_gradient_check"] = value_gradient_check(
                job.problem, job.integrator, chosen.path, cand.turn, job.miss_tol,
                cand.branch, deadline=job.deadline, integrated=traj is not None,
                sensitivities=None if traj is None else traj.end_sensitivities)
        if note:
            result.message = f"{note}; {result.message}"
        if result.converged and job.uncertified_basin is not None:
            ritz.shorter_path_exists(result, job.uncertified_basin)
    if binds:
        result.info["restriction_binding"] = True
        result.info["binding_resolved"] = job.binding_resolved
    return result


def _candidate(job: ShootingRun, found: SearchedExtremal) -> ChartCandidate:
    """A trajectory as the certification layer takes it (increasing s)."""
    problem, traj = job.problem, found.traj
    q = problem.formulation.evaluate_path(traj.s, traj.q, traj.lam, problem.chart.params,
                                          found.branch)
    miss = job.options.terminal_miss(problem, traj, found.turn)
    along = traj.length if not problem.reversed else traj.length[-1] - traj.length
    extra = {"length_along": along}
    if found.branch != CLOSED_FORM:
        extra["quadratic_residual"] = q["quadratic_residual"]
    return ChartCandidate(found.turn, traj.s, traj.q, q["p"], traj.lam,
                          float(traj.length[-1]), miss, found.start_source,
                          found.integrations, found.branch, arc=traj.length, extra=extra)
