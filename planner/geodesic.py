"""The unconstrained geodesic (beyond the paper): no coordinate has to be monotone.

The path is (x(tau), y(tau)), tau in [0, 1], on the surface z = f(x, y) with metric
g = I + grad f grad f^T.

* Direct: collocation of x' = u (Legendre-Gauss, as planner.collocation) with the
  constant-speed condition u^T g u = L^2 at every collocation point, minimising L; the
  length is recomputed along the interpolating polynomials afterwards.
* Indirect: geodesic shooting. In 3D arc length the geodesic equation of a graph surface
  is x'' = -grad f (x'^T H x') / (1 + |grad f|^2); the unknowns are the initial heading
  phi and the length L, solved by Newton with the integrator's exact sensitivities.

Both return PlanResult with ``formulation`` "geodesic"; ``s`` is the arc length, and
``state``/``costate``/``dH_du`` (of the chart formulations) are NaN.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.interpolate import CubicHermiteSpline

from . import ritz
from .certify import (
    LENGTH_TIE,
    MISS_LENGTH_TOL,
    Certificate,
    WorldCurve,
    certify,
    miss_length_error,
)
from .charts import auto_pole, make_chart
from .errors import DomainError, deadline_of, fits, raise_if_interrupted
from .integrator import (
    MAX_OUTPUT_POINTS,
    SAMPLES_PER_FEATURE,
    STALL_ITERATIONS,
    STALL_RATIO,
    IntegratorOptions,
    denser_output,
    integrated,
)
from .lattice import INFORMED_RESOLUTION, LatticePath, resolving_path
from .problem import Formulation, Problem
from .result import PlanPath, PlanResult
from .terrain import Point, Terrain, at_points, evaluate, mapped
from .transcription import (
    COARSE_QUADRATURE,
    LagrangeBasis,
    TranscriptionOptions,
    ipopt_solver,
    refinement_fits,
    solve_nlp,
    split_intervals,
)


@dataclass(frozen=True)
class GeodesicOptions(TranscriptionOptions):
    """The geodesic collocation's settings: the shared ones only (it has no chart, so no
    windings, and starts from the grid-graph path always). Any
    :class:`~planner.transcription.TranscriptionOptions` (a ``CollocationOptions`` too) is
    read for those."""


def _surface(terrain: Terrain):
    """Symbols x, y, the terrain's open surface there (:meth:`Terrain.surface`), and its
    gradient and Hessian, open."""
    x, y = terrain.symbol.sym("x"), terrain.symbol.sym("y")
    surface = terrain.surface(x, y)
    grad = ca.gradient(surface.z, ca.vertcat(x, y))
    hess = ca.jacobian(grad, ca.vertcat(x, y))
    return x, y, surface, grad, hess


def _result(terrain: Terrain, method: str, mode: str, curve: WorldCurve, failure: str,
            message: str, length: float, iterations: int, elapsed: float, info: dict,
            grid_length: float | None = None, timed_out: bool = False,
            deadline: float = math.inf) -> PlanResult:
    """The certified result (:func:`planner.certify.certify`) of a geodesic solver's path;
    ``failure`` is '' when the solver met its own tolerances, else why not. A solver
    stopped by its time limit (``timed_out``), or any path past ``deadline``, is not
    checked: no time is spent past the limit (:func:`planner.certify.certify`)."""
    return _certified(terrain, method, mode, curve, failure, message, length, iterations,
                      elapsed, info, grid_length, timed_out, deadline)[0]


def _certified(terrain: Terrain, method: str, mode: str, curve: WorldCurve, failure: str,
               message: str, length: float, iterations: int, elapsed: float, info: dict,
               grid_length: float | None, timed_out: bool,
               deadline: float) -> tuple[PlanResult, Certificate]:
    """:func:`_result` and its certificate."""
    x, y = curve.x, curve.y
    z = terrain(x, y)
    seg = np.sqrt(np.diff(x) ** 2 + np.diff(y) ** 2 + np.diff(z) ** 2)
    s = np.r_[0.0, np.cumsum(seg)]
    nan = np.full(x.shape, np.nan)
    heading = np.arctan2(curve.dy, curve.dx)
    path = PlanPath(s, nan, x, y, z, nan, heading, nan)
    cert = certify(terrain, curve, length if math.isfinite(length) else math.inf,
                   first_order=failure, grid_length=grid_length, s_label="arc length",
                   solver_failure=failure if timed_out else "", deadline=deadline)
    if cert.ok:
        cert.message = f"converged: {message}, " + cert.message.removeprefix("converged: ")
    elif not failure and not math.isfinite(length):
        cert.message = message
    converged, verdict = cert.as_answer()
    return PlanResult(method, "geodesic", mode, converged, verdict,
                      length=length if converged else math.nan, iterations=iterations,
                      solve_time_s=elapsed, path=path,
                      info={**info, "candidate_length": length, **cert.checks()}), cert


def _geodesic_nlp(terrain: Terrain, N: int, d: int, scheme: str, tol: float, max_iter: int,
                  verbose: bool, energy: bool = False):
    """The free-parameter collocation NLP on N intervals, built once per terrain and
    settings; start, goal and the mesh are its parameters. Positions are scaled by the
    start-goal distance (x = start + distance X), so IPOPT sees numbers of order one whatever
    the map units; the objective is L / distance subject to the constant speed L. With ``energy``
    it is instead the energy, the integral of the squared speed, with no speed condition:
    its minimisers are the same geodesics at constant speed (E = L^2 there, by
    Cauchy-Schwarz), and without the equality constraints IPOPT converges from rough
    guesses (grid paths on steep bowls) where the length NLP fails."""
    def build():
        xs, ys, surface, grad, _ = _surface(terrain)
        b = LagrangeBasis.build(d, scheme)
        u = terrain.symbol.sym("u", 2)
        speed2 = ca.Function("speed2", [xs, ys, u],
                             surface.closed([ca.dot(u, u) + ca.dot(grad, u) ** 2]))
        # In MX over whole-mesh matrices, the speed mapped over the N d collocation points
        # (as the polar collocation's NLP): unrolled in SX, each build on the Jacksboro DEM
        # took 3.3 s, four of them per first plan.
        points = N * d
        Xm, Xc, U = ca.MX.sym("Xm", 2, N + 1), ca.MX.sym("Xc", 2, points), \
            ca.MX.sym("U", 2, points)
        L, par = ca.MX.sym("L"), ca.MX.sym("par", 4 + N)      # start, goal, mesh fractions
        start, goal, frac = par[0:2], par[2:4], par[4:]
        distance = ca.norm_2(goal - start)
        world = ca.repmat(start, 1, points) + distance * Xc
        v2 = mapped(speed2, points)(world[0, :], world[1, :], U)          # (1, N d)
        g = []
        for i in range(2):
            nodes = ca.vertcat(Xm[i, :-1], ca.reshape(Xc[i, :], d, N))  # (d + 1, N)
            g += [ca.vec(ca.repmat(frac.T, d, 1) * ca.reshape(U[i, :], d, N)
                         - ca.DM(b.C[:, 1:]).T @ nodes),
                  (Xm[i, 1:] - ca.DM(b.at_one).T @ nodes).T]
        E = ca.dot(ca.vec(ca.DM(b.B[1:]) @ frac.T), v2.T)
        if not energy:
            g.append(v2.T - L**2)
        g += [Xm[:, 0], Xm[:, N] - (goal - start) / distance]
        w = ca.vertcat(ca.vec(Xm), ca.vec(Xc), ca.vec(U), *([] if energy else [L]))
        solver, stop = ipopt_solver(
            "geodesic", {"x": w, "f": E if energy else L, "g": ca.vertcat(*g), "p": par},
            tol=tol, max_iter=max_iter, verbose=verbose,
            # The length L couples every speed condition: one dense column in the KKT
            # matrix. MUMPS's automatic ordering let it fill in (Jacksboro, 250 intervals:
            # 1.2 s in the linear solves of six iterations); METIS's nested dissection
            # orders it last (0.12 s).
            extra={"ipopt.mumps_pivot_order": METIS_ORDERING})
        return solver, stop, speed2, b
    return terrain.cached(("geodesic nlp", N, d, scheme, tol, max_iter, verbose, energy), build)


@dataclass(frozen=True)
class _GeodesicShooting:
    """The geodesic shooting's two integrations, built once per terrain and output grid:
    :meth:`end` at the path's tolerance, and :meth:`jacobian` from the variational
    equations at the sensitivity tolerance (as in planner.shooting: held to the path's
    tolerance they would set the step size at every knot). Two calls, so that a Newton
    iteration can stop between its integrations. The integrators are called on their own,
    not inside a Function around them: CasADi prints the inputs of a call that fails
    inside another Function to stderr (on a rough DEM, eight lines for every Newton
    iterate whose length had grown past what CVODES could integrate)."""

    #: (heading, start) -> the initial state (x, y, unit velocity) and its derivative
    #: in (heading, length).
    initial: ca.Function
    path: ca.Function
    variational: ca.Function

    def end(self, heading: float, length: float, start: Point,
            goal: Point) -> tuple[np.ndarray, np.ndarray]:
        """The miss at the goal and the states at the output points after the start;
        RuntimeError when the integration fails."""
        x0, _ = evaluate(self.initial, heading, start)
        states = integrated(self.path, x0, [length])
        return states[0:2, -1] - np.asarray(goal, float), states

    def jacobian(self, heading: float, length: float, start: Point) -> np.ndarray:
        """d (x, y)_end / d (heading, length); RuntimeError when the integration fails."""
        x0, S0 = evaluate(self.initial, heading, start)
        out = integrated(self.variational, np.r_[x0.ravel(), S0.ravel(order="F")], [length])
        return out[4:, -1].reshape(4, 2, order="F")[0:2, :]


def _geodesic_shooting(terrain: Terrain, points: int, max_step: float) -> _GeodesicShooting:
    def build():
        xs, ys, surface, grad, hess = _surface(terrain)
        sym = terrain.symbol
        v, Lp, S = sym.sym("v", 2), sym.sym("L"), sym.sym("S", 4, 2)
        X = ca.vertcat(xs, ys, v)
        acc = -grad * ca.dot(v, hess @ v) / (1 + ca.dot(grad, grad))
        rate = ca.vertcat(v, acc)                  # d X / d (arc length)
        f = Lp * rate
        path_opts = IntegratorOptions(max_num_steps=20000, abstol=1e-14, reltol=1e-14)
        cvodes = path_opts.cvodes_options()
        if max_step > 0:
            cvodes["max_step_size"] = max_step
        F = ca.integrator("geodesic", "cvodes", {"x": X, "p": Lp, "ode": surface.closed([f])[0]},
                          0.0, np.linspace(0, 1, points)[1:], cvodes)
        # Columns of S: d X / d heading and d X / d length. The step bound holds here
        # too: without it the loose tolerance's steps had crossed the horseshoe's ring
        # ridge from flat ground unseen, and Newton, on a Jacobian without the ridge,
        # had moved away from the root 8 to 25-fold an iteration from 1e-7.
        dS = ca.jtimes(f, X, S) + ca.horzcat(ca.DM.zeros(4, 1), rate)
        sensitivity = IntegratorOptions(max_num_steps=20000).cvodes_options(True)
        if max_step > 0:
            sensitivity["max_step_size"] = max_step
        variational = ca.integrator(
            "geodesic_variational", "cvodes",
            {"x": ca.vertcat(X, ca.vec(S)), "p": Lp,
             "ode": surface.closed([ca.vertcat(f, ca.vec(dS))])[0]},
            0.0, 1.0, sensitivity)
        phi, start = ca.MX.sym("phi"), ca.MX.sym("start", 2)
        gradient = ca.Function("gradient", [xs, ys], surface.closed([grad]))
        dvec = ca.vertcat(ca.cos(phi), ca.sin(phi))
        g0 = gradient(start[0], start[1])
        v0 = dvec / ca.sqrt(1 + ca.dot(g0, dvec) ** 2)            # unit 3D speed
        S0 = ca.horzcat(ca.vertcat(0, 0, ca.jacobian(v0, phi)), ca.DM.zeros(4, 1))
        initial = ca.Function("geodesic_initial", [phi, start], [ca.vertcat(start, v0), S0])
        return _GeodesicShooting(initial, F, variational)
    return terrain.cached(("geodesic shooting", points, max_step), build)


#: The quadrature tolerance the collocation is refined to before it starts the geodesic
#: shooting (:func:`plan_geodesic`), refined on to its own ``quadrature_tol`` only when the
#: shooting fails from it: the shooting solves the geodesic to its own tolerance and is
#: certified on its own, and the collocation's recomputed length, reported as the
#: cross-check ``length_rel_diff``, still agrees with it far inside the 1e-9 the tests
#: hold it to (Jacksboro: 3e-11). On Jacksboro the plan takes 1.6 s against 2.2 s refined
#: to 1e-10 (meshes of 404 and 462 intervals instead of 619 and 721).
WARM_START_QUADRATURE = 1e-9
#: MUMPS's ICNTL(7) for METIS, IPOPT's ``mumps_pivot_order``.
METIS_ORDERING = 5


#: Splits of a tunnelling energy NLP's intervals (:meth:`_GeodesicCollocation.start`).
#: Across the middle of the horseshoe DEM the smoothed grid path's was 2.2e-1 off on 100
#: intervals and 3e-7 off on the 225 of one split, where the geodesic formulation had
#: failed after 105 s. Over a ridge 0.06 wide it was 9.0e-2 off after one split and 1.6e-4
#: after three (457 intervals), and the length NLP from that path ran 1244 iterations to
#: the time limit, where the shooting from the tunnelling path converges at once.
TUNNELLING_SPLITS = 1


@dataclass
class _GeodesicCollocation:
    """One collocation of the geodesic under way: its latest solution, refined on demand."""

    terrain: Terrain
    options: TranscriptionOptions
    origin: np.ndarray
    distance: float
    goal: Point
    deadline: float
    grid_length: float | None
    began: float
    sol: _GeodesicSolution
    iterations: int
    refinements: int = 0
    #: Whether the deadline stopped a solve from starting.
    stopped: bool = False
    #: Why the solves were abandoned after the energy NLP, or '' (see :meth:`start`).
    tunnelling: str = ""

    @classmethod
    def start(cls, terrain: Terrain, start: Point, goal: Point, o: TranscriptionOptions,
              guess, grid_length: float | None, deadline: float,
              refine_tunnelling: bool = True) -> _GeodesicCollocation:
        """The energy NLP, then the length NLP from it (:meth:`solve_length`), on the
        initial mesh (the points checked by the caller). Where the energy NLP's quadrature
        disagrees with the recomputed length by more than COARSE_QUADRATURE, its path
        crosses terrain its collocation points do not see: the intervals that disagree are
        split (:func:`planner.transcription.split_intervals`, to a tenth of it) and the
        energy NLP is solved again from the same guess, TUNNELLING_SPLITS times at most,
        unless not ``refine_tunnelling`` (a start abandoned where it tunnels: the grid
        path's, which the smoothed path's follows). Where it still tunnels, the length NLP
        is not solved (``tunnelling`` then says by how much): from such a path it had
        taken 630 IPOPT iterations to fail (on 60 pairs of six terrains that converge the
        disagreement is at most 4e-6)."""
        began = time.perf_counter()
        origin, distance = np.asarray(start, float), math.dist(start, goal)
        edges = np.linspace(0, 1, o.intervals + 1)
        polyline = _polyline_guess(terrain, guess, start, goal, edges, o)
        first = _GeodesicSolution.solve(terrain, o, edges, polyline, origin, distance, goal,
                                        energy=True, deadline=deadline)
        job = cls(terrain, o, origin, distance, goal, deadline, grid_length, began, first,
                  first.iterations)
        while refine_tunnelling and job.sol.success and \
                job.sol.quad_err > COARSE_QUADRATURE and job.refinements < TUNNELLING_SPLITS:
            edges = job.refined_mesh(job.sol, COARSE_QUADRATURE / 10)
            if edges is None:
                break
            polyline = _polyline_guess(terrain, guess, start, goal, edges, o)
            job.sol = _GeodesicSolution.solve(terrain, o, edges, polyline, origin, distance,
                                              goal, energy=True, deadline=deadline)
            job.iterations += job.sol.iterations
            job.refinements += 1
        first = job.sol
        if first.success and first.quad_err > COARSE_QUADRATURE:
            job.tunnelling = (f"the energy NLP's path tunnels: its quadrature disagrees "
                              f"with the recomputed length by {first.quad_err:.1e}")
            return job
        job.solve_length(polyline)
        return job

    def solve_length(self, polyline: tuple | None = None) -> None:
        """The length NLP on the initial mesh, from the energy NLP's solution (from
        ``polyline`` where that failed), when it fits before the deadline."""
        first = self.sol
        if not fits(self.deadline, first.seconds):   # no solve that cannot end before it
            self.stopped = True
            return
        edges = first.edges
        self.sol = _GeodesicSolution.solve(
            self.terrain, self.options, edges, first.on(edges) if first.success else polyline,
            self.origin, self.distance, self.goal, deadline=self.deadline)
        self.iterations += self.sol.iterations

    def refined_mesh(self, sol: _GeodesicSolution, quadrature_tol: float) -> np.ndarray | None:
        """``sol``'s mesh split for a total that agrees to ``quadrature_tol``
        (:func:`planner.transcription.split_intervals`), or None: when it agrees already,
        or when a solve on the split mesh is not expected to end before the deadline
        (:func:`planner.transcription.refinement_fits`; ``stopped`` then)."""
        refined = split_intervals(sol.edges, sol.dense, sol.nlp, quadrature_tol,
                                  self.options.degree)
        if refined is not None and not refinement_fits(self.deadline, sol.seconds,
                                                       len(sol.edges) - 1, len(refined) - 1):
            self.stopped = True
            return None
        return refined

    def refine(self, quadrature_tol: float) -> None:
        """Split the intervals whose lengths disagree until the total agrees to
        ``quadrature_tol``, at most ``options.max_refinements`` times for each tolerance
        (the loose one the shooting starts from had spent three of four on a random DEM
        with intractable discs, and the last left the total at 1.05e-10 against 1e-10). A
        refinement starts only when it is expected to end before the deadline
        (:func:`planner.transcription.refinement_fits`)."""
        o, sol, done = self.options, self.sol, 0
        while not self.stopped and sol.success and done < o.max_refinements:
            refined = self.refined_mesh(sol, quadrature_tol)
            if refined is None:
                break
            sol = _GeodesicSolution.solve(self.terrain, o, refined, sol.on(refined),
                                          self.origin, self.distance, self.goal,
                                          deadline=self.deadline)
            self.iterations += sol.iterations
            self.refinements += 1
            done += 1
        self.sol = sol

    def result(self, quadrature_tol: float) -> PlanResult:
        """The certified result of the latest solution, converged when IPOPT solved it and
        its quadrature agrees to ``quadrature_tol``."""
        o, sol = self.options, self.sol
        ok = bool(sol.success and sol.quad_err <= quadrature_tol)
        message = (f"IPOPT {sol.status}, length check {sol.quad_err:.1e} after "
                   f"{self.refinements} refinements")
        timed_out = not ok and (self.stopped or time.perf_counter() > self.deadline)
        if timed_out:
            message = f"time limit reached: {message}"
        return _result(self.terrain, "geodesic", "direct", sol.curve(), "" if ok else message,
                       message, float(sol.dense.sum()), self.iterations,
                       time.perf_counter() - self.began,
                       {"intervals": len(sol.edges) - 1, "degree": o.degree,
                        "scheme": o.scheme, "nlp_length": sol.L * self.distance,
                        "quadrature_rel_error": sol.quad_err, "refinements": self.refinements,
                        **({"time_limit_reached": True} if timed_out else {})},
                       self.grid_length, timed_out, self.deadline)


def collocate_geodesic(terrain: Terrain, start: Point, goal: Point, *,
                       options: TranscriptionOptions | None = None,
                       guess: tuple[np.ndarray, np.ndarray] | None = None,
                       grid_length: float | None = None,
                       deadline: float = math.inf) -> PlanResult:
    """Shortest path between two world points by direct collocation with a free
    parameterisation. ``guess`` is an initial polyline (x, y); the straight segment if
    None. Intervals whose recomputed length disagrees with the NLP's are split, at most
    ``options.max_refinements`` times, until the total agrees to ``options.quadrature_tol``.
    ``grid_length`` is the grid-graph path's surface length, evidence for the certificate.
    Past ``deadline`` (``time.perf_counter()``) IPOPT stops and no solve starts.
    """
    o = options or GeodesicOptions()
    _require_points(terrain, start, goal)
    job = _GeodesicCollocation.start(terrain, start, goal, o, guess, grid_length, deadline)
    if job.tunnelling:
        job.solve_length()
    job.refine(o.quadrature_tol)
    return job.result(o.quadrature_tol)


def _polyline_guess(terrain: Terrain, guess, start: Point, goal: Point, edges: np.ndarray,
                    o: TranscriptionOptions) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(mesh points, collocation points, slopes, L) in world units from a polyline
    parameterised by its 3D arc length, so that it has (nearly) the constant speed the
    constraints ask for."""
    b = LagrangeBasis.build(o.degree, o.scheme)
    gx, gy = guess if guess is not None else (np.array([start[0], goal[0]]),
                                              np.array([start[1], goal[1]]))
    planar = np.r_[0, np.cumsum(np.hypot(np.diff(gx), np.diff(gy)))]
    fine = np.linspace(0, planar[-1], 4001)
    fx, fy = np.interp(fine, planar, gx), np.interp(fine, planar, gy)
    fz = terrain(fx, fy)
    arc3 = np.r_[0, np.cumsum(np.sqrt(np.diff(fx) ** 2 + np.diff(fy) ** 2 + np.diff(fz) ** 2))]
    L0 = float(arc3[-1])
    tau_c = (edges[:-1, None] + np.diff(edges)[:, None] * b.tau[None, 1:]).ravel()

    def at(t):
        return np.column_stack([np.interp(t * L0, arc3, fx), np.interp(t * L0, arc3, fy)])

    slope = np.column_stack([np.interp(tau_c * L0, arc3, np.gradient(fx, arc3)),
                             np.interp(tau_c * L0, arc3, np.gradient(fy, arc3))]) * L0
    return at(edges), at(tau_c), slope, L0


