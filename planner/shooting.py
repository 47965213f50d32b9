"""Indirect shooting by variation of extremals (paper figures 5 and 8, tables 1 to 4).

The unknown is the initial costate lambda(s_start). One forward integration of state,
costate and accumulated 3D length (a CasADi integrator) gives the terminal state; the
variational equations, integrated alongside when asked, give d q(s) / d lambda(s_start)
exactly (CasADi automatic differentiation of the right-hand side).

Two modes:

* ``fast`` (default): per winding, a predictor for lambda(s_start) from the costate frozen
  along the straight chart line (exact on surfaces of revolution) and from the straight
  line's own costate, then Newton with exact sensitivities, safeguarded so that it never
  leaves the feasible band: a step that fails is halved, a bracket is bisected, and when
  Newton fails a scan of the band finds brackets. Terminal tolerance 1e-10.
* ``paper``: the paper's algorithm as published: bracketing from gamma in steps Delta
  until the miss is below zeta (at most M steps), Newton-Raphson (at most N iterations)
  to epsilon, random restarts gamma ~ U(0, 1) delta from a seeded generator; the root of
  the paper's quadratic selected by table 5 and the acute/obtuse rule.

Newton is written here rather than with casadi.rootfinder because the safeguards (band,
bracket, step halving) and the per-iteration record need to sit between iterations.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from functools import cached_property

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from .certify import CertifiedPath, ChartCandidate, best, certify_chart, pruned
from .collocation import collocate
from .compiled import CompileError, compiled
from .errors import (
    OptionError,
    SolverFailure,
    deadline_of,
    raise_if_interrupted,
    seconds_left,
)
from .lattice import InformedStart, informed_start
from .problem import (
    BAND_EDGE,
    CLOSED_FORM,
    LOWER_ROOT,
    UPPER_ROOT,
    Formulation,
    Problem,
    batch,
    wrap_angle,
)
from .result import Extremal, PlanResult

INTEGRATORS = ("cvodes", "rk", "euler")
#: Output samples of an adaptive integration per feature length of the terrain, and at most.
SAMPLES_PER_FEATURE = 4
MAX_OUTPUT_POINTS = 4097
#: The most fixed steps (rk, euler) one integration may take.
MAX_FIXED_STEPS = 1_000_000


@dataclass(frozen=True)
class IntegratorOptions:
    """How extremals are integrated.

    ``method`` "cvodes" (adaptive, ``abstol``/``reltol``), "rk" (CasADi's fixed-step RK4)
    or "euler" (explicit Euler, the scheme behind the paper's figure 6), with ``steps``
    fixed steps or a fixed ``step`` size in s. ``points`` is the number of output samples
    of an adaptive integration. CVODES runs Adams with functional iteration (the extremal
    ODE is not stiff: 3 to 4 times faster than BDF here, and more accurate at the same
    tolerances); ``stiff=True`` selects BDF with Newton iteration. ``jit=True`` compiles the
    right-hand side with the machine's C compiler (``compiler``) for CVODES, cached on disk
    (:mod:`planner.compiled`); where that fails (no compiler) the integrator is built
    without it and ``jit_active`` and ``jit_error`` say so.

    With CVODES the variational (sensitivity) equations are integrated in a second pass at
    ``sensitivity_tol``: they feed only Newton's derivative and the Jacobi check, and held
    to the path's own tolerance they would set the step size wherever the terrain's third
    derivatives jump (every knot of a bicubic B-spline: 5x the steps at 1024^2 samples).
    The integrations that only search (the band scan, the band edges) are held to it too.
    """

    method: str = "cvodes"
    abstol: float = 1e-13
    reltol: float = 1e-13
    max_num_steps: int = 5000
    steps: int = 400
    step: float | None = None
    points: int = 201
    stiff: bool = False
    jit: bool = False
    compiler: str = "gcc"
    sensitivity_tol: float = 1e-8

    def __post_init__(self) -> None:
        if self.method not in INTEGRATORS:
            raise OptionError(f"integrator must be one of {INTEGRATORS}, got {self.method!r}")
        if not (self.abstol > 0 and self.reltol > 0 and self.sensitivity_tol > 0):
            raise OptionError("integrator tolerances must be positive")
        if self.steps < 1 or self.points < 2 or self.max_num_steps < 1:
            raise OptionError("steps >= 1, points >= 2 and max_num_steps >= 1 are required")
        if self.steps > MAX_FIXED_STEPS:
            raise OptionError(f"steps must be at most {MAX_FIXED_STEPS}, got {self.steps}")
        if self.step is not None and not self.step > 0:
            raise OptionError(f"step must be positive, got {self.step}")

    def cvodes_options(self, sensitivity: bool = False) -> dict:
        tol = (self.sensitivity_tol,) * 2 if sensitivity else (self.abstol, self.reltol)
        opts = {"abstol": tol[0], "reltol": tol[1],
                "max_num_steps": self.max_num_steps, "disable_internal_warnings": True,
                "show_eval_warnings": False}
        if not self.stiff:
            opts.update(linear_multistep_method="adams", nonlinear_solver_iteration="functional")
        return opts

    def fixed_steps(self, span: float) -> int:
        """The fixed steps over ``span``; OptionError beyond MAX_FIXED_STEPS (a step of
        1e-9 over the paraboloid's 20.5 asked for 153 GiB)."""
        steps = max(1, math.ceil(span / self.step - 1e-9)) if self.step else self.steps
        if steps > MAX_FIXED_STEPS:
            raise OptionError(f"step {self.step:g} needs {steps} fixed steps over a span of "
                              f"{span:g}; at most {MAX_FIXED_STEPS} are allowed")
        return steps


@dataclass
class Trajectory:
    """One integrated extremal in the direction of increasing s."""

    lam0: float
    s: np.ndarray
    q: np.ndarray
    lam: np.ndarray
    length: np.ndarray
    feasible: bool
    reason: str = ""
    dq_dlam0: np.ndarray | None = None

    @property
    def q_end(self) -> float:
        return float(self.q[-1])


@contextlib.contextmanager
def stderr_silenced():
    """File descriptor 2 sent to the null device: an integration that fails inside the
    rootfinder (a trial iterate whose path leaves the band) makes CasADi write the inputs
    of every enclosing Function to stderr, dozens of lines for one recoverable step; the
    failure itself still reaches Python as an exception or a NaN residual. Process-wide
    while it lasts (the planner evaluates in one thread)."""
    sys.stderr.flush()
    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


class _NewtonResidual(ca.Callback):
    """G(lambda0, par) -> (miss, states) for ``casadi.rootfinder``, evaluated by the
    integrator's own functions: the miss q(s_last) - target at the path's tolerance, and
    (its Jacobian, :class:`_NewtonJacobian`) d miss / d lambda0 from the variational
    equations at ``sensitivity_tol``, exactly as the safeguarded Newton gets them. par =
    (s_first, q_first, s_last, target, chart parameters (2), branch); only lambda0 and the
    miss are differentiable. Every evaluation is recorded (the Newton history) and counted
    as one integration; an initial costate outside the band is NaN without integrating."""

    def __init__(self, integ: ExtremalIntegrator, steps: int, max_step: float) -> None:
        ca.Callback.__init__(self)
        self.integ, self.steps, self.max_step = integ, steps, max_step
        self.columns = integ.function(False, steps, max_step).size2_out(0)
        self.records: list[tuple[float, float]] = []
        self.construct("newton_residual", {"is_diff_in": [True, False],
                                           "is_diff_out": [True, False]})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 2

    def get_name_in(self, i: int) -> str:
        return ("lam0", "par")[i]

    def get_name_out(self, i: int) -> str:
        return ("miss", "states")[i]

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity.dense(7, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity.dense(4, self.columns)

    def start(self, arg, sensitivity: bool) -> tuple[list[float], list[float]] | None:
        """(x0, p) of the integrator, or None outside the band."""
        lam0 = float(arg[0])
        s0, q0, s1, _, c0, c1, branch = (float(v) for v in np.asarray(arg[1]).ravel())
        A0 = float(self.integ.formulation.metric(s0, q0, [c0, c1])[0])
        if not lam0**2 < A0 * (1 - BAND_EDGE):
            return None
        return [q0, lam0, 0.0, 0.0] + ([0.0, 1.0] if sensitivity else []), \
            [s0, s1 - s0, c0, c1, branch]

    def eval(self, arg):
        target = float(np.asarray(arg[1]).ravel()[3])
        states = ca.DM.nan(4, self.columns)
        begin = self.start(arg, False)
        if begin is not None:
            self.integ.integrations += 1
            try:
                with stderr_silenced():
                    states = self.integ.function(False, self.steps, self.max_step)(
                        x0=begin[0], p=begin[1])["xf"]
            except RuntimeError:
                pass
        end = np.asarray(states[:, -1]).ravel()
        miss = end[0] - target if np.all(np.isfinite(end)) and end[3] <= 0 else math.nan
        self.records.append((float(arg[0]), miss))
        return [ca.DM(miss), states]

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name, inames, onames, opts) -> ca.Function:
        self.jacobian_callback = _NewtonJacobian(self, name, inames, onames)
        return self.jacobian_callback


class _NewtonJacobian(ca.Callback):
    """d miss / d lambda0 of :class:`_NewtonResidual` by the variational pass (the other
    blocks are structurally zero: par and the states are declared non-differentiable)."""

    def __init__(self, residual: _NewtonResidual, name: str, inames, onames) -> None:
        ca.Callback.__init__(self)
        self.residual, self.inames, self.onames = residual, list(inames), list(onames)
        self.construct(name, {})

    def get_n_in(self) -> int:
        return 4

    def get_n_out(self) -> int:
        return 4

    def get_name_in(self, i: int) -> str:
        return self.inames[i]

    def get_name_out(self, i: int) -> str:
        return self.onames[i]

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return self.residual.get_sparsity_in(i) if i < 2 else \
            self.residual.get_sparsity_out(i - 2)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        rows = (1, 1, 4 * self.residual.columns, 4 * self.residual.columns)[i]
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity(rows, (1, 7, 1, 7)[i])

    def eval(self, arg):
        slope = math.nan
        r = self.residual
        begin = r.start(arg, True)
        if begin is not None:
            r.integ.integrations += 1
            try:
                with stderr_silenced():
                    xs = r.integ.function(True, r.steps, r.max_step)(x0=begin[0],
                                                                     p=begin[1])["xf"]
                slope = float(xs[4, -1])
            except RuntimeError:
                pass
        return [ca.DM(slope)] + [ca.DM(self.get_sparsity_out(i)) for i in (1, 2, 3)]


class ExtremalIntegrator:
    """Integrators of the extremal ODE for one formulation, built once and reused for every
    problem, initial costate, winding and Newton iteration.

    The ODE is written in tau in [0, 1], s = s0 + tau ds, with the interval, the chart
    parameters and the control law as parameters. States: q, lambda, accumulated length,
    and a band monitor that grows only where 1 - lambda^2 / A < BAND_EDGE; with
    ``sensitivity`` also d q / d lambda0 and d lambda / d lambda0.
    """

    def __init__(self, formulation: Formulation, options: IntegratorOptions) -> None:
        self.formulation = formulation
        self.options = options
        self._cache: dict[tuple[bool, int], ca.Function] = {}
        self.integrations = 0.0
        self.jit_active = False
        self.jit_cached = False
        self.jit_error = ""

    def _dae(self, sensitivity: bool) -> tuple:
        S = self.formulation.sym
        tau = S.sym("tau")
        # Separate symbols, since MX graphs differentiate only with respect to symbols.
        q, lam, length, band, dq_dl0, dlam_dl0 = (S.sym(n) for n in (
            "q", "lam", "length", "band", "dq_dlam0", "dlam_dlam0"))
        P = S.sym("P", 5)            # s0, ds, cp (2), branch
        s, ds = P[0] + tau * P[1], P[1]
        dq, dlam, L, margin = self.formulation.extremal_rhs(s, q, lam, P[2:4], P[4])
        flow = ca.vertcat(ds * dq, ds * dlam)
        ode = [flow, ds * L, ds * ca.fmax(0, BAND_EDGE - margin)]
        X = [q, lam, length, band]
        if sensitivity:
            ode.append(ca.jtimes(flow, ca.vertcat(q, lam), ca.vertcat(dq_dl0, dlam_dl0)))
            X += [dq_dl0, dlam_dl0]
        return tau, ca.vertcat(*X), P, ca.vertcat(*ode)

    def function(self, sensitivity: bool, steps: int, max_step: float = 0.0,
                 search: bool = False) -> ca.Function:
        """F(x0, p) -> xf with the states at every output point (columns); adaptive steps
        at most ``max_step`` in tau (0: unbounded); ``search``: the plain pass at the
        sensitivity tolerance (see :meth:`run`)."""
        cvodes = self.options.method == "cvodes"
        key = (sensitivity, 0 if cvodes else steps, max_step if cvodes else 0.0,
               search and cvodes)
        return self.cached(key, lambda: self._build(sensitivity, steps, max_step,
                                                    search=search))

    def max_step(self, problem: Problem) -> float:
        """The largest adaptive step in tau: the terrain's feature length over the larger of
        the start-goal distance and the span of s (about the world distance a step of 1 in
        tau covers along a path that does not wind), rounded down to a power of two so that
        few integrators are built. 0 (unbounded) for a terrain without a feature length.

        On flat ground the extremal's right-hand side vanishes and CVODES' steps grow
        without bound; this keeps them from stepping over a ridge narrower than a step.
        The output grid has SAMPLES_PER_FEATURE points per such step (at least
        ``IntegratorOptions.points``), so that the certificate's independent length check
        resolves the terrain too."""
        feature = self.formulation.terrain.feature_length
        if feature is None:
            return 0.0
        first, last = (np.asarray(problem.chart.to_world(*p), float) for p in problem.forward)
        (s0, _), (s1, _) = problem.forward
        scale = max(float(np.linalg.norm(last - first)), s1 - s0)
        ratio = feature / scale
        return 0.0 if ratio >= 1 else 2.0 ** math.floor(math.log2(ratio))

    def _build(self, sensitivity: bool, steps: int, max_step: float,
               differentiable: bool = False, search: bool = False) -> ca.Function:
        """The integrator; ``differentiable``: for CasADi's own sensitivities (the
        rootfinder's), built from the symbolic DAE (never the compiled right-hand side,
        which has no derivatives) and with the sensitivities outside CVODES' error test."""
        o = self.options
        tau, X, P, ode = self._dae(sensitivity)
        if o.method == "euler":
            h = 1.0 / steps
            step = ca.Function("euler_step", [X, ca.vertcat(tau, P)],
                               [X + h * ode])
            grid = np.linspace(0, 1, steps + 1)[:-1]
            acc = step.mapaccum("euler", steps)
            x0, p = self.formulation.sym.sym("x0", X.shape[0]), self.formulation.sym.sym("p", 5)
            params = ca.vertcat(ca.DM(grid).T, ca.repmat(p, 1, steps))
            xs = ca.horzcat(x0, acc(x0, params))
            return ca.Function("extremal_euler", [x0, p], [xs], ["x0", "p"], ["xf"])
        dae = {"t": tau, "x": X, "p": P, "ode": ode}
        if o.method == "rk":
            grid = np.linspace(0, 1, steps + 1)
            # NaN steps past the band edge are detected from the trajectory; CasADi's own
            # warning for each (12,887 lines on the horseshoe) is not shown.
            opts = {"number_of_finite_elements": 1, "show_eval_warnings": False}
        else:
            grid = np.linspace(0, 1, max(o.points, min(
                round(SAMPLES_PER_FEATURE / max_step) + 1 if max_step > 0 else 0,
                MAX_OUTPUT_POINTS)))
            opts = o.cvodes_options(sensitivity or search)
            opts["fsens_err_con"] = not differentiable
            if max_step > 0:
                opts["max_step_size"] = max_step
            if o.jit and not differentiable:
                S = self.formulation.sym
                none = S.sym("none", 0)
                rhs = ca.Function("extremal_ode_sens" if sensitivity else "extremal_ode",
                                  [tau, X, none, P, none], [ode, none, none, none],
                                  ca.dyn_in(), ca.dyn_out())
                try:
                    rhs, self.jit_cached = compiled(rhs, o.compiler)
                    self.jit_active = True
                    return ca.integrator("extremal", o.method, rhs, 0.0, grid[1:], opts)
                except CompileError as exc:       # no working compiler: plain evaluation
                    self.jit_active, self.jit_error = False, str(exc)
        return ca.integrator("extremal", o.method, dae, 0.0, grid[1:], opts)

    def run(self, problem: Problem, lam0: float, *, branch: float = CLOSED_FORM,
            sensitivity: bool = False, search: bool = False) -> Trajectory:
        """Integrate from the first point of ``problem`` (in increasing s) with
        lambda(s_first) = lam0. Never raises for an infeasible costate: the trajectory
        says ``feasible = False`` and why. ``search``: held only to the sensitivity
        tolerance, for integrations that locate brackets and bound the reach (the band
        scan, the band edges): never a path that is returned or certified, and 9x faster
        on the horseshoe's band scan, whose near-tangent extremals are the costliest."""
        (s0, q0), (s1, _) = problem.forward
        span = s1 - s0
        max_step, steps = self._grid(problem)
        A0 = float(self.formulation.metric(s0, q0, problem.chart.params)[0])
        if not (lam0**2 < A0 * (1 - BAND_EDGE)):
            return self._infeasible(lam0, s0, q0,
                                    f"lambda0 = {lam0:.6g} is outside the feasible band "
                                    f"|lambda| < sqrt(A) = {math.sqrt(A0):.6g} at the start")
        x0 = [q0, lam0, 0.0, 0.0] + ([0.0, 1.0] if sensitivity else [])
        p = [s0, span, *problem.chart.params, branch]
        self.integrations += 2 if sensitivity else 1
        two_pass = sensitivity and self.options.method == "cvodes"
        try:
            xs = self.function(sensitivity, steps, max_step, search and not sensitivity)(
                x0=x0, p=p)["xf"].full()
            if two_pass:          # the path at the path's tolerance, see IntegratorOptions
                xs[:4] = self.function(False, steps, max_step)(x0=x0[:4],
                                                               p=p)["xf"].full()
        except RuntimeError as exc:
            return self._infeasible(lam0, s0, q0, f"integration failed: {_first_line(exc)}")
        return self._trajectory(problem, lam0, xs, sensitivity)

    def _trajectory(self, problem: Problem, lam0: float, xs: np.ndarray,
                    sensitivity: bool = False) -> Trajectory:
        """The Trajectory of the states ``xs`` at the output points (after the first)."""
        (s0, q0), (s1, _) = problem.forward
        span = s1 - s0
        if self.options.method != "euler":
            x0 = [q0, lam0, 0.0, 0.0] + ([0.0, 1.0] if sensitivity else [])
            xs = np.hstack([np.array(x0)[:, None], xs])
        tau = np.linspace(0, 1, xs.shape[1])
        traj = Trajectory(lam0, s0 + tau * span, xs[0], xs[1], xs[2], True,
                          dq_dlam0=xs[4] if sensitivity else None)
        if not np.all(np.isfinite(xs)):
            traj.feasible, traj.reason = False, "non-finite state along the extremal"
        elif xs[3, -1] > 0:
            k = int(np.argmax(xs[3] > 0))
            traj.feasible = False
            traj.reason = (f"the costate left its feasible band (|lambda| -> sqrt(A): the path "
                           f"turns tangent to a level line of {problem.chart.s_label}) near "
                           f"{problem.chart.s_label} = {traj.s[max(k - 1, 0)]:.6g}")
        return traj

    def cached(self, key: tuple, build):
        """What ``build()`` makes from this integrator (a Function, a Callback), once per
        ``key``."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    def shooting_residual(self, problem: Problem) -> ca.Function:
        """G(lambda0, par) -> (miss, states): the terminal miss q(s_last) - target of the
        extremal from lambda(s_first) = lambda0, and its states at run()'s output points,
        with par = (s_first, q_first, s_last, target, chart parameters (2), branch), as a
        symbolic integrator call, differentiable in every input through CasADi's
        integrator sensitivities, so that the implicit function theorem differentiates the
        rootfinder's root in start and goal (:func:`parametric_solution`)."""
        max_step, steps = self._grid(problem)

        def build() -> ca.Function:
            integrate = self._build(False, steps, max_step, differentiable=True)
            lam0, par = ca.MX.sym("lam0"), ca.MX.sym("par", 7)
            s0, q0, s1, target = par[0], par[1], par[2], par[3]
            xs = integrate(x0=ca.vertcat(q0, lam0, 0, 0),
                           p=ca.vertcat(s0, s1 - s0, par[4:7]))["xf"]
            return ca.Function("shooting_residual", [lam0, par], [xs[0, -1] - target, xs],
                               ["lam0", "par"], ["miss", "states"])

        return self.cached(("residual", steps, max_step), build)

    def _grid(self, problem: Problem) -> tuple[float, int]:
        """The largest adaptive step and the fixed step count of ``problem``'s integrator."""
        steps = self.options.fixed_steps(problem.forward[1][0] - problem.forward[0][0])
        return self.max_step(problem), steps if self.options.method != "cvodes" else 0

    def newton(self, problem: Problem, tol: float, max_iter: int,
               differentiable: bool = False) -> ca.Function:
        """``casadi.rootfinder`` (its "newton" plugin, plain Newton steps without line
        search as the paper's Newton-Raphson, to |miss| <= ``tol`` in at most ``max_iter``
        iterations): R(lambda0 guess, par) -> (lambda0*, states at lambda0*). On the
        :class:`_NewtonResidual` (the integrator's own functions, the recorded history);
        ``differentiable``: on :meth:`shooting_residual`, for derivatives of the root."""
        max_step, steps = self._grid(problem)
        residual = self.shooting_residual(problem) if differentiable else \
            self.newton_residual(problem)
        return self.cached(("newton", steps, max_step, tol, max_iter, differentiable),
                           lambda: ca.rootfinder("shooting_newton", "newton", residual, {
                               "abstol": tol, "max_iter": max_iter, "error_on_fail": False,
                               "line_search": False, "show_eval_warnings": False}))

    def newton_residual(self, problem: Problem) -> _NewtonResidual:
        """The :class:`_NewtonResidual` of ``problem``'s integrator, built once."""
        max_step, steps = self._grid(problem)
        return self.cached(("newton residual", steps, max_step),
                           lambda: _NewtonResidual(self, steps, max_step))

    def solve_root(self, problem: Problem, lam0: float, target: float, *, tol: float,
                   max_iter: int, branch: float = CLOSED_FORM
                   ) -> tuple[Trajectory, list[tuple[float, float]], bool]:
        """Newton by ``casadi.rootfinder`` from ``lam0`` toward q(s_last) = ``target``: the
        trajectory at its last iterate, every evaluation's (lambda0, miss), and whether it
        met ``tol``. An iteration costs a plain integration and a sensitivity pass, as one
        of :meth:`run` with sensitivities; the path at the root is its auxiliary output."""
        (s0, q0), (s1, _) = problem.forward
        solver = self.newton(problem, tol, max_iter)
        residual = self.newton_residual(problem)
        residual.records.clear()
        par = [s0, q0, s1, target, *problem.chart.params, branch]
        try:
            root, states = solver(lam0, par)
        except RuntimeError as exc:
            return self._infeasible(lam0, s0, q0, f"rootfinder failed: {_first_line(exc)}"), \
                list(residual.records), False
        iterates = list(residual.records)
        traj = self._trajectory(problem, float(root), states.full())
        ok = bool(solver.stats().get("success")) and traj.feasible and \
            abs(traj.q_end - target) <= tol
        return traj, iterates, ok

    def costate_at(self, problem: Problem, lam0: float, s: np.ndarray) -> np.ndarray:
        """The costate of the extremal from lambda(s_first) = lam0 at the points ``s``
        (any order), from one adaptive integration with those output points."""
        (s0, q0), (s1, _) = problem.forward
        tau = (np.asarray(s, float) - s0) / (s1 - s0)
        grid = np.unique(tau[tau > 1e-15])
        tau_, X, P, ode = self._dae(False)
        o = self.options
        integ = ca.integrator("costate_at", "cvodes", {"t": tau_, "x": X, "p": P, "ode": ode},
                              0.0, grid, o.cvodes_options())
        lam = np.asarray(integ(x0=[q0, lam0, 0, 0], p=[s0, s1 - s0, *problem.chart.params,
                                                       CLOSED_FORM])["xf"])[1]
        return np.interp(tau, np.r_[0.0, grid], np.r_[lam0, lam])

    @staticmethod
    def _infeasible(lam0: float, s0: float, q0: float, reason: str) -> Trajectory:
        one = np.array([np.nan])
        return Trajectory(lam0, np.array([s0]), np.array([q0]), one, one, False, reason)


def integrator_for(formulation: Formulation,
                   options: IntegratorOptions | None = None) -> ExtremalIntegrator:
    """The ExtremalIntegrator of a formulation's terrain and chart with these options, built
    once and then reused by every solve, sweep and check on that terrain and chart, whatever
    the pole (a parameter of its integrators)."""
    options = options or IntegratorOptions()
    return formulation.terrain.cached(
        ("extremal integrator", formulation.chart.name, options),
        lambda: ExtremalIntegrator(formulation, options))


def _first_line(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[-1] if lines else type(exc).__name__


# ----------------------------------------------------------------------------- options

#: The tightest terminal tolerance fast mode accepts, in units of CVODES' relative
#: tolerance: below it the terminal miss is integration noise, and Newton "converges" on
#: whichever winding the noise happens to favour (tol 1e-16 returned the -270 deg extremal
#: of the paraboloid, 463.74, when the answer is 462.21).
TOLERANCE_OVER_RELTOL = 10.0


@dataclass(frozen=True)
class FastOptions:
    """Fast mode: terminal tolerance ``tol`` (radians in polar; relative to
    ``Problem.q_unit``, the largest end-point coordinate, in cartesian), at most ``max_iter``
    Newton iterations per start, ``scan_points`` costates in a band scan, the windings k
    searched (polar), an optional ``initial_costate`` that replaces the predictors (found
    by ``initial_source``), ``informed``: also start from the grid-graph shortest path
    (:mod:`planner.lattice`), whose initial slope predicts the costate of the globally
    shortest winding, ``value_gradient``: report ``value_gradient_check`` on a
    converged result (the implicit-function derivatives of the length, about 10
    integrations' worth; docs/method.md), and ``scan``: when a winding's predictors fail,
    look for brackets in a scan of the band (off: only the predictors, as when another
    search has already scanned)."""

    tol: float = 1e-10
    max_iter: int = 40
    scan_points: int = 32
    windings: tuple[int, ...] = (-1, 0, 1)
    initial_costate: float | None = None
    initial_source: str = "collocation"
    informed: bool = True
    value_gradient: bool = True
    scan: bool = True

    def __post_init__(self) -> None:
        if not self.tol > 0:
            raise OptionError(f"tol must be positive, got {self.tol}")
        if self.max_iter < 1 or self.scan_points < 2:
            raise OptionError("max_iter >= 1 and scan_points >= 2 are required")


@dataclass(frozen=True)
class PaperOptions:
    """The paper's algorithm parameters, defaults from its section 5.1."""

    gamma: float = 0.0
    zeta: float = 0.2
    epsilon: float = 1e-4
    Delta: float = 0.001
    M: int = 10000
    N: int = 100
    delta: float = 20.0
    max_restarts: int = 3
    seed: int = 0
    root: str = "table"        # "table" (table 5), "upper", "lower" or "both"

    def __post_init__(self) -> None:
        if not (self.zeta > 0 and self.epsilon > 0 and self.Delta > 0 and self.delta > 0):
            raise OptionError("zeta, epsilon, Delta and delta must be positive")
        if self.M < 1 or self.N < 1 or self.max_restarts < 0:
            raise OptionError("M >= 1, N >= 1 and max_restarts >= 0 are required")
        if self.root not in ("table", "upper", "lower", "both"):
            raise OptionError(f"root must be table, upper, lower or both, got {self.root!r}")
        if self.seed < 0:
            raise OptionError(f"seed must be a non-negative integer, got {self.seed}")


#: Default tolerance of the independent check of stationarity along a returned path.
SHOOTING_DH_DU_TOL = 1e-8


# ----------------------------------------------------------------------------- fast mode

class _TimeLimit(Exception):
    """The solve ran past its time limit."""


@dataclass
class _Found:
    """One extremal searched for: its trajectory (None when none was found) and why not,
    the integrations its search cost, which start found it, and its certificate."""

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


@dataclass
class _Solve:
    """One solve: the integrator, counts, the Newton record, and every extremal found with
    its certificate."""

    problem: Problem
    integrator: ExtremalIntegrator
    scan_points: int = 32
    miss_tol: float = 1e-10
    dH_du_tol: float = 1e-8
    mode: str = "fast"
    informed: InformedStart | None = None
    value_gradient: bool = True
    iterations: int = 0
    history: list[tuple[float, float]] = field(default_factory=list)
    deadline: float = math.inf
    found: list[_Found] = field(default_factory=list)
    info: dict = field(default_factory=dict)
    stop: str = ""

    @property
    def certified(self) -> list[CertifiedPath]:
        return [f.certified for f in self.found if f.certified is not None]

    def add(self, found: _Found) -> None:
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
            grid = None if self.informed is None else self.informed.length
            found.certified = certify_chart(self.problem, _candidate(self.problem, found,
                                                                     self.mode),
                                            miss_tol=self.miss_tol, dH_du_tol=self.dH_du_tol,
                                            grid_length=grid)
        self.found.append(found)

    def remaining(self) -> float | None:
        """Seconds left before the deadline (None without one) for a collocation started
        from here; raises _TimeLimit when none are."""
        if time.perf_counter() > self.deadline:
            raise _TimeLimit
        return seconds_left(self.deadline)

    def run(self, lam0: float, sensitivity: bool = True, branch: float = CLOSED_FORM,
            search: bool = False):
        raise_if_interrupted()
        if time.perf_counter() > self.deadline:
            raise _TimeLimit
        return self.integrator.run(self.problem, lam0, branch=branch, sensitivity=sensitivity,
                                   search=search)

    def root(self, lam0: float, target: float, tol: float, max_iter: int,
             branch: float = CLOSED_FORM) -> tuple[Trajectory, bool]:
        """Newton by ``casadi.rootfinder`` (:meth:`ExtremalIntegrator.solve_root`) from
        ``lam0``, its iterations and last iterate recorded."""
        raise_if_interrupted()
        if time.perf_counter() > self.deadline:
            raise _TimeLimit
        traj, iterates, ok = self.integrator.solve_root(
            self.problem, lam0, target, tol=tol, max_iter=max_iter, branch=branch)
        self.iterations += len(iterates)
        self.info["rootfinder_iterations"] = self.info.get("rootfinder_iterations", 0) + \
            len(iterates)
        # History in the mode's own terms: the paper's lambda and its miss, target - q_end.
        self.history += [(lam, miss) for lam, miss in iterates] if self.mode == "fast" \
            else [(-branch * lam, -miss) for lam, miss in iterates]
        return traj, ok

    @cached_property
    def band(self) -> float:
        """sqrt(A) at the first point: |lambda0| must stay below it."""
        (s0, q0), _ = self.problem.forward
        A0 = float(self.problem.formulation.metric(s0, q0, self.problem.chart.params)[0])
        return math.sqrt(A0) * (1 - 1e-9)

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
        t = np.linspace(-1, 1, self.scan_points + 2)[1:-1]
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


def edge_short_of(job: _Solve, side: float, target: float) -> Trajectory | None:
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
    nodes, weights = _GAUSS_64
    s = s0 + (nodes + 1) / 2 * (s1 - s0)
    q = q0 + (nodes + 1) / 2 * turn
    metric = batch(form.metric, s=s, q=q, cp=cp)
    A, B, C = metric["A"], metric["B"], metric["C"]
    D = A * C - B**2
    slope = turn / (s1 - s0)
    out = []
    A_ends = [float(form.metric(s0, q0, cp)[0]), float(form.metric(s1, q0 + turn, cp)[0])]
    bound = math.sqrt(min(A.min(), *A_ends)) * (1 - 1e-12)

    def excess(lam: float) -> float:
        p = (-B - lam * np.sqrt(D / (A - lam**2))) / A
        return float(np.dot(weights, p) * (s1 - s0) / 2 - turn)

    lo, hi = -bound, bound
    if np.all(np.isfinite([excess(lo), excess(hi)])) and excess(lo) * excess(hi) < 0:
        out.append((brentq(excess, lo, hi, xtol=1e-15, rtol=1e-15), "clairaut"))
    out.append((slope_costate(problem, slope), "straight"))
    return out


#: |miss| below which, after a tenfold decrease, a Newton iterate counts as inside the
#: region of quadratic convergence and CasADi's rootfinder polishes the root.
QUADRATIC_REGION = 1e-3


def _newton(job: _Solve, start: Trajectory, target: float, opts: FastOptions,
            bracket: tuple[Trajectory, Trajectory] | None = None,
            halvings: int = 12) -> tuple[Trajectory, str]:
    """Safeguarded Newton on miss(lambda0) = q(s_end) - target, a step that leaves the
    feasible band halved up to ``halvings`` times; inside the quadratic region
    (QUADRATIC_REGION) ``casadi.rootfinder`` takes over from the next iterate, and the
    safeguarded loop resumes if it fails outside that region (without it: its iterations
    count against ``opts.max_iter``). Returns the last trajectory and '' on success or the reason of
    failure."""
    traj = start
    lo = hi = None
    if bracket is not None:
        lo, hi = sorted(bracket, key=lambda t: t.lam0)
    best = math.inf
    stalls = 0
    quadratic = False
    polish = True
    k = 0                       # iterations spent, the rootfinder's included
    while k < opts.max_iter:
        k += 1
        miss = traj.q_end - target
        job.iterations += 1
        job.history.append((traj.lam0, miss))
        if abs(miss) <= opts.tol:
            return traj, ""
        quadratic = quadratic or (abs(miss) <= 0.1 * best and abs(miss) < QUADRATIC_REGION)
        stalls = stalls + 1 if abs(miss) > 0.9 * best else 0
        best = min(best, abs(miss))
        if stalls >= 8:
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
            edge = edge_short_of(job, math.copysign(1.0, cand), target)
            if edge is not None:
                return traj, (f"Newton heads for the band edge, whose extremal ends at "
                              f"q = {edge.q_end:.6g}, short of the target {target:.6g}")
        if abs(cand) >= job.band:
            cand = 0.5 * (traj.lam0 + math.copysign(job.band, cand))
        elif quadratic and polish:
            # Inside the region of quadratic convergence: CasADi's rootfinder finishes.
            before = job.iterations
            polished, ok = job.root(cand, target, opts.tol, max(1, opts.max_iter - k))
            if ok:
                return polished, ""
            left = abs(polished.q_end - target)
            if polished.feasible and left < QUADRATIC_REGION:
                # Newton from inside the quadratic region stops short of tol: the
                # integration's own accuracy (B-spline DEMs, long paths). The safeguarded
                # steps cannot do better; polishing again from each of them had cost 120
                # iterations on one horseshoe DEM winding.
                return polished, (f"Newton stalled at |miss| = {left:.3g} > tol "
                                  f"{opts.tol:.3g}, the integration's accuracy")
            k += job.iterations - before
            polish = quadratic = False
        for _halving in range(halvings):
            trial = job.run(cand)
            if trial.feasible:
                break
            cand = traj.lam0 + 0.5 * (cand - traj.lam0)
        else:
            return traj, f"every step from lambda0 = {traj.lam0:.6g} left the feasible band"
        traj = trial
    return traj, f"no convergence in {opts.max_iter} Newton iterations " \
                 f"(|miss| = {abs(traj.q_end - target):.3g})"


def _same_sign(a: float, b: float) -> bool:
    return (a > 0) == (b > 0)


def _rebracket(lo: Trajectory, hi: Trajectory, t: Trajectory, target: float):
    """Shrink the bracket [lo, hi] (opposite misses) with the new point t inside it."""
    if not (lo.lam0 < t.lam0 < hi.lam0):
        return lo, hi
    if _same_sign(t.q_end - target, lo.q_end - target):
        return t, hi
    return lo, t


def _solve_winding(job: _Solve, turn: float, opts: FastOptions
                   ) -> tuple[Trajectory | None, str, str]:
    """The extremal realising ``turn``, or None and why not, and which start found it.
    With ``opts.scan`` False (a start found elsewhere, as the global search's bent
    guesses) the band scan is not the fallback, and a Newton step that leaves the band is
    halved only three times."""
    (_, q0), _ = job.problem.forward
    target = q0 + turn
    scan = opts.scan
    guesses = [(opts.initial_costate, opts.initial_source)] \
        if opts.initial_costate is not None else _unique(_predictors(job.problem, turn))
    starts = [(t, source) for t, source in ((job.run(lam), source) for lam, source in guesses)
              if t.feasible]
    reasons = []
    if starts:
        first, source = min(starts, key=lambda ts: abs(ts[0].q_end - target))
        traj, why = _newton(job, first, target, opts, halvings=12 if scan else 3)
        if not why:
            return traj, "", source
        reasons.append(why)
    if not scan:
        return None, "; ".join(reasons) or "no predictor is feasible", ""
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
        seed = min((a, b), key=lambda t: abs(t.q_end - target))
        traj, why = _newton(job, job.run(seed.lam0), target, opts, bracket=(a, b))
        if not why:
            return traj, "", "scan"
        reasons.append(why)
    return None, "; ".join(dict.fromkeys(reasons)), ""


def _all_roots(job: _Solve, turn: float, opts: FastOptions) -> list[Trajectory]:
    """Every extremal of a winding that the band scan brackets (one per sign change)."""
    (_, q0), _ = job.problem.forward
    target = q0 + turn
    feasible = [t for t in job.scan if t.feasible]
    found = []
    for a, b in zip(feasible, feasible[1:], strict=False):
        if (a.q_end - target) * (b.q_end - target) < 0:
            seed = min((a, b), key=lambda t: abs(t.q_end - target))
            traj, why = _newton(job, job.run(seed.lam0), target, opts, bracket=(a, b))
            if not why:
                found.append(traj)
    return found


def _edge_brackets(job: _Solve, feasible: list[Trajectory], target: float,
                   refinements: int = 14) -> list[tuple[Trajectory, Trajectory]]:
    """Extremals that start nearly tangent to the level line of s sit between the outermost
    scanned costate and the band edge: march toward the edge the scan ends nearer to the
    target at, geometrically, until the miss changes sign."""
    end = min((feasible[0], feasible[-1]), key=lambda t: abs(t.q_end - target))
    side = math.copysign(1.0, end.lam0)
    if job.problem.chart.period and edge_short_of(job, side, target) is not None:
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


def _second_order_search(job: _Solve, opts: FastOptions) -> None:
    """The other extremals of every winding, from the band scan's brackets."""
    known = [f.traj.lam0 for f in job.found if f.traj is not None]
    for turn in dict.fromkeys(f.turn for f in job.found):
        before = job.integrator.integrations
        for traj in _all_roots(job, turn, opts):
            if all(abs(traj.lam0 - lam) > 1e-8 * max(1.0, abs(lam)) for lam in known):
                known.append(traj.lam0)
                job.add(_Found(turn, traj, "", job.integrator.integrations - before, "scan"))
                before = job.integrator.integrations


def _collocation_warm_start(job: _Solve, opts: FastOptions) -> None:
    """Newton from the costate of the collocation solution of every winding that has no
    certified extremal, from its straight line."""
    problem = job.problem
    (_, q0), _ = problem.forward
    for found in [f for f in job.found if f.certified is None and f.start_source != "bound"
                  or f.certified is not None and not f.certified.ok]:
        before = job.integrator.integrations
        direct = collocate(problem, turns=[found.turn], time_limit=job.remaining())
        if direct.converged:
            traj, failure = _newton(job, job.run(problem.first_costate(direct.path)),
                                    q0 + found.turn, opts)
            why = f"{found.why}; warm start from collocation: {failure or 'converged'}"
            if not failure:
                job.add(_Found(found.turn, traj, why, job.integrator.integrations - before,
                               "collocation"))
                continue
        else:
            why = f"{found.why}; collocation did not converge either ({direct.message})"
        found.why = why
        found.integrations += job.integrator.integrations - before


def _unique(guesses: list[tuple[float, str]]) -> list[tuple[float, str]]:
    out: list[tuple[float, str]] = []
    for v, source in guesses:
        if all(abs(v - w) > 1e-14 * max(1.0, abs(w)) for w, _ in out):
            out.append((v, source))
    return out


# ----------------------------------------------------------------------------- paper mode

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


def _paper_search(job: _Solve, branch: float, opts: PaperOptions,
                  rng: np.random.Generator) -> tuple[Trajectory | None, str, int]:
    """Figure 8 for one root branch. The paper's lambda enters its quadratic only squared;
    the costate integrated is its signed form -branch * lambda, consistent with the root."""
    outer = 0
    gamma = opts.gamma
    for restart in range(opts.max_restarts + 1):
        lam = gamma
        for _j in range(opts.M):
            outer += 1
            traj = job.run(-branch * lam, sensitivity=False, branch=branch)
            D = abs(_paper_miss(job.problem, traj)) if traj.feasible else math.inf
            if D < opts.zeta:
                # The inner Newton-Raphson (to epsilon, at most N iterations) is CasADi's
                # rootfinder, toward the goal angle nearest the bracketed end.
                target = traj.q_end + _paper_miss(job.problem, traj)
                t, ok = job.root(-branch * lam, target, opts.epsilon, opts.N, branch)
                if ok:
                    return t, "", outer
            lam += opts.Delta
        gamma = float(rng.uniform(0, 1) * opts.delta)
        if restart < opts.max_restarts:
            job.history.append((math.nan, math.nan))
    return None, (f"paper algorithm found no extremal in {opts.max_restarts + 1} runs of "
                  f"M = {opts.M} bracketing steps"), outer


# ----------------------------------------------------------------------------- the solution

#: Options of the solution Functions: their Jacobians by forward sensitivities. CasADi's
#: default here is reverse mode, an adjoint CVODES pass whose error on forbidden reached
#: 1e-6 in dL*/dr_s (a value-gradient check of 1.2e-7, against 3e-10 forward).
FORWARD_DERIVATIVES = {"ad_weight": 0, "jac_penalty": -1}


def parametric_solution(problem: Problem, integ: ExtremalIntegrator, tol: float,
                        branch: float = CLOSED_FORM) -> ca.Function:
    """S(start, goal, guess, offset) -> (lam0, length): the rootfinder's solution from the
    initial costate ``guess``, lambda and the length at the start, for start and goal in
    chart coordinates (in the problem's order, on the same side in s as the problem's),
    the goal reached at its angle plus ``offset`` (the winding's multiple of the period,
    see :func:`winding_offset`). CasADi differentiates it in start and goal by the
    implicit function theorem (its derivative in ``guess`` is zero). Built once per
    integrator, orientation, tolerance and branch, with its Jacobian."""
    residual = integ.shooting_residual(problem)

    def build() -> ca.Function:
        start, goal = ca.MX.sym("start", 2), ca.MX.sym("goal", 2)
        guess, offset = ca.MX.sym("guess"), ca.MX.sym("offset")
        first, last = (goal, start) if problem.reversed else (start, goal)
        par = ca.vertcat(first[0], first[1], last[0], last[1] + offset, problem.chart.params,
                         branch)
        root, states = integ.newton(problem, tol, 50, differentiable=True)(guess, par)
        lam_start = states[1, -1] if problem.reversed else root
        return ca.Function("solution", [start, goal, guess, offset],
                           [lam_start, states[2, -1]], ["start", "goal", "guess", "offset"],
                           ["lam0", "length"], FORWARD_DERIVATIVES)

    return integ.cached(("solution", residual, problem.reversed, tol, branch), build)


def winding_offset(problem: Problem, turn: float) -> float:
    """What the end angle must exceed the goal's by for the extremal to realise ``turn``
    (q_first + turn - q_last in increasing s)."""
    (_, q_first), (_, q_last) = problem.forward
    return q_first + turn - q_last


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
    fast = replace(fast or FastOptions(), windings=(winding,), informed=False)
    result = shoot(problem, integrator=integrator, fast=fast, warm_start=False)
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


def value_gradient_check(problem: Problem, integ: ExtremalIntegrator, path, turn: float,
                         tol: float, branch: float = CLOSED_FORM) -> float:
    """The largest difference between the derivatives of the optimal length with respect
    to the start and the goal (by the implicit function theorem, :func:`solution_function`)
    and what the costate and the Hamiltonian at the two ends of ``path`` say they are:
    d L*/d(s, q) = (H, -lambda) at the last point in increasing s, (-H, lambda) at the
    first. Relative to max(1, |H|, |lambda|) at the ends."""
    first_last = [0, -1] if not problem.reversed else [-1, 0]
    ends = np.array([[path.s[k], path.state[k]] for k in first_last])      # first, last
    start, goal = (ends[1], ends[0]) if problem.reversed else (ends[0], ends[1])
    lam_first = float(path.costate[first_last[0]])
    solution = parametric_solution(problem, integ, tol, branch)
    jacobian = integ.cached(("jacobian", solution), solution.jacobian)
    with stderr_silenced():
        out = jacobian(start=start, goal=goal, guess=lam_first,
                       offset=winding_offset(problem, turn))
    d_start = np.asarray(out["jac_length_start"]).ravel()
    d_goal = np.asarray(out["jac_length_goal"]).ravel()
    d_first, d_last = (d_goal, d_start) if problem.reversed else (d_start, d_goal)
    form, cp = problem.formulation, problem.chart.params
    lam = np.array([path.costate[k] for k in first_last])
    p = batch(form.control, s=ends[:, 0], q=ends[:, 1], lam=lam, cp=cp, branch=branch)["p_law"]
    H = batch(form.hamiltonian, s=ends[:, 0], q=ends[:, 1], p=p, lam=lam, cp=cp)["out0"]
    expected_first = np.array([-H[0], lam[0]])
    expected_last = np.array([H[1], -lam[1]])
    scale = max(1.0, *np.abs(H), *np.abs(lam))
    return float(max(np.max(np.abs(d_first - expected_first)),
                     np.max(np.abs(d_last - expected_last))) / scale)


# ----------------------------------------------------------------------------- entry point

def shoot(problem: Problem, *, mode: str = "fast", integrator: IntegratorOptions | None = None,
          fast: FastOptions | None = None, paper: PaperOptions | None = None,
          dH_du_tol: float = SHOOTING_DH_DU_TOL, warm_start: bool = True,
          time_limit: float | None = None,
          extremal_integrator: ExtremalIntegrator | None = None,
          informed: InformedStart | None = None) -> PlanResult:
    """Solve ``problem`` by indirect shooting.

    Parameters
    ----------
    problem : Problem
        Terrain, chart, start and goal.
    mode : {"fast", "paper"}
        The safeguarded Newton on every winding, or the paper's algorithm.
    integrator, fast, paper : options dataclasses; defaults when None.
    dH_du_tol : float
        Bound on max |dH/du| along the returned path for it to count as converged.
    warm_start : bool
        Fast mode: when no winding converges, solve by collocation and shoot again from its
        costates (the direct-then-indirect warm start of von Stryk and Bulirsch).
    time_limit : float, optional
        Seconds; past it no further integration starts, and the extremals found so far are
        assessed (converged = False with the reason if none is).
    extremal_integrator : ExtremalIntegrator, optional
        Reuse integrators already built for this formulation.
    informed : InformedStart, optional
        The grid-graph start (fast mode with ``fast.informed``); computed when None.

    Returns
    -------
    PlanResult
        Every extremal found is certified (:mod:`planner.certify`); the shortest certified
        one is returned. ``converged`` is False, with the reason in ``message``, when none
        is.
    """
    if mode not in ("fast", "paper"):
        raise OptionError(f"mode must be 'fast' or 'paper', got {mode!r}")
    if not dH_du_tol > 0:
        raise OptionError(f"dH_du_tol must be positive, got {dH_du_tol}")
    deadline = deadline_of(time_limit)
    integ = extremal_integrator or integrator_for(problem.formulation, integrator)
    counted_from = integ.integrations
    fast = fast or FastOptions()
    reach = TOLERANCE_OVER_RELTOL * integ.options.reltol
    if mode == "fast" and integ.options.method == "cvodes" and fast.tol < reach:
        raise OptionError(f"tol {fast.tol:g} is below what the integration can reach "
                          f"({TOLERANCE_OVER_RELTOL:g} x its reltol {integ.options.reltol:g}): "
                          f"ask for at least {reach:g}, or tighten IntegratorOptions.reltol")
    fast = replace(fast, tol=fast.tol * problem.q_unit)
    paper = paper or PaperOptions()
    tol = fast.tol if mode == "fast" else paper.epsilon
    if mode == "fast" and fast.informed and fast.initial_costate is None and informed is None:
        informed = informed_start(problem)
    elif mode == "paper":
        informed = None
    job = _Solve(problem, integ, scan_points=fast.scan_points, miss_tol=tol,
                 dH_du_tol=dH_du_tol, mode=mode, informed=informed,
                 value_gradient=fast.value_gradient or mode == "paper")
    job.deadline = deadline
    t_start = time.perf_counter()
    try:
        if mode == "fast":
            _run_fast(job, fast, warm_start)
        else:
            _run_paper(job, paper)
    except _TimeLimit:
        job.info["time_limit_reached"] = True
    elapsed = time.perf_counter() - t_start
    return _assemble(job, integ.integrations - counted_from, elapsed)


def _run_fast(job: _Solve, opts: FastOptions, warm_start: bool) -> None:
    """The grid-graph start first, then every other winding from the straight-line
    predictors, unless a bound shows it cannot beat the certified length already found
    (:func:`planner.certify.pruned`), then the second-order search and the collocation
    warm start where they are needed."""
    problem, integ, informed = job.problem, job.integrator, job.informed
    if informed is not None and informed.lattice is not None and informed.reversal:
        job.info["restriction_binding"] = True
        job.stop = (f"{informed.reversal}; the {problem.chart.name} chart cannot represent "
                    f"it (plan with the geodesic formulation)")
        return
    if informed is not None and informed.usable:
        _grid_start(job, informed, opts, warm_start)
    for turn in problem.turns(opts.windings):
        why = pruned(problem, turn, job.certified)
        if why:
            job.add(_Found(turn, None, why, 0, "bound"))
            continue
        # A winding the grid start certified is not solved again: its extremal is the one
        # near the grid graph's shortest path, and the straight-line predictors' would be
        # another extremal of it (the global search looks for those). The same answer on
        # the 13 comparison cases; 0.07 s of the horseshoe's 0.26.
        if any(f.turn == turn and f.certified is not None and f.certified.ok
               for f in job.found):
            continue
        before = integ.integrations
        traj, why, source = _solve_winding(job, turn, opts)
        job.add(_Found(turn, traj, why, integ.integrations - before, source))
    if _needs_second_order_search(job):
        _second_order_search(job, opts)
        job.info["second_order_search"] = True
    if warm_start and not any(c.ok for c in job.certified):
        _collocation_warm_start(job, opts)
        job.info["warm_start"] = "collocation"


def _grid_start(job: _Solve, informed: InformedStart, opts: FastOptions,
                warm_start: bool) -> None:
    """The extremal of the grid-graph path's winding: Newton from the costate of the
    collocation that starts from the whole grid-graph path (with ``warm_start``), else from
    the costate of the path's initial slope. The collocation goes first: it costs a few
    integrations' worth, and the initial slope of a lattice path is often too crude for
    Newton (the wrong sign on the horseshoe), whose failing steps near the band edge are
    the most expensive integrations of all."""
    problem = job.problem
    turn = problem.snapped_turn(informed.turn)
    target = problem.forward[0][1] + turn
    if warm_start:
        before = job.integrator.integrations
        direct = collocate(problem, turns=[turn], informed=informed, grid_guess=True,
                           time_limit=job.remaining())
        job.info["warm_start"] = "collocation"
        if direct.converged:
            traj, why = _newton(job, job.run(problem.first_costate(direct.path)), target, opts)
            if not why:
                job.add(_Found(turn, traj, "", job.integrator.integrations - before,
                               "collocation"))
                if job.found[-1].certified.ok:
                    return
    before = job.integrator.integrations
    first = job.run(slope_costate(problem, informed.slope))
    if first.feasible:
        traj, why = _newton(job, first, target, opts)
        if not why:
            job.add(_Found(turn, traj, "", job.integrator.integrations - before, "grid"))


def _needs_second_order_search(job: _Solve) -> bool:
    """True when the shortest stationary extremal found has a conjugate point (a saddle, as
    the straight-line guess gives on symmetric obstacles)."""
    stationary = [c for c in job.certified
                  if c.ok or c.certificate.conjugate_point is not None]
    return bool(stationary) and \
        min(stationary, key=lambda c: c.length).certificate.conjugate_point is not None


def _run_paper(job: _Solve, opts: PaperOptions) -> None:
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
        job.add(_Found(turn, traj, why, integ.integrations - before, "paper", branch))


def _assemble(job: _Solve, integrations: float, elapsed: float) -> PlanResult:
    """The shortest certified extremal, every extremal searched for reported."""
    problem = job.problem
    extremals = [f.extremal() if f.certified is None else f.certified.extremal()
                 for f in job.found]
    why = job.stop or "; ".join(e.message for e in extremals)
    if job.info.get("time_limit_reached"):
        why = f"time limit reached before an extremal converged; {why}".rstrip("; ")
    result = PlanResult("shooting", problem.chart.name, job.mode, False,
                        "no extremal found: " + why,
                        iterations=job.iterations, integrations=int(round(integrations)),
                        solve_time_s=elapsed, extremals=extremals, history=job.history,
                        info=job.info)
    if job.informed is not None:
        result.info["grid_length"] = job.informed.length
    chosen = best(job.certified)
    if chosen is not None:
        cert, cand = chosen.certificate, chosen.candidate
        result.converged, result.message = cert.ok, cert.message
        result.length = cand.length if cert.ok else math.nan
        result.path, result.terminal_miss = chosen.path, cand.terminal_miss
        result.lambda0 = float(chosen.path.costate[0])
        result.max_abs_dH_du = chosen.max_abs_dH_du
        result.info.update(turn=cand.turn, start_source=cand.start_source,
                           candidate_length=cand.length, **cert.checks())
        if cand.branch != CLOSED_FORM:
            result.info["max_abs_quadratic_residual"] = float(np.max(np.abs(
                chosen.path.extra["quadratic_residual"])))
        # The check (about 10 integrations) is made only before the deadline.
        if cert.ok and job.value_gradient:
            result.info["value_gradient_check"] = None if time.perf_counter() > job.deadline \
                else _checked_value_gradient(job, chosen.path, cand.turn, cand.branch)
    return result


def _checked_value_gradient(job: _Solve, path, turn: float, branch: float) -> float | None:
    """:func:`value_gradient_check` of the returned path, None if the rootfinder's
    integrations fail there."""
    try:
        return value_gradient_check(job.problem, job.integrator, path, turn, job.miss_tol,
                                    branch)
    except RuntimeError:
        return None


def _candidate(problem: Problem, found: _Found, mode: str) -> ChartCandidate:
    """A trajectory as the certification layer takes it (increasing s)."""
    traj = found.traj
    q = problem.formulation.evaluate_path(traj.s, traj.q, traj.lam, problem.chart.params,
                                          found.branch)
    miss = abs(_paper_miss(problem, traj)) if mode == "paper" else \
        abs(traj.q_end - (problem.forward[0][1] + found.turn))
    along = traj.length if not problem.reversed else traj.length[-1] - traj.length
    extra = {"length_along": along}
    if found.branch != CLOSED_FORM:
        extra["quadratic_residual"] = q["quadratic_residual"]
    return ChartCandidate(found.turn, traj.s, traj.q, q["p"], traj.lam,
                          float(traj.length[-1]), miss, found.start_source,
                          found.integrations, found.branch, arc=traj.length, extra=extra)
