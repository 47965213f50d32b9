"""A Ritz method for the chart problem: the cheapest direct solution of one winding, and
the first start :func:`planner.collocation.direct_starts` gives shooting.

q(s) is a C^1 piecewise cubic Hermite on N elements of s (uniform, or with nodes on the
knot lines of a B-spline terrain: :func:`on_knot_lines`): its nodal values and slopes are
the unknowns, the two end values are fixed. The length J is the sum over the
elements of a GAUSS_POINTS-point Gauss rule of L(s, q, q'). Newton's method minimises J
on its exact Hessian. L and its first and second derivatives in (q, p) come from CasADi's
automatic differentiation at the Gauss points
(:attr:`planner.problem.Formulation.running_cost_derivatives`). J's Hessian couples only
the unknowns of neighbouring nodes, so it is assembled in banded form and factored by
Cholesky (LAPACK's pbsv); where it is not positive definite the step is
regularised, and every step is damped until J decreases (Armijo).

There is no constraint and no multiplier. The unknowns are 2N, where the collocation has
(2d + 1) N and as many equality constraints, and there is no interior-point machinery.

The costate at the first point is the derivative of the optimal length in the first
point's q (dL*/dq_first = lambda, docs/method.md). At the discrete optimum, by the
envelope theorem, it is the derivative of J in the fixed first nodal value: exact
automatic differentiation of the discrete problem, no finite difference.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.linalg.lapack import dpbsv

from .certify import LENGTH_TIE, same_path
from .errors import raise_if_interrupted
from .lattice import ROUTE_EXCESS, LatticePath, in_chart
from .problem import BINDING_MARGIN, Problem, batch
from .result import PlanPath, PlanResult
from .transcription import COARSE_QUADRATURE

#: Elements of the Ritz mesh: at 100 the costate misses the goal by 5e-8 rad on the
#: horseshoe (the collocation's 100 intervals: 1e-8).
RITZ_ELEMENTS = 100
#: Gauss points per element of the rule J is minimised with, and of the finer rule its
#: length is checked against (a coarse rule tunnels through terrain it does not resolve).
GAUSS_POINTS = 4
CHECK_GAUSS_POINTS = 12
#: Newton's iteration limit, and its stop: the Newton decrement g' H^-1 g below
#: DECREMENT_TOL times J (the length is then stationary to far below what the shooting
#: needs from a start).
MAX_NEWTON = 25
DECREMENT_TOL = 1e-20
#: A Newton step whose decrement is below this times J is the last: Newton converges
#: quadratically, so the next decrement would be about its square, below DECREMENT_TOL,
#: and the step's J and first costate follow from the derivatives already evaluated to
#: second order in the step (:meth:`RitzDerivatives.after`), where evaluating them again
#: had been one iteration in five on haro-2.
LAST_STEP_DECREMENT = 1e-12
#: Armijo's sufficient decrease, and the most halvings of a step; a step whose predicted
#: decrease is below ROUNDING_DECREASE of J is taken whole (J's rounding would reject it,
#: and halving it had cost forbidden's variant 19 iterations of 2x progress each).
ARMIJO = 1e-4
MAX_HALVINGS = 30
ROUNDING_DECREASE = 1e-12
#: Above this Newton decrement, relative to J, the full step is tried on J alone (about
#: a third of the derivatives' cost) before its derivatives are evaluated: on the
#: regression set's Ritz solves 58 of 79 such full steps were rejected, against 37 of 207
#: between 1e-4 and 1e-2.
FAR_DECREMENT = 1e-2
#: Below this Newton decrement, relative to J, Newton is near its optimum, and a search
#: that only wants to know where it leads may stop it once its next iterate is a known
#: path (``solve``'s ``known``), or once its optimum cannot be shorter than a length it
#: has to beat (``solve``'s ``beat``).
NEAR_OPTIMUM_DECREMENT = 1e-3
#: Elements of a basin's Ritz solution (a search's guess: the global search's bent
#: guesses, the straight chart line of :func:`shorter_basin`): it only has to
#: find where the guess leads; the shooting from its costate then solves the extremal to
#: full accuracy.
BASIN_ELEMENTS = 30
#: The straight chart line is not solved (:func:`shorter_basin`) where it is
#: longer than the path it is to beat by more than this share: it runs across what that
#: path goes round (the horseshoe's ring, forbidden's walls, haro's hill), and Newton
#: from it spends its iterations coming down (25 on forbidden's variant, from 243 to 136
#: where the certified path is 32.3: a third of the plan). On the 13 comparison cases
#: none of those lines led to a shorter path; the sheared ridge's was 2.8 % longer.
STRAIGHT_LINE_EXCESS = 0.5


@cache
def _gauss(points: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss nodes and weights on [0, 1] (read-only; numpy's leggauss takes 0.5 ms, three
    times a plan)."""
    nodes, weights = np.polynomial.legendre.leggauss(points)
    out = (nodes + 1) / 2, weights / 2
    for a in out:
        a.setflags(write=False)
    return out