def _coefficients(Xm: np.ndarray, Xc: np.ndarray) -> np.ndarray:
    """Per interval, the mesh point and its collocation points: shape (N, d + 1, 2)."""
    return np.concatenate([Xm[:-1, None], Xc.reshape(len(Xm) - 1, -1, 2)], axis=1)


@dataclass
class _GeodesicSolution:
    """One solved geodesic NLP on one mesh (world units), with its length check."""

    edges: np.ndarray
    Xm: np.ndarray         # (N + 1, 2)
    Xc: np.ndarray         # (N d, 2)
    L: float               # scaled: length / distance
    dense: np.ndarray      # length per interval, 24-point Gauss along the polynomials
    nlp: np.ndarray        # the NLP's length per interval (speed L times its width)
    status: str
    success: bool
    iterations: int
    basis: LagrangeBasis
    seconds: float          # wall time of the solve

    @property
    def quad_err(self) -> float:
        return float(abs(self.dense.sum() - self.nlp.sum()) / self.dense.sum())

    @classmethod
    def solve(cls, terrain: Terrain, o: TranscriptionOptions, edges: np.ndarray, guess,
              origin: np.ndarray, distance: float, goal: Point, energy: bool = False,
              deadline: float = math.inf) -> _GeodesicSolution:
        N, d = len(edges) - 1, o.degree
        solver, stop, speed2, b = _geodesic_nlp(terrain, N, d, o.scheme, o.tol, o.max_iter,
                                                o.verbose, energy)
        stop.limit(deadline)
        Xm, Xc, U, L = guess
        w0 = np.r_[((Xm - origin) / distance).ravel(), ((Xc - origin) / distance).ravel(),
                   (U / distance).ravel(), [] if energy else L / distance]
        lbx = np.full(w0.shape, -np.inf)
        if not energy:
            lbx[-1] = 0.0                               # L >= 0: the speed condition is L^2
        began = time.perf_counter()
        out, stats = solve_nlp(solver, w0, lbg=0, ubg=0, lbx=lbx,
                               p=np.r_[origin, goal, np.diff(edges)])
        w = np.asarray(out["x"]).ravel()
        Xm = origin + distance * w[: 2 * (N + 1)].reshape(N + 1, 2)
        Xc = origin + distance * w[2 * (N + 1): 2 * (N + 1) + 2 * N * d].reshape(N * d, 2)
        _, q, dq, weights = b.gauss_points(edges, _coefficients(Xm, Xc))
        q, dq = q.reshape(-1, 2), dq.reshape(-1, 2)
        speed = np.sqrt(at_points(speed2, len(q), q[:, 0], q[:, 1], dq.T)[0])
        dense = (speed.reshape(N, -1) * weights).sum(axis=1)
        if energy:                               # E = L^2 at the optimum (scaled)
            L = math.sqrt(float(out["f"]))
        else:
            L = float(w[-1])
        return cls(edges, Xm, Xc, L, dense, L * distance * np.diff(edges),
                   str(stats.get("return_status")), bool(stats.get("success")),
                   int(stats.get("iter_count", 0)), b, time.perf_counter() - began)

    def on(self, edges: np.ndarray) -> tuple:
        """The initial guess on a new mesh from this solution's polynomials."""
        b, h = self.basis, np.diff(edges)
        tau_c = (edges[:-1, None] + h[:, None] * b.tau[None, 1:]).ravel()
        coef = _coefficients(self.Xm, self.Xc)
        Xc, U = b.evaluate(self.edges, coef, tau_c)
        Xm, _ = b.evaluate(self.edges, coef, edges)
        return Xm, Xc, U, float(self.nlp.sum())

    def curve(self) -> WorldCurve:
        """Five points per interval and the goal, with the polynomials' derivatives."""
        t = np.r_[(self.edges[:-1, None] + np.diff(self.edges)[:, None]
                   * np.linspace(0, 1, 6)[None, :-1]).ravel(), 1.0]
        coef = _coefficients(self.Xm, self.Xc)
        pts, slope = self.basis.evaluate(self.edges, coef, t)
        pts[-1] = self.Xm[-1]
        # From the left, a mesh point has the slope of the previous interval's polynomial.
        ends = np.einsum("r,kri->ki", self.basis.derivatives(np.array([1.0]))[0], coef) \
            / np.diff(self.edges)[:, None]
        left = slope.copy()
        left[5::5] = ends
        return WorldCurve(t, pts[:, 0], pts[:, 1], slope[:, 0], slope[:, 1], left[:, 0],
                          left[:, 1])


