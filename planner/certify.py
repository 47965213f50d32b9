"""The one certification layer: every solver's path is judged here, the same way.

A solver hands over what it found (samples of its path and its own claims: the length, the
terminal miss); :func:`certify` decides whether ``converged = True`` may be said. Every
check is recomputed from the terrain and the path samples alone, independently of the
solver that produced them:

1. **Domain**: every sample inside the terrain's domain.
2. **First order** (chart formulations): the terminal miss, and max |dH/du| evaluated from
   the formulation at the path's own (s, q, p, lambda).
3. **Smoothness**: along each piece of the path the fundamental theorem of calculus must
   hold for the elevation (the integral of grad f . dx equals the change of f) and for the
   slope (the integral of Hess f dx equals the change of grad f). A jump of the terrain
   (``if_else``) or a kink (``fabs``) breaks them by the size of the jump, whatever the
   quadrature, where a smooth terrain meets them to rounding.
4. **Length**: recomputed by a Gauss rule along the cubic Hermite interpolant of the
   samples, with z taken from the terrain; and the 3D polyline through the samples, a
   lower bound of the length of any path through them. A solver length below that bound
   (an integrator that stepped over a ridge) or apart from the recomputation fails.
5. **Second order**: the Legendre-Clebsch condition (H_uu > 0 along the path) and the
   Jacobi condition, from the Jacobi equation J'' + K J = 0 in arc length along the path
   itself (K the Gaussian curvature of the surface, J(0) = 0, J'(0) = 1). Conjugate points
   are intrinsic: this is the same condition as d q / d lambda(s_start) = 0 of a chart's
   family of extremals, but it needs no costate and no solver.
6. **Evidence of globality**: a path longer than the grid-graph path between the same
   points (``grid_length``) is flagged in the message.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import fits
from .problem import BINDING_MARGIN, CLOSED_FORM, Problem, batch, wrap_angle
from .result import Extremal, PlanPath
from .terrain import Terrain

#: Largest relative difference between a solver's length and its recomputation, unless the
#: recomputation's own interpolation error (estimated from every other sample) is larger.
LENGTH_CHECK_TOL = 1e-6
#: Above this estimated interpolation error the samples cannot certify a length at all.
RESOLUTION_CAP = 1e-3
#: Why a path found when the time limit had passed is not converged.
TIME_LIMIT_UNCERTIFIED = "time limit reached before the path was certified"
#: Relative slack of the polyline lower bound (rounding of the path samples).
POLYLINE_SLACK = 1e-9
#: Lengths this close (relative) are one length: below what the certificate can tell apart
#: (its length check and the solvers' tolerances), above the rounding of two solves of one
#: length (mirror-image paths on the horseshoe, by two routes: 6e-12). It decides ties
#: (:func:`shortest`), whether a path is longer than the grid graph's or than a winding's
#: bound, and which extremals the global search reports as one.
LENGTH_TIE = 1e-9
#: The most a path's terminal miss may change its length, relative to it: the miss times
#: |dL*/dq_last| = |lambda| at its end (docs/method.md), far below LENGTH_TIE, the
#: resolution lengths are compared at. On a world pair of the paraboloid whose polar
#: chart's pole lies 83 behind the start, |lambda| = 1e4 at the goal: a miss of 5.4e-11 rad,
#: within the shooting's 1e-10, had left the length 3.4e-9 of it short of Clairaut's.
MISS_LENGTH_TOL = 1e-10
#: A piece of the path breaks the fundamental theorem of calculus when its mismatch exceeds
#: this fraction of the variation along it, and keeps doing so on SMOOTH_SUBDIVISIONS
#: sub-pieces (a quadrature error shrinks there, a jump does not).
SMOOTH_TOL = 1e-6
SMOOTH_SUBDIVISIONS = 16
#: Gauss points per piece of the length rule.
GAUSS_POINTS = 8

_GAUSS = np.polynomial.legendre.leggauss(GAUSS_POINTS)


@dataclass(frozen=True)
class WorldCurve:
    """A path as samples of a world curve: parameter ``t`` increasing from the first to the
    last sample, positions ``x``, ``y`` and their derivatives ``dx``, ``dy`` by t (from the
    right); ``dx_left``, ``dy_left`` the derivatives from the left where they differ (the
    mesh points of a collocation, where the polynomials meet with a kink)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    dx_left: np.ndarray | None = None
    dy_left: np.ndarray | None = None

    def subset(self, keep) -> WorldCurve:
        """The samples ``keep`` (an index or a mask)."""
        left = (None, None) if self.dx_left is None else (self.dx_left[keep],
                                                          self.dy_left[keep])
        return WorldCurve(self.t[keep], self.x[keep], self.y[keep], self.dx[keep],
                          self.dy[keep], *left)

    def at(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """x, y and their derivatives at ``t``: on each piece the cubic Hermite through its
        two samples, with the right derivative of the first and the left one of the last."""
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        h = self.t[k + 1] - self.t[k]
        value, slope = _hermite_basis((t - self.t[k]) / h)
        (x, dx), (y, dy) = ((sum(c * b for c, b in zip(coef, value, strict=True)),
                             sum(c * b for c, b in zip(coef, slope, strict=True)) / h)
                            for coef in self._coefficients(k, h))
        return x, y, dx, dy

    def on_every_piece(self, u: np.ndarray) -> tuple[np.ndarray, ...]:
        """:meth:`at` the fractions ``u`` of every piece, shape (pieces, u.size): each
        coordinate's Hermite coefficients times the basis at ``u``, one matrix product (a
        path of 1025 samples at its 8 Gauss points a piece had spent a third of its
        certification's time evaluating the basis at every point, and a sixth in the
        products of each coefficient with it)."""
        k = np.arange(self.t.size - 1)
        h = np.diff(self.t)
        value, slope = _hermite_basis(u)
        (x, dx), (y, dy) = ((np.column_stack(coef) @ value,
                             np.column_stack(coef) @ slope / h[:, None])
                            for coef in self._coefficients(k, h))
        return x, y, dx, dy

    def _coefficients(self, k: np.ndarray, h: np.ndarray):
        """For x and y, the Hermite coefficients of the pieces ``k`` of widths ``h``: the
        value and derivative (by the piece's fraction) at each end."""
        for value, right, left in ((self.x, self.dx, self.dx_left),
                                   (self.y, self.dy, self.dy_left)):
            left = right if left is None else left
            yield value[k], right[k] * h, value[k + 1], left[k + 1] * h


def _hermite_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cubic Hermite basis (h00, h10, h01, h11) at the fractions ``u`` of a piece, and
    its derivatives in u: each (4, *u.shape)."""
    u2 = u * u
    u3 = u2 * u
    return (np.array([2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2]),
            np.array([6 * u2 - 6 * u, 3 * u2 - 4 * u + 1, -6 * u2 + 6 * u, 3 * u2 - 2 * u]))


@dataclass
class Certificate:
    """The verdict on one path and every figure it rests on.

    Attributes
    ----------
    ok : bool
        True only when every check passed.
    message : str
        Why not, or what was verified.
    length : float
        The recomputed length (Gauss rule along the path, z from the terrain).
    polyline_length : float
        The 3D polyline through the samples: a lower bound of the path's length.
    length_rel_diff : float
        |solver length - recomputed length| / recomputed length.
    legendre_clebsch_min, conjugate_point : float, float or None
        Second order: min H_uu along the path, and where the Jacobi field first vanishes
        (in the chart's independent variable, or arc length for the geodesic).
    """

    ok: bool
    message: str
    length: float = math.nan
    polyline_length: float = math.nan
    length_rel_diff: float = math.nan
    smooth: bool = True
    max_abs_dH_du: float = math.nan
    legendre_clebsch_min: float = math.nan
    conjugate_point: float | None = None
    min_band_margin: float = math.nan
    band_margin_at: float = math.nan
    restriction_binding: bool = False
    grid_length: float | None = None
    #: The recomputed length exceeds the grid-graph path's (beyond LENGTH_TIE): a shorter
    #: path exists.
    longer_than_grid: bool = False
    #: The verdict failed at the length check (every check before it passed): on samples
    #: too sparse along the path, a recomputation that denser samples of the same path
    #: may bring to the solver's length.
    length_unresolved: bool = False
    #: The recomputed length where the samples are a real path between the ends, whatever
    #: its optimality (inside the domain, on smooth terrain, resolved by its samples, its
    #: solver's length checked, its ends met): an upper bound of the shortest path of its
    #: solver's class (a chart's paths are monotone in s by construction), by which
    #: :func:`pruned` drops windings that cannot beat it; infinite where it is not one.
    upper_bound: float = math.inf
    extra: dict = field(default_factory=dict)

    @property
    def wants_denser_samples(self) -> bool:
        """Whether the samples are too sparse to check the length to LENGTH_CHECK_TOL: the
        check failed on them (``length_unresolved``), or passed only at their estimated
        interpolation error, the lengths further apart than LENGTH_CHECK_TOL. The solvers
        that can sample the same path more densely do so and certify again (on a random
        DEM pair of relief 30, 257 samples had passed the shooting's length 6.6e-6 from
        their recomputation, at its interpolation error of 1.4e-4)."""
        return self.length_unresolved or (self.ok and self.length_rel_diff > LENGTH_CHECK_TOL)

    def as_answer(self) -> tuple[bool, str]:
        """``converged`` and the message of a result that returns this path. A certified
        path longer than the grid-graph path is no answer: a shorter path exists (the grid
        graph's own, a real path on the surface), though the path stays a certified
        extremal of its winding in ``extremals``."""
        if self.ok and self.longer_than_grid:
            return False, f"a shorter path exists: {self.message.removeprefix('converged: ')}"
        return self.ok, self.message

    def against_grid(self, grid_length: float | None) -> None:
        """Held against the grid-graph path's length ``grid_length`` (None: none):
        ``longer_than_grid`` when the recomputed length exceeds it beyond LENGTH_TIE, which
        a certified path's message notes."""
        self.grid_length = grid_length
        self.longer_than_grid = grid_length is not None and \
            self.length > grid_length * (1 + LENGTH_TIE)
        if self.ok and self.longer_than_grid:
            self.message += f"; longer than the grid-graph path ({grid_length:.9g})"

    def checks(self) -> dict:
        """The figures for a result's ``info`` (JSON)."""
        out = {"length_check": self.length, "polyline_length": self.polyline_length,
               "length_check_rel_diff": self.length_rel_diff, "smooth": self.smooth,
               "legendre_clebsch_min": self.legendre_clebsch_min,
               "conjugate_point": self.conjugate_point, "grid_length": self.grid_length,
               "longer_than_grid": self.longer_than_grid}
        if math.isfinite(self.min_band_margin):
            out.update(min_band_margin=self.min_band_margin,
                       restriction_binding=self.restriction_binding,
                       band_margin_at=self.band_margin_at)
        return {**out, **self.extra}


def domain_exit(terrain: Terrain, x: np.ndarray, y: np.ndarray) -> str:
    """'' when every point is inside the terrain's domain, else where the path leaves it."""
    inside = terrain.contains(x, y, tol=terrain.edge_tolerance)
    if np.all(inside):
        return ""
    k = int(np.argmin(inside))
    return f"the path leaves the terrain domain at (x, y) = ({x[k]:.6g}, {y[k]:.6g})"


# ----------------------------------------------------------------------- the pieces

@dataclass
class _Pieces:
    """The Hermite interpolant of a curve at the Gauss points of every piece."""

    x: np.ndarray          # (n, G)
    y: np.ndarray
    vx: np.ndarray         # derivatives by t
    vy: np.ndarray
    weights: np.ndarray    # (n, G), piece widths included

    @classmethod
    def of(cls, curve: WorldCurve) -> _Pieces:
        """The pieces between consecutive samples."""
        nodes, w = _GAUSS
        h = np.diff(curve.t)
        return cls(*curve.on_every_piece((nodes + 1) / 2), h[:, None] * w[None, :] / 2)

    @classmethod
    def between(cls, curve: WorldCurve, left: np.ndarray, right: np.ndarray) -> _Pieces:
        """The pieces [left[i], right[i]]."""
        nodes, w = _GAUSS
        h = right - left
        t = left[:, None] + h[:, None] * (nodes[None, :] + 1) / 2
        return cls(*curve.at(t), h[:, None] * w[None, :] / 2)


def _speed(terrain: Terrain, pieces: _Pieces):
    """|d(x, y, z)/dt|, dz/dt, the gradient and the Hessian at the pieces' Gauss points."""
    z, grad, hess = terrain.derivatives(pieces.x, pieces.y)
    shape = pieces.x.shape
    gx, gy = grad[:, 0].reshape(shape), grad[:, 1].reshape(shape)
    speed, dz = _speed_of(pieces, gx, gy)
    return speed, dz, (gx, gy), tuple(h.reshape(shape) for h in hess.T)


def _speed_of(pieces: _Pieces, gx: np.ndarray, gy: np.ndarray) -> tuple[np.ndarray, ...]:
    """|d(x, y, z)/dt| and dz/dt at the pieces' Gauss points from the gradient there."""
    dz = gx * pieces.vx + gy * pieces.vy
    return np.sqrt(pieces.vx**2 + pieces.vy**2 + dz**2), dz


def _ftc_mismatch(pieces: _Pieces, z_change: np.ndarray, grad_change: np.ndarray,
                  dz: np.ndarray, hess) -> tuple[np.ndarray, ...]:
    """Per piece: |change of f - integral of grad f . dx| and |change of grad f - integral
    of Hess f dx|, with the variation each is measured against; ``z_change`` and
    ``grad_change`` (n, 2) are f and grad f at the pieces' right ends minus their left."""
    fxx, fxy, fyy = hess
    w = pieces.weights
    z_err = np.abs(z_change - np.sum(w * dz, axis=1))
    z_scale = np.sum(w * np.abs(dz), axis=1)
    hx, hy = fxx * pieces.vx + fxy * pieces.vy, fxy * pieces.vx + fyy * pieces.vy
    g_err = np.hypot(grad_change[:, 0] - np.sum(w * hx, axis=1),
                     grad_change[:, 1] - np.sum(w * hy, axis=1))
    g_scale = np.sum(w * np.hypot(hx, hy), axis=1)
    return z_err, z_scale, g_err, g_scale


def _rough_piece(terrain: Terrain, curve: WorldCurve, pieces: _Pieces, dz, hess,
                 z_ends: np.ndarray, grad_ends: np.ndarray) -> str:
    """Where the terrain is not smooth along the path (a jump or a kink), or ''. A piece
    whose fundamental theorem of calculus fails is a suspect; it is rough when the
    mismatch persists on its SMOOTH_SUBDIVISIONS sub-pieces (every suspect at once, one
    evaluation of the terrain). ``z_ends`` and ``grad_ends`` are f and its gradient at
    the samples."""
    z_err, z_scale, g_err, g_scale = _ftc_mismatch(pieces, np.diff(z_ends),
                                                   np.diff(grad_ends, axis=0), dz, hess)
    z_floor = 1e-12 * (1 + np.abs(z_ends).max())
    suspects = np.nonzero((z_err > SMOOTH_TOL * z_scale + z_floor)
                          | (g_err > SMOOTH_TOL * g_scale + 1e-9))[0]
    if suspects.size == 0:
        return ""
    n = SMOOTH_SUBDIVISIONS
    t = np.linspace(curve.t[suspects], curve.t[suspects + 1], n + 1, axis=1)   # (K, n+1)
    fine = _Pieces.between(curve, t[:, :-1].ravel(), t[:, 1:].ravel())
    _, fine_dz, _, fine_hess = _speed(terrain, fine)
    fine_x, fine_y, _, _ = curve.at(t.ravel())
    fine_z, fine_grad, _ = terrain.derivatives(fine_x, fine_y)
    fine_z, fine_grad = fine_z.reshape(t.shape), fine_grad.reshape(*t.shape, 2)
    ze, zs, ge, gs = (v.reshape(suspects.size, n).sum(axis=1) for v in _ftc_mismatch(
        fine, np.diff(fine_z, axis=1).ravel(), np.diff(fine_grad, axis=1).reshape(-1, 2),
        fine_dz, fine_hess))
    jumps = (ze > 0.5 * z_err[suspects]) & (ze > SMOOTH_TOL * zs + z_floor)
    kinks = (ge > 0.5 * g_err[suspects]) & (ge > SMOOTH_TOL * gs + 1e-9)
    rough = np.nonzero(jumps | kinks)[0]
    if rough.size == 0:
        return ""
    i = rough[0]
    k = suspects[i]
    where = (f"between (x, y) = ({curve.x[k]:.6g}, {curve.y[k]:.6g}) and "
             f"({curve.x[k + 1]:.6g}, {curve.y[k + 1]:.6g})")
    if jumps[i]:
        return (f"the terrain is not smooth along the path: its elevation jumps by "
                f"{ze[i]:.3g} {where}, which its gradient does not account for")
    return (f"the terrain is not smooth along the path: its slope jumps by {ge[i]:.3g} "
            f"{where} (a kink), which its Hessian does not account for")


#: The steps of the Jacobi field's propagation (:func:`_conjugate_point`) are taken by
#: series in y = -K h^2 up to |y| = SERIES_REACH, whose first neglected terms are below
#: 2e-18 there; their coefficients 1 / (2n)! and 1 / (2n + 1)!, highest first.
SERIES_REACH = 0.1
_COS_SERIES = tuple(1 / math.factorial(2 * n) for n in range(6, -1, -1))
_SIN_SERIES = tuple(1 / math.factorial(2 * n + 1) for n in range(6, -1, -1))


def _conjugate_point(arc_steps: np.ndarray, curvature: np.ndarray) -> int | None:
    """The first step after which the Jacobi field has vanished again, or None.

    J'' + K J = 0 in arc length, J(0) = 0, J'(0) = 1, propagated exactly through steps of
    arc length ``arc_steps`` on which K is held at ``curvature`` (both (pieces, G): the
    Gauss points of the length rule, each standing for its weight's share of the arc;
    steps are counted row by row): a second-order (Magnus) integrator whose transfer
    matrices are rotations or boosts. Each piece's transfer matrix is the product of its
    G steps' (at once for every piece), the products up to every piece carry the field
    to the piece's start, and then through the steps of every piece at once."""
    h, K = arc_steps, curvature
    # cos(w h) and sin(w h) / w, w = sqrt(K) (cosh and sinh where K < 0), are the series
    # in y = -K h^2 of sum y^n / (2n)! and h sum y^n / (2n + 1)!: every step at once, of
    # either sign, and exact to rounding up to |y| = SERIES_REACH; longer steps are
    # evaluated by the functions themselves (the functions, with np.where of both signs,
    # had been half of this function's time).
    y = -K * h * h
    cos, sinc = np.full(y.shape, _COS_SERIES[0]), np.full(y.shape, _SIN_SERIES[0])
    for c, s in zip(_COS_SERIES[1:], _SIN_SERIES[1:], strict=True):
        cos *= y
        cos += c
        sinc *= y
        sinc += s
    far = np.abs(y) > SERIES_REACH
    if np.any(far):
        w = np.sqrt(np.abs(K[far])) * h[far]
        bends = K[far] > 0
        with np.errstate(over="ignore", invalid="ignore"):
            cos[far] = np.where(bends, np.cos(w), np.cosh(w))
            sinc[far] = np.where(bends, np.sin(w), np.sinh(w)) / w
    sinc *= h
    msin = -K * sinc
    # (J, J') <- [[cos, sinc], [msin, cos]] (J, J') per step; a piece's product:
    a, b, c, d = cos[:, 0].copy(), sinc[:, 0].copy(), msin[:, 0].copy(), cos[:, 0].copy()
    for g in range(1, h.shape[1]):
        a, b, c, d = (cos[:, g] * a + sinc[:, g] * c, cos[:, g] * b + sinc[:, g] * d,
                      msin[:, g] * a + cos[:, g] * c, msin[:, g] * b + cos[:, g] * d)
    # The products of the pieces' matrices up to each piece, by doubling: log2(pieces)
    # passes over every piece at once (a loop over the pieces had been a quarter of the
    # certification's time on a 1025-sample path). The field at the start of piece k is
    # the product of those before it applied to (0, 1): its second column.
    span = 1
    while span < a.size:
        a[span:], b[span:], c[span:], d[span:] = (
            a[span:] * a[:-span] + b[span:] * c[:-span],
            a[span:] * b[:-span] + b[span:] * d[:-span],
            c[span:] * a[:-span] + d[span:] * c[:-span],
            c[span:] * b[:-span] + d[span:] * d[:-span])
        span *= 2
    J_first, dJ_first = np.r_[0.0, b[:-1]], np.r_[1.0, d[:-1]]
    fields = np.empty(h.shape)
    J, dJ = J_first, dJ_first
    for g in range(h.shape[1]):
        J, dJ = cos[:, g] * J + sinc[:, g] * dJ, msin[:, g] * J + cos[:, g] * dJ
        fields[:, g] = J
    vanished = np.nonzero(fields.ravel()[1:] <= 0.0)[0]
    return int(vanished[0]) + 1 if vanished.size else None


# ----------------------------------------------------------------------- the verdict

def certify(terrain: Terrain, curve: WorldCurve, claimed_length: float, *,
            first_order: str = "", legendre_clebsch: np.ndarray | None = None,
            report_at: np.ndarray | None = None, grid_length: float | None = None,
            binding: tuple[float, float] | None = None, s_label: str = "s",
            quantity: str = "path", solver_failure: str = "",
            deadline: float = math.inf, resolved: bool = True) -> Certificate:
    """Judge a path: the one certification every planner's result goes through.

    Parameters
    ----------
    terrain : Terrain
    curve : WorldCurve
        The path's samples, from start to goal or from goal to start.
    claimed_length : float
        The solver's length, checked against the recomputation and the polyline bound.
    first_order : str
        '' when the solver's first-order conditions (terminal miss, dH/du) hold, else why
        not.
    solver_failure : str
        '' when the solver ended normally, else how it failed (IPOPT's status); decides
        the verdict before any check.
    deadline : float
        ``time.perf_counter()`` of the run's time limit. The certification starts only
        when the time left covers what the last one on this terrain cost per sample, and
        no check starts past the deadline (it is read between them, none of which costs
        more than one evaluation of the terrain along the path); a path not certified
        for either reason is not converged (TIME_LIMIT_UNCERTIFIED), so that a time limit
        bounds the run to the step under way.
    legendre_clebsch : array, optional
        H_uu at the samples; the parametric Legendre function det(g) / |T|_g^3 when None.
    report_at : array, optional
        The chart's independent variable at the samples, in which the conjugate point is
        reported (arc length when None).
    grid_length : float, optional
        The grid-graph path's length between the same points (evidence of globality).
    binding : (min band margin, where), optional
        The chart's band margin: below BINDING_MARGIN the chart's restriction binds.
    resolved : bool
        False for a path its solver's mesh does not resolve (a collocation whose
        quadrature tunnels through the terrain): its band margin is reported, but is no
        evidence that the restriction binds (over a ridge narrower than its intervals a
        collocation's costate reached the band edge where the shortest path is
        r-monotone).

    Returns
    -------
    Certificate
    """
    cert = Certificate(False, "", grid_length=grid_length)
    if solver_failure:
        cert.message = solver_failure
        return cert
    late = Certificate(False, TIME_LIMIT_UNCERTIFIED, grid_length=grid_length)
    # Seconds per sample of the last complete certification on this terrain.
    cost = terrain.cached(("certification cost",), dict)
    if not fits(deadline, cost.get("per_sample_s", 0.0) * curve.t.size):
        return late
    began = time.perf_counter()
    if not all(np.all(np.isfinite(a)) for a in (curve.x, curve.y, curve.dx, curve.dy)) \
            or not math.isfinite(claimed_length):
        cert.message = first_order or f"non-finite values along the {quantity}"
        return cert
    distinct = np.r_[True, np.diff(curve.t) > 0]      # Radau: a mesh point twice
    if not np.all(distinct):
        curve = curve.subset(distinct)
        report_at = None if report_at is None else report_at[distinct]
    exit_message = domain_exit(terrain, curve.x, curve.y)
    if binding is not None:
        cert.min_band_margin, cert.band_margin_at = binding
        cert.restriction_binding = resolved and bool(binding[0] < BINDING_MARGIN)
    pieces = _Pieces.of(curve)
    speed, dz, grad, hess = _speed(terrain, pieces)
    seg3d = np.sum(pieces.weights * speed, axis=1)
    cert.length = float(seg3d.sum())
    z, grad_samples, _ = terrain.derivatives(curve.x, curve.y)
    cert.polyline_length = float(np.sum(np.sqrt(np.diff(curve.x) ** 2 + np.diff(curve.y) ** 2
                                                + np.diff(z) ** 2)))
    cert.length_rel_diff = abs(claimed_length - cert.length) / cert.length
    if time.perf_counter() > deadline:
        return late
    # The interpolant's own error, estimated from the same rule on every other sample
    # (the error of a cubic Hermite length falls as h^4: this overestimates it 15-fold).
    if curve.t.size >= 5:
        every_other = np.r_[0:curve.t.size - 1:2, curve.t.size - 1]
        coarse = _Pieces.of(curve.subset(every_other))
        grad_coarse = terrain.gradient(coarse.x, coarse.y)
        speed_coarse, _ = _speed_of(coarse, grad_coarse[..., 0], grad_coarse[..., 1])
        cert.extra["length_interpolation_error"] = float(abs(
            np.sum(coarse.weights * speed_coarse) - cert.length) / cert.length)
    tolerance = max(LENGTH_CHECK_TOL, cert.extra.get("length_interpolation_error", 0.0))
    sparse = "" if tolerance <= RESOLUTION_CAP else (
        f"the path's samples are too sparse to check its length independently "
        f"(interpolation error {tolerance:.1e} relative, bound {RESOLUTION_CAP:g})")
    fxx, fxy, fyy = hess
    gx, gy = grad
    if legendre_clebsch is None:          # det(g) / |T|_g^3 of the parametric problem
        det = 1 + gx**2 + gy**2
        legendre_clebsch = det / speed**3 * np.hypot(pieces.vx, pieces.vy) ** 3
    cert.legendre_clebsch_min = float(np.min(legendre_clebsch))
    if time.perf_counter() > deadline:
        return late
    K = (fxx * fyy - fxy**2) / (1 + gx**2 + gy**2) ** 2
    step = _conjugate_point(pieces.weights * speed, K)
    if step is not None:
        t_gauss = curve.t[:-1, None] + np.diff(curve.t)[:, None] * (_GAUSS[0][None, :] + 1) / 2
        where = report_at if report_at is not None else np.r_[0.0, np.cumsum(seg3d)]
        cert.conjugate_point = float(np.interp(t_gauss.ravel()[step], curve.t, where))
    if time.perf_counter() > deadline:
        return late
    rough = _rough_piece(terrain, curve, pieces, dz, hess, z, grad_samples)
    cert.smooth = not rough
    cert.ok, cert.message, cert.length_unresolved = _verdict(
        cert, exit_message, first_order, sparse, rough, claimed_length, s_label, tolerance)
    if not (exit_message or sparse or rough or cert.length_rel_diff > tolerance
            or _below_polyline(cert, claimed_length)):
        cert.upper_bound = cert.length
    cert.against_grid(grid_length)
    cost["per_sample_s"] = (time.perf_counter() - began) / curve.t.size
    return cert


def _below_polyline(cert: Certificate, claimed: float) -> bool:
    """Whether the solver's length ``claimed`` is below the 3D polyline through the path's
    own samples (beyond POLYLINE_SLACK): a length that stepped over terrain."""
    return claimed < cert.polyline_length * (1 - POLYLINE_SLACK)


def _verdict(cert: Certificate, exit_message: str, first_order: str, sparse: str, rough,
             claimed: float, s_label: str, tolerance: float) -> tuple[bool, str, bool]:
    """``ok``, the message, and whether the length check is the one that failed (``sparse``
    says why the samples cannot check it at all)."""
    if cert.restriction_binding:
        return False, (f"the {s_label}-monotone restriction binds at {s_label} = "
                       f"{cert.band_margin_at:.6g}: the path turns tangent to a level line "
                       f"of {s_label} (band margin {cert.min_band_margin:.1e}); the optimum "
                       f"would need {s_label} to reverse there"), False
    if exit_message:
        return False, exit_message, False
    if first_order:
        return False, first_order, False
    if sparse:
        return False, sparse, True
    if rough:
        return False, rough, False
    if _below_polyline(cert, claimed):
        return False, (f"the solver's length {claimed:.10g} is below the 3D polyline "
                       f"through its own path points ({cert.polyline_length:.10g}): the "
                       f"integration stepped over terrain it did not resolve"), False
    if cert.length_rel_diff > tolerance:
        return False, (f"the solver's length {claimed:.10g} disagrees with its independent "
                       f"recomputation {cert.length:.10g} by {cert.length_rel_diff:.1e} "
                       f"relative (bound {tolerance:.1e})"), True
    if not cert.legendre_clebsch_min > 0:
        return False, (f"not a minimum: the Legendre-Clebsch condition fails (min H_uu = "
                       f"{cert.legendre_clebsch_min:.3g})"), False
    if cert.conjugate_point is not None:
        return False, (f"not a minimum: conjugate point at {s_label} = "
                       f"{cert.conjugate_point:.6g}"), False
    return True, f"converged: length check {cert.length_rel_diff:.1e}, no conjugate point", \
        False


# ----------------------------------------------------------------------- chart paths

@dataclass
class ChartCandidate:
    """What a chart solver found for one winding, in the direction of increasing s.

    ``p`` is the slope dq/ds at the samples, ``lam`` the costate; ``control`` marks the
    samples where the solver has a control (dH/du is reported there, NaN elsewhere).
    ``p_left`` is the slope from the left where it differs from ``p`` (collocation mesh
    points). ``arc`` is the solver's accumulated length at the samples, when it has one: the path
    is then interpolated in it rather than in s, which stays well conditioned where the
    path runs nearly tangent to a level line of s. ``extra`` holds further per-sample
    arrays for the path (increasing s).
    """

    turn: float
    s: np.ndarray
    q: np.ndarray
    p: np.ndarray
    lam: np.ndarray
    length: float
    terminal_miss: float
    start_source: str = "straight"
    integrations: float = 0
    branch: float = CLOSED_FORM
    control: np.ndarray | None = None
    arc: np.ndarray | None = None
    p_left: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


@dataclass
class CertifiedPath:
    """A candidate with its path (start to goal) and its certificate."""

    candidate: ChartCandidate
    path: PlanPath
    certificate: Certificate
    max_abs_dH_du: float

    @property
    def ok(self) -> bool:
        return self.certificate.ok

    @property
    def length(self) -> float:
        """The solver's length (verified against the certificate's recomputation)."""
        return self.candidate.length

    def extremal(self) -> Extremal:
        c, cert = self.candidate, self.certificate
        return Extremal(c.turn, c.length, float(self.path.costate[0]), cert.ok,
                        cert.message, round(c.integrations), cert.conjugate_point,
                        c.start_source)


def miss_length_error(lam_last: float, miss: float, length: float) -> float:
    """The first-order change of the length ``length`` that a terminal miss ``miss`` in q
    makes, relative to it: |lambda at the end of the miss| times the miss over the length
    (dL*/dq_last = lambda there, docs/method.md)."""
    return abs(lam_last) * miss / length


def certify_chart(problem: Problem, cand: ChartCandidate, *, miss_tol: float,
                  dH_du_tol: float, grid_length: float | None = None,
                  first_order: str = "", solver_failure: str = "",
                  deadline: float = math.inf, resolved: bool = True,
                  miss_length_tol: float | None = MISS_LENGTH_TOL) -> CertifiedPath:
    """Certify a chart solver's candidate: stationarity and the band from the formulation at
    the path's own samples, then :func:`certify`. ``first_order`` and ``solver_failure``
    carry failures the solver already knows of (the quadrature check; IPOPT's status);
    ``resolved`` as in :func:`certify`; past ``deadline`` only the path is built. The
    terminal miss must be below ``miss_tol`` and its change of the length
    (:func:`miss_length_error`, reported as ``miss_length_error``) below
    ``miss_length_tol`` (None: not held to one, as the paper's tolerance is not)."""
    form, chart = problem.formulation, problem.chart
    cp = chart.params
    if time.perf_counter() > deadline:
        world = batch(form.world_point, s=cand.s, q=cand.q, p=cand.p, cp=cp)
        path = chart_path(problem, cand, world, np.full(cand.s.shape, np.nan))
        return CertifiedPath(cand, path, Certificate(
            False, solver_failure or TIME_LIMIT_UNCERTIFIED, grid_length=grid_length),
            math.nan)
    has_control = np.ones(cand.s.shape, bool) if cand.control is None else cand.control
    world = batch(form.world_point, s=cand.s, q=cand.q, p=cand.p, cp=cp)
    sc, qc, pc, lc = (a[has_control] for a in (cand.s, cand.q, cand.p, cand.lam))
    dH = np.full(cand.s.shape, np.nan)
    checks = batch(form.chart_checks, s=sc, q=qc, p=pc, lam=lc, cp=cp)
    dH[has_control], H_uu, margin = checks["dH_du"], checks["H_uu"], checks["margin"]
    k = int(np.argmin(margin))
    max_dH = float(np.nanmax(np.abs(dH))) if np.any(has_control) else math.nan
    miss_error = miss_length_error(float(cand.lam[-1]), cand.terminal_miss, cand.length)
    if not first_order:
        if not cand.terminal_miss <= miss_tol:
            first_order = f"terminal miss {cand.terminal_miss:.3g} exceeds tolerance " \
                          f"{miss_tol:.3g}"
        elif miss_length_tol is not None and miss_error > miss_length_tol:
            first_order = (f"terminal miss {cand.terminal_miss:.3g} changes the length by "
                           f"{miss_error:.2g} of it, above {miss_length_tol:.2g}")
        elif not max_dH <= dH_du_tol:
            first_order = f"max |dH/du| = {max_dH:.3g} exceeds {dH_du_tol:.3g}"
    dx, dy = chart.velocity(cand.s, cand.q, cand.p)
    dxl, dyl = (None, None) if cand.p_left is None else chart.velocity(cand.s, cand.q,
                                                                       cand.p_left)
    t = cand.s
    if cand.arc is not None and np.all(np.diff(cand.arc) > 0):
        grad = form.terrain.gradient(world["x"], world["y"])
        speed = np.sqrt(dx**2 + dy**2 + (grad[:, 0] * dx + grad[:, 1] * dy) ** 2)
        t, dx, dy = cand.arc, dx / speed, dy / speed
    curve = WorldCurve(t, world["x"], world["y"], dx, dy, dxl, dyl)
    cert = certify(form.terrain, curve, cand.length, first_order=first_order,
                   legendre_clebsch=H_uu, report_at=cand.s, grid_length=grid_length,
                   binding=(float(margin[k]), float(sc[k])), s_label=chart.s_label,
                   solver_failure=solver_failure, deadline=deadline, resolved=resolved)
    cert.extra["miss_length_error"] = miss_error
    if not cand.terminal_miss <= miss_tol:
        cert.upper_bound = math.inf         # not a path to the goal
    if cert.ok:
        cert.message = (f"converged: terminal miss {cand.terminal_miss:.2e}, max |dH/du| "
                        f"{max_dH:.2e}, " + cert.message.removeprefix("converged: "))
    path = chart_path(problem, cand, world, dH)
    return CertifiedPath(cand, path, cert, max_dH)


def chart_path(problem: Problem, cand: ChartCandidate, world: dict, dH: np.ndarray) -> PlanPath:
    """The reported path, from start to goal (reversed when the goal has the smaller s)."""
    order = slice(None, None, -1) if problem.reversed else slice(None)
    heading = world["u"] + (np.pi if problem.reversed else 0.0)
    extra = {k: v[order] for k, v in cand.extra.items()}
    return PlanPath(cand.s[order], cand.q[order], world["x"][order], world["y"][order],
                world["z"][order], cand.lam[order], wrap_angle(heading)[order], dH[order],
                extra)


def pruned(problem: Problem, turn: float, certified: list[CertifiedPath],
           grid_length: float | None = None) -> str:
    """Why the winding ``turn`` need not be solved, or "": when a lower bound of its length
    exceeds the length of a path already found, none of its extremals can be the answer:
    a certified one's, or the :attr:`Certificate.upper_bound` of one that is a real path
    but not certified (a collocation whose dH/du misses its tolerance near the band edge:
    on one paraboloid pair IPOPT had then spent 3.4 s on two windings 25 % longer), or
    ``grid_length``, the grid-graph path's (a real path's,
    :attr:`planner.lattice.LatticePath.real_length`), whatever its class, than which a
    longer path is no answer (:meth:`Certificate.as_answer`): where no path of the class
    is found, the ±360 deg windings of one pair, whose paths are at least 3.3 times the
    grid path, had cost 10.5 s of IPOPT at its iteration limit. The plane bound first
    (:meth:`Problem.length_bound`), then, where it does not decide, the bound of the
    paths split where they cross a circle (:meth:`Problem.crossing_bound`: a few thousand
    terrain samples, against the integrations of a winding's Newton)."""
    label = problem.chart.s_label
    found = [(c.length, f"the certified {c.length:.9g}") if c.ok else
             (c.certificate.upper_bound, f"the {c.certificate.upper_bound:.9g} of an "
              f"uncertified {label}-monotone path") for c in certified]
    if grid_length is not None:
        found.append((grid_length, f"the grid-graph path ({grid_length:.9g}), than which "
                                   f"a longer path is no answer"))
    found = [item for item in found if math.isfinite(item[0])]
    if not found:
        return ""
    least, than = min(found, key=lambda item: item[0])
    bound = problem.length_bound(turn)
    if bound > least * (1 + LENGTH_TIE):
        return (f"pruned: every {label}-monotone path with this turn is at least "
                f"{bound:.9g} long (the shortest plane curve with it, lifted by the climb), "
                f"more than {than}")
    crossing = problem.crossing_bound(turn, least)
    if crossing is None or not crossing.length > least * (1 + LENGTH_TIE):
        return ""
    return (f"pruned: every {label}-monotone path with this turn is at least "
            f"{crossing.length:.9g} long (split where it crosses {label} = "
            f"{crossing.circle:.6g}, the shortest plane curves to and from the crossing, "
            f"lifted by their climbs), more than {than}")


#: A coarse solution this close to a certified extremal everywhere (radians; relative to the
#: end points in cartesian, Problem.q_unit) is that extremal: 30 unrefined collocation
#: intervals are accurate to about 1e-5 there, and distinct extremals around an obstacle
#: differ by 1e-2 and more.
PATH_MATCH = 1e-3


def same_path(problem: Problem, s: np.ndarray, q: np.ndarray, certified: PlanPath) -> bool:
    """True when the samples q(s) lie within PATH_MATCH of a certified path everywhere: the
    same extremal (an extremal is fixed by its initial costate, and a path that close has
    it to the coarse solution's accuracy), not worth solving again."""
    order = np.argsort(certified.s)
    along = np.interp(s, certified.s[order], certified.state[order])
    return bool(np.max(np.abs(q - along)) < PATH_MATCH * problem.q_unit)


def shortest(items: list, length: Callable[[object], float],
             turn: Callable[[object], float]):
    """The item of least ``length`` (non-finite counts as infinite); of those within
    LENGTH_TIE of it, the one of smallest |turn|, then the positive turn (the winding-0 half
    turn, as :func:`~planner.problem.wrap_angle` maps it to +pi). On a symmetric terrain
    every route then returns the same one of two mirror-image paths, not the one its
    rounding happened to favour."""
    def finite(item) -> float:
        value = length(item)
        return value if math.isfinite(value) else math.inf
    least = min(finite(item) for item in items)
    tied = [item for item in items if finite(item) <= least * (1 + LENGTH_TIE)
            or finite(item) == least]
    return min(tied, key=lambda item: (abs(turn(item)), -turn(item)))


def best(certified: list[CertifiedPath]) -> CertifiedPath | None:
    """The shortest certified path; without one, the shortest first-order path (reported as
    not converged, with its reason), None when there is no path at all. Ties as
    :func:`shortest`."""
    if not certified:
        return None
    pool = [c for c in certified if c.ok] or certified
    return shortest(pool, lambda c: c.length, lambda c: c.candidate.turn)
