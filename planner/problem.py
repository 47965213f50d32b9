"""The path-length optimal control problem, built once symbolically in CasADi for a
terrain and a chart, and shared by every solver.

With p = dq/ds the running cost is L = sqrt(C + 2 B p + A p^2) (A = g_qq, B = g_sq,
C = g_ss of the surface metric in the chart; paper eq. 22 in polar, eq. 10 in cartesian),
the Hamiltonian H = L + lambda p, the costate equation dlambda/ds = -dL/dq at fixed p,
and the stationary control is p* = (-B - lambda sqrt(D / (A - lambda^2))) / A with
D = A C - B^2, valid while |lambda| < sqrt(A) (see docs/method.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .charts import Chart
from .errors import InfeasibleProblem
from .terrain import FEATURE_FRACTION, Terrain, at_points, layout_of

#: An extremal whose band margin falls below this anywhere is reported infeasible.
BAND_EDGE = 1e-10

#: How far inside the band's edge, relative to sqrt(A), a costate is started or bounded:
#: the band-edge extremals, the band scan, and the bracket of the Clairaut predictor.
BAND_CUSHION = 1e-9

#: Band margin 1 - lambda^2 / A below which the chart's restriction is reported binding.
BINDING_MARGIN = 1e-6

#: The grids (points in s, points in q) that Problem.mirror_symmetric tests, in order: 4
#: degrees apart in q on the fine one, over the whole turn of a polar chart.
MIRROR_SAMPLES = ((9, 9), (17, 91))

#: Circles between the ends on which :meth:`Problem.crossing_bound` splits the paths, its
#: samples per feature length along each (coarse, then fine where the margin decides),
#: and the most samples it takes at once.
CROSSING_CIRCLES = 16
CROSSING_RESOLUTIONS = (2, 8)
MAX_CROSSING_SAMPLES = 10_000
#: The largest |dz/dtheta| sampled on a circle, times this, is taken to bound it between
#: the samples (:meth:`Problem.crossing_bound`).
LIPSCHITZ_SAFETY = 2.0

#: Control laws: the closed-form sign-consistent root, or the paper's quadratic roots.
CLOSED_FORM, UPPER_ROOT, LOWER_ROOT = 0.0, 1.0, -1.0


class _shared:
    """A :class:`Formulation`'s symbolic quantity, built once per terrain and chart kind
    and shared by every Formulation of them (kept on the terrain, dropped with it):
    :func:`planner.plan` makes a Formulation per call, whose functions, and their maps
    (:func:`planner.terrain.mapped`), had been built anew on every plan."""

    def __init__(self, build: Callable) -> None:
        self.build, self.__doc__ = build, build.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, formulation: Formulation | None, owner: type | None = None):
        if formulation is None:
            return self
        store = formulation.terrain.cached(("formulation", formulation.chart.name), dict)
        if self.name not in store:
            store[self.name] = self.build(formulation)
        return store[self.name]


@dataclass(eq=False)
class Formulation:
    """Running cost, Hamiltonian, control law and costate equation for ``terrain`` in ``chart``.

    All functions take the chart parameters ``cp`` (the pole, for polar) as an input, so
    one formulation and the solvers compiled from it serve any pole.
    """

    terrain: Terrain
    chart: Chart
    sym: type = field(init=False)

    def __post_init__(self) -> None:
        self.sym = self.terrain.symbol

    # -- symbols and the expressions every function is made of ------------------------
    @_shared
    def expressions(self) -> dict:
        """The formulation's symbols (s, q, p, lam, cp, branch) and the expressions of its
        functions in them, open (:class:`planner.terrain.Surface`: a B-spline's cell
        constants are free symbols in them; :meth:`closed` closes them): the world point
        x, y, z, the metric A, B, C, D, L, the band margin, the control law p_law, the
        costate rate, H, the heading and dH/du, H_uu, the paper quadratic's residual, and
        at the control law (p = p_law) the extremal's dq, dlam and L_law."""
        S = self.sym
        s, q, p, lam, branch = (S.sym(n) for n in ("s", "q", "p", "lam", "branch"))
        cp = S.sym("cp", 2)
        x, y = self.chart.world(s, q, cp)
        surface = self.terrain.surface(x, y)
        z = surface.z
        fs, fq = ca.jacobian(z, s), ca.jacobian(z, q)
        gss, gsq, gqq = self.chart.plane_metric(s, q)
        A, B, C = gqq + fq**2, gsq + fs * fq, gss + fs**2
        D = A * C - B**2
        L = ca.sqrt(C + 2 * B * p + A * p**2)
        margin = 1 - lam**2 / A
        # Outside the band R is NaN. CasADi reports a NaN right-hand side to CVODES as a
        # recoverable failure, so an adaptive trial step that overshoots the band is
        # retried with a smaller step rather than ending the integration; accepted steps
        # that leave the band are caught by the band monitor of the shooting.
        R = ca.sqrt(D / (A * margin))
        # The paper's quadratic (eq. 12 / eq. 24 up to a positive factor), from squaring
        # dL/dp = -lambda: A (A - lam^2) p^2 + 2 B (A - lam^2) p + B^2 - lam^2 C = 0. Its
        # discriminant factors as 4 A (A - lam^2) lam^2 D, so its roots are
        # (-B +- |lam| R) / A; written factored, the root has a derivative at lam = 0.
        p_quadratic = (-B + branch * ca.fabs(lam) * R) / A
        p_closed = (-B - lam * R) / A
        p_law = ca.if_else(branch == CLOSED_FORM, p_closed, p_quadratic)
        costate_rate = -ca.jacobian(L, q)
        H = L + lam * p
        # dH/du = (dL/dp + lam) dp/du at the heading u of slope p; and as u = heading(p),
        # d2H/du2 = H_pp / u'^2 - H_p u'' / u'^3 (derivatives in p).
        u = self.chart.heading(s, q, p)
        du = ca.jacobian(u, p)
        H_p = ca.jacobian(H, p)
        H_uu = ca.jacobian(H_p, p) / du**2 - H_p * ca.jacobian(du, p) / du**3
        dlam, L_law = ca.substitute([costate_rate, L], [p], [p_law])
        return dict(s=s, q=q, p=p, lam=lam, cp=cp, branch=branch, x=x, y=y, z=z,
                    surface=surface, A=A, B=B, C=C, D=D, L=L, margin=margin, p_law=p_law,
                    costate_rate=costate_rate, H=H, heading=u, dH_du=H_p / du, H_uu=H_uu,
                    quad=(A * p + B) ** 2 - lam**2 * L**2, dq=p_law, dlam=dlam, L_law=L_law)

    def closed(self, expressions: list, **values) -> list:
        """Expressions in :attr:`expressions`' symbols closed
        (:meth:`planner.terrain.Surface.closed`), and then the symbols named in ``values``
        replaced by theirs (the integrators' s = s0 + tau ds, say)."""
        e = self.expressions
        closed = e["surface"].closed(list(expressions))
        if values:
            closed = ca.substitute(closed, [e[k] for k in values], list(values.values()))
        return closed

    def _function(self, name: str, inputs: list[str], outputs: dict,
                  at_control: bool = False) -> ca.Function:
        """The Function of ``inputs`` (names of symbols) to ``outputs`` (output name:
        expression, or the name of one), closed; ``at_control`` substitutes the control
        law for p."""
        e = self.expressions
        values = [e[o] if isinstance(o, str) else o for o in outputs.values()]
        if at_control:
            values = ca.substitute(values, [e["p"]], [e["p_law"]])
        return ca.Function(name, [e[n] for n in inputs], self.closed(values), inputs,
                           list(outputs))

    @_shared
    def running_cost(self) -> ca.Function:
        """L(s, q, p, cp): arc length of the surface per unit s."""
        return self._function("running_cost", ["s", "q", "p", "cp"], {"L": "L"})

    @_shared
    def running_cost_derivatives(self) -> ca.Function:
        """L(s, q, p, cp) and its first and second derivatives in (q, p): what the Ritz
        method's Newton assembles J's gradient and Hessian from (:mod:`planner.ritz`)."""
        e = self.expressions
        L, q, p = e["L"], e["q"], e["p"]
        L_q, L_p = ca.jacobian(L, q), ca.jacobian(L, p)
        return self._function("running_cost_derivatives", ["s", "q", "p", "cp"], {
            "L": L, "L_q": L_q, "L_p": L_p, "L_qq": ca.jacobian(L_q, q),
            "L_qp": ca.jacobian(L_q, p), "L_pp": ca.jacobian(L_p, p)})

    @_shared
    def metric(self) -> ca.Function:
        """(A, B, C)(s, q, cp): the surface metric coefficients g_qq, g_sq, g_ss."""
        return self._function("metric", ["s", "q", "cp"], {"A": "A", "B": "B", "C": "C"})

    @_shared
    def hamiltonian(self) -> ca.Function:
        """H(s, q, p, lam, cp) = L + lam p."""
        return self._function("hamiltonian", ["s", "q", "p", "lam", "cp"], {"H": "H"})

    @_shared
    def control(self) -> ca.Function:
        """p(s, q, lam, cp, branch): the stationary control; ``branch`` 0 is the closed-form
        sign-consistent root, +1/-1 the upper/lower root of the paper's quadratic."""
        return self._function("control", ["s", "q", "lam", "cp", "branch"],
                              {"p_law": "p_law"})

    @_shared
    def costate_rate(self) -> ca.Function:
        """dlambda/ds(s, q, p, cp) = -dH/dq at fixed p."""
        return self._function("costate_rate", ["s", "q", "p", "cp"],
                              {"dlam": "costate_rate"})

    @_shared
    def extremal_rhs(self) -> ca.Function:
        """Right-hand side along an extremal: (dq/ds, dlambda/ds, L, band margin) as functions
        of (s, q, lam, cp, branch), the control law substituted."""
        return self._function("extremal_rhs", ["s", "q", "lam", "cp", "branch"],
                              {"dq": "dq", "dlam": "dlam", "L": "L_law", "margin": "margin"})

    @_shared
    def stationarity(self) -> ca.Function:
        """dH/du(s, q, p, lam, cp): the derivative of H with respect to the heading u, as the
        paper reports it; (dL/dp + lam) dp/du."""
        return self._function("stationarity", ["s", "q", "p", "lam", "cp"],
                              {"dH_du": "dH_du"})

    @_shared
    def legendre_clebsch(self) -> ca.Function:
        """H_uu(s, q, p, lam, cp): the second derivative of H in the heading u at the heading
        of slope p (the Legendre-Clebsch condition asks H_uu > 0)."""
        return self._function("legendre_clebsch", ["s", "q", "p", "lam", "cp"],
                              {"H_uu": "H_uu"})

    @_shared
    def chart_checks(self) -> ca.Function:
        """(dH/du, H_uu, band margin)(s, q, p, lam, cp): what the certificate checks at a
        chart path's samples (stationarity, Legendre-Clebsch and the band), in one
        evaluation: they share the metric and its derivatives."""
        return self._function("chart_checks", ["s", "q", "p", "lam", "cp"],
                              {"dH_du": "dH_du", "H_uu": "H_uu", "margin": "margin"})

    @_shared
    def band_margin(self) -> ca.Function:
        """1 - lambda^2 / A (s, q, lam, cp): how far a costate lies inside the feasible band
        |lambda| < sqrt(A), where the chart's restriction binds as it nears 0 (the path
        turns tangent to a level line of s)."""
        return self._function("band_margin", ["s", "q", "lam", "cp"], {"margin": "margin"})

    @_shared
    def world_point(self) -> ca.Function:
        """(x, y, z, heading u)(s, q, p, cp): where a chart point lies and which way a path
        of slope p through it heads."""
        return self._function("world_point", ["s", "q", "p", "cp"],
                              {"x": "x", "y": "y", "z": "z", "u": "heading"})

    @_shared
    def path_quantities(self) -> ca.Function:
        """Everything reported per path point, from (s, q, lam, cp, branch): world x, y, z,
        control p, heading u, dH/du, the paper quadratic's residual, the band margin."""
        return self._function("path_quantities", ["s", "q", "lam", "cp", "branch"], {
            "x": "x", "y": "y", "z": "z", "p": "p", "heading": "heading", "dH_du": "dH_du",
            "H_uu": "H_uu", "quadratic_residual": "quad", "margin": "margin"},
            at_control=True)

    def evaluate_path(self, s: np.ndarray, q: np.ndarray, lam: np.ndarray, cp: np.ndarray,
                      branch: float = CLOSED_FORM) -> dict[str, np.ndarray]:
        """``path_quantities`` at arrays of points."""
        return batch(self.path_quantities, s=s, q=q, lam=lam, cp=cp, branch=branch)