#: Why the geodesic shooting stopped at its deadline.
LATE_SHOOTING = "time limit reached before the geodesic shooting converged"
#: Newton iterations within which the geodesic shooting's least |miss| must have fallen
#: CONTRACTION-fold below its first: from a collocation's start Newton contracts at once,
#: and where it does not, the end point is too sensitive to the initial heading to be shot
#: at (on random DEMs, misses of 15 to 33 on paths of 45 to 52 from the collocation's
#: heading: Newton had wandered for 7 to 29 iterations, up to 1.9 s, to the same verdict).
#: On 200 random world pairs it ends no shooting that converged (the geodesic plans 0.84
#: of their time).
CONTRACTION_ITERATIONS = 4
CONTRACTION = 0.1


def shoot_geodesic(terrain: Terrain, start: Point, goal: Point, *, heading: float,
                   length: float, tol: float = 1e-10, max_iter: int = 30,
                   points: int = 401, grid_length: float | None = None,
                   deadline: float = math.inf) -> PlanResult:
    """Geodesic shooting from ``start`` with unknowns (initial heading, length), Newton
    from the given guesses (for example a collocation result's). Converged when the
    terminal miss is below ``tol`` times the start-goal distance, or, where integration
    noise of the end point (about 1e-10 of 31 km on real terrain) keeps it above that,
    when it is below 100 times as much and the next Newton step would change the length
    by less than ``tol`` relative (the length is then known to that accuracy). Past
    ``deadline`` (``time.perf_counter()``) neither of a Newton iteration's two
    integrations (the path, then its sensitivities) starts."""
    t0 = time.perf_counter()
    shooting = _shooting_for(terrain, length, points)
    bound = tol * math.dist(start, goal)
    unknown = np.array([heading, length], float)
    history = []
    best = (math.inf, unknown, None)
    ok, message, stalls = False, f"no convergence in {max_iter} Newton iterations", 0
    timed_out = False
    for _ in range(max_iter):
        raise_if_interrupted()
        if time.perf_counter() > deadline:
            message, timed_out = LATE_SHOOTING, True
            break
        try:
            r, path = shooting.end(*unknown, start, goal)
        except RuntimeError as exc:
            message = f"integration failed: {str(exc).splitlines()[-1]}"
            break
        miss = float(np.linalg.norm(r))
        history.append((float(unknown[0]), miss))
        stalls = stalls + 1 if miss > STALL_RATIO * best[0] else 0
        if miss < best[0]:
            best = (miss, unknown, path)
        miss_error = _miss_length_error(terrain, r.ravel(), path[:, -1], float(unknown[1]))
        if miss <= bound and miss_error <= MISS_LENGTH_TOL:
            ok, message = True, f"terminal miss {miss:.2e}"
            best = (miss, unknown, path)
            break
        if len(history) >= CONTRACTION_ITERATIONS and \
                best[0] > CONTRACTION * history[0][1]:
            message = (f"Newton does not contract: |miss| {best[0]:.3g} at best in "
                       f"{len(history)} iterations from {history[0][1]:.3g} (the end point "
                       f"is too sensitive to the initial heading)")
            break
        if time.perf_counter() > deadline:
            message, timed_out = LATE_SHOOTING, True
            break
        try:
            Jm = shooting.jacobian(*unknown, start)
        except RuntimeError as exc:
            message = f"integration failed: {str(exc).splitlines()[-1]}"
            break
        step = np.linalg.solve(Jm, -r.ravel())
        if miss <= 100 * bound and abs(step[1]) <= tol * unknown[1]:
            ok, message = True, (f"terminal miss {miss:.2e}, next length step "
                                 f"{abs(step[1]) / unknown[1]:.1e} relative")
            best = (miss, unknown, path)
            break
        if stalls >= STALL_ITERATIONS:          # integration noise above the bound
            message = f"Newton stagnated at |miss| = {best[0]:.3g} (bound {bound:.3g})"
            break
        unknown = unknown + step
        if unknown[1] <= 0:
            message = "the length became negative"
            break
    miss, unknown, path = best
    miss_error = math.nan
    if path is None:
        path = np.full((4, 1), np.nan)
    else:
        miss_error = _miss_length_error(terrain, path[0:2, -1] - np.asarray(goal, float),
                                        path[:, -1], float(unknown[1]))
    first = np.r_[start, _unit_velocity(terrain, start, float(unknown[0]))]

    def judged(samples: np.ndarray) -> tuple[PlanResult, Certificate]:
        states = np.column_stack([first, samples])
        t = np.linspace(0.0, 1.0, states.shape[1])
        curve = WorldCurve(t, states[0], states[1], unknown[1] * states[2],
                           unknown[1] * states[3])
        return _certified(terrain, "geodesic", "indirect", curve, "" if ok else message,
                          message, float(unknown[1]) if ok else math.nan, len(history),
                          time.perf_counter() - t0, {"heading0": float(unknown[0]),
                                                     "miss_length_error": miss_error},
                          grid_length, timed_out, deadline)
    result, cert = judged(path)
    # Samples too sparse to check the length to LENGTH_CHECK_TOL (a terrain narrower than
    # its feature length):
    # the solution integrated once more on as many more as the certificate asks for, as
    # the polar shooting does (ShootingRun._resample).
    density = denser_output(np.linspace(0.0, unknown[1], path.shape[1] + 1),
                            terrain.feature_length,
                            cert.extra.get("length_interpolation_error", 0.0)) \
        if cert.wants_denser_samples else 1
    if density > 1 and fits(deadline, result.solve_time_s / max(1, 2 * len(history))):
        denser = _geodesic_shooting(terrain, path.shape[1] * density + 1,
                                    _max_step(terrain, length))
        try:
            r, dense_path = denser.end(*unknown, start, goal)
        except RuntimeError:            # the certificate of the sparser samples stands
            r, dense_path = np.full(2, np.inf), None
        if float(np.linalg.norm(r)) <= max(miss, bound):
            miss = float(np.linalg.norm(r))
            result, cert = judged(dense_path)
    result.history = history
    result.terminal_miss = miss
    return result


