"""The planner against the peers a user would pick instead (issue 13), in one run, at matched
accuracy (1e-6 and 1e-9 relative length error):

- ``scipy.integrate.solve_bvp`` on the geodesic equations x'' = -grad f (x'^T H x') /
  (1 + |grad f|^2) (any affine parameter), from the grid-graph path, the 30-line script a
  user would write (its Jacobian by solve_bvp's own finite differences); its tolerance is
  tightened 1e-4, 1e-6, ... until the length meets the target;
- a plain CasADi Opti transcription of the polar problem, trapezoid and Hermite-Simpson,
  from the same grid path, its N doubled until the length meets the target.

The reference length is Clairaut's exact geodesic on the paraboloid, elsewhere the planner's
unconstrained geodesic (collocation then geodesic shooting, a different formulation from
the polar default's). The planner's time is the default ``planner.plan`` (polar, every
winding, the grid-graph start and every certificate), and beside it the bare solve of the
returned winding from the same grid-graph start without the value-function check. The
peers' times include the grid-graph path they start from. A peer that never meets a target
is recorded as such. Each time is the least of two warm runs; at 1e-9 the default and the
rung each peer met it with are then timed again in turn, the least of INTERLEAVED_RUNS
each. The quick run takes one case."""

import math

import casadi as ca
import numpy as np
from conftest import QUICK, interleaved_timing, warm_timing
from scipy.integrate import solve_bvp

from planner.api import plan
from planner.charts import PolarChart
from planner.clairaut import geodesic as clairaut_geodesic
from planner.collocation import direct_starts
from planner.compare import all_cases
from planner.geodesic import plan_geodesic
from planner.lattice import INFORMED_RESOLUTION, shortest_path
from planner.problem import Formulation, Problem
from planner.scenarios import SCENARIOS
from planner.shooting import FastOptions, shoot

TARGETS = (1e-6, 1e-9)
BVP_TOLERANCES = (1e-4, 1e-6, 1e-8, 1e-10)
OPTI_INTERVALS = {"hermite-simpson": (25, 50, 100, 200, 400, 800),
                  "trapezoid": (50, 200, 800, 3200)}


def _bvp_length(terrain, start, goal, path_x, path_y, tol: float) -> float:
    """solve_bvp on the geodesic equations from the polyline (path_x, path_y)."""
    seg = np.hypot(np.diff(path_x), np.diff(path_y))
    tau = np.r_[0, np.cumsum(seg)] / seg.sum()
    tau, keep = np.unique(tau, return_index=True)
    px, py = path_x[keep], path_y[keep]
    guess = np.vstack([px, py, np.gradient(px, tau), np.gradient(py, tau)])

    def rhs(_, Y):
        _, g, h = terrain.derivatives(Y[0], Y[1])
        u, v = Y[2], Y[3]
        quad = u * u * h[:, 0] + 2 * u * v * h[:, 1] + v * v * h[:, 2]
        scale = quad / (1 + g[:, 0] ** 2 + g[:, 1] ** 2)
        return np.vstack([u, v, -g[:, 0] * scale, -g[:, 1] * scale])

    def bc(a, b):
        return np.array([a[0] - start[0], a[1] - start[1], b[0] - goal[0], b[1] - goal[1]])

    sol = solve_bvp(rhs, bc, tau, guess, tol=tol, max_nodes=200000)
    if not sol.success:
        return math.nan
    nodes, weights = np.polynomial.legendre.leggauss(16)
    mesh = sol.x
    a, b = mesh[:-1, None], mesh[1:, None]
    t = ((a + b) / 2 + (b - a) / 2 * nodes[None, :]).ravel()
    Y = sol.sol(t)
    _, g, _ = terrain.derivatives(Y[0], Y[1])
    speed = np.sqrt(Y[2] ** 2 + Y[3] ** 2 + (g[:, 0] * Y[2] + g[:, 1] * Y[3]) ** 2)
    return float(np.sum(speed.reshape(len(mesh) - 1, -1) * weights[None, :]
                        * (b - a) / 2))


def _opti_length(problem: Problem, s_guess, q_guess, N: int, scheme: str) -> float:
    """The polar problem min int L(s, q, q') ds by a plain Opti transcription on N uniform
    intervals: trapezoid, or Hermite-Simpson (separated form, midpoint variables); its
    length recomputed by the scheme's own quadrature."""
    (s0, q0), (s1, q1) = problem.forward
    form, cp = problem.formulation, ca.DM(problem.chart.params)
    opti = ca.Opti()
    s = np.linspace(s0, s1, N + 1)
    h = (s1 - s0) / N
    Q, P = opti.variable(N + 1), opti.variable(N + 1)
    L = form.running_cost.map(N + 1)(s[None, :], Q.T, P.T, ca.repmat(cp, 1, N + 1))
    if scheme == "trapezoid":
        opti.subject_to(Q[1:] - Q[:-1] == h / 2 * (P[1:] + P[:-1]))
        J = h / 2 * (ca.sum2(L) * 2 - L[0] - L[-1])
    else:
        Qm, Pm = opti.variable(N), opti.variable(N)
        sm = (s[:-1] + s[1:]) / 2
        Lm = form.running_cost.map(N)(sm[None, :], Qm.T, Pm.T, ca.repmat(cp, 1, N))
        opti.subject_to(Qm == (Q[1:] + Q[:-1]) / 2 + h / 8 * (P[:-1] - P[1:]))
        opti.subject_to(Q[1:] - Q[:-1] == h / 6 * (P[:-1] + 4 * Pm + P[1:]))
        J = h / 6 * (ca.sum2(L[:-1]) + 4 * ca.sum2(Lm) + ca.sum2(L[1:]))
        opti.set_initial(Qm, np.interp(sm, s_guess, q_guess))
    opti.subject_to(Q[0] == q0)
    opti.subject_to(Q[-1] == q1)
    opti.minimize(J)
    opti.set_initial(Q, np.interp(s, s_guess, q_guess))
    opti.set_initial(P, np.gradient(np.interp(s, s_guess, q_guess), s))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-12,
                                                  "max_iter": 500})
    try:
        return float(opti.solve().value(J))
    except RuntimeError:
        return math.nan


