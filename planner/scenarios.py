"""Synthetic terrains of the paper's experiments, reconstructed (the paper gives no formulas;
these definitions are the project's)."""

from __future__ import annotations

import casadi as ca

from .terrain import Terrain, from_function

#: The horseshoe of the paper's figures 9 and 17 to 20: a ring ridge of height H, radius R
#: and width w with an opening of angular scale sigma facing theta = 0.
HORSESHOE = dict(H=20.0, R=5.5, w=1.0, sigma=0.5)


def horseshoe(H: float = HORSESHOE["H"], R: float = HORSESHOE["R"], w: float = HORSESHOE["w"],
              sigma: float = HORSESHOE["sigma"], half_width: float = 40.0) -> Terrain:
    """z = H exp(-((rho - R)/w)^2) (1 - exp(-(2 - 2 x/rho)/sigma^2)).

    2 - 2 x/rho = 2 (1 - cos theta) is written as (y^2 / rho^2) * 2 / (1 + cos theta) away
    from the origin; at rho = 0, where the ring factor vanishes, the opening factor is taken
    as its value on the positive x axis (0), so the function is finite everywhere.
    """
    def f(x, y):
        rho2 = x**2 + y**2
        rho = ca.sqrt(rho2)
        one_minus_cos = ca.if_else(rho2 > 0, 1 - x / ca.if_else(rho2 > 0, rho, 1), 0)
        ring = H * ca.exp(-((rho - R) / w) ** 2)
        return ring * (1 - ca.exp(-2 * one_minus_cos / sigma**2))

    w_ = half_width
    return from_function(f, (-w_, w_, -w_, w_), name="horseshoe")