def _shooting_for(terrain: Terrain, length: float, points: int) -> _GeodesicShooting:
    """The shooting's integrations for a path of about ``length``: its largest step from
    the terrain's feature length, and at least as many samples per feature length as the
    polar shooting's."""
    max_step = _max_step(terrain, length)
    if max_step > 0:
        points = max(points, min(round(SAMPLES_PER_FEATURE / max_step) + 1,
                                 MAX_OUTPUT_POINTS))
    return _geodesic_shooting(terrain, points, max_step)


def integrate_geodesic(terrain: Terrain, start: Point, heading: float, length: float, *,
                       points: int = 401) -> np.ndarray:
    """The geodesic from ``start`` leaving at ``heading`` (radians from the x axis, in the
    plane), integrated over arc length ``length`` exactly as :func:`shoot_geodesic`
    integrates each Newton iterate (same tolerance, steps and samples): the states
    (x, y, dx/dtau, dy/dtau) for tau = arc length / ``length`` at the samples after the
    start, shape (4, samples). One plain integration, the unit in which the benchmarks
    state the geodesic's costs and its time limits' overrun."""
    terrain.require_inside(*start, "start")
    return _shooting_for(terrain, length, points).end(heading, length, start, start)[1]


def _miss_length_error(terrain: Terrain, miss: np.ndarray, end: np.ndarray,
                       length: float) -> float:
    """:func:`planner.certify.miss_length_error` of the terminal miss ``miss`` (end - goal,
    in the plane), with the derivative of the length along it from dL*/d goal = G v, the
    metric G = I + grad z grad z^T times the unit-speed velocity v at the end (the
    geodesic's states ``end``: x, y, v). On steep ground G v is much longer than the
    miss alone tells (1 + |grad z|^2 = 1.3e4 on the paraboloid 56 from its axis)."""
    size = float(np.linalg.norm(miss))
    if size == 0:
        return 0.0
    grad = terrain.gradient(float(end[0]), float(end[1]))
    v = np.asarray(end[2:4], float)
    along = float(np.dot(miss, v + grad * float(np.dot(grad, v)))) / size
    return miss_length_error(along, size, length)


