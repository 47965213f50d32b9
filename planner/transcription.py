"""What the two collocations share (the chart's, :mod:`planner.collocation`, and the
geodesic's, :mod:`planner.geodesic`): their settings, the Lagrange basis on each interval,
the mesh refinement, and IPOPT with a deadline."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import INTERRUPTED, OptionError, fits

SCHEMES = ("legendre", "radau")
#: IPOPT's return statuses of a solved NLP.
IPOPT_SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: The largest relative disagreement between an unrefined NLP's quadrature and the length
#: recomputed along its path for the path to count as a basin worth shooting from (the
#: warm start's and the global search's bent guesses', the geodesic's energy NLP's;
#: forbidden: coarse paths tunnelling through the walls were 10-85 % off).
COARSE_QUADRATURE = 1e-2


class DeadlineStop(ca.Callback):
    """IPOPT's iteration callback: asks it to stop (status User_Requested_Stop) once
    ``time.perf_counter()`` passes ``deadline``, or after ``iteration_limit`` iterations
    (:meth:`limit`), which each solve sets. IPOPT's own ``max_wall_time`` and ``max_iter``
    are fixed when the solver is built, and the solvers are built once per terrain (and
    shared by the collocation and the warm starts); the callback's limits change with
    every call."""

    def __init__(self, nx: int, ng: int, n_par: int) -> None:
        ca.Callback.__init__(self)
        self.sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": n_par, "f": 1}
        self.deadline = float("inf")
        self.iteration_limit = math.inf
        self.calls = 0
        self.construct("deadline_stop", {})

    def limit(self, deadline: float, iterations: float = math.inf) -> None:
        """The next solve's deadline and iteration limit."""
        self.deadline, self.iteration_limit, self.calls = deadline, iterations, 0

    @property
    def iterations_reached(self) -> bool:
        """Whether the last solve was stopped at its iteration limit."""
        return self.calls > self.iteration_limit

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.sizes.get(ca.nlpsol_out(i), 0), 1)

    def eval(self, arg):
        self.calls += 1           # IPOPT calls it once an iteration, its iteration 0 too
        return [1.0 if time.perf_counter() > self.deadline or INTERRUPTED.is_set()
                or self.calls > self.iteration_limit else 0.0]


def ipopt_solver(name: str, nlp: dict, *, tol: float, max_iter: int, verbose: bool,
                 extra: dict | None = None, derivatives: dict | None = None
                 ) -> tuple[ca.Function, DeadlineStop]:
    """``casadi.nlpsol(name, "ipopt", nlp, ...)`` at IPOPT tolerance ``tol`` and iteration
    limit ``max_iter``, silent unless ``verbose``, with ``extra`` IPOPT options, the
    ``derivatives`` a transcription gives itself (nlpsol's ``grad_f`` and ``hess_lag``
    Functions; CasADi builds the others by automatic differentiation) and a DeadlineStop
    as its iteration callback (kept with it: CasADi holds only a reference)."""
    sizes = [nlp[k].numel() if k in nlp else 0 for k in ("x", "g", "p")]
    stop = DeadlineStop(*sizes)
    options = {"ipopt.tol": tol, "ipopt.max_iter": max_iter,
               "ipopt.print_level": 5 if verbose else 0, "print_time": verbose,
               "ipopt.sb": "yes", "show_eval_warnings": False, **(extra or {}),
               "iteration_callback": stop, **(derivatives or {})}
    return ca.nlpsol(name, "ipopt", nlp, options), stop


def refinement_fits(deadline: float, last_solve_s: float, intervals: int,
                    refined_intervals: int) -> bool:
    """Whether a solve on the refined mesh ends before ``deadline``, expected to cost the
    last solve's duration scaled by the growth of the mesh (an IPOPT iteration's cost
    grows with the intervals, and its start-up cannot be stopped)."""
    return fits(deadline, last_solve_s * refined_intervals / max(intervals, 1))


def solve_nlp(solver: ca.Function, x0: np.ndarray, **args) -> tuple[dict, dict]:
    """IPOPT's output and statistics; when IPOPT (or an evaluation inside it) raises, the
    initial point, no multipliers, a NaN objective and a status that says why."""
    try:
        return solver(x0=x0, **args), solver.stats()
    except RuntimeError as exc:
        return ({"x": x0, "lam_g": np.zeros(solver.size1_out("lam_g")), "f": np.nan},
                {"return_status": f"solver error: {str(exc).splitlines()[-1]}",
                 "success": False, "iter_count": 0})


@dataclass(frozen=True)
class TranscriptionOptions:
    """The settings every collocation of the package shares (the chart's,
    :class:`CollocationOptions`, and the geodesic's, ``planner.geodesic.GeodesicOptions``).
    """

    #: N, the mesh's intervals (refinements split them).
    intervals: int = 100
    #: d, the collocation points per interval.
    degree: int = 3
    #: "legendre" (Gauss) or "radau" collocation points.
    scheme: str = "legendre"
    #: IPOPT's tolerance.
    tol: float = 1e-12
    #: IPOPT's iteration limit on each mesh.
    max_iter: int = 3000
    #: The relative disagreement allowed between the NLP's quadrature of the length and
    #: the length recomputed along the dense path; intervals that exceed it are split.
    quadrature_tol: float = 1e-10
    #: The most rounds of splitting.
    max_refinements: int = 4
    #: IPOPT prints its iterations.
    verbose: bool = False

    def __post_init__(self) -> None:
        if self.intervals < 1:
            raise OptionError(f"intervals must be >= 1, got {self.intervals}")
        if not 1 <= self.degree <= 9:
            raise OptionError(f"degree must be in 1..9, got {self.degree}")
        if self.scheme not in SCHEMES:
            raise OptionError(f"scheme must be one of {SCHEMES}, got {self.scheme!r}")
        if not (self.tol > 0 and self.quadrature_tol > 0) or self.max_iter < 1 \
                or self.max_refinements < 0:
            raise OptionError("tol, quadrature_tol > 0, max_iter >= 1 and "
                              "max_refinements >= 0 are required")


