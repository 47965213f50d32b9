"""Direct collocation of the same problem, solved with IPOPT.

Transcription (as CasADi's direct_collocation example): N intervals of s, on each a
Lagrange polynomial of degree d through the mesh state and d collocation points
(Legendre-Gauss by default, or Radau). Decision variables: the state q at mesh and
collocation points and the control p = dq/ds at collocation points. Constraints: the
defects h p_kj - sum_r C_rj q_kr = 0, continuity to the next mesh point, and the two
boundary conditions. Objective: the Gauss quadrature sum_kj B_j h L(s_kj, q_kj, p_kj) of
the same running cost the shooting integrates.

Costates: with IPOPT's Lagrangian f + lam_g' g, stationarity in p_kj gives
B_j h dL/dp + h lam_g = 0, so lambda_kj = lam_g[kj] / B_j (docs/method.md).

Quadrature tunnelling guard: after each solve the length of the continuous collocation
path is recomputed with a much finer Gauss rule per interval; intervals whose recomputed
length disagrees with the NLP's are split and the NLP is solved again (h-refinement), and
a disagreement that persists ends as converged = False. The reported length is the
recomputed one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.interpolate import CubicHermiteSpline

from . import ritz
from .certify import (
    PATH_MATCH,
    CertifiedPath,
    ChartCandidate,
    best,
    certify_chart,
    pruned,
    same_path,
)
from .errors import OptionError, deadline_of, fits, raise_if_interrupted
from .lattice import InformedStart, informed_start
from .problem import BINDING_MARGIN, Problem, batch
from .result import DirectStart, Extremal, PlanPath, PlanResult
from .terrain import mapped
from .transcription import (
    COARSE_QUADRATURE,
    IPOPT_SOLVED,
    DeadlineStop,
    LagrangeBasis,
    TranscriptionOptions,
    ipopt_solver,
    refinement_fits,
    solve_nlp,
    split_intervals,
)

#: Default bound on max |dH/du| at the collocation points. Looser than the shooting's:
#: IPOPT meets stationarity in the scaled NLP to its tolerance, and dividing the
#: multipliers by B_j h and multiplying by dp/du (large where the path climbs a wall
#: steeply) magnifies that residual.
COLLOCATION_DH_DU_TOL = 1e-6
#: The quadrature agreement the warm start's refinement ladder stops at
#: (:func:`direct_starts`): its costates only have to start Newton in the extremal's
#: basin. Refined to the collocation's own 1e-10, the ladder of one horseshoe DEM pair
#: reached 480 intervals and 681 IPOPT iterations in 19 s; on 200 random pairs of that DEM
#: the plans took 1.9x less time in all, with the same 180 converged.
COSTATE_START_QUADRATURE = 1e-6
#: The most IPOPT iterations of a warm start's solve (:func:`direct_starts`). Its solves
#: took at most 159 on 200 random pairs of the horseshoe DEM; on a random DEM two
#: windings that have no extremal had each run to IPOPT's 3000 (30 s).
WARM_START_ITERATIONS = 500


@dataclass(frozen=True)
class CollocationOptions(TranscriptionOptions):
    """The chart collocation's settings: the shared ones and its own three."""

    #: "uniform", or "steep": intervals denser where the terrain along the initial guess
    #: is steep.
    mesh: str = "uniform"
    #: The windings k solved (polar), as in the shooting.
    windings: tuple[int, ...] = (-1, 0, 1)
    #: Also start from the grid-graph shortest path (:mod:`planner.lattice`).
    informed: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mesh not in ("uniform", "steep"):
            raise OptionError(f"mesh must be 'uniform' or 'steep', got {self.mesh!r}")


