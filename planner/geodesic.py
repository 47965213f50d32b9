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
import weakref

import casadi as ca
import numpy as np

from .collocation import CollocationOptions, _Basis
from .errors import DomainError
from .result import Path, PlanResult
from .terrain import Terrain

Point = tuple[float, float]


def _surface(terrain: Terrain):
    sym = ca.SX if terrain.function.is_a("SXFunction") else ca.MX
    x, y = sym.sym("x"), sym.sym("y")
    z = terrain.function(x, y)
    grad = ca.gradient(z, ca.vertcat(x, y))
    hess = ca.jacobian(grad, ca.vertcat(x, y))
    return sym, x, y, z, grad, hess


def _result(terrain: Terrain, method: str, mode: str, x: np.ndarray, y: np.ndarray, ok: bool,
            message: str, length: float, iterations: int, elapsed: float,
            info: dict) -> PlanResult:
    z = terrain(x, y)
    seg = np.sqrt(np.diff(x) ** 2 + np.diff(y) ** 2 + np.diff(z) ** 2)
    s = np.r_[0.0, np.cumsum(seg)]
    nan = np.full(x.shape, np.nan)
    heading = np.r_[np.arctan2(np.diff(y), np.diff(x)), np.nan]
    path = Path(s, nan, x, y, z, nan, heading, nan)
    inside = terrain.contains(x, y, tol=1e-9)
    if ok and not np.all(inside):
        k = int(np.argmin(inside))
        ok, message = False, f"the path leaves the terrain domain at ({x[k]:.6g}, {y[k]:.6g})"
    return PlanResult(method, "geodesic", mode, ok, message, length=length,
                      iterations=iterations, solve_time_s=elapsed, path=path, info=info)


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _cached(terrain: Terrain, key: tuple, build):
    per_terrain = _CACHE.setdefault(terrain, {})
    if key not in per_terrain:
        per_terrain[key] = build()
    return per_terrain[key]


def _geodesic_nlp(terrain: Terrain, N: int, d: int, scheme: str, tol: float, max_iter: int,
                  verbose: bool):
    """The free-parameter collocation NLP (start and goal are its parameters), its speed
    function and basis, built once per terrain and settings."""
    def build():
        sym, xs, ys, _, grad, _ = _surface(terrain)
        b = _Basis.build(d, scheme)
        u = sym.sym("u", 2)
        speed2 = ca.Function("speed2", [xs, ys, u], [ca.dot(u, u) + ca.dot(grad, u) ** 2])
        Xm, Xc, U = sym.sym("Xm", 2, N + 1), sym.sym("Xc", 2, N * d), sym.sym("U", 2, N * d)
        L, ends = sym.sym("L"), sym.sym("ends", 4)
        h = 1.0 / N
        g = []
        for k in range(N):
            pts = ca.horzcat(Xm[:, k], Xc[:, k * d:(k + 1) * d])
            for j in range(1, d + 1):
                c = k * d + j - 1
                g.append(h * U[:, c] - pts @ ca.DM(b.C[:, j]))
                g.append(speed2(Xc[0, c], Xc[1, c], U[:, c]) - L**2)
            g.append(Xm[:, k + 1] - pts @ ca.DM(b.D))
        g += [Xm[:, 0] - ends[0:2], Xm[:, N] - ends[2:4]]
        w = ca.vertcat(ca.vec(Xm), ca.vec(Xc), ca.vec(U), L)
        solver = ca.nlpsol("geodesic", "ipopt",
                           {"x": w, "f": L, "g": ca.vertcat(*g), "p": ends},
                           {"ipopt.tol": tol, "ipopt.max_iter": max_iter,
                            "ipopt.print_level": 5 if verbose else 0, "print_time": verbose,
                            "ipopt.sb": "yes"})
        return solver, speed2, b
    return _cached(terrain, ("nlp", N, d, scheme, tol, max_iter, verbose), build)