def _unit_velocity(terrain: Terrain, point: Point, heading: float) -> np.ndarray:
    """The planar velocity of unit 3D speed in direction ``heading`` at ``point``."""
    direction = np.array([math.cos(heading), math.sin(heading)])
    grad = terrain.gradient(*point)
    return direction / math.sqrt(1 + float(np.dot(grad, direction)) ** 2)


def _max_step(terrain: Terrain, length: float) -> float:
    """The largest adaptive step in tau (arc length / L): the terrain's feature length over
    twice the length guess, rounded down to a power of two (0: unbounded)."""
    feature = terrain.feature_length
    if feature is None or not length > 0:
        return 0.0
    ratio = feature / (2 * length)
    return 0.0 if ratio >= 1 else 2.0 ** math.floor(math.log2(ratio))


def _require_points(terrain: Terrain, start: Point, goal: Point) -> None:
    for point, what in ((start, "start"), (goal, "goal")):
        terrain.require_inside(*point, what)
    if start == goal:
        raise DomainError("start and goal are the same point")


def plan_geodesic(terrain: Terrain, start: Point, goal: Point, *,
                  options: TranscriptionOptions | None = None,
                  guess: tuple[np.ndarray, np.ndarray] | None = None,
                  time_limit: float | None = None) -> PlanResult:
    """Collocation refined to WARM_START_QUADRATURE, then geodesic shooting from its
    heading and length; the shooting result (with the collocation's in ``info``) when it
    converges. When it does not, the collocation is refined to its own ``quadrature_tol``
    and shot from again, and the collocation's result is returned if that fails too. Its
    ``iterations`` and ``solve_time_s`` are those of both (each is in ``info`` too).

    ``guess`` is the collocation's initial polyline (x, y); by default the 16-connected
    grid-graph shortest path at 1/INFORMED_RESOLUTION (1/100) of the start-goal distance,
    or finer where that one tunnels (:func:`planner.lattice.resolving_path`); the straight
    segment where the grid graph finds none. Its surface length is also the results'
    ``grid_length``. When the result from the grid-graph path does not
    converge (a path longer than the grid-graph path does not either: a shorter one
    exists), everything is solved again from that path smoothed
    (:meth:`planner.lattice.LatticePath.smoothed`): that result when it converges, else the
    first, with the iterations and time of both, and ``info["start_source"]`` says which
    (``grid`` or ``smoothed grid``). Neither start is better everywhere: beside the
    horseshoe's ring ridge the NLP from the lattice's corners had crossed the ridge between
    collocation points and failed after 630 IPOPT iterations, and on another pair the
    smoothed path leads to a geodesic 6 % longer. A converged result from the grid-graph
    path is then held against the basins of the straight segment and of the lattice's other
    routes (:func:`_against_the_basins`). ``time_limit`` (seconds) bounds every solve.
    """
    _require_points(terrain, start, goal)
    deadline = deadline_of(time_limit)
    lattice = resolving_path(terrain, start, goal,
                             spacing=math.dist(start, goal) / INFORMED_RESOLUTION, routes=True)
    grid_length = None if lattice is None else lattice.real_length
    o = options or GeodesicOptions()
    if guess is not None or lattice is None:
        return _plan_from(terrain, start, goal, o, guess, grid_length, deadline)
    first = _plan_from(terrain, start, goal, o, (lattice.x, lattice.y), grid_length, deadline,
                       abandon_tunnelling=True)
    first.info["start_source"] = "grid"
    if first.converged:
        return _against_the_basins(terrain, start, goal, o, first, lattice, deadline)
    if time.perf_counter() > deadline:
        return first
    second = _plan_from(terrain, start, goal, o, lattice.smoothed(), grid_length, deadline)
    second.info["start_source"] = "smoothed grid"
    chosen, other = (second, first) if second.converged else (first, second)
    _add_effort(chosen, other)
    if not chosen.converged:
        chosen.message += f"; from the {other.info['start_source']} path: {other.message}"
        return chosen
    return _against_the_basins(terrain, start, goal, o, chosen, lattice, deadline)


