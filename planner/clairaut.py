"""Exact geodesics on surfaces of revolution z = g(r) by Clairaut's relation.

With the pole on the axis, r^2 dtheta/ds = c along a geodesic; an r-monotone geodesic from
(r_s, theta_s) to (r_f, theta_f) has

    theta_f - theta_s = int c sqrt(1 + g'^2) / (r sqrt(r^2 - c^2)) dr,  |c| < min(r_s, r_f)
    length            = int r sqrt(1 + g'^2) / sqrt(r^2 - c^2) dr

(docs/method.md). The substitution r = sqrt(c^2 + t^2) removes the endpoint
singularity, so scipy.integrate.quad gives both to near machine precision; one scalar root
(brentq) per turn gives c. This is the independent reference the tests measure against.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from scipy.integrate import quad
from scipy.optimize import brentq


@dataclass(frozen=True)
class ClairautGeodesic:
    """Exact r-monotone geodesic: Clairaut constant c (the polar costate is -c), turn, length."""

    c: float
    turn: float
    length: float


def _integrals(dg: Callable[[float], float], r0: float, r1: float, c: float) -> tuple[float, float]:
    lo, hi = sorted((r0, r1))
    t0, t1 = math.sqrt(lo**2 - c**2), math.sqrt(hi**2 - c**2)

    def turn_integrand(t: float) -> float:
        r = math.sqrt(c**2 + t**2)
        return c * math.sqrt(1 + dg(r) ** 2) / r**2

    def length_integrand(t: float) -> float:
        r = math.sqrt(c**2 + t**2)
        return math.sqrt(1 + dg(r) ** 2)

    opts = dict(epsabs=1e-14, epsrel=1e-13, limit=500)
    turn = quad(turn_integrand, t0, t1, **opts)[0]
    length = quad(length_integrand, t0, t1, **opts)[0]
    return turn, length


def geodesic_of_constant(dg: Callable[[float], float], r0: float, r1: float,
                         c: float) -> ClairautGeodesic:
    """The r-monotone geodesic from radius r0 to r1 with Clairaut constant ``c``
    (|c| < min(r0, r1)): its turn (the sign of c) and length."""
    t, length = _integrals(dg, r0, r1, abs(c))
    return ClairautGeodesic(c, math.copysign(t, c) if c else 0.0, length)


def geodesic(dg: Callable[[float], float], r0: float, r1: float, turn: float) -> ClairautGeodesic:
    """The r-monotone geodesic realising ``turn`` (radians, signed, anticlockwise positive)
    from radius r0 to r1 on the surface with profile slope g'(r) = ``dg(r)``.

    Raises ValueError if no r-monotone geodesic realises the turn.
    """
    edge = min(r0, r1) * (1 - 1e-15)
    reach = _integrals(dg, r0, r1, edge)[0]
    if abs(turn) >= reach:
        raise ValueError(f"turn {turn:.6g} exceeds the largest r-monotone turn {reach:.6g}")
    if turn == 0:
        return geodesic_of_constant(dg, r0, r1, 0.0)
    c = brentq(lambda c: _integrals(dg, r0, r1, c)[0] - abs(turn), 0.0, edge,
               xtol=1e-16, rtol=1e-15, maxiter=200)
    return geodesic_of_constant(dg, r0, r1, math.copysign(c, turn))
