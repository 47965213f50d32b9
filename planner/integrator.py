"""Integrating extremals: the extremal ODE with its variational equations as CasADi
integrators (CVODES, fixed-step RK4 or Euler), built once per formulation and options, and
the shooting problem they define as CasADi Functions: the terminal miss, its Newton by
``casadi.rootfinder``, and the optimal solution differentiated by the implicit function
theorem (the value-function check). The searches that use them are in
:mod:`planner.shooting`.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .certify import LENGTH_CHECK_TOL
from .compiled import CompileError, compiled
from .errors import INTERRUPTED, OptionError, fits
from .problem import BAND_EDGE, CLOSED_FORM, Formulation, Problem, batch
from .terrain import evaluate, mapped

#: Newton's stall rule, for the chart shooting and the geodesic's alike: an iteration
#: whose miss is above STALL_RATIO of the best so far is a stall, and STALL_ITERATIONS in a
#: row mean the integration's noise is above the tolerance.
STALL_RATIO = 0.9
STALL_ITERATIONS = 8

#: A terminal miss within this factor of the shooting's tolerance is the integration's own
#: accuracy: one near-band-edge forbidden pair's miss is noise of 4e-10 rad at CVODES' 1e-13
#: and 6e-11 at 1e-14, about the shooting's 1e-10, and a horseshoe DEM pair's 1e-9 at both,
#: which Newton meets by chance, or not. The rootfinder takes the slope of its first
#: iterate inside it for the rest (:class:`_NewtonJacobian`), and one stopped inside it is
#: solved again on a finer integrator (``planner.shooting.ShootingRun.root``).
NOISE_BAND = 100.0
#: How far (a factor either way) a secant may lie from the chord's slope it replaces.
SECANT_RANGE = 2.0
#: A rootfinder iterate is expected to be its last (:meth:`_NewtonResidual.expected_last`)
#: after one that missed by at most this many tolerances (a chord from the Ritz slope
#: gains 2e4 to 1e5 a step on six comparison cases), or whose miss times the contraction
#: of the step to it is within as many (forbidden's variant: 6e-4, 3e-6, then the root).
#: It integrates the variational equations with the path
#: (:meth:`ExtremalIntegrator._variational_dae`): the value-function check's
#: derivatives, and an exact slope should it not be the last. At 1e3 tolerances without
#: the contraction, 19 of the regression set's 61 plans had integrated a check of their
#: own; 14 with it, in 431 integrations against 437; none since a direct start's first
#: iterate and an exact step's carry them too (EXACT_STEP_MISS: 384 integrations).
FINAL_ITERATE_MISS = 1e4
#: After an iterate that integrated the variational equations, whose Newton step is then
#: exact, the next iterate is expected to be the last when this iterate missed by at
#: most this (rad): the exact step squares the miss, the next one |miss|^2 times 0.04 to
#: 0.36 per rad on the regression set (horseshoe 19: 1.5e-5, then 8e-11). Integrating the
#: variational equations one iterate too soon costs 0.3 to 0.9 of a plain integration,
#: one iterate too late the value-function check's own integration (1.5 to 2).
EXACT_STEP_MISS = 1e-4

#: What an integration with the variational equations costs at most, in plain ones (1.3
#: to 1.9 measured): under a time limit an iterate integrates them only when the time
#: left covers as much, so that it ends, as a plain one would start, before the limit.
VARIATIONAL_INTEGRATIONS = 2.0

INTEGRATORS = ("cvodes", "rk", "euler")
#: The states of a plain integration (q, lambda, length, band monitor), and of one that
#: carries the variational equations as well (:meth:`ExtremalIntegrator._variational_dae`:
#: V = d(q, lambda) / d(q_first, lambda0) by columns, then d length / d(q_first,
#: lambda0)), their start (V = I) and the row of d q / d lambda0.
PLAIN_STATES = 4
VARIATIONAL_STATES = 10
VARIATIONAL_START = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
VARIATIONAL_SLOPE_ROW = 6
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
    #: CVODES' most steps between two output points: an extremal needing more is stopped
    #: there as infeasible (near a ridge or the band edge, where its steps shrink without
    #: bound: CV_TOO_MUCH_WORK). 500 had stopped real extremals across the horseshoe DEM's
    #: knots; 2000 stops none of 48 horseshoe and horseshoe DEM pairs (the same lengths as
    #: 5000, the old default) and the failing ones 2.5 times sooner.
    max_num_steps: int = 2000
    steps: int = 400
    step: float | None = None
    points: int = 201
    stiff: bool = False
    jit: bool = False
    compiler: str = "gcc"
    sensitivity_tol: float = 1e-8
    #: CVODES' tolerance for the value-function check's variational integration
    #: (:meth:`ExtremalIntegrator.end_derivatives`). At 1e-12 the check measured at most
    #: 8e-11 on the 13 comparison cases, the horseshoe DEM and a horseshoe pair round the
    #: ring, within 4e-11 of the check at the path's 1e-13, in 0.8 to 0.97 of its time
    #: (at 1e-11: 0.7 to 0.9, and 1.3e-9 on that pair).
    value_check_tol: float = 1e-12

    def __post_init__(self) -> None:
        if self.method not in INTEGRATORS:
            raise OptionError(f"integrator must be one of {INTEGRATORS}, got {self.method!r}")
        if not (self.abstol > 0 and self.reltol > 0 and self.sensitivity_tol > 0
                and self.value_check_tol > 0):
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
    #: d(q, lambda, length) at the last point / d(q_first, lambda0), 3 x 2, when the
    #: integration carried the variational equations (:meth:`ExtremalIntegrator.solve_root`
    #: with ``variational``): what the value-function check differentiates by.
    end_sensitivities: np.ndarray | None = None

    @property
    def q_end(self) -> float:
        return float(self.q[-1])


def end_sensitivities(last):
    """d(q, lambda, length) / d(q_first, lambda0) (3 x 2) from the states of
    :meth:`ExtremalIntegrator._variational_dae` at one point (a column; MX or DM)."""
    return ca.vertcat(ca.reshape(last[PLAIN_STATES:PLAIN_STATES + 4], 2, 2),
                      last[PLAIN_STATES + 4:VARIATIONAL_STATES].T)


@dataclass(frozen=True)
class ExtremalFlow:
    """An extremal's flow in tau, the DAEs' independent variable: the symbols tau, q,
    lambda, length and P = (s0, ds, cp (2), branch); the flow d(q, lambda)/dtau, the
    length's rate and the band margin, open (:attr:`Formulation.expressions`: q and
    lambda are the formulation's own symbols, s = s0 + tau ds)."""

    formulation: Formulation
    tau: ca.SX | ca.MX
    q: ca.SX | ca.MX
    lam: ca.SX | ca.MX
    length: ca.SX | ca.MX
    P: ca.SX | ca.MX
    flow: ca.SX | ca.MX
    rate: ca.SX | ca.MX
    margin: ca.SX | ca.MX

    @property
    def band_rate(self):
        """The band monitor's rate: positive only where 1 - lambda^2 / A < BAND_EDGE."""
        return self.P[1] * ca.fmax(0, BAND_EDGE - self.margin)

    def closed(self, ode):
        """A right-hand side made of these, closed (:meth:`Formulation.closed`), in tau
        and P."""
        P = self.P
        return self.formulation.closed([ode], s=P[0] + self.tau * P[1], cp=P[2:4],
                                       branch=P[4])[0]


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
    """G(lambda0, par) -> miss for ``casadi.rootfinder``, evaluated by the integrator's own
    functions: the miss q(s_last) - target at the path's tolerance, and (its Jacobian,
    :class:`_NewtonJacobian`) d miss / d lambda0 from the variational equations at
    ``sensitivity_tol``, exactly as the safeguarded Newton gets them. par = (s_first,
    q_first, s_last, target, chart parameters (2), branch). The states of the last
    evaluation stay here (``last``), in numpy: passed through the rootfinder as an output,
    a 1025-point path's were copied four times (a third of a millisecond per iterate on
    the haro cases). Every evaluation is recorded (the Newton history) and counted
    as one integration; an initial costate outside the band is NaN without integrating,
    and so is every evaluation past ``deadline`` (``time.perf_counter()``) or after Ctrl-C,
    which ends the rootfinder within the integration under way. ``tol`` is the
    rootfinder's abstol: a miss within it needs no Jacobian (:class:`_NewtonJacobian`).

    ``variational``: an iterate expected to be the last (:meth:`expected_last`)
    integrates the variational equations with the path (under a time limit only when the
    time left covers VARIATIONAL_INTEGRATIONS plain ones), all at the path's
    tolerance (:meth:`ExtremalIntegrator._variational_dae`; 1.3 to 1.9 times a plain
    integration), and its states have VARIATIONAL_STATES rows (PLAIN_STATES at the other
    iterates): the value-function check's derivatives come with the root, and
    its Jacobian is d q_last / d lambda0 from the same integration. On a B-spline DEM
    that integration is also far less noisy: the variational states' error test resolves
    the knot crossings that the path's own steps pass over (the end angle's scatter over
    costates 1e-11 apart on the horseshoe DEM: 4e-9 rad plain, 1e-11 with them), where
    Newton on plain integrations meets a 1e-10 tolerance by chance (one DEM pair: 53
    rootfinder iterations, against 3)."""

    def __init__(self, integ: ExtremalIntegrator, steps: int, max_step: float,
                 variational: bool = False) -> None:
        ca.Callback.__init__(self)
        self.integ, self.steps, self.max_step = integ, steps, max_step
        self.variational = variational
        self.records: list[tuple[float, float]] = []
        #: lambda0 and the states (rows, output points) of the last evaluation; None
        #: when it did not integrate.
        self.last: tuple[float, np.ndarray | None] = (math.nan, None)
        self.deadline = math.inf
        self.tol = 0.0
        #: Whether the starting costate is expected to be the root (a direct solution's):
        #: its integration then carries the variational equations (:meth:`expected_last`).
        self.expected_root = False
        #: A Jacobian to take at every iterate instead of integrating one (NaN: none),
        #: replaced by the secant of the last two iterates where that is trustworthy
        #: (:meth:`_NewtonJacobian.secant`).
        self.fixed_slope = math.nan
        #: The Jacobian at the first iterate within NOISE_BAND of ``tol``, taken at every
        #: later one there: within the integration's noise Newton meets ``tol`` by chance,
        #: and the slope does not change (one horseshoe DEM winding: 36 iterations).
        self.noise_slope = math.nan
        self.construct("newton_residual", {"is_diff_in": [True, False],
                                           "is_diff_out": [True]})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ("lam0", "par")[i]

    def get_name_out(self, i: int) -> str:
        return "miss"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity.dense(7, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(1, 1)

    def start(self, arg, sensitivity: bool) -> tuple[list[float], list[float]] | None:
        """(x0, p) of the integrator, or None outside the band or past the deadline."""
        if time.perf_counter() > self.deadline or INTERRUPTED.is_set():
            return None
        lam0 = float(arg[0])
        s0, q0, s1, _, c0, c1, branch = (float(v) for v in np.asarray(arg[1]).ravel())
        A0 = float(self.integ.formulation.metric(s0, q0, [c0, c1])[0])
        if not lam0**2 < A0 * (1 - BAND_EDGE):
            return None
        return [q0, lam0, 0.0, 0.0] + ([0.0, 1.0] if sensitivity else []), \
            [s0, s1 - s0, c0, c1, branch]

    def eval(self, arg):
        target = float(np.asarray(arg[1]).ravel()[3])
        states = None
        begin = self.start(arg, False)
        final = self.variational and self.expected_last() and fits(
            self.deadline, VARIATIONAL_INTEGRATIONS * self.integ.integration_s)
        if begin is not None:
            self.integ.integrations += 1
            began = time.perf_counter()
            try:
                integrate = self.integ.function(False, self.steps, self.max_step,
                                                variational=final)
                with stderr_silenced():
                    states = integrated(integrate, begin[0] + (VARIATIONAL_START if final
                                                               else []), begin[1])
                if not final:
                    self.integ.integration_s = time.perf_counter() - began
            except RuntimeError:
                pass
        end = states[:PLAIN_STATES, -1] if states is not None else np.full(PLAIN_STATES,
                                                                              math.nan)
        miss = end[0] - target if np.all(np.isfinite(end)) and end[3] <= 0 else math.nan
        self.records.append((float(arg[0]), miss))
        self.last = (float(arg[0]), states)
        return [ca.DM(miss)]

    def expected_last(self) -> bool:
        """Whether the next iterate is expected to be the last: the first when the start is
        ``expected_root``; one after a miss within FINAL_ITERATE_MISS tolerances, or within
        EXACT_STEP_MISS of an iterate that integrated the variational equations (its step
        exact), or that would be within FINAL_ITERATE_MISS once more contracted as much as
        by the step to it (the ratio of the last two misses, where it fell)."""
        if not self.records:
            return self.expected_root
        last = abs(self.records[-1][1])
        bound = FINAL_ITERATE_MISS * self.tol
        states = self.last[1]
        if last <= bound or (states is not None and states.shape[0] == VARIATIONAL_STATES
                             and last <= EXACT_STEP_MISS):
            return True
        if len(self.records) < 2:
            return False
        before = abs(self.records[-2][1])
        return before > last and last * (last / before) <= bound

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name, inames, onames, opts) -> ca.Function:
        self.jacobian_callback = _NewtonJacobian(self, name, inames, onames)
        return self.jacobian_callback