def batch(function: ca.Function, **inputs) -> dict[str, np.ndarray]:
    """Evaluate a scalar-input CasADi Function at arrays of points (1-D inputs are mapped,
    others are broadcast), returning flat numpy arrays by output name."""
    shape = layout_of(function)
    if inputs.keys() != set(shape.names_in):
        raise KeyError(f"{function.name()} takes {list(shape.names_in)}, given "
                       f"{sorted(inputs)}")
    n = max((np.size(inputs[k]) for k, numel in zip(shape.names_in, shape.numel_in,
                                                    strict=True)
             if numel == 1 and np.ndim(inputs[k]) == 1), default=1)
    out = at_points(function, n, *(inputs[name] for name in shape.names_in))
    return {name: values.ravel() for name, values in zip(shape.names_out, out, strict=True)}


@dataclass(frozen=True)
class Problem:
    """One planning problem: a formulation and start and goal points in chart coordinates
    (polar: r, theta in radians; cartesian: x, y).

    A goal with a smaller s than the start is solved in reverse (the shortest path has the
    same length both ways) and reported from start to goal.
    """

    formulation: Formulation
    start: tuple[float, float]
    goal: tuple[float, float]

    def __post_init__(self) -> None:
        chart, terrain = self.formulation.chart, self.formulation.terrain
        for point, what in ((self.start, "start"), (self.goal, "goal")):
            chart.check_point(*point, what)
            x, y = chart.to_world(*point)
            terrain.require_inside(float(x), float(y), what)
        if abs(self.goal[0] - self.start[0]) <= 1e-12 * max(1.0, abs(self.start[0])):
            raise InfeasibleProblem(
                f"start and goal have the same {chart.s_label} = {self.start[0]:g}: "
                f"{chart.s_label} is the independent variable of the {chart.name} formulation "
                f"and must change monotonically along the path")

    @property
    def chart(self) -> Chart:
        return self.formulation.chart

    @property
    def reversed(self) -> bool:
        return self.goal[0] < self.start[0]

    @property
    def forward(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(first, last) point in the direction of increasing s."""
        return (self.goal, self.start) if self.reversed else (self.start, self.goal)

    def first_costate(self, path) -> float:
        """The costate at the first point, in increasing s, of a reported path."""
        return float(path.costate[-1] if self.reversed else path.costate[0])

    @property
    def q_unit(self) -> float:
        """The unit of a terminal miss in q: 1 for an angle (polar); for a length
        (cartesian), the largest end-point coordinate, at least 1, so that a tolerance on
        the miss is relative to the problem's size (an integration cannot place the end
        of a 3600-long path on a steep paraboloid to better than about 3e-9 in y)."""
        if self.chart.period:
            return 1.0
        return max(1.0, *(abs(float(v)) for v in (*self.start, *self.goal)))

    def winding_of(self, turn: float) -> int:
        """The winding k of a change of state: turn = wrapped difference + 2 pi k."""
        if not self.chart.period:
            return 0
        (_, q0), (_, q1) = self.forward
        return round((turn - float(wrap_angle(q1 - q0))) / self.chart.period)

    def snapped_turn(self, turn: float) -> float:
        """The exact turn of the winding of ``turn`` (an approximate one, as a grid-graph
        path's), as :meth:`turns` gives it."""
        return self.turns((self.winding_of(turn),))[0]

    def length_bound(self, turn: float) -> float:
        """A lower bound of the length of every path from start to goal that is monotone in
        s and realises ``turn``: the shortest such plane curve, lifted by the climb.

        Polar: the path keeps r >= r_a = min(r_start, r_goal), so its plane projection is
        at least the taut string around the disk r < r_a with that turn
        (:func:`taut_string`). Cartesian: the straight distance. The surface length is at
        least sqrt(plane^2 + dz^2) (Minkowski's inequality for the integral of (dl, dz)).
        """
        (s0, q0), (s1, q1) = self.forward
        if self.chart.period:
            plane = float(taut_string(abs(s0), abs(s1), abs(turn)))
        else:
            plane = math.hypot(s1 - s0, q1 - q0)
        return math.hypot(plane, float(np.ptp(self._end_elevations())))

    def _end_elevations(self) -> np.ndarray:
        """z at the first and the last point, in increasing s."""
        ends = np.array([self.chart.to_world(s, q) for s, q in self.forward], float)
        return self.formulation.terrain(ends[:, 0], ends[:, 1])

    def crossing_bound(self, turn: float, beat: float) -> CrossingBound | None:
        """A lower bound of the length of every r-monotone path with ``turn`` (polar),
        tighter than :meth:`length_bound` where the terrain between the ends is not flat:
        None without a period, or where it would take more than MAX_CROSSING_SAMPLES
        samples of the terrain.

        Such a path crosses every circle r = rho between r_a and r_b, at some angle
        q_first + psi (psi in the universal cover), and the parts before and after the
        crossing are r-monotone paths with turns psi and turn - psi: each is at least its
        own taut string lifted by its own climb (:meth:`length_bound`'s argument), so the
        path is at least B(rho, psi) = hypot(string(r_a, rho, psi), z(rho, psi) - z_first)
        + hypot(string(rho, r_b, turn - psi), z_last - z(rho, psi)) for its psi, and at
        least min over psi of B for each of CROSSING_CIRCLES circles. Past the psi where
        the two strings alone exceed sqrt(beat^2 - climb^2) (the climb between the ends)
        no crossing can beat it; between those, psi
        is sampled along the circle (:meth:`_crossing_minima`) and the sampled minimum
        lowered by half a step times a Lipschitz constant of B in psi. The samples are
        CROSSING_RESOLUTIONS[0] a feature length first; the finer ones only on the circles
        whose sampled minimum exceeds ``beat`` but whose bound does not (the margin, which
        falls with the step, decides there; where the minimum itself does not exceed
        ``beat`` no step can make the bound exceed it). On the horseshoe from inside the
        ring, a winding that must leave through its opening and then turn the long way
        round is bounded by what it turns outside the ring (horseshoe 19's -225 and +495
        deg windings, whose plane bounds are 23.9 and 28.6 against the certified 32.9).
        """
        if not self.chart.period:
            return None
        (s0, _), (s1, _) = self.forward
        r_a, r_b = abs(s0), abs(s1)
        feature = self.formulation.terrain.feature_length or (r_b - r_a) * FEATURE_FRACTION
        circles = np.linspace(r_a, r_b, CROSSING_CIRCLES + 2)[1:-1]
        # A path shorter than beat is shorter than it in the plane by the ends' climb
        # (Minkowski): on the paraboloid, 27 against 462.
        z_ends = self._end_elevations()
        plane = math.sqrt(max(beat**2 - float(np.ptp(z_ends)) ** 2, 0.0))
        reach_in, reach_out = _reach(r_a, circles, plane), _reach(circles, r_b, plane)
        low = np.maximum(-reach_in, turn - reach_out)
        high = np.minimum(reach_in, turn + reach_out)
        if np.any(high < low):              # a circle no path shorter than beat crosses
            return CrossingBound(math.inf, float(circles[int(np.argmax(high < low))]))
        best, todo = None, np.arange(circles.size)
        for per_feature in CROSSING_RESOLUTIONS:
            steps = feature / (per_feature * circles[todo])
            counts = np.ceil((high[todo] - low[todo]) / steps).astype(int) + 1
            if counts.sum() > MAX_CROSSING_SAMPLES:
                break
            minima, bounds = self._crossing_minima(turn, circles[todo], low[todo],
                                                   high[todo], counts, z_ends)
            k = int(np.argmax(bounds))
            if best is None or bounds[k] > best.length:
                best = CrossingBound(float(bounds[k]), float(circles[todo][k]))
            todo = todo[minima > beat]
            if best.length > beat or not todo.size:
                break
        return best

    def _crossing_minima(self, turn: float, circles: np.ndarray, low: np.ndarray,
                         high: np.ndarray, counts: np.ndarray, z_ends: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
        """Per circle, the least B(rho, psi) (:meth:`crossing_bound`) over ``counts`` psi
        evenly from ``low`` to ``high``, and that minimum lowered by half their spacing
        times the Lipschitz constant r_a + rho (the strings) plus twice LIPSCHITZ_SAFETY
        times the largest |dz/dtheta| sampled on the circle (the climbs): a bound of B
        between the samples. A crossing outside the terrain's domain belongs to no path.
        ``z_ends``: the elevations of the first and the last point."""
        (s0, q0), (s1, _) = self.forward
        chart, terrain = self.chart, self.formulation.terrain
        r_a, r_b = abs(s0), abs(s1)
        z_first, z_last = (float(z) for z in z_ends)
        spacing = (high - low) / np.maximum(counts - 1, 1)
        first = np.cumsum(counts) - counts
        rho = np.repeat(circles, counts)
        psi = np.repeat(low, counts) + np.repeat(spacing, counts) * (
            np.arange(counts.sum()) - np.repeat(first, counts))
        x, y = chart.to_world(rho, q0 + psi)
        inside = terrain.contains(x, y)
        z = np.full(rho.shape, np.nan)
        dz_dtheta = np.zeros(rho.shape)
        if np.any(inside):
            xi, yi = x[inside], y[inside]
            z[inside] = terrain(xi, yi)
            grad = terrain.gradient(xi, yi)
            pole = chart.params
            dz_dtheta[inside] = (xi - pole[0]) * grad[:, 1] - (yi - pole[1]) * grad[:, 0]
        with np.errstate(invalid="ignore"):
            lengths = np.hypot(taut_string(r_a, rho, np.abs(psi)), z - z_first) + \
                np.hypot(taut_string(rho, r_b, np.abs(turn - psi)), z_last - z)
        lengths[~inside] = np.inf
        minima = np.minimum.reduceat(lengths, first)
        steepest = np.maximum.reduceat(np.abs(dz_dtheta), first)
        return minima, minima - spacing / 2 * (r_a + circles
                                               + 2 * LIPSCHITZ_SAFETY * steepest)

    def cannot_represent(self, why: str) -> str:
        """The message of a result whose chart's restriction binds: ``why`` the shortest
        path is not monotone in s, and what to plan it with instead."""
        return (f"{why}; the {self.chart.name} chart cannot represent it (plan with the "
                f"geodesic formulation)")

    def metric_free_of_q(self) -> bool:
        """Whether the chart's metric (A, B, C) is the same at three angles a third of a
        turn apart, to rounding, at 16 radii between the ends: a surface of revolution
        about the chart's pole. There the r-monotone geodesic of each turn is unique
        (Clairaut: the turn is monotone in the constant) and Clairaut's predictor is
        exact. A sampled test: what it admits is still integrated and certified. False
        in a chart without a period."""
        period = self.chart.period
        if not period:
            return False
        (s0, q0), (s1, _) = self.forward
        s = np.repeat(np.linspace(s0, s1, 16), 3)
        q = q0 + np.tile([0.0, period / 3, 2 * period / 3], 16)
        metric = batch(self.formulation.metric, s=s, q=q, cp=self.chart.params)
        values = np.stack([metric[k].reshape(16, 3) for k in ("A", "B", "C")])
        spread = np.ptp(values, axis=2)
        return bool(np.all(spread <= 1e-12 * (1 + np.abs(values).max(axis=2))))

    def mirror_symmetric(self, half_width: float) -> bool:
        """Whether the reflection (s, q) -> (s, 2 q0 - q) about the chart line through both
        end points is an isometry: the ends share q (q0), and A and C equal their mirror
        images' and B the negative of its, to rounding, at the points inside the domain
        of s between the ends and q within ``half_width`` of q0 (MIRROR_SAMPLES grids, a
        coarse one first that an asymmetric terrain fails cheaply), and the domain is
        its own mirror image. Every path then has a mirror image of the same length, and
        its extremals' mirror images are extremals, certified alike. A sampled test, as
        :meth:`metric_free_of_q`."""
        (s0, q0), (s1, q1) = self.forward
        chart, terrain = self.chart, self.formulation.terrain
        if q1 != q0 or not self._domain_mirrored():
            return False
        for n_s, n_q in MIRROR_SAMPLES:
            s = np.repeat(np.linspace(s0, s1, n_s), n_q)
            q = np.tile(np.linspace(q0 - half_width, q0 + half_width, n_q), n_s)
            inside = terrain.contains(*chart.to_world(s, q))
            s, q = s[inside], q[inside]
            metric = batch(self.formulation.metric, s=s, q=q, cp=chart.params)
            mirror = batch(self.formulation.metric, s=s, q=2 * q0 - q, cp=chart.params)
            # To rounding of the metric's size (B vanishes on the mirror line itself).
            size = 1 + max(np.abs(metric[k]).max(initial=0.0) for k in ("A", "C"))
            if not all(np.all(np.abs(metric[k] - sign * mirror[k]) <= 1e-12 * size)
                       for k, sign in (("A", 1), ("B", -1), ("C", 1))):
                return False
        return True

    def _domain_mirrored(self) -> bool:
        """Whether the reflection about the chart line q = q0 through the first point maps
        the domain's rectangle onto itself: its corners onto its corners (to rounding).
        The metric is then compared where the paths can go, inside the domain (a DEM's
        fit is defined nowhere else)."""
        xmin, xmax, ymin, ymax = self.formulation.terrain.domain
        corners = np.array([(xmin, ymin), (xmin, ymax), (xmax, ymin), (xmax, ymax)])
        s, q = self.chart.to_chart(corners[:, 0], corners[:, 1])
        mirrored = np.column_stack(self.chart.to_world(s, 2 * self.forward[0][1] - q))
        scale = max(1.0, float(np.abs(corners).max()))
        return all(np.min(np.max(np.abs(corners - m), axis=1)) <= 1e-9 * scale
                   for m in mirrored)

    def chart_line(self, turn: float, amplitude: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The straight chart line from the first point to the last that changes q by
        ``turn``, plus ``amplitude`` * sin(pi t), t in [0, 1]: (s, q) at 201 points in
        increasing s (a guess: the paper's straight line, and the global search's bent
        ones)."""
        (s0, q0), (s1, _) = self.forward
        t = np.linspace(0, 1, 201)
        return s0 + t * (s1 - s0), q0 + turn * t + amplitude * np.sin(np.pi * t)

    def turns(self, windings: tuple[int, ...]) -> list[float]:
        """The change in q to match, per winding: wrapped to (-pi, pi], plus 2 pi k (polar);
        the plain difference for charts without a period."""
        (s0, q0), (s1, q1) = self.forward
        period = self.chart.period
        if period is None:
            return [float(q1 - q0)]
        base = float(wrap_angle(q1 - q0))
        return [base + period * k for k in windings]


@dataclass(frozen=True)
class CrossingBound:
    """A lower bound of a winding's length (:meth:`Problem.crossing_bound`) and the circle
    r = ``circle`` on which it splits the paths."""

    length: float
    circle: float


def taut_string(r_a, r_b, angle):
    """The shortest plane curve between radii ``r_a`` and ``r_b`` that turns by ``angle``
    (>= 0) about the pole and keeps r >= min(r_a, r_b): the chord while angle <= alpha =
    arccos(min / max) (the chord is then r-monotone), else the arc of the circle r = min
    over angle - alpha and its tangent sqrt(max^2 - min^2) to the farther end. Arrays
    broadcast."""
    lo, hi = np.minimum(r_a, r_b), np.maximum(r_a, r_b)
    alpha = np.arccos(lo / hi)
    chord = np.sqrt(np.maximum(lo**2 + hi**2 - 2 * lo * hi * np.cos(angle), 0.0))
    return np.where(angle <= alpha, chord, lo * (angle - alpha) + np.sqrt(hi**2 - lo**2))


def _reach(r_a, r_b, length: float) -> np.ndarray:
    """The largest turn whose :func:`taut_string` between ``r_a`` and ``r_b`` is no longer
    than ``length``; -1 where even no turn is."""
    lo, hi = np.minimum(r_a, r_b), np.maximum(r_a, r_b)
    tangent = np.sqrt(hi**2 - lo**2)
    cos = np.clip((lo**2 + hi**2 - length**2) / (2 * lo * hi), -1.0, 1.0)
    return np.where(length >= tangent, np.arccos(lo / hi) + (length - tangent) / lo,
                    np.where(length >= hi - lo, np.arccos(cos), -1.0))


def wrap_angle(a):
    """Angle wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, float), 2 * np.pi)