def _geodesic_residual(terrain: Terrain, points: int) -> ca.Function:
    """(heading, length, start, goal) -> (end miss, its Jacobian, trajectory), one
    integrator per terrain and output grid."""
    def build():
        sym, xs, ys, _, grad, hess = _surface(terrain)
        v = sym.sym("v", 2)
        Lp = sym.sym("L")
        acc = -grad * ca.dot(v, hess @ v) / (1 + ca.dot(grad, grad))
        dae = {"x": ca.vertcat(xs, ys, v), "p": Lp, "ode": Lp * ca.vertcat(v, acc)}
        opts = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 20000,
                "linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional",
                "disable_internal_warnings": True, "show_eval_warnings": False}
        F = ca.integrator("geodesic", "cvodes", dae, 0.0, np.linspace(0, 1, points)[1:], opts)
        phi, L = ca.MX.sym("phi"), ca.MX.sym("Lv")
        start, goal = ca.MX.sym("start", 2), ca.MX.sym("goal", 2)
        gradient = ca.Function("gradient", [xs, ys], [grad])
        dvec = ca.vertcat(ca.cos(phi), ca.sin(phi))
        g0 = gradient(start[0], start[1])
        v0 = dvec / ca.sqrt(1 + ca.dot(g0, dvec) ** 2)            # unit 3D speed
        traj = F(x0=ca.vertcat(start, v0), p=L)["xf"]
        end = traj[0:2, -1]
        return ca.Function("residual", [phi, L, start, goal],
                           [end - goal, ca.jacobian(end, ca.vertcat(phi, L)), traj])
    return _cached(terrain, ("shooting", points), build)


def collocate_geodesic(terrain: Terrain, start: Point, goal: Point, *,
                       options: CollocationOptions | None = None,
                       guess: tuple[np.ndarray, np.ndarray] | None = None,
                       length_tol: float = 1e-9) -> PlanResult:
    """Shortest path between two world points by direct collocation with a free
    parameterisation. ``guess`` is an initial polyline (x, y); the straight segment if
    None."""
    o = options or CollocationOptions()
    for point, what in ((start, "start"), (goal, "goal")):
        terrain.require_inside(*point, what)
    if start == goal:
        raise DomainError("start and goal are the same point")
    t0 = time.perf_counter()
    solver, speed2, b = _geodesic_nlp(terrain, o.intervals, o.degree, o.scheme, o.tol,
                                      o.max_iter, o.verbose)
    N, d, h = o.intervals, o.degree, 1.0 / o.intervals
    # Initial guess: the polyline parameterised by its 3D arc length, so that it has
    # (nearly) the constant speed the constraints ask for.
    gx, gy = guess if guess is not None else (np.array([start[0], goal[0]]),
                                              np.array([start[1], goal[1]]))
    planar = np.r_[0, np.cumsum(np.hypot(np.diff(gx), np.diff(gy)))]
    fine = np.linspace(0, planar[-1], 4001)
    fx, fy = np.interp(fine, planar, gx), np.interp(fine, planar, gy)
    fz = terrain(fx, fy)
    arc3 = np.r_[0, np.cumsum(np.sqrt(np.diff(fx) ** 2 + np.diff(fy) ** 2 + np.diff(fz) ** 2))]
    L0 = float(arc3[-1])
    tau_m = np.linspace(0, 1, N + 1)
    tau_c = (tau_m[:-1, None] + h * b.tau[None, 1:]).ravel()

    def at(t):
        return np.interp(t * L0, arc3, fx), np.interp(t * L0, arc3, fy)

    xm, ym = at(tau_m)
    xc, yc = at(tau_c)
    ux = np.interp(tau_c * L0, arc3, np.gradient(fx, arc3)) * L0
    uy = np.interp(tau_c * L0, arc3, np.gradient(fy, arc3)) * L0
    w0 = np.r_[np.column_stack([xm, ym]).ravel(), np.column_stack([xc, yc]).ravel(),
               np.column_stack([ux, uy]).ravel(), L0]
    try:
        lbx = np.full(w0.shape, -np.inf)
        lbx[-1] = 0.0                                   # L >= 0: the speed condition is L^2
        out = solver(x0=w0, lbg=0, ubg=0, lbx=lbx, p=np.r_[start, goal])
        stats = solver.stats()
    except RuntimeError as exc:
        return _result(terrain, "collocation", o.scheme, np.array([start[0]]),
                       np.array([start[1]]), False, f"IPOPT error: {exc}", math.nan, 0,
                       time.perf_counter() - t0, {})
    wv = np.asarray(out["x"]).ravel()
    Xm_v = wv[: 2 * (N + 1)].reshape(N + 1, 2)
    Xc_v = wv[2 * (N + 1): 2 * (N + 1) + 2 * N * d].reshape(N * d, 2)
    L_v = float(wv[-1])
    # Independent length: 24-point Gauss rule along the interpolating polynomials.
    nodes, weights = np.polynomial.legendre.leggauss(24)
    t = (nodes + 1) / 2
    V, dV = b.values(t), b.derivatives(t)
    dense = 0.0
    px, py = [], []
    for k in range(N):
        coef = np.vstack([Xm_v[k], Xc_v[k * d:(k + 1) * d]])          # (d + 1, 2)
        q, dq = V @ coef, dV @ coef / h
        speed = np.sqrt(np.asarray(speed2.map(len(t))(q[:, 0], q[:, 1], dq.T))).ravel()
        dense += float(np.dot(weights / 2, speed) * h)
        fine = b.values(np.linspace(0, 1, 6)[:-1]) @ coef
        px.extend(fine[:, 0])
        py.extend(fine[:, 1])
    px.append(Xm_v[-1, 0])
    py.append(Xm_v[-1, 1])
    quad_err = abs(dense - L_v) / dense
    ok = bool(stats.get("success")) and quad_err <= length_tol
    message = (f"converged: IPOPT {stats.get('return_status')}, length check {quad_err:.1e}"
               if ok else f"IPOPT {stats.get('return_status')}, length check {quad_err:.1e}")
    return _result(terrain, "collocation", o.scheme, np.array(px), np.array(py), ok, message,
                   dense, int(stats.get("iter_count", 0)), time.perf_counter() - t0,
                   {"intervals": N, "degree": d, "nlp_length": L_v,
                    "quadrature_rel_error": quad_err})