def _add_effort(result: PlanResult, other: PlanResult) -> None:
    """``other``'s iterations and time added to ``result``'s."""
    result.iterations += other.iterations
    result.solve_time_s += other.solve_time_s


def _against_the_basins(terrain: Terrain, start: Point, goal: Point,
                        o: TranscriptionOptions, found: PlanResult, lattice: LatticePath,
                        deadline: float) -> PlanResult:
    """``found`` (converged from the grid-graph path ``lattice``), or the geodesic from the
    basin of the straight segment or of one of the lattice's other routes where that basin
    is a shorter path and its geodesic converges shorter. The segment is the straight
    chart line of the polar chart about the automatic pole (:func:`planner.charts.auto_pole`,
    on the line through both points), whose Ritz solution, and the routes', are held
    against ``found`` (:func:`planner.ritz.shorter_basin`); the cubic, sampled in the
    world, is the collocation's guess. The result has the iterations and time of both;
    ``info["straight_line"]`` and ``info["grid_routes"]`` say where each led."""
    chart = make_chart("polar", auto_pole(start, goal))
    problem = Problem(Formulation(terrain, chart),
                      *(tuple(float(v) for v in chart.to_chart(*p)) for p in (start, goal)))
    basin = ritz.shorter_basin(problem, problem.turns((0,))[0], found.length,
                               lattice=lattice, deadline=deadline)
    found.info.update(basin.info())
    if basin.solution is None or time.perf_counter() > deadline:
        return found
    cubic = basin.solution
    s = np.linspace(cubic.s[0], cubic.s[-1], 8 * cubic.s.size)
    x, y = chart.to_world(s, CubicHermiteSpline(cubic.s, cubic.q, cubic.slope)(s))
    if problem.reversed:
        x, y = x[::-1], y[::-1]
    other = _plan_from(terrain, start, goal, o, (x, y), lattice.real_length, deadline)
    other.info["start_source"] = basin.source
    if other.converged and other.length < found.length * (1 - LENGTH_TIE):
        _add_effort(other, found)
        other.info.update(basin.info())
        return other
    _add_effort(found, other)
    found.info.update(basin.info(
        f", whose geodesic is no shorter ({other.length:.9g})" if other.converged else
        f", whose geodesic did not converge: {other.message}"))
    return found