def _first_meeting(target: float, reference: float, ladder, solve, start_s: float) -> dict:
    """The cheapest rung of ``ladder`` whose length is within ``target`` of the reference,
    and its time plus ``start_s`` (the grid path it starts from); None when none is."""
    for rung in ladder:
        length, elapsed = warm_timing(lambda rung=rung: solve(rung))
        error = abs(length - reference) / reference if math.isfinite(length) else math.inf
        if error <= target:
            return {"setting": rung, "time_s": elapsed + start_s, "rel_error": error}
    return {"setting": None, "time_s": None, "rel_error": None}


#: Timings of the default and of each peer's rung at 1e-9, taken in turn: this machine's
#: speed changes within a process by up to 1.4x, and timed apart the default and a peer
#: had caught different phases (horseshoe 20 at 1.47x and 0.96x of solve_bvp in two runs
#: of the same code).
INTERLEAVED_RUNS = 5


def _case_row(name: str, case) -> dict:
    """The planner's and the peers' figures on one comparison case."""
    terrain = SCENARIOS[name].build()
    problem = Problem(Formulation(terrain, PolarChart()), case.start_rad, case.goal_rad)
    start = tuple(float(v) for v in problem.chart.to_world(*problem.start))
    goal = tuple(float(v) for v in problem.chart.to_world(*problem.goal))
    ours, ours_s = warm_timing(lambda: plan(terrain, chart_start=case.start_rad,
                                            chart_goal=case.goal_rad))
    geo = plan_geodesic(terrain, start, goal)
    reference = geo.length
    if name == "paraboloid" and ours.converged:
        reference = clairaut_geodesic(lambda r: 2 * r, problem.start[0], problem.goal[0],
                                      ours.info["turn"]).length
    lattice, lattice_s = warm_timing(lambda: shortest_path(
        terrain, start, goal, spacing=math.dist(start, goal) / INFORMED_RESOLUTION))
    bare_s = None
    if ours.converged:
        bare = FastOptions(windings=(problem.winding_of(ours.info["turn"]),),
                           value_gradient=False)
        _, bare_s = warm_timing(lambda: shoot(problem, options=bare, direct=direct_starts))
    row = {"scenario": name, "figure": case.figure, "reference_m": reference,
           "planner_s": ours_s, "planner_one_winding_s": bare_s, "grid_path_s": lattice_s,
           "planner_converged": bool(ours.converged),
           "planner_rel_error": abs(ours.length - reference) / reference
           if ours.converged else None}
    s_guess, q_guess = problem.chart.to_chart(lattice.x, lattice.y)
    q_guess = np.unwrap(q_guess) + problem.start[1] - q_guess[0]
    order = np.argsort(s_guess)
    guess = (s_guess[order], q_guess[order])
    for target in TARGETS:
        key = f"{target:g}"
        row[f"solve_bvp@{key}"] = _first_meeting(
            target, reference, BVP_TOLERANCES,
            lambda tol: _bvp_length(terrain, start, goal, lattice.x, lattice.y, tol),
            lattice_s)
        if ours.converged:          # the polar peers need an r-monotone path
            for scheme, ladder in OPTI_INTERVALS.items():
                row[f"opti_{scheme}@{key}"] = _first_meeting(
                    target, reference, ladder, lambda N, scheme=scheme: _opti_length(
                        problem, *guess, N, scheme), lattice_s)

    def from_the_grid(solve):
        """A peer's solve with the grid-graph path it starts from."""
        def run():
            found = shortest_path(terrain, start, goal,
                                  spacing=math.dist(start, goal) / INFORMED_RESOLUTION)
            solve(found)
        return run

    # The ratios at 1e-9 from timings taken in turn (INTERLEAVED_RUNS).
    runs = {"planner": lambda: plan(terrain, chart_start=case.start_rad,
                                    chart_goal=case.goal_rad)}
    bvp = row["solve_bvp@1e-09"]["setting"]
    if bvp is not None:
        runs["solve_bvp@1e-09"] = from_the_grid(
            lambda found: _bvp_length(terrain, start, goal, found.x, found.y, bvp))
    for scheme in OPTI_INTERVALS:
        key = f"opti_{scheme}@1e-09"
        if key in row and row[key]["setting"] is not None:
            runs[key] = from_the_grid(lambda found, N=row[key]["setting"], scheme=scheme:
                                      _opti_length(problem, *guess, N, scheme))
    timed = interleaved_timing(runs, INTERLEAVED_RUNS)
    row["planner_s"] = timed.pop("planner")
    for key, seconds in timed.items():
        row[key]["time_s"] = seconds
    return row


def test_the_default_against_solve_bvp_and_opti(record):
    cases = [c for c in all_cases() if not QUICK or (c[0], c[1].figure) == ("paraboloid", "12")]
    rows = []
    for name, case in cases:
        row = _case_row(name, case)
        rows.append(row)
        print(name, case.figure, {k: (v["time_s"] if isinstance(v, dict) else v)
                                  for k, v in row.items()}, flush=True)
    record("peers", {"rows": rows})
    for row in rows:
        if row["planner_converged"]:
            assert row["planner_rel_error"] <= 1e-9, row