def shoot_geodesic(terrain: Terrain, start: Point, goal: Point, *, heading: float,
                   length: float, tol: float = 1e-10, max_iter: int = 30,
                   points: int = 401) -> PlanResult:
    """Geodesic shooting from ``start`` with unknowns (initial heading, length), Newton
    from the given guesses (for example a collocation result's)."""
    t0 = time.perf_counter()
    residual = _geodesic_residual(terrain, points)
    unknown = np.array([heading, length], float)
    history = []
    ok, message = False, f"no convergence in {max_iter} Newton iterations"
    for _ in range(max_iter):
        try:
            r, Jm, path = (np.asarray(v) for v in residual(*unknown, start, goal))
        except RuntimeError as exc:
            message = f"integration failed: {str(exc).splitlines()[-1]}"
            break
        miss = float(np.linalg.norm(r))
        history.append((float(unknown[0]), miss))
        if miss <= tol:
            ok, message = True, f"converged: terminal miss {miss:.2e}"
            break
        step = np.linalg.solve(Jm, -r.ravel())
        unknown = unknown + step
        if unknown[1] <= 0:
            message = "the length became negative"
            break
    x = np.r_[start[0], path[0]] if history else np.array([start[0]])
    y = np.r_[start[1], path[1]] if history else np.array([start[1]])
    result = _result(terrain, "shooting", "geodesic", x, y, ok, message,
                     float(unknown[1]) if ok else math.nan, len(history),
                     time.perf_counter() - t0, {"heading0": float(unknown[0])})
    result.history = history
    result.terminal_miss = history[-1][1] if history else math.nan
    return result


def plan_geodesic(terrain: Terrain, start: Point, goal: Point, *,
                  options: CollocationOptions | None = None,
                  guess: tuple[np.ndarray, np.ndarray] | None = None) -> PlanResult:
    """Collocation, then geodesic shooting from its heading and length; the shooting result
    (with the collocation's in ``info``) when it converges, else the collocation's."""
    direct = collocate_geodesic(terrain, start, goal, options=options, guess=guess)
    if direct.path is None or not math.isfinite(direct.length):
        return direct
    x, y = direct.path.x, direct.path.y
    heading = math.atan2(y[1] - y[0], x[1] - x[0])
    indirect = shoot_geodesic(terrain, start, goal, heading=heading, length=direct.length)
    indirect.info["collocation_length"] = direct.length
    indirect.info["collocation_converged"] = direct.converged
    if indirect.converged:
        indirect.info["length_rel_diff"] = abs(indirect.length - direct.length) / direct.length
        return indirect
    direct.message += f"; geodesic shooting from it: {indirect.message}"
    return direct