def _plan_from(terrain: Terrain, start: Point, goal: Point, o: TranscriptionOptions, guess,
               grid_length: float | None, deadline: float,
               abandon_tunnelling: bool = False) -> PlanResult:
    """:func:`plan_geodesic` from the polyline ``guess`` (the straight segment if None).
    Where the energy NLP's path tunnels (:meth:`_GeodesicCollocation.start`), with
    ``abandon_tunnelling`` the result says so and nothing more is solved (another start
    follows); without, the geodesic shooting starts from that path first, and the length
    NLP and its refinements follow only when it fails: over a ridge narrower than the
    lattice spacing every start tunnels, and the length NLP had taken 488 IPOPT
    iterations and its refinement (778 intervals) 171 more, 81 s, to a path the shooting
    then left in 6 iterations, as it leaves the energy NLP's in 0.1 s."""
    job = _GeodesicCollocation.start(terrain, start, goal, o, guess, grid_length, deadline,
                                     refine_tunnelling=not abandon_tunnelling)
    loose = max(o.quadrature_tol, WARM_START_QUADRATURE)
    tried = None
    if job.tunnelling:
        direct = job.result(loose)
        direct.message = f"{job.tunnelling}; {direct.message}"
        if abandon_tunnelling:
            return direct
        tried = _shoot_from(terrain, start, goal, direct, grid_length, deadline)
        if tried is not None and tried.converged:
            return _joined(direct, tried, job.sol.quad_err, deadline)
        job.solve_length()
    job.refine(loose)
    direct = job.result(loose)
    indirect = _shoot_from(terrain, start, goal, direct, grid_length, deadline)
    if indirect is not None and not indirect.converged and job.sol.quad_err > o.quadrature_tol:
        # The shooting failed from the loose start: the collocation is refined to its own
        # tolerance, to be the answer or a better start.
        job.refine(o.quadrature_tol)
        direct = job.result(o.quadrature_tol)
        again = _shoot_from(terrain, start, goal, direct, grid_length, deadline)
        if again is not None:
            again.iterations += indirect.iterations
            again.solve_time_s += indirect.solve_time_s
            indirect = again
    if indirect is None:
        return _limited(direct, deadline)
    if tried is not None:
        indirect.iterations += tried.iterations
        indirect.solve_time_s += tried.solve_time_s
    return _joined(direct, indirect, job.sol.quad_err, deadline)