def _hermite(t: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """On elements of widths h (N,) in the global t, q and dq/dt at the local points ``t``
    (G, in [0, 1]) as weights of each element's (q_left, P_left, q_right, P_right),
    P = dq/dt: (N, 4, G) each."""
    h = np.asarray(h, float)[:, None, None]
    t = t[None, None, :]
    one = np.ones_like(h)
    value = np.concatenate([one * (2 * t**3 - 3 * t**2 + 1), h * (t**3 - 2 * t**2 + t),
                            one * (-2 * t**3 + 3 * t**2), h * (t**3 - t**2)], axis=1)
    slope = np.concatenate([(6 * t**2 - 6 * t) / h, one * (3 * t**2 - 4 * t + 1),
                            (-6 * t**2 + 6 * t) / h, one * (3 * t**2 - 2 * t)], axis=1)
    return value, slope


@dataclass
class RitzSolution:
    """The Ritz solution of one winding: the nodes ``s`` (increasing), q and dq/ds there,
    the costate at the first node, J (``length``) and J by the finer rule along the same
    cubic (``checked_length``), Newton's iterations, ``message``: '' when Newton
    converged, else why not, and ``end_slope``."""

    s: np.ndarray
    q: np.ndarray
    slope: np.ndarray
    lambda0: float
    length: float
    checked_length: float
    iterations: int
    message: str
    #: d q_last / d lambda0 at the discrete optimum (:meth:`RitzFunctional.end_slope`);
    #: NaN when Newton did not converge.
    end_slope: float
    #: The least band margin fell EDGE_DROP-fold with each split about its node, through
    #: EDGE_REFINEMENTS splits or to BINDING_MARGIN (:func:`toward_the_edge`): an optimum
    #: on the edge, whatever its last margin.
    to_the_edge: bool = False
    #: Newton was stopped near its optimum: its next iterate is a path ``solve`` was told
    #: is known, or its optimum is longer than the length it was told to beat
    #: (``message`` says which).
    abandoned: bool = False
    #: The band margins at the nodes, once :meth:`band_margins` has evaluated them (the
    #: refinement, the guards and the binding test all ask: 1.6 ms of haro-2's 34).
    margins: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def converged(self) -> bool:
        return not self.message

    @property
    def quadrature_rel_error(self) -> float:
        """J against the finer rule's length, relative."""
        return abs(self.length - self.checked_length) / self.checked_length

    def band_margins(self, problem: Problem) -> np.ndarray:
        """The band margin 1 - lambda^2 / A at the nodes, lambda = -dL/dp there (the first
        node's the envelope costate); ``problem`` is the one solved."""
        if self.margins is None:
            form, cp = problem.formulation, problem.chart.params
            d = batch(form.running_cost_derivatives, s=self.s, q=self.q, p=self.slope,
                      cp=cp)
            lam = -d["L_p"]
            lam[0] = self.lambda0
            self.margins = batch(form.band_margin, s=self.s, q=self.q, lam=lam,
                                 cp=cp)["margin"]
        return self.margins

    def band_margin(self, problem: Problem) -> tuple[float, float]:
        """The least band margin over the nodes, and the s where it is."""
        margin = self.band_margins(problem)
        k = int(np.argmin(margin))
        return float(margin[k]), float(self.s[k])

    def binding(self, problem: Problem) -> str:
        """Where the chart's restriction binds (the band margin below BINDING_MARGIN at a
        node, or falling to it with every split: ``to_the_edge``), or ''."""
        margin, where = self.band_margin(problem)
        label = problem.chart.s_label
        falling = ", falling with every split there" if self.to_the_edge else ""
        return (f"the {label}-monotone restriction binds at {label} = {where:.6g} (band "
                f"margin {margin:.1e}{falling})") \
            if margin < BINDING_MARGIN or self.to_the_edge else ""

    def unsound(self, quadrature_tol: float) -> str:
        """Why this solution is no basin to start Newton in, or '': Newton did not
        converge, or its Gauss rule disagrees with the finer one by more than
        ``quadrature_tol`` (a path tunnelling through terrain its elements do not
        resolve)."""
        if not self.converged:
            return f"Ritz: {self.message}"
        if self.quadrature_rel_error > quadrature_tol:
            return (f"Ritz: its quadrature disagrees with the finer rule by "
                    f"{self.quadrature_rel_error:.1e} relative (tunnelling)")
        return ""


class _Mesh:
    """The elements of a mesh with nodes ``edges`` in t = (s - s0) / (s1 - s0), from 0 to
    1: their Hermite weights at the Gauss points, and where each element's four unknowns
    sit among the 2N (-1 for the fixed end values)."""

    def __init__(self, edges: np.ndarray) -> None:
        self.edges = edges
        self.N = N = edges.size - 1
        self.h = np.diff(edges)
        self.t, self.w = _gauss(GAUSS_POINTS)
        self.value, self.slope = _hermite(self.t, self.h)
        # Unknowns in node order: P_0, then (q_k, P_k) for k = 1 .. N - 1, then P_N, so
        # that an element's four lie within 3 of each other (a band of 3).
        k = np.arange(N)
        q_index = np.where(k == 0, -1, 2 * k - 1)
        q_next = np.where(k + 1 == N, -1, 2 * k + 1)
        self.index = np.column_stack([q_index, 2 * k, q_next, 2 * k + 2])      # (N, 4)
        self.index[-1, 3] = 2 * N - 1
        # Where each element's gradient and upper Hessian entries go: flat positions in
        # the gradient and in the banded Hessian (4 rows of 2N, 3 superdiagonals).
        free = self.index >= 0
        self.grad_from, self.grad_to = np.nonzero(free.ravel())[0], self.index[free]
        i, j = np.broadcast_arrays(self.index[:, :, None], self.index[:, None, :])
        upper = ((i >= 0) & (j >= 0) & (i <= j)).reshape(N, 16)
        self.hess_from = np.nonzero(upper.ravel())[0]
        self.hess_to = ((3 + i - j) * 2 * N + j).reshape(N, 16)[upper]
        # d q / d unknown and d q / d t at the Gauss points, and the products of pairs of
        # them that J's element Hessians weigh by L_qq, L_qp and L_pp: (N, G, 16), in t
        # (the functional scales the slope's by the span of s).
        def outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return np.einsum("nig,njg->ngij", a, b).reshape(N, -1, 16)
        self.pairs = (outer(self.value, self.value),
                      outer(self.value, self.slope) + outer(self.slope, self.value),
                      outer(self.slope, self.slope))

    def unknowns(self, Q: np.ndarray, P: np.ndarray) -> np.ndarray:
        """The 2N unknowns of nodal values Q and slopes P (dq/dt)."""
        x = np.empty(2 * self.N)
        x[0], x[-1] = P[0], P[-1]
        x[1:-1:2], x[2:-1:2] = Q[1:-1], P[1:-1]
        return x

    def nodal(self, x: np.ndarray, q_first: float, q_last: float) -> tuple[np.ndarray, ...]:
        """(Q, P) at the nodes from the unknowns (filled in: ``np.r_`` had been an eighth of a J
        evaluation on the global search's 30 elements)."""
        Q, P = np.empty(self.N + 1), np.empty(self.N + 1)
        Q[0], Q[1:-1], Q[-1] = q_first, x[1:-1:2], q_last
        P[0], P[1:-1], P[-1] = x[0], x[2:-1:2], x[-1]
        return Q, P

    def local(self, Q: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Each element's (q_left, P_left, q_right, P_right): (N, 4)."""
        return np.column_stack([Q[:-1], P[:-1], Q[1:], P[1:]])

    def points(self, t: np.ndarray) -> np.ndarray:
        """The global t of the local points ``t`` of every element: (N, G)."""
        return self.edges[:-1, None] + self.h[:, None] * t[None, :]


@cache
def _uniform_mesh(elements: int) -> _Mesh:
    """The mesh of ``elements`` uniform elements, built once (its arrays are only read):
    a third of a millisecond a solve."""
    return _Mesh(np.linspace(0, 1, elements + 1))


@dataclass
class RitzDerivatives:
    """J at a point, its gradient, its Hessian (upper banded form, 3 superdiagonals, for
    LAPACK's pbsv), its derivative in the fixed first value q_first (the
    costate at the first point at an optimum), and each element's 4 x 4 Hessian in its
    (q_left, P_left, q_right, P_right), flattened (N, 16), the fixed values' included."""

    length: float
    gradient: np.ndarray
    band: np.ndarray
    lambda0: float
    element_hessians: np.ndarray

    def after(self, mesh: _Mesh, step: np.ndarray, decrement: float) -> RitzDerivatives:
        """These derivatives carried through the Newton ``step`` of Newton decrement
        ``decrement``: J + g.step + step.H.step / 2 = J - decrement / 2, and lambda0 =
        dJ/dq_first moved by its derivative in the unknowns (the first element's Hessian
        row of q_first) times the step; the error is of second order in the step. The
        Hessians stay those before the step (they set only the end slope)."""
        first, H = mesh.index[0], self.element_hessians
        moved = sum(H[0, u] * step[first[u]] for u in (1, 2, 3) if first[u] >= 0)
        return RitzDerivatives(self.length - decrement / 2, np.zeros_like(self.gradient),
                               self.band, self.lambda0 + float(moved), H)


class RitzFunctional:
    """J, the Gauss rule of the length over cubic Hermite elements (``elements`` uniform
    ones, or those between the nodes ``edges`` in s), as a function of the 2N unknowns
    (nodal slopes and inner nodal values, in node order), for one problem and the winding
    whose last q is ``q_goal``; with its gradient and banded Hessian
    (:meth:`derivatives`)."""

    def __init__(self, problem: Problem, q_goal: float, elements: int = RITZ_ELEMENTS,
                 edges: np.ndarray | None = None) -> None:
        self.problem = problem
        (self.s0, self.q0), (self.s1, _) = problem.forward
        self.q1 = q_goal
        self.span = self.s1 - self.s0
        self.mesh = m = _uniform_mesh(elements) if edges is None else \
            _Mesh((np.asarray(edges, float) - self.s0) / self.span)
        self.s_gauss = self.s0 + self.span * m.points(m.t)
        self.weights = self.span * m.h[:, None] * m.w[None, :]                 # (N, G)
        # d q / d unknown and d p / d unknown at the Gauss points, and their pairs.
        self.dq, self.dp = m.value, m.slope / self.span
        qq, qp, pp = m.pairs
        self.pairs = (qq, qp / self.span, pp / self.span**2)

    def _along(self, x: np.ndarray, function, s: np.ndarray, value: np.ndarray,
               slope: np.ndarray) -> dict:
        """``function`` (of s, q, p, cp) along the cubic of ``x`` at the points ``s``
        (N, G) of each element, whose Hermite weights are ``value`` and ``slope``."""
        m = self.mesh
        U = m.local(*m.nodal(x, self.q0, self.q1))
        return batch(function, s=s.ravel(), q=np.einsum("nu,nug->ng", U, value).ravel(),
                     p=np.einsum("nu,nug->ng", U, slope).ravel() / self.span,
                     cp=self.problem.chart.params)

    def _at_gauss(self, x: np.ndarray, function) -> dict:
        """``function`` at the Gauss points of J's rule."""
        m = self.mesh
        return self._along(x, function, self.s_gauss, m.value, m.slope)

    def length(self, x: np.ndarray) -> float:
        L = self._at_gauss(x, self.problem.formulation.running_cost)["L"]
        return float(np.sum(L.reshape(self.mesh.N, -1) * self.weights))

    def checked_length(self, x: np.ndarray) -> float:
        """The length of the same cubic by CHECK_GAUSS_POINTS per element."""
        m, span = self.mesh, self.span
        t, w = _gauss(CHECK_GAUSS_POINTS)
        L = self._along(x, self.problem.formulation.running_cost,
                        self.s0 + span * m.points(t), *_hermite(t, m.h))["L"]
        return float(np.sum(L.reshape(m.N, -1) * (span * m.h[:, None] * w[None, :])))

    def derivatives(self, x: np.ndarray) -> RitzDerivatives:
        """J and its derivatives at the unknowns ``x``."""
        m = self.mesh
        d = self._at_gauss(x, self.problem.formulation.running_cost_derivatives)
        W = self.weights
        L, L_q, L_p, L_qq, L_qp, L_pp = (W * d[k].reshape(m.N, -1) for k in (
            "L", "L_q", "L_p", "L_qq", "L_qp", "L_pp"))
        grad_local = (np.einsum("ng,nug->nu", L_q, self.dq)
                      + np.einsum("ng,nug->nu", L_p, self.dp))                  # (N, 4)
        qq, qp, pp = self.pairs
        hess_local = (np.einsum("ng,ngk->nk", L_qq, qq) + np.einsum("ng,ngk->nk", L_qp, qp)
                      + np.einsum("ng,ngk->nk", L_pp, pp))                       # (N, 16)
        n = 2 * m.N
        grad = np.bincount(m.grad_to, grad_local.ravel()[m.grad_from], n)
        band = np.bincount(m.hess_to, hess_local.ravel()[m.hess_from], 4 * n).reshape(4, n)
        return RitzDerivatives(float(np.sum(L)), grad, band, float(grad_local[0, 0]),
                               hess_local)

    def end_slope(self, at: RitzDerivatives) -> float:
        """d q_last / d lambda0 of the discrete optimum ``at``: 1 / (d lambda0 / d q_last)
        by the implicit function theorem on its stationarity g(x, q_last) = 0, dx/dq_last
        = -H^-1 dg/dq_last (one more banded solve), lambda0 = dJ/dq_first."""
        m, H = self.mesh, at.element_hessians
        first, last = m.index[0], m.index[-1]
        rhs = np.zeros(2 * m.N)
        for u in (0, 1, 3):                       # q_last is the last element's third
            if last[u] >= 0:
                rhs[last[u]] += H[-1, 4 * u + 2]
        dx = _newton_step(at.band, rhs)
        dlam = (H[0, 2] if m.N == 1 else 0.0) + sum(
            H[0, u] * dx[first[u]] for u in (1, 2, 3) if first[u] >= 0)
        return 1.0 / dlam if dlam else math.nan


def _newton_step(band: np.ndarray, grad: np.ndarray) -> np.ndarray:
    """-H^-1 g by banded Cholesky, H shifted toward positive definite where it is not.
    LAPACK's pbsv directly, as ``scipy.linalg.solveh_banded`` calls it, without that
    function's checks of its arguments at every try: most of each try's time, and far
    from the optimum a Newton step tries five shifts (the global search's Ritz basins)."""
    if not (np.all(np.isfinite(band)) and np.all(np.isfinite(grad))):
        raise ValueError("array must not contain infs or NaNs")
    shift = 0.0
    scale = float(np.max(np.abs(band[-1]))) or 1.0
    for _ in range(12):
        shifted = band.copy()
        shifted[-1] += shift
        _, step, info = dpbsv(shifted, -grad, lower=0, overwrite_ab=1)
        if info == 0:
            return step
        if info < 0:
            raise ValueError(f"illegal value in argument {-info} of LAPACK's pbsv")
        shift = max(10 * shift, 1e-8 * scale)
    return -grad / scale


def solve(problem: Problem, q_goal: float, s_guess: np.ndarray, q_guess: np.ndarray, *,
          elements: int = RITZ_ELEMENTS, edges: np.ndarray | None = None,
          refine: bool = False, test_edge: bool = True, deadline: float = math.inf,
          known: Callable[[np.ndarray, np.ndarray], bool] | None = None,
          beat: float = math.inf, longest_start: float = math.inf) -> RitzSolution:
    """The Ritz solution from q(s) = q_goal's winding, from the guess q_guess(s_guess)
    (increasing s; the grid-graph path), by damped Newton.

    Parameters
    ----------
    problem : Problem
    q_goal : float
        q at the last point in increasing s (the goal's q plus the winding's turn).
    s_guess, q_guess : arrays
        The initial path, sampled in increasing s, shifted to start at the first point's
        q (a guess may be one turn off it).
    elements : int
        N, the uniform elements of s.
    edges : array, optional
        The elements' nodes in s instead, from the first point's to the last's.
    refine : bool
        Solve again from the solution where uniform elements cannot follow the path: on
        a B-spline terrain with nodes on the knot lines it crosses (:func:`on_knot_lines`;
        the horseshoe DEM's costate misses the goal by 6e-8 rad after it, 6e-5 before),
        and where its costate comes near the band edge with the elements there split
        (:func:`at_the_band_edge`); and a least margin below EDGE_SUSPECT_MARGIN is tested
        for an optimum on the edge (:func:`toward_the_edge`) unless not ``test_edge``.
        The iterations count every solve that is kept; a solve that does not converge
        leaves the one before.
    deadline : float
        ``time.perf_counter()`` past which no further iteration starts (the solution then
        says it did not converge).
    known : callable, optional
        ``known(s, q)``: whether the path q at the nodes s is one the caller knows. Once
        Newton's decrement is below NEAR_OPTIMUM_DECREMENT of J and its next iterate is
        known, Newton stops there (``abandoned``; not converged): a search for other
        extremals wants no more of it (haro-2's three bent guesses that lead to the
        default's path: 12 of their 37 iterations).
    beat : float
        A length the caller wants beaten: once Newton's decrement is below
        NEAR_OPTIMUM_DECREMENT of J and J less the decrement is still above ``beat``, the
        discrete optimum (J less about half the decrement) cannot be shorter, and Newton
        stops there (``abandoned``; not converged).
    longest_start : float
        A guess whose J exceeds this is not solved (``abandoned``, after one evaluation).

    Returns
    -------
    RitzSolution
        ``message`` says why Newton did not converge, when it did not.
    """
    found = _solve(problem, q_goal, s_guess, q_guess, elements, edges, deadline, known,
                   beat=beat, longest_start=longest_start)
    if not refine:
        return found
    # From the nodes' interpolation: from the cubic, Newton reaches the same solution
    # (lambda0 within 1e-12) in fewer iterations (6 against 9 on one DEM pair), but
    # which chord step then lands within the DEM integration's noise (3e-10 rad, three
    # times the tolerance) changes with it: on the pair of issue 13's bar (the DEM at
    # the analytic horseshoe's integrations or fewer) 3 integrations against 2, and
    # 1543 against 1546 on the 61 runs of the regression set.
    found = _again(problem, q_goal, found, elements, on_knot_lines, deadline,
                   from_cubic=False)
    found = _again(problem, q_goal, found, elements, at_the_band_edge, deadline)
    return toward_the_edge(problem, q_goal, found, elements, deadline) if test_edge \
        else found


@dataclass(frozen=True)
class Basin:
    """Where the straight chart line and the lattice's other routes lead
    (:func:`shorter_basin`): the shortest of their Ritz solutions that is a path shorter
    than the one to beat (else None), which start it came from (``start``: "straight
    line", or the route's number, from 1), and what became of each: ``outcome`` the
    straight line's, ``routes`` each route's."""

    solution: RitzSolution | None
    start: str
    outcome: str
    routes: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The start whose basin is the solution's, in words."""
        return "the straight chart line" if self.start == STRAIGHT_LINE else \
            f"the grid graph's route {self.start}"

    @property
    def source(self) -> str:
        """The ``start_source`` of the extremals solved from the basin."""
        return "straight basin" if self.start == STRAIGHT_LINE else "route basin"

    @property
    def start_outcome(self) -> str:
        """What became of the solution's start."""
        return self.outcome if self.start == STRAIGHT_LINE else \
            self.routes[int(self.start) - 1]

    def info(self, suffix: str = "") -> dict[str, Any]:
        """The result's ``info["straight_line"]`` and ``info["grid_routes"]`` (where the
        lattice had other routes), ``suffix`` added to the solution's start's outcome."""
        outcome = self.outcome + (suffix if self.start == STRAIGHT_LINE else "")
        info: dict[str, Any] = {"straight_line": outcome}
        if self.routes:
            info["grid_routes"] = [f"{o}{suffix}" if str(k) == self.start else o
                                   for k, o in enumerate(self.routes, 1)]
        return info


#: The straight chart line's name as a :class:`Basin`'s start.
STRAIGHT_LINE = "straight line"
#: What a basin's outcome says when its solution's extremal was not certified.
UNCERTIFIED = ", whose extremal was not certified"


def shorter_basin(problem: Problem, turn: float, rival: float,
                  rival_path: PlanPath | None = None, lattice: LatticePath | None = None,
                  deadline: float = math.inf, rival_name: str = "the certified one") -> Basin:
    """The straight chart line of ``turn`` (:meth:`Problem.chart_line`), then each of
    ``lattice``'s other routes (:func:`planner.lattice.other_routes`) of that turn in this
    chart, solved by Ritz on BASIN_ELEMENTS elements, against a certified path of length
    ``rival`` (and its samples ``rival_path``, in this problem's chart): the solution of
    the shortest that converged sound (COARSE_QUADRATURE, off the band edge) to a cubic
    that the finer rule finds shorter than ``rival`` by more than LENGTH_TIE, a real path
    shorter than it. Newton stops once it leads to ``rival_path`` or its optimum cannot be
    shorter than the best so far (``known`` and ``beat`` of :func:`solve`), and a start
    longer than ``rival`` by more than STRAIGHT_LINE_EXCESS is not solved. ``rival_name``
    says in the outcomes what ``rival`` is the length of.

    The grid graph's chords misjudge routes by up to the stencil's angular error (a few
    1e-3 relative), and the solvers started from its path find the extremal of its route:
    over a sheared ridge every formulation's default had certified one 4.4e-3 longer than
    the straight line's, which the collocation method had found from it; between two
    hills beside the line, one (the straight line's) 1.0e-2 longer than the route round
    one of them, the lattice's third route."""
    target = problem.forward[0][1] + turn
    known = None if rival_path is None else (
        lambda nodes, q_next: same_path(problem, nodes, q_next, rival_path))
    best, start, beat = None, STRAIGHT_LINE, rival
    outcomes = []
    for name, guess, why in [(STRAIGHT_LINE, problem.chart_line(turn), "")] + \
            _routes_in_chart(problem, turn, rival, lattice):
        if not why:
            basin = solve(problem, target, *guess, elements=BASIN_ELEMENTS, deadline=deadline,
                          known=known, beat=beat,
                          longest_start=rival * (1 + STRAIGHT_LINE_EXCESS))
            why = basin.message or basin.unsound(COARSE_QUADRATURE) or \
                basin.binding(problem)
            if not why and not basin.checked_length < beat * (1 - LENGTH_TIE):
                why = f"its Ritz path ({basin.checked_length:.9g}) is no shorter"
        if why:
            outcomes.append(f"not solved: {why}")
            continue
        outcomes.append(f"a path shorter than {rival_name} "
                        f"({basin.checked_length:.9g} against {rival:.9g})")
        best, start, beat = basin, name, basin.checked_length
    return Basin(best, start, outcomes[0], tuple(outcomes[1:]))


def _routes_in_chart(problem: Problem, turn: float, rival: float,
                     lattice: LatticePath | None
                     ) -> list[tuple[str, tuple[np.ndarray, np.ndarray] | None, str]]:
    """``lattice``'s other routes in ``problem``'s chart, numbered from 1, each with its
    (s, q) in increasing s, or why it is no start against a certified path of length
    ``rival`` in the winding ``turn``: its lattice length more than ROUTE_EXCESS above
    ``rival`` (the lattice overstates a route by less), or another winding's."""
    if lattice is None:
        return []
    chart = problem.chart
    first = np.asarray(chart.to_world(*problem.forward[0]), float)
    found = []
    for k, route in enumerate(lattice.routes, 1):
        if route.length > rival * (1 + ROUTE_EXCESS):
            found.append((str(k), None, f"its lattice length ({route.length:.9g}) is more "
                                        f"than {ROUTE_EXCESS:.0%} above {rival:.9g}"))
            continue
        x, y = route.x, route.y
        if math.dist(first, (x[-1], y[-1])) < math.dist(first, (x[0], y[0])):
            x, y = x[::-1], y[::-1]
        mapped = in_chart(problem, x, y, lattice.spacing)
        why = mapped.reversal or ("" if problem.snapped_turn(mapped.turn) == turn else
                                  f"its turn is another winding's ({mapped.turn:.6g} rad)")
        found.append((str(k), (mapped.s, mapped.q), why))
    return found


def shorter_path_exists(result: PlanResult, basin: Basin) -> None:
    """``result`` (converged) made no answer: ``basin``'s start leads to a shorter path
    whose own solution was not certified, so a shorter path exists, as where a path is
    longer than the grid-graph path; the path stays a certified extremal in
    ``extremals``."""
    result.converged, result.length = False, math.nan
    result.message = (f"a shorter path exists: {basin.name}'s basin is "
                      f"{basin.start_outcome}{UNCERTIFIED}; "
                      f"{result.message.removeprefix('converged: ')}")


def edge_suspect(problem: Problem, found: RitzSolution) -> bool:
    """Whether ``found`` converged with its least band margin below EDGE_SUSPECT_MARGIN and
    above BINDING_MARGIN: what :func:`toward_the_edge` tests."""
    return found.converged and \
        BINDING_MARGIN <= found.band_margin(problem)[0] < EDGE_SUSPECT_MARGIN


def toward_the_edge(problem: Problem, q_goal: float, found: RitzSolution,
                    elements: int = RITZ_ELEMENTS, deadline: float = math.inf
                    ) -> RitzSolution:
    """``found``, or where its least band margin is below EDGE_SUSPECT_MARGIN (and above
    BINDING_MARGIN) and falls EDGE_DROP-fold with each of EDGE_REFINEMENTS splits of the
    elements about its node (:func:`about_the_least_margin`), or until it is below
    BINDING_MARGIN, the last split solution, ``to_the_edge``: an optimum on the band
    edge. Otherwise the splits are only a test and ``found`` is returned as it was:
    near-edge interior extremals (margins of 3e-3 and 5e-3 on two random pairs) start
    Newton as well as before from it."""
    if not edge_suspect(problem, found):
        return found
    trial, margin = found, found.band_margin(problem)[0]
    for _ in range(EDGE_REFINEMENTS):
        again = _again(problem, q_goal, trial, elements, about_the_least_margin, deadline)
        if again is trial:
            return found
        split_margin = again.band_margin(problem)[0]
        if not split_margin < margin / EDGE_DROP:
            return found
        trial, margin = again, split_margin
        if margin < BINDING_MARGIN:
            break
    trial.to_the_edge = True
    return trial


def _again(problem: Problem, q_goal: float, found: RitzSolution, elements: int,
           nodes_for, deadline: float, from_cubic: bool = True) -> RitzSolution:
    """``found`` solved again on the nodes ``nodes_for(problem, found)`` when it converged
    and they are given, from its own cubic (``from_cubic``) or its nodes' interpolation;
    ``found`` itself when not, or when that solve does not converge."""
    edges = nodes_for(problem, found) if found.converged else None
    if edges is None:
        return found
    again = _solve(problem, q_goal, found.s, found.q, elements, edges, deadline,
                   slope_guess=found.slope if from_cubic else None)
    again.iterations += found.iterations
    return again if again.converged else found


def _solve(problem: Problem, q_goal: float, s_guess: np.ndarray, q_guess: np.ndarray,
           elements: int, edges: np.ndarray | None, deadline: float,
           known: Callable[[np.ndarray, np.ndarray], bool] | None = None,
           slope_guess: np.ndarray | None = None, beat: float = math.inf,
           longest_start: float = math.inf) -> RitzSolution:
    """:func:`solve` on one mesh; from the cubic Hermite through (s_guess, q_guess) with
    the slopes ``slope_guess`` (dq/ds) where they are given (a solution on a coarser
    mesh, which the finer one represents exactly: Newton starts at its optimum), else
    from the nodes' linear interpolation and its differences."""
    functional = RitzFunctional(problem, q_goal, elements, edges)
    m = functional.mesh
    nodes = functional.s0 + functional.span * m.edges
    if slope_guess is not None:
        cubic = CubicHermiteSpline(s_guess, q_guess, slope_guess)
        Q, P = cubic(nodes), cubic(nodes, 1) * functional.span
    else:
        Q = np.interp(nodes, s_guess, q_guess) + functional.q0 - q_guess[0]
        P = np.interp(nodes, s_guess, np.gradient(q_guess, s_guess)) * functional.span
    Q[0], Q[-1] = functional.q0, q_goal
    x = m.unknowns(Q, P)
    message = f"no convergence in {MAX_NEWTON} Newton iterations"
    stopped = False
    at = functional.derivatives(x)
    iterations = 1
    while True:
        J, grad = at.length, at.gradient
        if iterations == 1 and J > longest_start:
            message = f"its guess ({J:.9g}) is longer than {longest_start:.9g}"
            stopped = True
            break
        if not (math.isfinite(J) and np.all(np.isfinite(grad))):
            message = "non-finite length or gradient"
            break
        step = _newton_step(at.band, grad)
        decrement = -float(grad @ step)
        if decrement <= DECREMENT_TOL * J:
            message = ""
            break
        if 0 <= decrement <= LAST_STEP_DECREMENT * J:
            x, at, message = x + step, at.after(m, step, decrement), ""
            iterations += 1
            break
        if decrement <= NEAR_OPTIMUM_DECREMENT * J and J - decrement > beat:
            message = f"stopped near its optimum: longer than {beat:.9g}"
            stopped = True
            break
        if known is not None and decrement <= NEAR_OPTIMUM_DECREMENT * J and \
                known(nodes, m.nodal(x + step, functional.q0, q_goal)[0]):
            message = "stopped near its optimum: its next iterate is a known path"
            stopped = True
            break
        if iterations >= MAX_NEWTON:
            break
        raise_if_interrupted()
        if time.perf_counter() > deadline:
            message = "time limit reached"
            break
        if decrement < 0:                   # not a descent direction: steepest descent
            step, decrement = -grad, float(grad @ grad)
        # Near the optimum the full step's derivatives are the next iteration's (it is
        # nearly always accepted); far from it (FAR_DECREMENT) it is tried on J alone
        # first. A rejected step is halved on J alone.
        far = decrement > FAR_DECREMENT * J
        trial = None if far else functional.derivatives(x + step)
        a = 1.0
        # Below ROUNDING_DECREASE of J the decrease cannot be measured: Newton's full step.
        if decrement > ROUNDING_DECREASE * J and not (
                functional.length(x + step) if far else trial.length) <= J - ARMIJO * decrement:
            for _ in range(MAX_HALVINGS):
                a /= 2
                if functional.length(x + a * step) <= J - ARMIJO * a * decrement:
                    break
            else:
                message = "the line search found no decrease"
                break
            trial = None
        if trial is None:
            trial = functional.derivatives(x + a * step)
        x = x + a * step
        at = trial
        iterations += 1
    Q, P = m.nodal(x, functional.q0, q_goal)
    return RitzSolution(nodes, Q, P / functional.span, at.lambda0, at.length,
                        functional.checked_length(x), iterations, message,
                        functional.end_slope(at) if not message else math.nan,
                        abandoned=stopped)


def on_knot_lines(problem: Problem, found: RitzSolution,
                  samples: int = 16) -> np.ndarray | None:
    """Nodes for solving again with every knot line of a B-spline terrain that ``found``
    crosses on an element boundary (None on a terrain without a fit): its nodes, each
    within a quarter element of a crossing moved onto it, and the other crossings
    added. Across a knot line the bicubic's third derivatives jump, and an element that
    straddles one is a cubic across a kink of the path's third derivative: the costate
    of 100 uniform elements on the horseshoe DEM misses the goal by 6e-5 rad, where on
    the analytic terrain by 5e-8. Crossings are located on ``samples`` points an element
    of the solution's cubic, linearly between them."""
    fit = problem.formulation.terrain.fit
    if fit is None:
        return None
    t = np.linspace(0, 1, samples, endpoint=False)
    h = np.diff(found.s)
    value, _ = _hermite(t, h)                   # in s: the nodal slopes are dq/ds
    U = np.column_stack([found.q[:-1], found.slope[:-1], found.q[1:], found.slope[1:]])
    s = np.r_[(found.s[:-1, None] + h[:, None] * t[None, :]).ravel(), found.s[-1]]
    q = np.r_[np.einsum("nu,nug->ng", U, value).ravel(), found.q[-1]]
    crossings = []
    for coordinate, knots in zip(problem.chart.to_world(s, q), (fit.tx, fit.ty),
                                 strict=True):
        lines = np.unique(knots)[1:-1]
        cell = np.searchsorted(lines, coordinate)
        for k in np.nonzero(np.diff(cell))[0]:
            a, b = coordinate[k], coordinate[k + 1]
            for line in lines[min(cell[k], cell[k + 1]):max(cell[k], cell[k + 1])]:
                crossings.append(s[k] + (line - a) / (b - a) * (s[k + 1] - s[k]))
    if not crossings:
        return None
    nodes, near = found.s.copy(), 0.25 * np.mean(h)
    taken = np.zeros(nodes.size, bool)
    taken[[0, -1]] = True
    extra = []
    for crossing in np.unique(crossings):         # each node moves onto one crossing
        k = int(np.argmin(np.abs(found.s - crossing)))
        if not taken[k] and abs(found.s[k] - crossing) < near:
            nodes[k], taken[k] = crossing, True
        else:
            extra.append(crossing)
    edges = np.unique(np.r_[nodes, extra])
    return edges[np.r_[True, np.diff(edges) > 1e-3 * np.mean(h)]]


#: Nodes whose band margin is below this lie near the band edge (:func:`at_the_band_edge`):
#: the elements about them are split EDGE_SPLIT-fold where the costate lies on the edge,
#: those about the least margin's node where it only comes near.
NEAR_EDGE_MARGIN = 0.05
#: A least band margin below this is tested for an optimum on the band edge
#: (:func:`toward_the_edge`): EDGE_REFINEMENTS splits about its node, each of which must
#: lower it EDGE_DROP-fold (one binding horseshoe pair: 5.2e-3, 1.4e-4, 1.3e-6).
EDGE_SUSPECT_MARGIN = 5e-2
EDGE_SPLIT = 16
EDGE_REFINEMENTS = 2
EDGE_DROP = 10.0


def at_the_band_edge(problem: Problem, found: RitzSolution) -> np.ndarray | None:
    """Nodes for solving again where ``found``'s costate comes near the band edge (None
    where no node's margin is below NEAR_EDGE_MARGIN). There the path turns tangent to a
    level line of s and its slope grows without bound, which uniform cubics do not
    follow.

    On the edge (a margin below BINDING_MARGIN) every element with a node whose margin is
    below NEAR_EDGE_MARGIN is split EDGE_SPLIT-fold: on forbidden's variant, whose path
    leaves r = 5 nearly tangent to it, the costate of 100 uniform elements lies outside
    the band, that of 115 elements misses the goal by 6e-4 rad (the collocation's first
    mesh: 0.19). Near it, the elements about the node of least margin
    (:func:`about_the_least_margin`): on horseshoe 19, least margin 0.04, 100 uniform
    elements miss the goal by 6e-4 rad and this split by 1.5e-5 (one integration fewer);
    every element near the edge split had been 760 elements on a forbidden pair whose
    path runs near it for a third of its length, and one integration more."""
    margins = found.band_margins(problem)
    if np.min(margins) < BINDING_MARGIN:
        return _split(found.s, margins < NEAR_EDGE_MARGIN)
    return about_the_least_margin(problem, found) \
        if np.min(margins) < NEAR_EDGE_MARGIN else None


def about_the_least_margin(problem: Problem, found: RitzSolution) -> np.ndarray:
    """Nodes with the elements about ``found``'s node of least band margin and its two
    neighbours split EDGE_SPLIT-fold (the least node's own two elements alone: the
    horseshoe DEM pair's Ritz Newton did not converge in MAX_NEWTON iterations)."""
    k = int(np.argmin(found.band_margins(problem)))
    at = np.zeros(found.s.size, bool)
    at[max(k - 1, 0):k + 2] = True
    return _split(found.s, at)


def _split(s: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The nodes ``s`` with every element that has a node flagged in ``at`` split
    EDGE_SPLIT-fold."""
    split = at[:-1] | at[1:]
    pieces = [np.linspace(a, b, EDGE_SPLIT + 1)[:-1] if cut else [a]
              for a, b, cut in zip(s[:-1], s[1:], split, strict=True)]
    return np.r_[np.concatenate(pieces), s[-1]]