class Transcription:
    """The collocation NLP of one formulation for N intervals, built once and solved for any
    start, goal, pole and mesh (all parameters of the NLP)."""

    def __init__(self, problem: Problem, intervals: int, options: CollocationOptions) -> None:
        self.formulation = problem.formulation
        self.N, self.d = intervals, options.degree
        self.basis = LagrangeBasis.build(options.degree, options.scheme)
        self.options = options
        self.solver, self.stop = self._build()

    def _build(self) -> tuple[ca.Function, DeadlineStop]:
        """The NLP in MX over whole-mesh matrices: L enters once, mapped over the N d
        collocation points, so the build does not grow with N (unrolled, it took 0.2 s at
        N = 100 and 0.75 s at N = 400 to build).

        Scaled to the unit interval: the slopes are dq/dt with t = (s - s0) / (s1 - s0) and
        the objective is the length over s1 - s0. In metres (a DEM: s ~ 5e4 m, dq/ds ~
        1e-5 rad/m) the Hessian in dq/ds reached 1e12 and IPOPT stopped on
        Search_Direction_Becomes_Too_Small within ten iterations."""
        N, d, b = self.N, self.d, self.basis
        Qm, Qc = ca.MX.sym("Qm", N + 1), ca.MX.sym("Qc", d, N)
        slopes = ca.MX.sym("slopes", d, N)                      # dq/dt
        par = ca.MX.sym("par", 6 + N)       # s0, s1, cp (2), q_start, q_goal, mesh fractions
        s0, s1, cp, q_start, q_goal, frac = par[0], par[1], par[2:4], par[4], par[5], par[6:]
        span = s1 - s0
        h = span * frac.T                                       # (1, N)
        left = s0 + span * ca.cumsum(ca.vertcat(0, frac[:-1])).T
        tau = ca.DM(b.tau[1:])                                  # (d, 1)
        s_c = ca.repmat(left, d, 1) + tau @ h                   # (d, N), like Qc and slopes
        points = N * d
        at_points = (ca.vec(s_c).T, ca.vec(Qc).T, ca.vec(slopes).T / span,
                     ca.repmat(cp, 1, points))
        L = mapped(self.formulation.running_cost, points)(*at_points)
        weights = ca.vec(ca.DM(b.B[1:]) @ frac.T).T             # (1, N d)
        J = ca.dot(weights, L)
        nodes = ca.vertcat(Qm[:-1].T, Qc)                       # (d + 1, N): q_k0 .. q_kd
        defects = ca.repmat(frac.T, d, 1) * slopes - ca.DM(b.C[:, 1:]).T @ nodes
        continuity = Qm[1:] - (ca.DM(b.at_one).T @ nodes).T
        g = ca.vertcat(ca.vec(defects), continuity, Qm[0] - q_start, Qm[N] - q_goal)
        x = ca.vertcat(Qm, ca.vec(Qc), ca.vec(slopes))
        o = self.options
        return ipopt_solver("collocation", {"x": x, "f": J, "g": g, "p": par}, tol=o.tol,
                            max_iter=o.max_iter, verbose=o.verbose,
                            derivatives=self._lagrangian_hessian(x, par, g, weights, at_points,
                                                                span))

    def _lagrangian_hessian(self, x, par, g, weights, at_points, span) -> dict:
        """The Lagrangian's Hessian, given to IPOPT: the constraints are linear, and J is
        the weighted sum of L at the collocation points, so it is the weighted 2 x 2
        blocks of L's second derivatives in (q, slope) per point, from the formulation's
        derivatives of L by automatic differentiation (its common subexpressions
        eliminated). CasADi's own, differentiating the mapped L twice, took 3.6 ms an
        evaluation at N = 100 against 1.2: 40 % of a warm plan on the horseshoe. (Its
        gradient of J, by reverse mode through the map, is cheaper than L's first and
        second derivatives together, and stays.)"""
        N, points = self.N, self.N * self.d
        _, _, _, L_qq, L_qp, L_pp = mapped(self.formulation.running_cost_derivatives,
                                           points)(*at_points)
        qc = N + 1 + np.arange(points)                          # Qc_i and slope_i in x
        slope = qc + points
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
        w = lam_f * weights
        # Upper triangle, by columns: (Qc_i, Qc_i); then (Qc_i, slope_i), (slope_i, slope_i).
        pattern = ca.Sparsity.triplet(x.numel(), x.numel(), np.r_[qc, np.c_[qc, slope].ravel()],
                                      np.r_[qc, np.c_[slope, slope].ravel()])
        hessian = ca.MX(pattern, ca.vertcat((w * L_qq).T, ca.vec(ca.vertcat(
            w * L_qp / span, w * L_pp / span**2))))
        return {"hess_lag": ca.Function("hess_lag", [x, par, lam_f, lam_g], [hessian])}

    def unpack(self, x: np.ndarray, span: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States at the mesh and collocation points, and dq/ds (from the NLP's dq/dt)."""
        N, d = self.N, self.d
        Qm = x[: N + 1]
        Qc = x[N + 1: N + 1 + N * d].reshape(N, d)          # vec is column-major: (d, N)
        slopes = x[N + 1 + N * d:].reshape(N, d) / span
        return Qm, Qc, slopes

    def pack(self, Qm: np.ndarray, Qc: np.ndarray, slopes: np.ndarray, span: float) -> np.ndarray:
        return np.r_[Qm, Qc.ravel(), slopes.ravel() * span]


@dataclass
class _Solution:
    """One solved NLP on one mesh, with its independent checks."""

    edges: np.ndarray      # mesh in s (N + 1)
    Qm: np.ndarray
    Qc: np.ndarray
    slopes: np.ndarray
    lam: np.ndarray        # (N, d) costates at collocation points
    objective: float
    dense_length: np.ndarray   # recomputed length per interval
    nlp_length: np.ndarray     # the NLP's quadrature per interval
    status: str
    success: bool
    iterations: int

    @property
    def length(self) -> float:
        """The length recomputed along the path."""
        return float(np.sum(self.dense_length))

    @property
    def quadrature_rel_error(self) -> float:
        """The NLP's quadrature of the length against the recomputed one, relative."""
        return abs(self.length - self.objective) / self.length

    def first_costate(self, basis: LagrangeBasis) -> float:
        """The costate at the first mesh point, from the first interval's polynomial."""
        return float(self.lam[0] @ _lagrange_weights(basis.tau[1:], 0.0))


def _ritz_message(found: ritz.RitzSolution) -> str:
    """What a Ritz start's message says it solved."""
    return f"Newton on {len(found.s) - 1} cubic elements, {found.iterations} iterations"


def _ritz_refusal(problem: Problem, found: ritz.RitzSolution, grid: InformedStart) -> str:
    """Why the Ritz solution starts no Newton ('' when it does): the collocation's own
    guards (:func:`direct_starts`) on its quadrature, the band and its length against
    the grid-graph path's."""
    unsound = found.unsound(COARSE_QUADRATURE)
    if unsound:
        return unsound
    if grid.shorter_than(found.length, COARSE_QUADRATURE):
        return "Ritz: longer than the grid-graph path"
    return found.binding(problem)


def _forward(problem: Problem, path: PlanPath) -> tuple[np.ndarray, np.ndarray]:
    """A reported path's samples (s, q) in increasing s."""
    return (path.s[::-1], path.state[::-1]) if problem.reversed else (path.s, path.state)


class _Collocator:
    """Solves one problem by collocation: caches transcriptions by N, refines meshes."""

    def __init__(self, problem: Problem, options: CollocationOptions,
                 deadline: float = float("inf"), iteration_limit: float = math.inf) -> None:
        self.problem = problem
        self.options = options
        self.iterations = 0
        self.deadline = deadline
        #: IPOPT iterations a solve may take, below options.max_iter (the NLPs are shared
        #: with the collocation method, so it is the iteration callback's).
        self.iteration_limit = iteration_limit
        #: Seconds the last NLP solve took: a start or a refinement begins only when that
        #: fits before the deadline (an IPOPT solve's start-up cannot be stopped).
        self.last_solve_s = 0.0
        #: Whether the time limit stopped anything.
        self.time_limit_reached = False

    @property
    def out_of_time(self) -> bool:
        return time.perf_counter() > self.deadline

    def nlp(self, intervals: int) -> Transcription:
        """The NLP for ``intervals``, built once per formulation and solver settings (start,
        goal, pole and mesh are its parameters)."""
        o = self.options
        key = (intervals, o.degree, o.scheme, o.tol, o.max_iter, o.verbose)
        form = self.problem.formulation
        return form.terrain.cached(("collocation", form.chart.name, *key),
                                   lambda: Transcription(self.problem, intervals, o))

    def initial_mesh(self, turn: float) -> np.ndarray:
        (s0, q0), (s1, _) = self.problem.forward
        N = self.options.intervals
        if self.options.mesh == "uniform":
            return np.linspace(s0, s1, N + 1)
        # Density 1 + |grad f| along the straight chart line, equidistributed.
        s = np.linspace(s0, s1, 20 * N + 1)
        x, y = self.problem.chart.to_world(s, q0 + turn * (s - s0) / (s1 - s0))
        slope = np.linalg.norm(self.problem.formulation.terrain.gradient(x, y), axis=-1)
        density = 1 + slope / max(np.mean(slope), 1e-12)
        cum = np.r_[0, np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(s))]
        return np.interp(np.linspace(0, cum[-1], N + 1), cum, s)

    def solve(self, edges: np.ndarray, guess: tuple[np.ndarray, np.ndarray, np.ndarray],
              q_goal: float) -> _Solution:
        nlp = self.nlp(len(edges) - 1)
        (s0, q0), (s1, _) = self.problem.forward
        span = s1 - s0
        frac = np.diff(edges) / span
        par = np.r_[s0, s1, self.problem.chart.params, q0, q_goal, frac]
        nlp.stop.limit(self.deadline, self.iteration_limit)
        began = time.perf_counter()
        out, stats = solve_nlp(nlp.solver, nlp.pack(*guess, span), p=par, lbg=0, ubg=0)
        raise_if_interrupted()
        if nlp.stop.iterations_reached:
            stats["return_status"] = f"stopped at the iteration limit {self.iteration_limit}"
        self.last_solve_s = time.perf_counter() - began
        self.iterations += int(stats.get("iter_count", 0))
        x = np.asarray(out["x"]).ravel()
        lam_g = np.asarray(out["lam_g"]).ravel()
        Qm, Qc, slopes = nlp.unpack(x, span)
        N, d, b = nlp.N, nlp.d, nlp.basis
        # The scaled objective (length / span) scales the multipliers by 1 / span.
        lam = lam_g[: N * d].reshape(N, d) * span / b.B[1:]
        if self.out_of_time:                  # not certified: no time spent on its lengths
            nlp_length = dense = np.full(N, np.nan)
        else:
            nlp_length, dense = self._lengths(edges, Qm, Qc, slopes, b)
        return _Solution(edges, Qm, Qc, slopes, lam, float(out["f"]) * span, dense, nlp_length,
                         str(stats.get("return_status", "unknown")),
                         bool(stats.get("success", False)), int(stats.get("iter_count", 0)))

    def _lengths(self, edges, Qm, Qc, slopes, b: LagrangeBasis) -> tuple[np.ndarray, np.ndarray]:
        """Per interval: the NLP's quadrature of L, and L integrated along the interpolating
        polynomial with a 24-point Gauss rule (its own slope, not the NLP's p)."""
        form, cp = self.problem.formulation, self.problem.chart.params
        N, h = len(edges) - 1, np.diff(edges)
        s_c = edges[:-1, None] + h[:, None] * b.tau[None, 1:]
        L_c = batch(form.running_cost, s=s_c.ravel(), q=Qc.ravel(), p=slopes.ravel(), cp=cp)["L"]
        nlp_length = (L_c.reshape(N, -1) * b.B[1:]).sum(axis=1) * h
        s, q, p, weights = b.gauss_points(edges, np.column_stack([Qm[:-1], Qc]))
        L = batch(form.running_cost, s=s.ravel(), q=q.ravel(), p=p.ravel(), cp=cp)["L"]
        return nlp_length, (L.reshape(N, -1) * weights).sum(axis=1)

    def refine(self, sol: _Solution) -> tuple[np.ndarray, tuple] | None:
        """Split the intervals whose lengths disagree; None when none do, or when the
        solution lies on the band edge (the chart's restriction binds there: refining only
        makes IPOPT crawl along the edge, 1756 iterations at the fifth refinement of
        forbidden's straight start, and certification reports the binding anyway; where
        the solution tunnels, beyond COARSE_QUADRATURE, it says that instead,
        :func:`_certified`)."""
        if self.binds(sol):
            return None
        new_edges = split_intervals(sol.edges, sol.dense_length, sol.nlp_length,
                                    self.options.quadrature_tol, self.options.degree)
        if new_edges is None:
            return None
        return new_edges, self.interpolate(sol, new_edges)

    def next_mesh(self, sol: _Solution, refinements: int) -> tuple[np.ndarray, tuple] | None:
        """The refinement ladder's next mesh and guess after ``sol``, its ``refinements``-th
        solve; None when the ladder ends: after max_refinements, when nothing needs
        refining (:meth:`refine`), or when the next solve would not end before the
        deadline (``time_limit_reached`` is then set)."""
        if refinements >= self.options.max_refinements:
            return None
        refined = self.refine(sol)
        if refined is None:
            return None
        if not refinement_fits(self.deadline, self.last_solve_s, len(sol.edges) - 1,
                               len(refined[0]) - 1):
            self.time_limit_reached = True
            return None
        return refined

    def refined_on(self, sol: _Solution, q_goal: float) -> tuple[_Solution, int]:
        """``sol`` solved again on each next mesh of the ladder (:meth:`next_mesh`) while
        IPOPT solves it, up to max_refinements: the last solution and its refinements."""
        refinements = 0
        while sol.success and (refined := self.next_mesh(sol, refinements)) is not None:
            refinements += 1
            sol = self.solve(refined[0], refined[1], q_goal)
        return sol, refinements

    def band_margin(self, sol: _Solution) -> tuple[float, float]:
        """The least band margin 1 - lambda^2 / A over the collocation points, and the s
        where it is."""
        h = np.diff(sol.edges)
        s_c = sol.edges[:-1, None] + h[:, None] * self.nlp(len(h)).basis.tau[None, 1:]
        margin = batch(self.problem.formulation.band_margin, s=s_c.ravel(), q=sol.Qc.ravel(),
                       lam=sol.lam.ravel(), cp=self.problem.chart.params)["margin"]
        k = int(np.argmin(margin))
        return float(margin[k]), float(s_c.ravel()[k])

    def binds(self, sol: _Solution) -> bool:
        """True when the band margin falls below BINDING_MARGIN at a collocation point."""
        return self.band_margin(sol)[0] < BINDING_MARGIN

    def binding(self, sol: _Solution) -> str:
        """Where the chart's restriction binds (the band margin below BINDING_MARGIN at a
        collocation point), or ''."""
        margin, where = self.band_margin(sol)
        label = self.problem.chart.s_label
        return (f"the {label}-monotone restriction binds at {label} = {where:.6g} (band "
                f"margin {margin:.1e})") if margin < BINDING_MARGIN else ""

    def interpolate(self, sol: _Solution, edges: np.ndarray) -> tuple:
        """Initial guess on a new mesh from the polynomials of a solution."""
        b = self.nlp(len(sol.edges) - 1).basis
        h_new = np.diff(edges)
        pts = np.r_[edges[:-1, None] + h_new[:, None] * b.tau[None, :]].ravel()
        q, p = _evaluate(sol, b, pts)
        q = q.reshape(len(edges) - 1, -1)
        p = p.reshape(len(edges) - 1, -1)
        Qm = np.r_[q[:, 0], sol.Qm[-1]]
        return Qm, q[:, 1:], p[:, 1:]


def _evaluate(sol: _Solution, b: LagrangeBasis, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q(s) and dq/ds(s) of the piecewise polynomial of a solution."""
    return b.evaluate(sol.edges, np.column_stack([sol.Qm[:-1], sol.Qc]), s)


def _straight_guess(problem: Problem, edges: np.ndarray, b: LagrangeBasis, turn: float) -> tuple:
    (s0, q0), (s1, _) = problem.forward
    slope = turn / (s1 - s0)
    h = np.diff(edges)
    s_c = edges[:-1, None] + h[:, None] * b.tau[None, 1:]
    Qm = q0 + slope * (edges - s0)
    return Qm, q0 + slope * (s_c - s0), np.full_like(s_c, slope)


def _candidate(problem: Problem, sol: _Solution, b: LagrangeBasis, turn: float,
               source: str) -> ChartCandidate:
    """Mesh and collocation points in increasing s; costates at mesh points from the degree
    d - 1 polynomial through each interval's collocation costates; the control (and so
    dH/du) only at collocation points."""
    form, cp = problem.formulation, problem.chart.params
    N, d = sol.Qc.shape
    h = np.diff(sol.edges)
    def per_interval(mesh: np.ndarray, colloc: np.ndarray) -> np.ndarray:
        # Each interval's mesh point, then its collocation points; the last mesh point.
        return np.r_[np.column_stack([mesh[:-1], colloc]).ravel(), mesh[-1]]

    s = per_interval(sol.edges, sol.edges[:-1, None] + h[:, None] * b.tau[None, 1:])
    q = per_interval(sol.Qm, sol.Qc)
    is_colloc = per_interval(np.zeros(N + 1, bool), np.ones((N, d), bool)).astype(bool)
    lam_mesh = np.r_[sol.lam @ _lagrange_weights(b.tau[1:], 0.0),
                     sol.lam[-1] @ _lagrange_weights(b.tau[1:], 1.0)]
    lam = per_interval(lam_mesh, sol.lam)
    _, slope = _evaluate(sol, b, s)
    slope[is_colloc] = sol.slopes.ravel()
    # From the left, a mesh point has the slope of the previous interval's polynomial.
    coef = np.column_stack([sol.Qm[:-1], sol.Qc])
    ends = (b.derivatives(np.array([1.0])) @ coef.T).ravel() / h
    slope_left = slope.copy()
    mesh = np.nonzero(~is_colloc)[0]
    slope_left[mesh[1:]] = ends
    world = batch(form.world_point, s=s, q=q, p=slope, cp=cp)
    along = np.r_[0, np.cumsum(np.sqrt(np.diff(world["x"]) ** 2 + np.diff(world["y"]) ** 2
                                       + np.diff(world["z"]) ** 2))]
    if problem.reversed:
        along = along[-1] - along
    miss = abs(sol.Qm[-1] - (problem.forward[0][1] + turn))
    return ChartCandidate(turn, s, q, slope, lam, sol.length, miss,
                          source, control=is_colloc, p_left=slope_left,
                          extra={"collocation_point": is_colloc.astype(float),
                                 "polyline_length": along})


def _lagrange_weights(nodes: np.ndarray, at: float) -> np.ndarray:
    """The weights w with values @ w the interpolating polynomial through (nodes, values)
    evaluated at ``at`` (the Lagrange basis there)."""
    return np.array([np.prod([(at - m) / (n - m) for m in nodes if m != n]) for n in nodes])


def direct_starts(problem: Problem, turn: float, informed: InformedStart | None,
                  time_limit: float | None) -> Iterator[DirectStart | CertifiedPath]:
    """Shooting's warm starts from direct solutions of the one winding ``turn``
    (``shoot(problem, direct=direct_starts)``, as :func:`planner.plan` calls it), from
    ``informed``'s whole grid-graph path when it is given, else from the straight chart
    line: lazily, the Ritz solution's costate and then that of each mesh of the
    collocation's refinement ladder, which the shooting asks for only while Newton fails
    from the last one. The first collocation start's message also says why there was no
    Ritz start, or that Newton failed from it.

    From a grid-graph path the first start is the Ritz method's (:func:`planner.ritz.solve`
    on RITZ_ELEMENTS cubic elements, refined on a B-spline's knot lines and at the band
    edge: a fifth to a half of IPOPT's time on the collocation's first mesh, with a
    costate as close, and its d q_last / d lambda0 for Newton's Jacobian), unless it fails
    the guards below (then the ladder starts at once).

    The ladder is the collocation's (:func:`collocate`: 100 uniform intervals first,
    intervals split where the quadrature disagrees), stopped at COSTATE_START_QUADRATURE,
    from the Ritz solution where that started Newton (which failed from it), else from
    the grid-graph path or the straight line. A
    mesh's costate is given when IPOPT solved the NLP (IPOPT_SOLVED) and the NLP's
    quadrature agrees with the recomputed length to COARSE_QUADRATURE (a looser one means
    a path tunnelling through terrain its mesh does not resolve: the next mesh is solved
    instead). The ladder ends, with a start of no costate that says why, when IPOPT
    fails (or takes more than WARM_START_ITERATIONS), when the chart's restriction binds
    (a costate on the band edge starts no Newton; on a mesh that tunnels, beyond
    COARSE_QUADRATURE, the binding is ``resolved=False``: over a ridge of width 0.06 a
    refinement's costate touched the edge on a mesh 8 % off, where the shortest path is
    r-monotone), when a path from the grid-graph path is longer than it by more than
    COARSE_QUADRATURE (the NLP has found another extremal, which the grid graph beats: on
    one horseshoe DEM pair, 72.25 against 23.89, four meshes in 6.5 s; the shooting from
    the grid path's slope found the 23.24 extremal), when the ladder is done (the
    quadrature agrees, or after max_refinements) and when the next solve would not fit
    the time left.

    Where Newton failed from the last costate of a ladder from the grid-graph path, on a
    mesh that resolves the path, the ladder's solution is refined on to the collocation's
    own quadrature tolerance and yielded certified (a CertifiedPath, :func:`_answer`),
    before the last start: IPOPT found the extremal of the grid graph's route, but
    shooting cannot follow it (on a random DEM, three paths nearly tangent to a circle
    about the pole, where every integration from near their costate left the band; the
    shooting had failed after 18 to 66 s, most of them IPOPT's on windings that the
    certified path now prunes). Not from the straight line: on another pair of that DEM
    its solution, certified, was 2.5 % longer than the geodesic formulation's path, which
    reverses r near the start, and the grid graph's route has the better claim to be the
    shortest.
    """
    options = CollocationOptions(quadrature_tol=COSTATE_START_QUADRATURE)
    job = _Collocator(problem, options, deadline_of(time_limit), WARM_START_ITERATIONS)
    (_, q0), _ = problem.forward
    grid = informed if informed is not None and informed.usable else None
    refused = ritz_binding = ""
    if grid is not None:
        found = ritz.solve(problem, q0 + turn, grid.s, grid.q, refine=True, test_edge=False,
                           deadline=job.deadline)
        refusal = _ritz_refusal(problem, found, grid)
        suspect = ritz.edge_suspect(problem, found)
        if suspect and refusal:
            found = ritz.toward_the_edge(problem, q0 + turn, found, deadline=job.deadline)
            refusal = _ritz_refusal(problem, found, grid)
        elif suspect:
            # Near the band edge the chord goes first, and the test for an optimum on the
            # edge (ritz.toward_the_edge) only where it fails: on 14 of the 61 regression
            # runs the margin was suspect and the optimum interior, and the test had cost
            # 9.5 ms of horseshoe 19's 55.
            yield DirectStart("ritz", found.lambda0, _ritz_message(found), found.end_slope,
                              chord_only=True)
            tested = ritz.toward_the_edge(problem, q0 + turn, found, deadline=job.deadline)
            if tested is found:         # interior: Newton on the sensitivities from it
                yield DirectStart("ritz", found.lambda0, _ritz_message(found))
            found = tested
            refusal = _ritz_refusal(problem, found, grid)
        refused = f"no Ritz start ({refusal})" if refusal else ""
        # Only a margin seen falling to the edge as the elements were split: one below
        # BINDING_MARGIN alone may be the elements' (forbidden's variant; on one horseshoe
        # DEM pair the shooting from the grid path's slope then converged).
        if refusal and found.to_the_edge:
            ritz_binding = found.binding(problem)
        if not refused and not suspect:
            yield DirectStart("ritz", found.lambda0, _ritz_message(found), found.end_slope)
        if not refusal:
            refused = "Newton failed from the Ritz start"

    def ended(why: str) -> DirectStart:
        """The ladder's last start, of no costate: binding when the Ritz solution's margin
        fell to the band edge as its elements were split (``to_the_edge``) and the
        collocation gave no costate either (on one horseshoe pair its path went to another
        extremal, 36.8 against the grid path's 27.2)."""
        if ritz_binding:
            return DirectStart("collocation", None, f"{ritz_binding} (the Ritz solution); "
                               f"{why}", binding=True)
        return DirectStart("collocation", None, why)
    edges = job.initial_mesh(turn)
    b = job.nlp(len(edges) - 1).basis
    if grid is None:
        guess = _straight_guess(problem, edges, b, turn)
    elif not refusal:
        # From the Ritz solution, which Newton from its costate could not follow: on a
        # random DEM pair, where every integration from near it failed, IPOPT from the
        # grid-graph path had reached another extremal of the winding, 0.97 % longer than
        # the Ritz solution, and its path was the certified answer.
        guess = _guess_from_cubic(CubicHermiteSpline(found.s, found.q, found.slope),
                                  edges, b)
    else:
        guess = _guess_from_samples(grid.s, grid.q, edges, b)
    refinements = 0
    while True:
        sol = job.solve(edges, guess, q0 + turn)
        if sol.status not in IPOPT_SOLVED:
            yield ended(f"IPOPT: {sol.status}")
            return
        total, quadrature = sol.length, sol.quadrature_rel_error
        binding = job.binding(sol)
        if binding:
            resolved = quadrature <= COARSE_QUADRATURE
            yield DirectStart("collocation", None, binding if resolved else (
                f"{binding} on {len(edges) - 1} intervals whose quadrature disagrees with "
                f"the recomputed length by {quadrature:.1e} (unresolved)"), binding=True,
                resolved=resolved)
            return
        if grid is not None and grid.shorter_than(total, COARSE_QUADRATURE):
            yield ended(
                f"its path on {len(edges) - 1} intervals ({total:.9g}) is longer than the "
                f"grid-graph path it started from ({grid.length:.9g}): another extremal")
            return
        if quadrature <= COARSE_QUADRATURE:
            yield DirectStart("collocation", sol.first_costate(b), "; ".join(filter(None, (
                f"IPOPT {sol.status} on {len(edges) - 1} intervals", refused))))
            refused = ritz_binding = ""
        refined = job.next_mesh(sol, refinements)
        if refined is None:
            if grid is not None and quadrature <= COARSE_QUADRATURE and \
                    not job.time_limit_reached:
                yield _answer(problem, job, turn, sol, refinements, grid.length)
            yield ended(
                f"no further mesh after {len(edges) - 1} intervals"
                if quadrature <= COARSE_QUADRATURE else
                f"the NLP's quadrature disagrees with the recomputed length by "
                f"{quadrature:.1e} relative on {len(edges) - 1} intervals (quadrature "
                f"tunnelling)")
            return
        refinements += 1
        edges, guess = refined
        b = job.nlp(len(edges) - 1).basis


def _answer(problem: Problem, ladder: _Collocator, turn: float, sol: _Solution,
            refinements: int, grid_length: float | None) -> CertifiedPath:
    """The warm-start ladder's solution ``sol`` (after ``refinements``) refined on as
    :func:`collocate` refines, to the default CollocationOptions' quadrature tolerance,
    up to max_refinements more times (within the ladder's own, on a random DEM with
    intractable discs, the total had stopped at 2.2e-10 where the collocation method
    reaches 3.2e-11), and certified as :func:`collocate` certifies."""
    job = _Collocator(problem, CollocationOptions(), ladder.deadline)
    (_, q0), _ = problem.forward
    sol, more = job.refined_on(sol, q0 + turn)
    return _certified(problem, job, turn, "collocation", sol, refinements + more,
                      COLLOCATION_DH_DU_TOL, grid_length).certified


def collocate(problem: Problem, options: CollocationOptions | None = None, *,
              guess: PlanPath | None = None, turns: list[float] | None = None,
              dH_du_tol: float = COLLOCATION_DH_DU_TOL,
              informed: InformedStart | None = None, grid_guess: bool = False,
              time_limit: float | None = None) -> PlanResult:
    """Solve ``problem`` by direct collocation with IPOPT.

    Parameters
    ----------
    problem : Problem
    options : CollocationOptions
    guess : PlanPath, optional
        An initial path (for example a shooting result); without it the straight chart
        line of each winding is the initial guess, and (with ``options.informed``) the
        grid-graph shortest path too.
    turns : list of float, optional
        The changes of state to solve for, instead of the windings of ``options``; from
        the straight line, or from ``informed``'s grid-graph path with ``grid_guess``.
    dH_du_tol : float
        Bound on max |dH/du| at the collocation points for converged = True.
    informed : InformedStart, optional
        The grid-graph start; computed when None and needed.
    time_limit : float, optional
        Seconds; past it IPOPT is stopped at its next iteration and no further solve
        starts (converged = False with the reason unless a solution was certified).

    Returns
    -------
    PlanResult
        ``method`` "collocation", ``mode`` the scheme, ``iterations`` the IPOPT iterations
        of every solve, ``info`` with ``intervals``, ``degree`` and the quadrature check.
        Every solution is certified (:mod:`planner.certify`); the shortest certified one
        is returned, once the grid start's winding is held against the basins of the
        straight chart line and the lattice's other routes (:func:`_against_the_basins`,
        ``info["straight_line"]`` and ``info["grid_routes"]``).
    """
    options = options or CollocationOptions()
    job = _Collocator(problem, options, deadline_of(time_limit))
    t_start = time.perf_counter()
    starts: list[tuple[float, str, tuple[np.ndarray, np.ndarray] | None]] = []
    if guess is not None:
        s, q = _forward(problem, guess)
        starts.append((float(q[-1] - q[0]), "guess", (s, q)))
    elif turns is not None and grid_guess and informed is not None and informed.usable:
        starts += [(turn, "grid", (informed.s, informed.q)) for turn in turns]
    elif turns is not None:
        starts += [(turn, "straight", None) for turn in turns]
    else:
        if options.informed and informed is None:
            informed = informed_start(problem)
        if informed is not None and informed.lattice is not None and informed.reversal:
            return _stopped(problem, options, informed, time.perf_counter() - t_start)
        if informed is not None and informed.usable:
            turn = problem.snapped_turn(informed.turn)
            starts.append((turn, "grid", (informed.s, informed.q)))
        starts += [(turn, "straight", None) for turn in problem.turns(options.windings)]
    grid = None if informed is None else informed.length
    solved: list[_Solved] = []
    bounded: list[Extremal] = []
    (_, q0), _ = problem.forward
    for turn, source, shape in starts:
        late = not fits(job.deadline, job.last_solve_s)
        job.time_limit_reached |= late
        why = "not solved: the time limit was reached" if late else \
            pruned(problem, turn, [c.certified for c in solved], grid)
        if why:
            bounded.append(Extremal(turn, float("nan"), float("nan"), False, why,
                                    start_source=source if late else "bound"))
            continue
        edges = job.initial_mesh(turn)
        b = job.nlp(len(edges) - 1).basis
        start = _straight_guess(problem, edges, b, turn) if shape is None else \
            _guess_from_samples(*shape, edges, b)
        sol = job.solve(edges, start, q0 + turn)
        known = _known_path(problem, job, sol, turn, solved)
        if known:
            bounded.append(Extremal(turn, float("nan"), float("nan"), False, known,
                                    start_source=source))
            continue
        sol, refinements = job.refined_on(sol, q0 + turn)
        solved.append(_certified(problem, job, turn, source, sol, refinements, dH_du_tol,
                                 grid))
        if source == "grid":        # before the other windings, which it may prune
            _along_the_grid_route(problem, job, solved, dH_du_tol, informed)
    basins = _against_the_basins(problem, job, solved, dH_du_tol, grid, informed)
    result = _assemble(problem, job, solved, bounded, time.perf_counter() - t_start, options)
    if basins is not None:
        result.info.update(basins.outcome.info(ritz.UNCERTIFIED if basins.uncertified
                                               else ""))
        if basins.uncertified and result.converged:
            ritz.shorter_path_exists(result, basins.outcome)
    return result


@dataclass(frozen=True)
class _Basins:
    """What the basins of the straight chart line and the lattice's other routes came to
    (:func:`_against_the_basins`), and whether the shorter path among them has a solution
    that was not certified."""

    outcome: ritz.Basin
    uncertified: bool = False


def _against_the_basins(problem: Problem, job: _Collocator, solved: list[_Solved],
                        dH_du_tol: float, grid_length: float | None,
                        informed: InformedStart | None) -> _Basins | None:
    """The shortest certified solution of the grid start's winding held against the basins
    of the straight chart line and of the lattice's other routes
    (:func:`planner.ritz.shorter_basin`), as fast shooting holds its extremal:
    where one is a shorter path, its cubic starts one more solve of that winding,
    refined and certified as the others (``start_source`` "straight basin" or "route
    basin"). None where the grid start (or its Ritz solution's, :func:`_along_the_grid_route`)
    has no certified solution. IPOPT from the
    straight line itself need
    not reach the basin that Newton on the Ritz elements reaches from it: on a random DEM
    pair the collocation had certified 34.096 from both starts, where the basin's
    extremal is 33.683."""
    grid = [c.certified for c in solved
            if c.certified.ok and c.certified.candidate.start_source in ("grid", "ritz")]
    if not grid or not fits(job.deadline, job.last_solve_s):
        return None
    turn = grid[0].candidate.turn
    rival = min((c.certified for c in solved
                 if c.certified.ok and c.certified.candidate.turn == turn),
                key=lambda c: c.length)
    found = ritz.shorter_basin(problem, turn, rival.length, rival.path,
                               None if informed is None else informed.lattice, job.deadline)
    basin = found.solution
    if basin is None or not fits(job.deadline, job.last_solve_s):
        return _Basins(found)
    solved.append(_from_cubic(problem, job, turn, basin, found.source, dH_du_tol,
                              grid_length))
    return _Basins(found, not solved[-1].certified.ok)


def _from_cubic(problem: Problem, job: _Collocator, turn: float, cubic: ritz.RitzSolution,
                source: str, dH_du_tol: float, grid_length: float | None) -> _Solved:
    """The winding ``turn`` solved from a Ritz solution's cubic on the initial mesh, refined
    and certified as every start."""
    (_, q0), _ = problem.forward
    edges = job.initial_mesh(turn)
    guess = _guess_from_cubic(CubicHermiteSpline(cubic.s, cubic.q, cubic.slope), edges,
                              job.nlp(len(edges) - 1).basis)
    sol, refinements = job.refined_on(job.solve(edges, guess, q0 + turn), q0 + turn)
    return _certified(problem, job, turn, source, sol, refinements, dH_du_tol, grid_length)


def _along_the_grid_route(problem: Problem, job: _Collocator, solved: list[_Solved],
                          dH_du_tol: float, informed: InformedStart | None) -> None:
    """Where no certified solution of the grid-graph path's winding is as short as that
    path (IPOPT from its corners failed, or found another extremal of the winding: a
    shorter path exists), the winding solved again from the grid path's Ritz solution
    (:func:`planner.ritz.solve`, as fast shooting's first direct start; ``start_source``
    "ritz"), which follows its route. On a random DEM pair IPOPT from the grid path had
    reached 58.379 against the grid path's 54.940, and the lattice's other route then led
    to a certified 53.182, where the grid route's extremal, which fast shooting
    certifies, is 53.012; on another, IPOPT from the grid path had left the domain, and
    the straight starts of the other windings, which the extremal of the grid route
    prunes, took 40 s."""
    if informed is None or not informed.usable or not fits(job.deadline, job.last_solve_s):
        return
    turn = problem.snapped_turn(informed.turn)
    if any(c.certified.ok and c.certified.candidate.turn == turn
           and not c.certified.certificate.longer_than_grid for c in solved):
        return
    (_, q0), _ = problem.forward
    found = ritz.solve(problem, q0 + turn, informed.s, informed.q, refine=True,
                       deadline=job.deadline)
    if found.converged and not found.unsound(COARSE_QUADRATURE) and \
            not found.binding(problem):
        solved.append(_from_cubic(problem, job, turn, found, "ritz", dH_du_tol,
                                  informed.length))


def _known_path(problem: Problem, job: _Collocator, sol: _Solution, turn: float,
                solved: list[_Solved]) -> str:
    """Why a start's first solve need not be refined and certified, or "": it lies on a
    path of the same turn that an earlier start already certified (the grid-graph and
    straight-line starts of one winding often reach the same extremal; refining and
    certifying it twice cost a third of a collocation on the horseshoe)."""
    if not sol.success:
        return ""
    b = job.nlp(len(sol.edges) - 1).basis
    s = np.linspace(sol.edges[0], sol.edges[-1], 4 * len(sol.edges))
    q, _ = _evaluate(sol, b, s)
    for earlier in solved:
        c = earlier.certified
        if c.ok and c.candidate.turn == turn and same_path(problem, s, q, c.path):
            return (f"not refined: its first solve lies within {PATH_MATCH:g} of the path "
                    f"the {c.candidate.start_source} start certified")
    return ""


def _stopped(problem: Problem, options: CollocationOptions, informed: InformedStart,
             elapsed: float) -> PlanResult:
    """The result when the grid-graph path shows that the chart cannot represent the
    shortest path."""
    return PlanResult("collocation", problem.chart.name, options.scheme, False,
                      problem.cannot_represent(informed.reversal), solve_time_s=elapsed,
                      info={"restriction_binding": True, "grid_length": informed.length})


def _guess_from_samples(s: np.ndarray, q: np.ndarray, edges: np.ndarray, b: LagrangeBasis) -> tuple:
    """The initial guess on a mesh from samples q(s) in increasing s."""
    s_c = _collocation_points(edges, b)
    slope = np.gradient(q, s)
    return np.interp(edges, s, q), np.interp(s_c, s, q), np.interp(s_c, s, slope)


def _guess_from_cubic(cubic: CubicHermiteSpline, edges: np.ndarray, b: LagrangeBasis) -> tuple:
    """The initial guess on a mesh from a cubic q(s) (a Ritz solution's)."""
    s_c = _collocation_points(edges, b)
    return cubic(edges), cubic(s_c), cubic(s_c, 1)


def _collocation_points(edges: np.ndarray, b: LagrangeBasis) -> np.ndarray:
    """s at each interval's collocation points (intervals by rows)."""
    return edges[:-1, None] + np.diff(edges)[:, None] * b.tau[None, 1:]


@dataclass
class _Solved:
    """One start's final NLP solution, its certificate and how it was reached."""

    certified: CertifiedPath
    solution: _Solution
    quadrature_rel_error: float
    refinements: int


def _certified(problem: Problem, job: _Collocator, turn: float, source: str, sol: _Solution,
               refinements: int, dH_du_tol: float, grid_length: float | None) -> _Solved:
    """A solution certified (:mod:`planner.certify`), the quadrature check first."""
    cand = _candidate(problem, sol, job.nlp(len(sol.edges) - 1).basis, turn, source)
    quad_err = sol.quadrature_rel_error
    failure = ""
    if quad_err > job.options.quadrature_tol:
        failure = (f"the NLP's quadrature disagrees with the recomputed path length by "
                   f"{quad_err:.2e} relative after {refinements} refinements "
                   f"(quadrature tunnelling)")
    checked = certify_chart(problem, cand, miss_tol=1e-9 * max(1.0, abs(turn)),
                            dH_du_tol=dH_du_tol, grid_length=grid_length, first_order=failure,
                            solver_failure="" if sol.success else f"IPOPT: {sol.status}",
                            deadline=job.deadline, resolved=quad_err <= COARSE_QUADRATURE)
    if checked.ok:
        checked.certificate.message = (f"converged: IPOPT {sol.status}, quadrature check "
                                       f"{quad_err:.1e}, " + checked.certificate.message
                                       .removeprefix("converged: "))
    return _Solved(checked, sol, quad_err, refinements)


def _assemble(problem: Problem, job: _Collocator, solved: list[_Solved],
              bounded: list[Extremal], elapsed: float,
              options: CollocationOptions) -> PlanResult:
    """The shortest certified solution; every start reported, pruned ones included."""
    limit = {"time_limit_reached": True} if job.out_of_time or job.time_limit_reached else {}
    if not solved:       # out of time, or every start pruned (by the grid-graph path)
        return PlanResult("collocation", problem.chart.name, options.scheme, False,
                          "time limit reached before any start was solved" if limit else
                          "no extremal found: " + "; ".join(e.message for e in bounded),
                          iterations=job.iterations, solve_time_s=elapsed, extremals=bounded,
                          info=dict(limit))
    chosen = best([c.certified for c in solved])
    record = next(c for c in solved if c.certified is chosen)
    sol, cert, cand = record.solution, chosen.certificate, chosen.candidate
    converged, message = cert.as_answer()
    if not converged and limit:
        message = f"time limit reached: {message}"
    return PlanResult(
        "collocation", problem.chart.name, options.scheme, converged, message,
        length=cand.length if converged else float("nan"),
        lambda0=float(chosen.path.costate[0]), max_abs_dH_du=chosen.max_abs_dH_du,
        terminal_miss=cand.terminal_miss, iterations=job.iterations, integrations=0,
        solve_time_s=elapsed,
        extremals=[c.certified.extremal() for c in solved] + bounded, path=chosen.path,
        info={"intervals": len(sol.edges) - 1, "degree": options.degree, "turn": cand.turn,
              "nlp_objective": sol.objective,
              "quadrature_rel_error": record.quadrature_rel_error,
              "refinements": record.refinements, "ipopt_status": sol.status,
              "start_source": cand.start_source, "candidate_length": cand.length,
              **cert.checks(), **limit})