def _joined(direct: PlanResult, indirect: PlanResult, quadrature: float,
            deadline: float) -> PlanResult:
    """The shooting's result when it converged, else the collocation's, with the
    iterations and time of both (each in ``info`` too) and the other's figures;
    ``quadrature`` the collocation's quadrature error."""
    # Timings sit under one key ("timings"), which with solve_time_s is all that differs
    # between two runs of the same input.
    guess_length = direct.info["candidate_length"]
    split = {"collocation_iterations": direct.iterations,
             "shooting_iterations": indirect.iterations,
             "timings": {"collocation_s": direct.solve_time_s,
                         "shooting_s": indirect.solve_time_s}}
    both = (direct.iterations + indirect.iterations, direct.solve_time_s + indirect.solve_time_s)
    if indirect.converged:
        indirect.info.update(split, collocation_length=guess_length,
                             collocation_converged=direct.converged,
                             collocation_quadrature_rel_error=quadrature,
                             length_rel_diff=abs(indirect.length - guess_length) /
                             guess_length)
        indirect.iterations, indirect.solve_time_s = both
        return indirect
    direct.info.update(split)
    direct.iterations, direct.solve_time_s = both
    direct.message += f"; geodesic shooting from it: {indirect.message}"
    return _limited(direct, deadline)


def _shoot_from(terrain: Terrain, start: Point, goal: Point, direct: PlanResult,
                grid_length: float | None, deadline: float) -> PlanResult | None:
    """Geodesic shooting from a collocation's length and its tangent at the start (the
    chord to its second sample had been 6e-4 rad off on Jacksboro, a 210 m miss at the
    goal, 15 m from the tangent: five Newton iterations against three); None when the
    collocation gave no path to start from."""
    guess_length = direct.info["candidate_length"]
    if direct.path is None or not math.isfinite(guess_length):
        return None
    return shoot_geodesic(terrain, start, goal, heading=float(direct.path.heading[0]),
                          length=guess_length, grid_length=grid_length, deadline=deadline)


def _limited(result: PlanResult, deadline: float) -> PlanResult:
    """``result``, marked ``time_limit_reached`` when it failed past the deadline."""
    if not result.converged and time.perf_counter() > deadline:
        result.info["time_limit_reached"] = True
    return result