class _NewtonJacobian(ca.Callback):
    """d miss / d lambda0 of :class:`_NewtonResidual` by the variational pass (the other
    blocks are structurally zero: par and the states are declared non-differentiable).
    CasADi's Newton evaluates the Jacobian with the residual at every iterate, the last
    included, and tests the residual after; at a miss within the residual's ``tol`` the
    iterate is the root and its Jacobian is never read, so its sensitivity pass is not
    made (one of a converged polish's integrations, one in three on the horseshoe); at an
    iterate that integrated the variational equations their slope is taken, exact, and
    replaces a fixed slope for the iterates after it."""

    def __init__(self, residual: _NewtonResidual, name: str, inames, onames) -> None:
        ca.Callback.__init__(self)
        self.residual, self.inames, self.onames = residual, list(inames), list(onames)
        self.construct(name, {})

    def get_n_in(self) -> int:
        return 3

    def get_n_out(self) -> int:
        return 2

    def get_name_in(self, i: int) -> str:
        return self.inames[i]

    def get_name_out(self, i: int) -> str:
        return self.onames[i]

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return self.residual.get_sparsity_in(i) if i < 2 else \
            self.residual.get_sparsity_out(0)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(1, 1) if i == 0 else ca.Sparsity(1, 7)

    def eval(self, arg):
        r = self.residual
        miss = float(arg[2])            # the residual at this iterate, its nominal output
        states = r.last[1]              # of this iterate: evaluated just before
        exact = float(states[VARIATIONAL_SLOPE_ROW, -1]) if states is not None and \
            states.shape[0] == VARIATIONAL_STATES else math.nan
        if math.isfinite(exact):        # d q_last / d lambda0 from the same integration
            if math.isfinite(r.fixed_slope):
                r.fixed_slope = exact
            return [ca.DM(exact), ca.DM(self.get_sparsity_out(1))]
        noise = abs(miss) <= NOISE_BAND * r.tol
        if math.isfinite(r.fixed_slope):
            r.fixed_slope = self.secant(r.fixed_slope)
        slope = r.fixed_slope if math.isfinite(r.fixed_slope) else \
            r.noise_slope if noise else math.nan
        if math.isfinite(slope):
            return [ca.DM(slope), ca.DM(self.get_sparsity_out(1))]
        begin = None if abs(miss) <= r.tol else r.start(arg, True)
        if begin is not None:
            r.integ.integrations += 1
            try:
                with stderr_silenced():
                    slope = float(integrated(r.integ.function(True, r.steps, r.max_step),
                                             *begin)[4, -1])
            except RuntimeError:
                pass
        if noise:
            r.noise_slope = slope
        return [ca.DM(slope), ca.DM(self.get_sparsity_out(1))]

    def secant(self, slope: float) -> float:
        """The secant of the last two iterates (the current one last), or ``slope`` where
        it cannot be trusted: misses apart by less than NOISE_BAND times the tolerance
        (their noise would be a share of it), or a secant of the other sign or more than
        SECANT_RANGE-fold from ``slope``. A chord converges linearly at its slope's relative
        error, the secant superlinearly: horseshoe 19's Ritz start is 2 % off, and the
        chord had taken 6 iterations to 1e-14 where the secant takes 4."""
        records = self.residual.records
        if len(records) < 2:
            return slope
        (lam_a, miss_a), (lam_b, miss_b) = records[-2], records[-1]
        if not (math.isfinite(miss_a) and math.isfinite(miss_b) and lam_a != lam_b
                and abs(miss_b - miss_a) > NOISE_BAND * self.residual.tol):
            return slope
        secant = (miss_b - miss_a) / (lam_b - lam_a)
        return secant if 1 / SECANT_RANGE <= secant / slope <= SECANT_RANGE else slope