@dataclass(frozen=True)
class LagrangeBasis:
    """Lagrange basis on [0, 1] through 0 and the collocation points."""

    tau: np.ndarray        # 0 and the d collocation points
    C: np.ndarray          # C[r, j]: derivative of basis r at point j
    at_one: np.ndarray     # at_one[r]: basis r at 1 (continuity to the next interval)
    B: np.ndarray          # B[j]: quadrature weight of point j
    power: np.ndarray      # power[r]: basis r's coefficients, highest power first
    power_slope: np.ndarray  # power_slope[r]: its derivative's, padded to the same length

    @classmethod
    def build(cls, degree: int, scheme: str) -> LagrangeBasis:
        tau = np.r_[0.0, ca.collocation_points(degree, scheme)]
        n = degree + 1
        power, power_slope = np.zeros((n, n)), np.zeros((n, n))
        for r in range(n):
            poly = np.poly1d([1.0])
            for m in range(n):
                if m != r:
                    poly *= np.poly1d([1.0, -tau[m]]) / (tau[r] - tau[m])
            power[r] = poly.coeffs
            power_slope[r, 1:] = np.polyder(poly).coeffs
        C = (np.vander(tau, n) @ power_slope.T).T
        at_one = np.vander([1.0], n)[0] @ power.T
        B = np.array([np.polyint(np.poly1d(power[r]))(1.0) for r in range(n)])
        return cls(tau, C, at_one, B, power, power_slope)

    def values(self, t: np.ndarray) -> np.ndarray:
        """Basis values at t: shape (len(t), d + 1)."""
        return np.vander(np.asarray(t, float).ravel(), len(self.tau)) @ self.power.T

    def derivatives(self, t: np.ndarray) -> np.ndarray:
        return np.vander(np.asarray(t, float).ravel(), len(self.tau)) @ self.power_slope.T

    def evaluate(self, edges: np.ndarray, coef: np.ndarray,
                 s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Value and derivative at ``s`` of the piecewise polynomial on the mesh ``edges``
        with coefficients ``coef[k, r, ...]`` (interval k, basis r)."""
        k = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(edges) - 2)
        h = np.diff(edges)[k]
        t = (s - edges[k]) / h
        value = np.einsum("ir,ir...->i...", self.values(t), coef[k])
        slope = np.einsum("ir,ir...->i...", self.derivatives(t), coef[k])
        return value, slope / h.reshape(-1, *[1] * (coef.ndim - 2))

    def gauss_points(self, edges: np.ndarray, coef: np.ndarray) -> tuple[np.ndarray, ...]:
        """The 24-point Gauss rule on every interval, for recomputing a length along the
        piecewise polynomial (coefficients ``coef[k, r, ...]``): the points s (N, 24), the
        values and slopes there (N, 24, ...) and the weights (N, 24), widths included."""
        nodes, weights = np.polynomial.legendre.leggauss(24)
        t, h = (nodes + 1) / 2, np.diff(edges)
        scale = h.reshape(-1, 1, *[1] * (coef.ndim - 2))
        value = np.einsum("tr,kr...->kt...", self.values(t), coef)
        slope = np.einsum("tr,kr...->kt...", self.derivatives(t), coef) / scale
        return (edges[:-1, None] + h[:, None] * t[None, :], value, slope,
                h[:, None] * weights[None, :] / 2)

#: The fewest and the most pieces a refinement splits an interval into.
SPLIT_PIECES = (2, 8)


def split_intervals(edges: np.ndarray, dense: np.ndarray, quadrature: np.ndarray,
                    quadrature_tol: float, degree: int) -> np.ndarray | None:
    """The mesh refined for a total length that agrees to ``quadrature_tol``; None when it
    already does (the recomputed lengths ``dense`` and the NLP's ``quadrature`` summed), or
    when no interval exceeds its share. Every interval whose two lengths disagree by more
    than its share (quadrature_tol times the length over sqrt(N): errors of random sign
    add up as sqrt(N)) is split into enough pieces for it, as its error falls at least as
    h^(d + 1) (2 to 8 pieces); and so, largest first, are as many more as it takes for
    the disagreements of the intervals left whole to add up to half the tolerance: errors
    of one sign add up as N (on a rough DEM the geodesic's had stalled at 1.2e-10 against
    1e-10 over four refinements, no interval more than 6e-12 off)."""
    total = float(np.sum(dense))
    if abs(total - float(np.sum(quadrature))) <= quadrature_tol * total:
        return None
    signed = dense - quadrature
    error = np.abs(signed)
    threshold = quadrature_tol * total / max(len(dense), 1) ** 0.5
    split = error > threshold
    order = np.argsort(-error, kind="stable")
    # Left whole after splitting the k largest: the sum of the others' signed errors.
    left = float(np.sum(signed)) - np.r_[0.0, np.cumsum(signed[order])]
    k = int(np.argmax(np.abs(left) <= 0.5 * quadrature_tol * total))
    split[order[:k]] = True
    if not np.any(split):
        return None
    share = np.minimum(threshold, np.where(split, error, np.inf))
    pieces = np.where(split, np.clip(np.ceil(
        (error / share) ** (1 / (degree + 1))), *SPLIT_PIECES), 1).astype(int)
    return np.unique(np.concatenate(
        [np.linspace(a, b, n + 1)[:-1] for a, b, n in
         zip(edges[:-1], edges[1:], pieces, strict=True)] + [edges[-1:]]))
