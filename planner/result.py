"""One result type for every planner, in the style of scipy.optimize.OptimizeResult,
with the JSON form that other tools read."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class PlanPath:
    """A path sampled at points s (the independent variable of the chart), from start to goal.

    ``state`` is q(s) (theta for polar, y for cartesian), ``costate`` lambda(s), ``heading``
    the world heading u of the direction of travel, ``dH_du`` the stationarity residual.
    """

    s: np.ndarray
    state: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    costate: np.ndarray
    heading: np.ndarray
    dH_du: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def to_dict(self) -> dict[str, list[float]]:
        keys = ("s", "state", "x", "y", "z", "costate", "heading", "dH_du")
        out = {k: _floats(getattr(self, k)) for k in keys}
        out.update({k: _floats(v) for k, v in self.extra.items()})
        return out

    def length_3d(self) -> float:
        """Length of the polyline through the samples (a lower bound of the path length)."""
        return float(np.sum(np.sqrt(np.diff(self.x) ** 2 + np.diff(self.y) ** 2
                                    + np.diff(self.z) ** 2)))


@dataclass
class Extremal:
    """One extremal searched for: its total turn (the change in state it realises), length,
    costate at the start, the forward-integration equivalents its search cost, and which
    predictor found it (``start_source``: straight, clairaut, grid, collocation, bent,
    scan)."""

    turn: float
    length: float
    lambda0: float
    converged: bool
    message: str = ""
    integrations: int = 0
    conjugate_point: float | None = None
    start_source: str = "straight"

    def to_dict(self, angular: bool) -> dict[str, Any]:
        out = {"length": _float(self.length), "lambda0": _float(self.lambda0),
               "converged": self.converged, "message": self.message,
               "integrations": int(self.integrations), "start_source": self.start_source,
               "conjugate_point": None if self.conjugate_point is None
               else _float(self.conjugate_point)}
        if angular:
            return {"turn_deg": _float(math.degrees(self.turn)), **out}
        return {"turn": _float(self.turn), **out}


#: PlanResult.status: its meanings.
STATUS = {0: "converged: a certified path", 1: "no certified path (the message says why)",
          2: "the chart's monotonicity restriction binds", 3: "the time limit was reached"}


@dataclass(frozen=True)
class DirectStart:
    """What a direct solver gives shooting's warm start (``planner.shooting.DirectSolver``)
    for one winding: the method's name, the costate of its solution at the first point in
    increasing s, or None when it has no solution worth starting Newton from, and what it
    solved or why not (``message``); ``end_slope``, when the method has it, d q_last /
    d lambda0 of its solution (the implicit function theorem on its discrete optimality),
    which Newton from the costate takes as its Jacobian instead of integrating one;
    ``binding``: there is no costate because the solution's lies on the band edge (the
    chart's restriction binds where the message says); ``chord_only``: Newton from it
    takes ``end_slope``'s chord and its secants alone, and where they fail asks for the
    next start instead of Newton on the integrated sensitivities (a start near the band
    edge, whose test for an optimum on the edge waits for the chord to fail);
    ``resolved``: with ``binding``, False where the solution's mesh does not resolve its
    path (its quadrature tunnels), so that the binding is unconfirmed."""

    method: str
    lambda0: float | None
    message: str
    end_slope: float | None = None
    binding: bool = False
    chord_only: bool = False
    resolved: bool = True


@dataclass
class PlanResult:
    """The outcome of a planner run.

    Attributes
    ----------
    converged : bool
        True only when the terminal miss and max |dH/du| meet their tolerances, as checked
        after the solve; ``message`` says why not otherwise.
    length : float
        3D path length (NaN when there is no path).
    lambda0 : float
        Costate at the start point.
    path : PlanPath or None
        The path from start to goal, or None when no extremal was found.

    The names of ``scipy.optimize.OptimizeResult`` are there too: ``success``, ``status``
    (see STATUS), ``fun`` (the length; None unless converged), ``x`` (lambda0, as an
    array), ``nit`` (iterations) and ``nfev`` (integrations); ``result["key"]`` reads an
    attribute or an ``info`` entry.
    """

    method: str
    formulation: str
    mode: str
    converged: bool
    message: str
    length: float = math.nan
    lambda0: float = math.nan
    max_abs_dH_du: float = math.nan
    terminal_miss: float = math.nan
    iterations: int = 0
    integrations: int = 0
    solve_time_s: float = 0.0
    extremals: list[Extremal] = field(default_factory=list)
    path: PlanPath | None = None
    history: list[tuple[float, float]] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return bool(self.converged)

    @property
    def status(self) -> int:
        """0 converged, 1 no certified path, 2 the chart's monotonicity restriction binds,
        3 the time limit was reached first (STATUS)."""
        if self.converged:
            return 0
        if self.info.get("restriction_binding"):
            return 2
        if self.info.get("time_limit_reached"):
            return 3
        return 1

    @property
    def fun(self) -> float | None:
        return float(self.length) if self.converged else None

    @property
    def x(self) -> np.ndarray:
        return np.array([self.lambda0])

    @property
    def nit(self) -> int:
        return self.iterations

    @property
    def nfev(self) -> int:
        return self.integrations

    def __getitem__(self, key: str) -> Any:
        if key in self.info:
            return self.info[key]
        if key.startswith("_") or not hasattr(self, key):
            raise KeyError(key)
        return getattr(self, key)

    def keys(self) -> list[str]:
        """The names ``result[...]`` reads: the fields, the OptimizeResult names, the info
        keys."""
        return [*self.__dataclass_fields__, "success", "status", "fun", "x", "nit", "nfev",
                *self.info]

    def to_dict(self) -> dict[str, Any]:
        """The JSON contract (angles in radians; ``turn_deg`` in degrees)."""
        angular = self.formulation == "polar"
        out = {
            "method": self.method, "formulation": self.formulation, "mode": self.mode,
            "converged": bool(self.converged), "status": self.status, "message": self.message,
            "length": _float(self.length), "lambda0": _float(self.lambda0),
            "max_abs_dH_du": _float(self.max_abs_dH_du),
            "terminal_miss": _float(self.terminal_miss),
            "iterations": int(self.iterations), "integrations": int(self.integrations),
            "solve_time_s": float(self.solve_time_s),
            "extremals": [e.to_dict(angular) for e in self.extremals],
            "history": [[_float(a), _float(b)] for a, b in self.history],
            "path": self.path.to_dict() if self.path is not None else None,
        }
        out.update({k: _jsonable(v) for k, v in self.info.items()})
        return out

    def to_json(self, indent: int | None = 1) -> str:
        return json_text(self.to_dict(), indent)

    def __repr__(self) -> str:
        figures = [f"method={self.method!r}", f"formulation={self.formulation!r}",
                   f"mode={self.mode!r}", f"success={self.success}", f"status={self.status}"]
        if self.converged:
            figures.append(f"fun={self.length:.12g}")
        if math.isfinite(self.lambda0):
            figures.append(f"lambda0={self.lambda0:.12g}")
        if math.isfinite(self.max_abs_dH_du):
            figures.append(f"max_abs_dH_du={self.max_abs_dH_du:.2e}")
        figures += [f"nit={self.iterations}", f"nfev={self.integrations}",
                    f"message={self.message!r}"]
        return "PlanResult(" + ", ".join(figures) + ")"


def _float(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _floats(a) -> list[float | None]:
    return [_float(v) for v in np.asarray(a, float).ravel()]


def _jsonable(v):
    """``v`` with every non-finite number (at any depth) as None, numpy as Python."""
    if isinstance(v, dict):
        return {k: _jsonable(w) for k, w in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(w) for w in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (np.floating, float)):
        return _float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v


def json_text(data, indent: int | None = 1) -> str:
    """Strict JSON of any result block: NaN and infinities become null, so that every
    block (results, comparisons, sweeps) parses with any JSON reader."""
    return json.dumps(_jsonable(data), indent=indent, allow_nan=False)