@dataclass(frozen=True)
class EndStates:
    """The ends of many plain integrations (:meth:`ExtremalIntegrator.run_many`): q and the
    length at the last point, the band monitor there (> 0: the extremal left the band),
    and the s where it first left it (NaN where it never did)."""

    q_end: np.ndarray
    length: np.ndarray
    band: np.ndarray
    left_band_at: np.ndarray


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
        #: Seconds the last value-function check took (see value_gradient_check), and the
        #: last integration at the path's tolerance (per plain integration).
        self.value_check_s = 0.0
        self.integration_s = 0.0
        self.jit_active = False
        self.jit_cached = False
        self.jit_error = ""

    def _extremal_flow(self) -> ExtremalFlow:
        """What both DAEs below are made of (:class:`ExtremalFlow`)."""
        e = self.formulation.expressions
        S = self.formulation.sym
        tau, length, P = S.sym("tau"), S.sym("length"), S.sym("P", 5)
        ds = P[1]
        return ExtremalFlow(self.formulation, tau, e["q"], e["lam"], length, P,
                            ca.vertcat(ds * e["dq"], ds * e["dlam"]), ds * e["L_law"],
                            e["margin"])

    def _dae(self, sensitivity: bool) -> tuple:
        S = self.formulation.sym
        f = self._extremal_flow()
        band, dq_dl0, dlam_dl0 = (S.sym(n) for n in ("band", "dq_dlam0", "dlam_dlam0"))
        ode = [f.flow, f.rate, f.band_rate]
        X = [f.q, f.lam, f.length, band]
        if sensitivity:
            ode.append(ca.jtimes(f.flow, ca.vertcat(f.q, f.lam), ca.vertcat(dq_dl0, dlam_dl0)))
            X += [dq_dl0, dlam_dl0]
        return f.tau, ca.vertcat(*X), f.P, f.closed(ca.vertcat(*ode))

    def _variational_dae(self) -> tuple:
        """The plain states (q, lambda, length, band monitor, as :meth:`_dae`) with the
        variational equations in the two directions (q_first, lambda0) as further states:
        V = d(q, lambda) / d(q_first, lambda0) (2 x 2, by columns) and d length /
        d(q_first, lambda0), from V = I."""
        S = self.formulation.sym
        f = self._extremal_flow()
        band = S.sym("band")
        V, d_length = S.sym("V", 2, 2), S.sym("d_length", 2)
        state = ca.vertcat(f.q, f.lam)
        ode = ca.vertcat(f.flow, f.rate, f.band_rate,
                         ca.vec(ca.jacobian(f.flow, state) @ V),
                         (ca.jacobian(f.rate, state) @ V).T)
        X = ca.vertcat(f.q, f.lam, f.length, band, ca.vec(V), d_length)
        return f.tau, X, f.P, f.closed(ode)

    def function(self, sensitivity: bool, steps: int, max_step: float = 0.0,
                 search: bool = False, variational: bool = False,
                 density: int = 1) -> ca.Function:
        """F(x0, p) -> xf with the states at every output point (columns); adaptive steps
        at most ``max_step`` in tau (0: unbounded); ``search``: the plain pass at the
        sensitivity tolerance (see :meth:`run`); ``variational``: the states of
        :meth:`_variational_dae`, all held to the path's tolerance; ``density``: as many
        times the output points (:meth:`resampled`)."""
        cvodes = self.options.method == "cvodes"
        key = (sensitivity, 0 if cvodes else steps, max_step if cvodes else 0.0,
               search and cvodes, variational, density if cvodes else 1)
        return self.cached(key, lambda: self._build(sensitivity, steps, max_step,
                                                    search=search, variational=variational,
                                                    density=density))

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
               differentiable: bool = False, search: bool = False,
               variational: bool = False, tol: float | None = None,
               density: int = 1) -> ca.Function:
        """The integrator, with ``density`` times the output points (MAX_OUTPUT_POINTS at
        most; adaptive integrations only); ``differentiable``: for CasADi's own sensitivities (the
        rootfinder's), built from the symbolic DAE (never the compiled right-hand side,
        which has no derivatives) and with the sensitivities outside CVODES' error test;
        ``variational``: of :meth:`_variational_dae`, compiled too with ``jit`` (on the
        path's output grid all the same: CVODES' ``max_num_steps`` counts between output
        points, and to the last point alone a 161^2 DEM's path ran out of them)."""
        o = self.options
        tau, X, P, ode = self._variational_dae() if variational else self._dae(sensitivity)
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
            per_feature = round(SAMPLES_PER_FEATURE / max_step) if max_step > 0 else \
                o.points - 1
            grid = np.linspace(0, 1, max(o.points, min(per_feature * density + 1,
                                                       MAX_OUTPUT_POINTS)))
            opts = o.cvodes_options(sensitivity or search)
            if tol is not None:
                opts.update(abstol=tol, reltol=tol)
            opts["fsens_err_con"] = not differentiable
            if max_step > 0:
                opts["max_step_size"] = max_step
            if o.jit and not differentiable:
                S = self.formulation.sym
                none = S.sym("none", 0)
                name = "extremal_ode_variational" if variational else \
                    "extremal_ode_sens" if sensitivity else "extremal_ode"
                rhs = ca.Function(name,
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
            sensitivity: bool = False, search: bool = False,
            path: Trajectory | None = None) -> Trajectory:
        """Integrate from the first point of ``problem`` (in increasing s) with
        lambda(s_first) = lam0. Never raises for an infeasible costate: the trajectory
        says ``feasible = False`` and why. ``search``: held only to the sensitivity
        tolerance, for integrations that locate brackets and bound the reach (the band
        scan, the band edges): never a path that is returned or certified, and 9x faster
        on the horseshoe's band scan, whose near-tangent extremals are the costliest.
        ``path``: with ``sensitivity``, this costate's feasible extremal as a plain run
        of this integrator gave it, whose path pass is then not made again (a predictor's
        start, integrated plainly first: one integration in a Newton of six)."""
        (s0, q0), _ = problem.forward
        max_step, steps = self._grid(problem)
        A0 = float(self.formulation.metric(s0, q0, problem.chart.params)[0])
        if not (lam0**2 < A0 * (1 - BAND_EDGE)):
            return self._infeasible(lam0, s0, q0,
                                    f"lambda0 = {lam0:.6g} is outside the feasible band "
                                    f"|lambda| < sqrt(A) = {math.sqrt(A0):.6g} at the start")
        x0 = [q0, lam0, 0.0, 0.0] + ([0.0, 1.0] if sensitivity else [])
        p = flow_parameters(problem, branch)
        two_pass = sensitivity and self.options.method == "cvodes"
        path_given = two_pass and path is not None and path.feasible and path.lam0 == lam0
        passes = 1 if path_given or not sensitivity else 2
        self.integrations += passes
        began = time.perf_counter()
        try:
            if path_given:
                # Feasible, so its band monitor stayed 0.
                states = np.vstack([path.q[1:], path.lam[1:], path.length[1:],
                                    np.zeros(path.q.size - 1)])
            elif two_pass:
                # The path at the path's tolerance (see IntegratorOptions) first: an
                # extremal that fails, or leaves the band, is not integrated with its
                # sensitivity, whose pass takes twice as long to fail (CVODES' step
                # limit near a horseshoe's ridge: 57 ms against 30).
                states = integrated(self.function(False, steps, max_step), x0[:4], p)
                plain = self._trajectory(problem, lam0, states)
                if not plain.feasible:
                    return plain
            xs = integrated(self.function(sensitivity, steps, max_step,
                                          search and not sensitivity), x0, p)
            if two_pass:
                xs[:4] = states
        except RuntimeError as exc:
            return self._infeasible(lam0, s0, q0, f"integration failed: {_first_line(exc)}")
        if not search:
            self.integration_s = (time.perf_counter() - began) / passes
        return self._trajectory(problem, lam0, xs, sensitivity)

    def denser_sampling(self, arc: np.ndarray, interpolation_error: float = 0.0) -> int:
        """:func:`denser_output` for this terrain's paths; 1 for fixed steps."""
        if self.options.method != "cvodes":
            return 1
        return denser_output(arc, self.formulation.terrain.feature_length,
                             interpolation_error)

    def run_variational(self, problem: Problem, lam0: float, *, branch: float = CLOSED_FORM,
                        density: int = 1) -> Trajectory:
        """The extremal from ``lam0`` integrated with its variational equations (as the
        rootfinder's last iterate: their ``end_sensitivities`` for the value-function
        check, and the DEM's knot crossings resolved), on ``density`` times the output
        points: one integration, for an extremal expected to be the answer."""
        (s0, q0), _ = problem.forward
        max_step, steps = self._grid(problem)
        self.integrations += 1
        try:
            with stderr_silenced():
                xs = integrated(self.function(False, steps, max_step, variational=True,
                                              density=density),
                                [q0, lam0, 0.0, 0.0] + VARIATIONAL_START,
                                flow_parameters(problem, branch))
        except RuntimeError as exc:
            return self._infeasible(lam0, s0, q0, f"integration failed: {_first_line(exc)}")
        return self._trajectory(problem, lam0, xs)

    def _trajectory(self, problem: Problem, lam0: float, xs: np.ndarray,
                    sensitivity: bool = False) -> Trajectory:
        """The Trajectory of the states ``xs`` at the output points (after the first)."""
        (s0, q0), (s1, _) = problem.forward
        span = s1 - s0
        variational = xs.shape[0] == VARIATIONAL_STATES and \
            bool(np.all(np.isfinite(xs[PLAIN_STATES:, -1])))
        if xs.shape[0] == VARIATIONAL_STATES and not variational:
            xs = xs[:PLAIN_STATES]
        if self.options.method != "euler":
            x0 = [q0, lam0, 0.0, 0.0] + ([0.0, 1.0] if sensitivity else
                                         VARIATIONAL_START if variational else [])
            xs = np.hstack([np.array(x0)[:, None], xs])
        tau = np.linspace(0, 1, xs.shape[1])
        traj = Trajectory(lam0, s0 + tau * span, xs[0], xs[1], xs[2], True,
                          dq_dlam0=xs[4] if sensitivity else
                          xs[VARIATIONAL_SLOPE_ROW] if variational else None)
        if variational:
            traj.end_sensitivities = np.asarray(end_sensitivities(ca.DM(xs[:, -1])))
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

    def rate(self) -> ca.Function:
        """rate(tau, x, p) -> d(q, lambda, length)/ds at the plain state x."""
        def build() -> ca.Function:
            tau, X, P, ode = self._dae(False)
            return ca.Function("rate", [tau, X, P], [ode[:3] / P[1]])
        return self.cached(("rate",), build)

    def end_derivatives(self, problem: Problem) -> ca.Function:
        """E(q0, lam0, p) -> d_x_last: the derivatives of the state x = (q, lambda, length)
        at s_last of the extremal from q(s_first) = q0 and lambda(s_first) = lam0 in
        (q_first, lam0), p as :meth:`run` passes it. What the value-function check
        differentiates the optimal length by (:func:`value_gradient_check`), where the
        rootfinder's last iterate has not integrated them already.

        The derivatives are the variational equations integrated with the path, as states
        held to ``value_check_tol`` (:meth:`_variational_dae`): at the path's own tolerance
        half the time of CasADi's forward sensitivities of the integrator in two
        directions, and as accurate (1e-12 apart on the horseshoe and forbidden cases)."""
        max_step, steps = self._grid(problem)

        def build() -> ca.Function:
            integrate = self._build(False, steps, max_step, variational=True,
                                    tol=self.options.value_check_tol)
            q0, lam0, p = ca.MX.sym("q0"), ca.MX.sym("lam0"), ca.MX.sym("p", 5)
            last = integrate(x0=ca.vertcat(q0, lam0, 0, 0, *VARIATIONAL_START),
                             p=p)["xf"][:, -1]
            return ca.Function("end_derivatives", [q0, lam0, p], [end_sensitivities(last)],
                               ["q0", "lam0", "p"], ["d_x_last"])

        return self.cached(("end_derivatives", steps, max_step), build)

    def _grid(self, problem: Problem) -> tuple[float, int]:
        """The largest adaptive step and the fixed step count of ``problem``'s integrator."""
        steps = self.options.fixed_steps(problem.forward[1][0] - problem.forward[0][0])
        return self.max_step(problem), steps if self.options.method != "cvodes" else 0

    def newton(self, problem: Problem, tol: float, max_iter: int,
               differentiable: bool = False, variational: bool = False) -> ca.Function:
        """``casadi.rootfinder`` (its "newton" plugin, plain Newton steps without line
        search as the paper's Newton-Raphson, to |miss| <= ``tol`` in at most ``max_iter``
        iterations): R(lambda0 guess, par) -> lambda0*. On the :class:`_NewtonResidual`
        (the integrator's own functions, the recorded history, the last iterate's states);
        ``differentiable``: on :meth:`shooting_residual`, for derivatives of the root, and
        then R -> (lambda0*, states at lambda0*)."""
        max_step, steps = self._grid(problem)
        residual = self.shooting_residual(problem) if differentiable else \
            self.newton_residual(problem, variational)
        return self.cached(("newton", steps, max_step, tol, max_iter, differentiable,
                            variational),
                           lambda: ca.rootfinder("shooting_newton", "newton", residual, {
                               "abstol": tol, "max_iter": max_iter, "error_on_fail": False,
                               "line_search": False, "show_eval_warnings": False}))

    def newton_residual(self, problem: Problem, variational: bool = False) -> _NewtonResidual:
        """The :class:`_NewtonResidual` of ``problem``'s integrator, built once."""
        max_step, steps = self._grid(problem)
        return self.cached(("newton residual", steps, max_step, variational),
                           lambda: _NewtonResidual(self, steps, max_step, variational))

    def solve_root(self, problem: Problem, lam0: float, target: float, *, tol: float,
                   max_iter: int, branch: float = CLOSED_FORM, deadline: float = math.inf,
                   slope: float | None = None, variational: bool = False,
                   expected_root: bool = False
                   ) -> tuple[Trajectory, list[tuple[float, float]], bool]:
        """Newton by ``casadi.rootfinder`` from ``lam0`` toward q(s_last) = ``target``: the
        trajectory at its last iterate, every evaluation's (lambda0, miss), and whether it
        met ``tol``. An iteration costs a plain integration and a sensitivity pass, as one
        of :meth:`run` with sensitivities; the path at the root is its auxiliary output.
        Past ``deadline`` (``time.perf_counter()``) no integration starts: the rootfinder
        fails. With ``slope`` every iteration takes it as d miss / d lambda0 until the
        secant of the last two iterates can replace it (:meth:`_NewtonJacobian.secant`):
        one plain integration an iteration, converging superlinearly where a chord
        converges linearly at its slope's relative error. ``variational``: the expected
        last iterates integrate the variational equations with the path
        (:class:`_NewtonResidual`), and the trajectory at such a root carries their
        ``end_sensitivities``; ``expected_root``: the start is expected to be the root, so
        that with ``variational`` its own integration carries them."""
        (s0, q0), (s1, _) = problem.forward
        solver = self.newton(problem, tol, max_iter, variational=variational)
        residual = self.newton_residual(problem, variational)
        residual.records.clear()
        residual.deadline, residual.tol = deadline, tol
        residual.expected_root = expected_root
        residual.fixed_slope = math.nan if slope is None else slope
        residual.noise_slope = math.nan
        residual.last = (math.nan, None)
        par = [s0, q0, s1, target, *problem.chart.params, branch]
        try:
            solver(lam0, par)
        except RuntimeError as exc:
            return self._infeasible(lam0, s0, q0, f"rootfinder failed: {_first_line(exc)}"), \
                list(residual.records), False
        iterates = list(residual.records)
        # The last iterate's own lambda0 with its states (the root itself is one Newton
        # step past them where the rootfinder stopped on its step size).
        last_lam0, states = residual.last
        if states is None:
            return self._infeasible(last_lam0, s0, q0, "non-finite state along the extremal"), \
                iterates, False
        traj = self._trajectory(problem, last_lam0, states)
        ok = bool(solver.stats().get("success")) and traj.feasible and \
            abs(traj.q_end - target) <= tol
        return traj, iterates, ok

    def run_many(self, problem: Problem, lambdas: np.ndarray) -> EndStates:
        """Plain integrations of many initial costates in one mapped CasADi call (the
        integrator's ``map``); when one fails (the batch fails with it) each is integrated
        alone. Costates outside the band at the start are not integrated (NaN)."""
        lambdas = np.asarray(lambdas, float)
        (s0, q0), (s1, _) = problem.forward
        A0 = float(self.formulation.metric(s0, q0, problem.chart.params)[0])
        n = lambdas.size
        q_end, length, band, left = (np.full(n, np.nan) for _ in range(4))
        idx = np.nonzero(lambdas**2 < A0 * (1 - BAND_EDGE))[0]
        if not idx.size:
            return EndStates(q_end, length, band, left)
        F = self.function(False, self.options.fixed_steps(s1 - s0), self.max_step(problem))
        x0 = np.vstack([np.full(idx.size, q0), lambdas[idx], np.zeros((2, idx.size))])
        p = np.tile(np.r_[s0, s1 - s0, problem.chart.params, CLOSED_FORM][:, None],
                    (1, idx.size))
        try:
            xs = mapped(F, idx.size)(x0, p).full().reshape(4, idx.size, -1)
        except RuntimeError:
            for k in idx:
                t = self.run(problem, float(lambdas[k]))
                q_end[k], length[k] = (t.q_end, t.length[-1]) if t.feasible else \
                    (np.nan, np.nan)
                band[k] = 0.0 if t.feasible else 1.0
            return EndStates(q_end, length, band, left)
        self.integrations += idx.size
        m = xs.shape[2]
        tau = np.linspace(0, 1, m) if self.options.method == "euler" else \
            np.linspace(0, 1, m + 1)[1:]
        for c, k in enumerate(idx):
            q_end[k], length[k], band[k] = xs[0, c, -1], xs[2, c, -1], xs[3, c, -1]
            if xs[3, c, -1] > 0:
                left[k] = s0 + (s1 - s0) * tau[int(np.argmax(xs[3, c] > 0))]
        return EndStates(q_end, length, band, left)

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
        lam = np.asarray(integ(x0=[q0, lam0, 0, 0],
                               p=flow_parameters(problem, CLOSED_FORM))["xf"])[1]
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


