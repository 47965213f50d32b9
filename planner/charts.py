"""Charts of the plane: an independent variable s and a state q with (x, y) = chart(s, q).

Polar (paper section 4): s = r, q = theta about a pole. Cartesian (paper section 3):
s = x, q = y. Both feed one formulation (planner.problem) through three facts: the map to
the world plane, the flat metric of the plane in the chart, and the heading of a path
q(s) with slope p = dq/ds.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import DomainError


@dataclass(frozen=True)
class PolarChart:
    """s = r >= 0, q = theta (radians) about ``pole``; (x, y) = pole + r (cos q, sin q)."""

    pole: tuple[float, float] = (0.0, 0.0)
    name: str = "polar"
    period: float | None = 2 * np.pi
    s_label: str = "r"
    q_label: str = "theta"

    @property
    def params(self) -> np.ndarray:
        return np.asarray(self.pole, float)

    @staticmethod
    def world(s, q, cp):
        return cp[0] + s * ca.cos(q), cp[1] + s * ca.sin(q)

    @staticmethod
    def plane_metric(s, q):
        """(g_ss, g_sq, g_qq) of the flat plane: dr^2 + r^2 dtheta^2."""
        return 1, 0, s**2

    @staticmethod
    def heading(s, q, p):
        """World heading u of the direction of increasing r: tan(u - theta) = r p (eq. 20)."""
        return q + ca.atan(s * p)

    @staticmethod
    def slope(s, q, u):
        """p = dtheta/dr of the heading u (eq. 20)."""
        return ca.tan(u - q) / s

    def to_world(self, s, q) -> tuple[np.ndarray, np.ndarray]:
        s, q = np.asarray(s, float), np.asarray(q, float)
        return self.pole[0] + s * np.cos(q), self.pole[1] + s * np.sin(q)

    @staticmethod
    def velocity(s, q, p) -> tuple[np.ndarray, np.ndarray]:
        """(dx/ds, dy/ds) of a path q(s) with slope p."""
        s, q, p = (np.asarray(v, float) for v in (s, q, p))
        return np.cos(q) - s * p * np.sin(q), np.sin(q) + s * p * np.cos(q)

    def to_chart(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        dx, dy = np.asarray(x, float) - self.pole[0], np.asarray(y, float) - self.pole[1]
        return np.hypot(dx, dy), np.arctan2(dy, dx)

    def check_point(self, s: float, q: float, what: str) -> None:
        if not (np.isfinite(s) and np.isfinite(q)):
            raise DomainError(f"{what} must be finite, got r={s}, theta={q}")
        if s <= 0:
            raise DomainError(f"{what} must have r > 0 (r = {s:g}): the pole is singular")


@dataclass(frozen=True)
class CartesianChart:
    """s = x, q = y (paper section 3)."""

    name: str = "cartesian"
    period: float | None = None
    s_label: str = "x"
    q_label: str = "y"

    @property
    def params(self) -> np.ndarray:
        return np.zeros(2)

    @staticmethod
    def world(s, q, cp):
        return s, q

    @staticmethod
    def plane_metric(s, q):
        return 1, 0, 1

    @staticmethod
    def heading(s, q, p):
        """World heading u of the direction of increasing x: tan u = p (eq. 8)."""
        return ca.atan(p)

    @staticmethod
    def slope(s, q, u):
        """p = dy/dx of the heading u (eq. 8)."""
        return ca.tan(u)

    @staticmethod
    def to_world(s, q) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(s, float), np.asarray(q, float)

    @staticmethod
    def velocity(s, q, p) -> tuple[np.ndarray, np.ndarray]:
        """(dx/ds, dy/ds) of a path q(s) with slope p."""
        p = np.asarray(p, float)
        return np.ones_like(p), p

    @staticmethod
    def to_chart(x, y) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(x, float), np.asarray(y, float)

    @staticmethod
    def check_point(s: float, q: float, what: str) -> None:
        if not (np.isfinite(s) and np.isfinite(q)):
            raise DomainError(f"{what} must be finite, got x={s}, y={q}")


Chart = PolarChart | CartesianChart


def auto_pole(start_xy: tuple[float, float], goal_xy: tuple[float, float],
              behind: float = 1.0) -> tuple[float, float]:
    """A pole for planning between two world points in the polar chart: on the line through
    them, ``behind`` times their distance behind the start. Along the straight segment r
    then grows from that distance to ``1 + behind`` times it, so the segment is r-monotone
    and paths that bend sideways by up to about 45 degrees of their length stay so."""
    (x0, y0), (x1, y1) = start_xy, goal_xy
    dx, dy = x1 - x0, y1 - y0
    if dx == 0 and dy == 0:
        raise DomainError("start and goal are the same point")
    return (x0 - behind * dx, y0 - behind * dy)


def make_chart(name: str, pole: tuple[float, float] = (0.0, 0.0)) -> Chart:
    """The chart called ``name`` ("polar" or "cartesian")."""
    if name == "polar":
        return PolarChart(tuple(float(v) for v in pole))
    if name == "cartesian":
        return CartesianChart()
    raise ValueError(f"unknown formulation {name!r}: expected 'polar' or 'cartesian'")