def denser_output(arc: np.ndarray, feature: float | None,
                  interpolation_error: float = 0.0) -> int:
    """How many times the output points (a power of two) would bring the samples of a path
    with accumulated length ``arc`` at its samples within the ``feature`` length over
    SAMPLES_PER_FEATURE of each other in arc length, and the certificate's estimate of
    their ``interpolation_error`` (relative, falling as the fourth power of their spacing)
    to LENGTH_CHECK_TOL, at most MAX_OUTPUT_POINTS; 1 where they are. An output grid
    uniform in s thins out along the path where it runs nearly tangent to a level line of
    s; the estimate speaks for a terrain whose features are narrower than its feature
    length (a ridge a fifth of it wide: the samples' interpolation error 1.8e-2, 5e-5 on
    four times the points)."""
    if arc.size < 2:
        return 1
    need = (interpolation_error / LENGTH_CHECK_TOL) ** 0.25
    if feature is not None:
        need = max(need, float(np.max(np.diff(arc))) * SAMPLES_PER_FEATURE / feature)
    most = (MAX_OUTPUT_POINTS - 1) // (arc.size - 1)
    if need <= 1 or most < 2:
        return 1
    return int(min(2 ** math.ceil(math.log2(need)), 2 ** math.floor(math.log2(most))))


def integrated(integrator: ca.Function, x0, p) -> np.ndarray:
    """The states (rows) at the output points (columns) of an integrator Function from
    ``x0`` with parameters ``p``, through :func:`planner.terrain.evaluate`, straight into
    numpy memory: a call through DM and ``full()`` had cost a tenth of a plain
    integration of 1025 points. RuntimeError when the integration fails."""
    args = [x0 if name == "x0" else p if name == "p" else [] for name in integrator.name_in()]
    return evaluate(integrator, *args)[integrator.name_out().index("xf")]


def _first_line(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[-1] if lines else type(exc).__name__


# --------------------------------------------------- the solution, by the implicit function theorem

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


def flow_parameters(problem: Problem, branch: float = CLOSED_FORM) -> list[float]:
    """The extremal integrators' parameter vector p = (s_first, span of s, chart
    parameters (2), branch of the control law) for ``problem``."""
    (s0, _), (s1, _) = problem.forward
    return [s0, s1 - s0, *problem.chart.params, branch]


def winding_offset(problem: Problem, turn: float) -> float:
    """What the end angle must exceed the goal's by for the extremal to realise ``turn``
    (q_first + turn - q_last in increasing s)."""
    (_, q_first), (_, q_last) = problem.forward
    return q_first + turn - q_last


#: What a first value-function check costs, in plain integrations at the path's tolerance
#: (measured: about 29 on the Jacksboro DEM, 1.0 s).
VALUE_CHECK_INTEGRATIONS = 40
#: The most Newton iterations of the value-function check's rootfinder from a direct
#: solution's costate: those that converge take 2 in the test suite, and on a random DEM
#: pair whose end angle moves 2000 rad per unit of lambda0, 50 had spent 6 s (100
#: integrations) in the integration's noise, for no check.
VALUE_CHECK_NEWTON_ITERATIONS = 10


def value_gradient_check(problem: Problem, integ: ExtremalIntegrator, path, turn: float,
                         tol: float, branch: float = CLOSED_FORM,
                         deadline: float = math.inf, integrated: bool = False,
                         sensitivities: np.ndarray | None = None) -> float | None:
    """The largest difference between the derivatives of the optimal length with respect
    to the start and the goal (by the implicit function theorem on the terminal condition,
    see :func:`_value_gradient_error`) and what the costate and the Hamiltonian at the two
    ends of ``path`` say they are: d L*/d(s, q) = (H, -lambda) at the last point in
    increasing s, (-H, lambda) at the first. Relative to max(1, |H|, |lambda|) at the ends.

    None when the integrations fail or give no finite derivative (the sensitivities of the
    control law at lambda = 0 exactly, a meridian), or when the check would not end before
    ``deadline`` (``time.perf_counter()``): it cannot be stopped once started, so it starts
    only when the time left covers its last duration on this integrator, or the first time
    VALUE_CHECK_INTEGRATIONS integrations (one is made to time them if none was).
    ``integrated``: ``path`` is the extremal integrated from its own first costate (a
    shooting's), whose end state the check takes instead of integrating it again; and
    ``sensitivities``, with it, that integration's own d(q, lambda, length)_last /
    d(q_first, lambda0) (:attr:`Trajectory.end_sensitivities`), which the check then takes
    instead of integrating the variational equations."""
    given = integrated and sensitivities is not None
    cost = integ.value_check_s
    if not cost and math.isfinite(deadline) and not given:
        if not integ.integration_s:
            integ.run(problem, problem.first_costate(path))
        cost = VALUE_CHECK_INTEGRATIONS * integ.integration_s
    if not given and not fits(deadline, cost):
        return None
    began = time.perf_counter()
    try:
        with np.errstate(invalid="ignore", divide="ignore"):
            error = _value_gradient_error(problem, integ, path, turn, tol, branch,
                                          integrated, sensitivities)
        return error if math.isfinite(error) else None
    except RuntimeError:
        return None
    finally:
        if not given:               # the duration of a check that integrates
            integ.value_check_s = time.perf_counter() - began


def _value_gradient_error(problem: Problem, integ: ExtremalIntegrator, path, turn: float,
                          tol: float, branch: float, integrated: bool,
                          sensitivities: np.ndarray | None) -> float:
    """The implicit function theorem on the terminal condition F = q(s_last) - target = 0
    of the extremal from lambda(s_first), with x = (q, lambda, length):
    d lambda0 / d e = -(dF/de) / (dF/d lambda0) and dL*/de = dL/de + dL/d lambda0 *
    d lambda0 / d e for each end coordinate e. d x_last / d(q_first, lambda0) are CasADi's
    forward sensitivities (two directions); the ends' s enter through the flow itself,
    d x_last / d s_last = f(s_last) and d x_last / d s_first = -(d x_last / d x_first)
    f(s_first). Unless ``path`` is ``integrated`` (the extremal from its own first
    costate at the path's tolerance), that extremal is integrated first, and solved
    again by the rootfinder (VALUE_CHECK_NEWTON_ITERATIONS at most) when it misses the
    goal by more than ``tol`` (a collocation's costate)."""
    first, last = (0, -1) if not problem.reversed else (-1, 0)
    (s0, q0), (s1, _) = problem.forward
    target = q0 + turn
    p = flow_parameters(problem, branch)
    lam_first = float(path.costate[first])
    with stderr_silenced():
        if integrated:
            lam0, end = lam_first, (float(path.state[last]), float(path.costate[last]))
        else:
            traj = integ.run(problem, lam_first, branch=branch)
            if not (traj.feasible and abs(traj.q_end - target) <= tol):
                traj, _, solved = integ.solve_root(
                    problem, lam_first, target, tol=tol,
                    max_iter=VALUE_CHECK_NEWTON_ITERATIONS, branch=branch)
                if not solved:
                    return math.nan
            lam0, end = traj.lam0, (float(traj.q[-1]), float(traj.lam[-1]))
        # Rows q, lambda, length; columns (q0, lambda0).
        sens = sensitivities if integrated and sensitivities is not None else \
            np.asarray(integ.end_derivatives(problem)(q0, lam0, p))
    rate = integ.rate()
    rate_first, rate_last = (np.asarray(rate(tau, [q, lam, 0, 0], p)).ravel()
                             for tau, q, lam in ((0, q0, lam0), (1, *end)))
    by_s_first = -(sens[:, 0] * rate_first[0] + sens[:, 1] * rate_first[1])
    by_s_first[2] -= rate_first[2]
    # d(q_last, length_last) / d(s_first, q_first, s_last, q_last); the target moves with
    # q_last one for one.
    dF = np.array([by_s_first[0], sens[0, 0], rate_last[0], -1.0])
    dL = np.array([by_s_first[2], sens[2, 0], rate_last[2], 0.0])
    gradient = dL - sens[2, 1] * dF / sens[0, 1]
    d_first, d_last = gradient[:2], gradient[2:]
    form, cp = problem.formulation, problem.chart.params
    s_ends = np.array([path.s[first], path.s[last]])
    q_ends = np.array([path.state[first], path.state[last]])
    lam = np.array([path.costate[first], path.costate[last]])
    p_law = batch(form.control, s=s_ends, q=q_ends, lam=lam, cp=cp, branch=branch)["p_law"]
    H = batch(form.hamiltonian, s=s_ends, q=q_ends, p=p_law, lam=lam, cp=cp)["H"]
    expected_first = np.array([-H[0], lam[0]])
    expected_last = np.array([H[1], -lam[1]])
    scale = max(1.0, *np.abs(H), *np.abs(lam))
    return float(max(np.max(np.abs(d_first - expected_first)),
                     np.max(np.abs(d_last - expected_last))) / scale)
