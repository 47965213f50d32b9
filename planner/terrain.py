"""Terrains z = f(x, y) as CasADi functions: analytic, least-squares bicubic B-spline, mobility.

Every derivative of a terrain is taken by CasADi's automatic differentiation of the
symbolic expression; nothing here differentiates numerically.
"""

from __future__ import annotations

import dataclasses
import math
import re
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from math import factorial

import casadi as ca
import numpy as np
from scipy.interpolate import BSpline, NdBSpline, make_lsq_spline

from .errors import DomainError, TerrainError

Domain = tuple[float, float, float, float]
#: A world point (x, y).
Point = tuple[float, float]
#: The fewest samples along each axis a grid may have (a bicubic fit's four).
MIN_SAMPLES = 4
UNBOUNDED: Domain = (-np.inf, np.inf, -np.inf, np.inf)
#: Default feature length of an analytic terrain, as a fraction of its domain's shorter side.
FEATURE_FRACTION = 1 / 200


#: Mapped sizes kept per function (the oldest goes first).
MAPPED_SIZES = 64
_MAPPED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def mapped(function: ca.Function, n: int) -> ca.Function:
    """``function.map(n)``, built once per function and size, and dropped with the function
    (a global cache of 512 had held every terrain's functions alive: 0.6 MB per terrain
    planned on and let go)."""
    sizes = _MAPPED.setdefault(function, {})
    if n not in sizes:
        if len(sizes) >= MAPPED_SIZES:
            sizes.pop(next(iter(sizes)))
        sizes[n] = function.map(n)
    return sizes[n]


@dataclass(frozen=True)
class Layout:
    """What evaluating a Function at numeric arguments needs to know of its inputs and
    outputs, read once (:func:`layout_of`): each of CasADi's queries is a call through
    SWIG, and asked at every call they had been a quarter of a two-point evaluation's
    73 us and half of :func:`planner.problem.batch`'s overhead."""

    names_in: tuple[str, ...]
    names_out: tuple[str, ...]
    numel_in: tuple[int, ...]
    #: Each input's nonzeros' positions in its dense column-major form.
    nonzeros_in: tuple[np.ndarray, ...]
    rows_out: tuple[int, ...]
    cols_out: tuple[int, ...]
    nnz_out: tuple[int, ...]
    #: Each output's nonzeros' positions in its dense column-major form; None when dense.
    dense_out: tuple[np.ndarray | None, ...]

    def filled(self, i: int, values: np.ndarray) -> np.ndarray:
        """Output ``i``'s nonzeros ``values`` (along the first axis) with its structural
        zeros put in: its dense column-major entries."""
        where = self.dense_out[i]
        if where is None:
            return values
        dense = np.zeros((self.rows_out[i] * self.cols_out[i], *values.shape[1:]))
        dense[where] = values
        return dense


_LAYOUTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def layout_of(function: ca.Function) -> Layout:
    """The :class:`Layout` of ``function``, read once and dropped with it."""
    if function not in _LAYOUTS:
        outputs = [function.sparsity_out(i) for i in range(function.n_out())]
        _LAYOUTS[function] = Layout(
            tuple(function.name_in()), tuple(function.name_out()),
            tuple(function.numel_in(i) for i in range(function.n_in())),
            tuple(np.asarray(function.sparsity_in(i).find(), int)
                  for i in range(function.n_in())),
            tuple(sp.size1() for sp in outputs), tuple(sp.size2() for sp in outputs),
            tuple(sp.nnz() for sp in outputs),
            tuple(None if sp.is_dense() else np.asarray(sp.find(), int) for sp in outputs))
    return _LAYOUTS[function]


#: Points one call of a scalar SX function's lane-batched form evaluates
#: (:func:`at_points`): the virtual machine's cost per call, shared by this many points.
#: 64 had evaluated a few per cent faster and cost a fresh terrain's first plan a third
#: more in building them.
LANES = 16
_LANED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _laned(function: ca.Function) -> ca.Function | None:
    """One SX function of LANES points side by side, inputs and outputs concatenated
    across as a map's; None for a function that is not SX (it is mapped as it is)."""
    if function not in _LANED:
        laned = None
        if function.is_a("SXFunction"):
            inputs = [ca.SX.sym(function.name_in(i), function.size1_in(i),
                                function.size2_in(i) * LANES) for i in range(function.n_in())]
            laned = ca.Function(f"{function.name()}_lanes", inputs,
                                function.map(LANES).call(inputs), function.name_in(),
                                function.name_out())
        _LANED[function] = laned
    return _LANED[function]


def _if_else_zero(condition: np.ndarray, value: np.ndarray) -> np.ndarray:
    # The condition's truth as C's (NaN is true, -0 false), without a comparison's array
    # (2.6 against 4.0 us at 400 points; the horseshoe's derivatives hold hundreds).
    return np.where(condition, value, 0.0)


def _as_float(comparison: Callable) -> Callable:
    return lambda *a: comparison(*a).astype(float)


#: The numpy ufunc of each elementwise SX operation :class:`VectorProgram` runs: the
#: arithmetic, sqrt, rounding and comparisons give CasADi's value bit for bit, the
#: elementary functions (exp, log, the trigonometric and hyperbolic ones, pow, atan2)
#: agree with the C library's that CasADi calls to 2 ulp (bit for bit too where numpy
#: calls the same; on a machine with AVX-512 it runs its own SIMD versions: 1 ulp for
#: exp and log, 2 for sinh and the inverse hyperbolic functions; tests/test_terrain.py).
#: An SX function with any other operation (tanh, 3 ulp) is evaluated by CasADi.
_UNARY_OPS = {
    ca.OP_ASSIGN: np.positive, ca.OP_NEG: np.negative, ca.OP_SQ: np.square,
    ca.OP_TWICE: lambda x: x + x, ca.OP_INV: np.reciprocal, ca.OP_SQRT: np.sqrt,
    ca.OP_FABS: np.abs, ca.OP_SIGN: np.sign, ca.OP_FLOOR: np.floor, ca.OP_CEIL: np.ceil,
    ca.OP_EXP: np.exp, ca.OP_LOG: np.log, ca.OP_SIN: np.sin, ca.OP_COS: np.cos,
    ca.OP_TAN: np.tan, ca.OP_ASIN: np.arcsin, ca.OP_ACOS: np.arccos, ca.OP_ATAN: np.arctan,
    ca.OP_SINH: np.sinh, ca.OP_COSH: np.cosh,
    ca.OP_ASINH: np.arcsinh, ca.OP_ACOSH: np.arccosh, ca.OP_ATANH: np.arctanh,
    ca.OP_LOG1P: np.log1p, ca.OP_EXPM1: np.expm1, ca.OP_NOT: _as_float(np.logical_not),
}
_BINARY_OPS = {
    ca.OP_ADD: np.add, ca.OP_SUB: np.subtract, ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide,
    ca.OP_POW: np.power, ca.OP_CONSTPOW: np.power, ca.OP_FMIN: np.fmin, ca.OP_FMAX: np.fmax,
    ca.OP_ATAN2: np.arctan2, ca.OP_HYPOT: np.hypot, ca.OP_FMOD: np.fmod,
    ca.OP_COPYSIGN: np.copysign, ca.OP_IF_ELSE_ZERO: _if_else_zero,
    ca.OP_LT: _as_float(np.less), ca.OP_LE: _as_float(np.less_equal),
    ca.OP_EQ: _as_float(np.equal), ca.OP_NE: _as_float(np.not_equal),
    ca.OP_AND: _as_float(np.logical_and), ca.OP_OR: _as_float(np.logical_or),
}
#: The kinds of a :class:`VectorProgram`'s steps.
_CONSTANT, _INPUT, _OUTPUT, _UNARY, _BINARY, _CALL = range(6)


class VectorProgram:
    """An SX function's algorithm run once for many points: each of its operations one
    numpy ufunc over every point at once, in the function's own order and on its work
    vector (CasADi's virtual machine runs every operation once a point). The operations
    give CasADi's values, the elementary functions to 2 ulp (:data:`_UNARY_OPS`). A call
    of another function (a B-spline's cell and knot lookups) is that function evaluated
    at every point at once by :func:`at_points`: on the DEMs here, 2 to 6 times a map's
    speed. A slot per value instead of the work vector's reused ones had run out of
    cache: 4x slower on 4096 points of a polar running cost's derivatives."""

    def __init__(self, function: ca.Function, steps: list[tuple]) -> None:
        # Not the function itself: held as the value of its own weak key (_PROGRAMS), it
        # would keep itself alive (82 MB over 1000 plans on fresh terrains).
        self.name, self.steps, self.layout = function.name(), steps, layout_of(function)
        self.work_size = function.sz_w()

    @classmethod
    def of(cls, function: ca.Function) -> VectorProgram | None:
        """The program of an SX ``function``; None for one that is not SX, has an
        operation without a ufunc here, or calls a function whose inputs or outputs
        :func:`_call` does not take."""
        if not function.is_a("SXFunction"):
            return None
        calls = function.instructions_sx() if function.get_function() else None
        steps = []
        for k in range(function.n_instructions()):
            op, out = function.instruction_id(k), function.instruction_output(k)
            arg = function.instruction_input(k)
            if op == ca.OP_CONST:
                steps.append((_CONSTANT, out[0], function.instruction_constant(k), None))
            elif op == ca.OP_INPUT:
                steps.append((_INPUT, out[0], arg[0], arg[1]))
            elif op == ca.OP_OUTPUT:
                steps.append((_OUTPUT, out[0], out[1], arg[0]))
            elif op in _UNARY_OPS:
                steps.append((_UNARY, out[0], _UNARY_OPS[op], arg[0]))
            elif op in _BINARY_OPS:
                steps.append((_BINARY, out[0], _BINARY_OPS[op], tuple(arg[:2])))
            elif op == ca.OP_CALL and _columns_called(callee := calls[k].which_function(),
                                                      arg, out):
                steps.append((_CALL, tuple(out), callee, tuple(arg)))
            else:
                return None
        return cls(function, steps)

    def __call__(self, n: int, *args) -> list[np.ndarray]:
        """What :func:`at_points` returns."""
        shape = self.layout
        inputs = []
        for i, arg in enumerate(args):
            data = np.asarray(arg, float).ravel(order="F")
            per_point = shape.numel_in[i]
            if data.size not in (per_point, per_point * n):
                raise ValueError(f"argument {i} of {self.name} has {data.size} "
                                 f"elements, {per_point} or {per_point * n} expected")
            # Rows: the input's nonzeros; columns: the points (one, repeated, or n).
            inputs.append(data.reshape(-1, per_point).T[shape.nonzeros_in[i]])
        nonzeros = [np.zeros((nnz, n)) for nnz in shape.nnz_out]
        work: list = [None] * self.work_size
        with np.errstate(all="ignore"):
            for kind, out, a, b in self.steps:
                if kind == _BINARY:
                    work[out] = a(work[b[0]], work[b[1]])
                elif kind == _UNARY:
                    work[out] = a(work[b])
                elif kind == _INPUT:
                    work[out] = inputs[a][b]
                elif kind == _CONSTANT:
                    work[out] = a
                elif kind == _CALL:
                    _call(a, n, work, b, out)
                else:
                    nonzeros[out][a] = work[b]
        return [shape.filled(i, values).reshape(cols, rows, n).transpose(1, 2, 0).reshape(
                    rows, n * cols)
                for i, (values, rows, cols) in enumerate(zip(nonzeros, shape.rows_out,
                                                             shape.cols_out, strict=True))]


def _columns_called(callee: ca.Function, arguments: list[int], results: list[int]) -> bool:
    """Whether a call of ``callee`` with these operand and result slots is one that
    :func:`_call` makes: dense inputs and column outputs, one slot a nonzero."""
    shape = layout_of(callee)
    return all(d is None for d in shape.dense_out) and set(shape.cols_out) <= {1} and \
        len(arguments) == sum(shape.numel_in) and len(results) == sum(shape.nnz_out) and \
        all(nz.size == numel for nz, numel in zip(shape.nonzeros_in, shape.numel_in,
                                                  strict=True))


def _call(callee: ca.Function, n: int, work: list, arguments: tuple[int, ...],
          results: tuple[int, ...]) -> None:
    """``callee`` at n points from the work slots ``arguments`` (its inputs' nonzeros in
    order) into the slots ``results`` (its outputs'), a negative slot unused."""
    shape, taken, args = layout_of(callee), 0, []
    for numel in shape.numel_in:
        rows = [np.broadcast_to(work[j], (n,)) for j in arguments[taken:taken + numel]]
        args.append(np.vstack(rows).ravel(order="F"))
        taken += numel
    values = [row for out in at_points(callee, n, *args) for row in out]
    for slot, value in zip(results, values, strict=True):
        if slot >= 0:
            work[slot] = value


#: From this many points an SX function is run as a :class:`VectorProgram`: below it the
#: lane-batched map is faster (the program costs a ufunc call per operation). At 400
#: points (the Ritz method's Gauss points) it was the faster on 11 of 12 functions (the
#: terrain, its derivatives and the polar running cost's on four terrains), at 256 on 7.
VECTOR_POINTS = 384
_PROGRAMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _program(function: ca.Function) -> VectorProgram | None:
    """:meth:`VectorProgram.of`, built once per function and dropped with it."""
    if function not in _PROGRAMS:
        _PROGRAMS[function] = VectorProgram.of(function)
    return _PROGRAMS[function]


def at_points(function: ca.Function, n: int, *args) -> list[np.ndarray]:
    """``evaluate(mapped(function, n), *args)``: ``function`` at ``n`` points, each
    argument one point's worth (repeated) or n points' (concatenated across), each output
    n points' side by side. An SX function is run as a :class:`VectorProgram` from
    VECTOR_POINTS points; below, LANES points a call, the last block padded with the last
    point (on 8000 points of a terrain's derivatives, half a map's time: a map calls the
    virtual machine once a point)."""
    program = _program(function) if n >= VECTOR_POINTS else None
    if program is not None:
        return program(n, *args)
    laned = _laned(function)
    if laned is None or n < LANES:
        return evaluate(mapped(function, n), *args)
    blocks = -(-n // LANES)
    shape = layout_of(function)
    padded = []
    for per_point, arg in zip(shape.numel_in, args, strict=True):
        data = np.asarray(arg, float).ravel(order="F")
        if data.size == per_point * n:
            data = np.concatenate([data, np.tile(data[-per_point:], blocks * LANES - n)])
        padded.append(data)
    return [out[:, :cols * n]
            for cols, out in zip(shape.cols_out, evaluate(mapped(laned, blocks), *padded),
                                 strict=True)]


def evaluate(function: ca.Function, *args) -> list[np.ndarray]:
    """``function`` at numeric arguments, its outputs as numpy arrays of their shapes
    (size1, size2), evaluated through a ``casadi.FunctionBuffer`` straight from and into
    numpy memory: a call through DM and ``full()`` had spent about as long converting
    as evaluating (a 5000-point map of the terrain's derivatives, say). An argument with
    fewer elements than its input is repeated, as CasADi's call repeats a mapped
    function's single-call argument; outputs with structural zeros are filled in."""
    shape = layout_of(function)
    buffer, run = function.buffer()
    held = []
    for i, arg in enumerate(args):
        data = np.asarray(arg, float).ravel(order="F")
        need = shape.numel_in[i]
        if data.size != need:
            if not data.size or need % data.size:
                raise ValueError(f"argument {i} of {function.name()} has {data.size} "
                                 f"elements, its input {need}")
            data = np.resize(data, need)        # repeated
        data = np.ascontiguousarray(data)
        held.append(data)
        buffer.set_arg(i, memoryview(data))
    nonzeros = []
    for i, nnz in enumerate(shape.nnz_out):
        nonzeros.append(np.empty(nnz))
        buffer.set_res(i, memoryview(nonzeros[-1]))
    run()
    if buffer.ret():
        raise RuntimeError(f"evaluation of {function.name()} failed")
    return [shape.filled(i, values).reshape(cols, rows).T
            for i, (values, rows, cols) in enumerate(zip(nonzeros, shape.rows_out,
                                                         shape.cols_out, strict=True))]


@dataclass(frozen=True)
class Grid:
    """Samples ``z[j, i]`` = elevation at (x[i], y[j]); x and y strictly increasing;
    optional ``mobility`` of the same shape with values in [0, 1]."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    mobility: np.ndarray | None = None
    #: As :attr:`Terrain.crs` and :attr:`Terrain.units`.
    crs: str | None = None
    units: str | None = None

    def __post_init__(self) -> None:
        for name in ("x", "y"):
            a = getattr(self, name)
            if a.ndim != 1 or a.size < MIN_SAMPLES:
                raise TerrainError(f"axis {name} must be 1-D with at least {MIN_SAMPLES} "
                                   f"samples")
            if not np.all(np.isfinite(a)) or not np.all(np.diff(a) > 0):
                raise TerrainError(f"axis {name} must be finite and strictly increasing")
        if self.z.shape != (self.y.size, self.x.size):
            raise TerrainError(f"z has shape {self.z.shape}, expected (ny, nx) = "
                               f"({self.y.size}, {self.x.size})")
        if not np.all(np.isfinite(self.z)):
            raise TerrainError("elevations contain NaN or infinite values")
        if self.mobility is not None:
            if self.mobility.shape != self.z.shape:
                raise TerrainError(f"mobility has shape {self.mobility.shape}, "
                                   f"expected {self.z.shape}")
            if not np.all(np.isfinite(self.mobility)) or self.mobility.min() < 0 \
                    or self.mobility.max() > 1:
                raise TerrainError("mobility values must lie in [0, 1]")


#: The mean Earth radius (IUGG), metres.
EARTH_RADIUS_M = 6_371_008.8
#: The largest scale distortion the equirectangular projection of a geographic grid may
#: have (the relative error of an east-west length at the grid's edge latitude).
MAX_PROJECTION_DISTORTION = 1e-2


def equirectangular(lon: np.ndarray, lat: np.ndarray, west: float, south: float,
                    lat0: float | None = None) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Longitudes and latitudes (degrees) projected equirectangularly, true to scale at
    ``lat0`` (the middle of ``lat``'s range by default): x east and y north, in metres from
    (``west``, ``south``). Returns (x, y, lat0, the scale distortion
    max |cos(lat) / cos(lat0) - 1| over the grid)."""
    if lat0 is None:
        lat0 = 0.5 * (float(np.min(lat)) + float(np.max(lat)))
    metres_per_deg = math.pi / 180 * EARTH_RADIUS_M
    x = (np.asarray(lon, float) - west) * metres_per_deg * math.cos(math.radians(lat0))
    y = (np.asarray(lat, float) - south) * metres_per_deg
    edges = np.radians([np.min(lat), np.max(lat)])
    distortion = float(np.max(np.abs(np.cos(edges) / math.cos(math.radians(lat0)) - 1)))
    return x, y, lat0, distortion


@dataclass(frozen=True)
class PiecewisePolynomial:
    """A terrain made of polynomial pieces: ``lookup`` (x, y) -> the constants of the piece
    under the point, with derivatives exactly zero, and ``polynomial`` (x, y, constants)
    -> z, both SX; the terrain's function is the one of the other."""

    lookup: ca.Function
    polynomial: ca.Function


@dataclass(frozen=True)
class Surface:
    """A terrain's elevation at symbolic (x, y), for building Functions on it.

    ``z`` is written in x, y and ``cell``: free symbols for the constants a piecewise
    terrain looks up at the point (:class:`PiecewisePolynomial`; none on other terrains),
    which expressions made of z differentiate as the constants they are. ``lookup`` is
    their value at (x, y). :meth:`closed` makes such expressions a Function's outputs.
    """

    z: ca.SX | ca.MX
    cell: ca.SX
    lookup: ca.SX
    #: Whether common subexpressions are eliminated: on SX without call nodes (the cell
    #: symbols stand in for the lookup's).
    eliminate: bool

    def closed(self, expressions: list) -> list:
        """``expressions`` with common subexpressions eliminated across them where
        ``eliminate`` says (CasADi does not do it by default: the Ritz method's L and
        its derivatives, 765 -> 463 instructions on the horseshoe, 1182 -> 744 on its
        DEM), and then the cell symbols replaced by the lookup. The elimination never
        meets a call node: it hashes the called function's tables, 0.12 s a Function on
        the horseshoe DEM."""
        if self.eliminate:
            expressions = ca.cse(expressions)
        if self.cell.numel():
            expressions = ca.substitute(expressions, [self.cell], [self.lookup])
        return expressions


@dataclass(frozen=True)
class Terrain:
    """A smooth elevation z = f(x, y) on the rectangle ``domain`` = (xmin, xmax, ymin, ymax).

    ``function`` is a CasADi Function of two scalars (x, y) returning z; it may be built
    from SX (analytic terrains, and B-spline terrains around one call of their cell
    lookup) or MX operations.
    """

    function: ca.Function
    domain: Domain = UNBOUNDED
    name: str = "terrain"
    feature_scale: float | None = None
    #: The coordinate reference system of x and y, as a DEM file gave it (and how the
    #: planner projected it), or None when unknown.
    crs: str | None = None
    #: The unit of x, y and z ("metre"), or None when unknown.
    units: str | None = None
    #: The B-spline ``function`` is the piecewise polynomial of (:func:`bspline_terrain`),
    #: or None: grids of elevations are evaluated from it (:func:`sample`).
    fit: BSplineFit | None = dataclasses.field(default=None, compare=False, repr=False)
    #: ``function`` as its pieces, where it is piecewise (a B-spline's cells), else None.
    pieces: PiecewisePolynomial | None = dataclasses.field(default=None, compare=False,
                                                           repr=False)

    @property
    def symbol(self) -> type:
        """casadi.SX, or casadi.MX for a terrain built from MX operations."""
        return ca.SX if self.function.is_a("SXFunction") else ca.MX

    def surface(self, x, y) -> Surface:
        """The elevation at symbols or expressions (x, y) of :attr:`symbol`'s type."""
        if self.pieces is None:
            return Surface(self.function(x, y), ca.SX(0, 1), ca.SX(0, 1),
                           self.symbol is ca.SX and not self.function.get_function())
        cell = ca.SX.sym("cell", self.pieces.lookup.numel_out(0))
        return Surface(self.pieces.polynomial(x, y, cell), cell, self.pieces.lookup(x, y),
                       True)

    def frame(self) -> dict[str, str | None]:
        """The terrain's name, CRS and units: the JSON's ``terrain`` block."""
        return {"name": self.name, "crs": self.crs, "units": self.units}

    @property
    def feature_length(self) -> float | None:
        """The smallest length over which the terrain may change shape: ``feature_scale`` if
        given (a B-spline's smallest knot interval), else 1/200 of the shorter side of a
        bounded domain (FEATURE_FRACTION), None for an unbounded one. Integrators take no
        step longer than this across the terrain, so that no ridge is stepped over."""
        if self.feature_scale is not None:
            return self.feature_scale
        sides = (self.domain[1] - self.domain[0], self.domain[3] - self.domain[2])
        return FEATURE_FRACTION * min(sides) if np.all(np.isfinite(sides)) else None

    @cached_property
    def built(self) -> dict:
        """The integrators and NLPs solvers have built for this terrain, by what they depend
        on (chart, transcription, options; never the pole or the end points, which are
        their parameters). Held by the terrain, so that every plan on the same terrain
        reuses them, and they go when the terrain goes."""
        return {}

    def __getstate__(self) -> dict:
        """Pickled without what solvers built (a worker process builds its own)."""
        return {k: v for k, v in self.__dict__.items() if k != "built"}

    def cached(self, key: tuple, build: Callable):
        """``built[key]``, from ``build()`` the first time."""
        if key not in self.built:
            self.built[key] = build()
        return self.built[key]

    def __call__(self, x, y) -> np.ndarray:
        """Elevation at arrays of points (broadcast), as a numpy array."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        flat, = at_points(self.function, x.size, x.ravel(), y.ravel())
        return flat.reshape(x.shape)

    @cached_property
    def _gradient(self) -> ca.Function:
        xs, ys = self.symbol.sym("x"), self.symbol.sym("y")   # SX where it can: half MX's time
        surface = self.surface(xs, ys)
        return ca.Function("grad", [xs, ys], surface.closed(
            [ca.horzcat(ca.jacobian(surface.z, xs), ca.jacobian(surface.z, ys))]))

    def gradient(self, x, y) -> np.ndarray:
        """(df/dx, df/dy) at arrays of points, shape (..., 2), by automatic differentiation."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        out, = at_points(self._gradient, x.size, x.ravel(), y.ravel())
        return out.reshape(*x.shape, 2)

    @cached_property
    def _derivatives(self) -> ca.Function:
        xs, ys = self.symbol.sym("x"), self.symbol.sym("y")
        surface = self.surface(xs, ys)
        grad = ca.gradient(surface.z, ca.vertcat(xs, ys))
        hess = ca.jacobian(grad, ca.vertcat(xs, ys))
        return ca.Function("derivatives", [xs, ys], surface.closed(
            [surface.z, grad, ca.vertcat(hess[0, 0], hess[0, 1], hess[1, 1])]))

    def derivatives(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
        """z, the gradient (n, 2) and the Hessian (f_xx, f_xy, f_yy) (n, 3) at 1-D arrays of
        points, by automatic differentiation."""
        x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
        z, g, h = at_points(self._derivatives, x.size, x, y)
        return z.ravel(), g.T, h.T

    def contains(self, x, y, *, tol: float = 0.0) -> np.ndarray:
        """True where (x, y) lies inside the domain (closed rectangle, widened by ``tol``)."""
        xmin, xmax, ymin, ymax = self.domain
        x, y = np.asarray(x, float), np.asarray(y, float)
        return (x >= xmin - tol) & (x <= xmax + tol) & (y >= ymin - tol) & (y <= ymax + tol)

    @property
    def edge_tolerance(self) -> float:
        """How far outside the domain a point still counts as on its edge (rounding):
        1e-9 of the domain's largest coordinate, for the end points and for paths alike."""
        return 1e-9 * _scale(self.domain)

    def require_inside(self, x: float, y: float, what: str) -> None:
        """Raise DomainError unless the point is inside the domain (to ``edge_tolerance``)."""
        if not bool(self.contains(x, y, tol=self.edge_tolerance)):
            raise DomainError(
                f"{what} ({x:.12g}, {y:.12g}) is outside the terrain domain "
                f"x in [{self.domain[0]:g}, {self.domain[1]:g}], "
                f"y in [{self.domain[2]:g}, {self.domain[3]:g}]"
            )


def _scale(domain: Domain) -> float:
    finite = [abs(v) for v in domain if np.isfinite(v)]
    return max(finite, default=1.0) or 1.0


def from_function(func: Callable, domain: Domain = UNBOUNDED, *, name: str = "analytic",
                  symbol: type = ca.SX, feature_scale: float | None = None) -> Terrain:
    """A terrain from a Python function f(x, y) written with casadi-compatible operations.

    ``feature_scale`` is the smallest length over which it changes shape (the width of its
    narrowest ridge); by default 1/200 of the domain's shorter side
    (:attr:`Terrain.feature_length`).

    Raises TerrainError if ``func`` cannot be evaluated symbolically or does not return a
    scalar.
    """
    x, y = symbol.sym("x"), symbol.sym("y")
    try:
        z = func(x, y)
        z = symbol(z) if not isinstance(z, symbol) else z
    except Exception as exc:  # the user's function may fail in any way
        raise TerrainError(
            f"terrain function {name!r} cannot be evaluated with casadi symbols "
            f"(use casadi operations such as casadi.exp, not numpy or math): {exc}"
        ) from None
    if z.shape != (1, 1):
        raise TerrainError(f"terrain function {name!r} must return a scalar, got shape {z.shape}")
    _check_domain(domain)
    if feature_scale is not None and not (np.isfinite(feature_scale) and feature_scale > 0):
        raise TerrainError(f"feature_scale must be positive, got {feature_scale}")
    terrain = Terrain(ca.Function(_identifier(name), [x, y], [z]),
                      tuple(float(v) for v in domain), name, feature_scale)
    probe = _probe_points(terrain.domain)
    values = terrain(probe[0], probe[1])
    if not np.all(np.isfinite(values)):
        k = int(np.argmin(np.isfinite(values)))
        raise TerrainError(
            f"terrain function {name!r} is not finite at (x, y) = ({probe[0][k]:g}, "
            f"{probe[1][k]:g}); build it from casadi operations (math.exp of a casadi "
            f"symbol silently gives NaN)")
    return terrain


def _probe_points(domain: Domain) -> tuple[np.ndarray, np.ndarray]:
    """A few points inside the domain (a bounded box around the origin if unbounded)."""
    bounds = list(zip(domain[::2], domain[1::2], strict=True))
    lo = [a if np.isfinite(a) else min(b, 1.0) - 2.0 for a, b in bounds]
    hi = [b if np.isfinite(b) else a + 2.0 for a, (_, b) in zip(lo, bounds, strict=True)]
    t = np.array([0.5, 0.2, 0.8, 0.37])
    return lo[0] + t * (hi[0] - lo[0]), lo[1] + t[::-1] * (hi[1] - lo[1])


def _identifier(name: str) -> str:
    """A CasADi-acceptable function name derived from a terrain name: ASCII letters, digits
    and single underscores, starting with a letter ("terrain_" is put in front of any
    other start, which also keeps it clear of CasADi's reserved names such as "null")."""
    ident = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9]", "_", name)).strip("_")
    return ident if ident[:1].isalpha() and ident.lower() != "null" else f"terrain_{ident}" \
        .rstrip("_")


def _check_domain(domain: Domain) -> None:
    if len(domain) != 4 or not (domain[0] < domain[1] and domain[2] < domain[3]):
        raise TerrainError(f"domain must be (xmin, xmax, ymin, ymax) with min < max, got {domain}")


def paraboloid(half_width: float = 60.0) -> Terrain:
    """z = x^2 + y^2 (paper figures 6 and 12 to 16)."""
    w = half_width
    return from_function(lambda x, y: x**2 + y**2, (-w, w, -w, w), name="paraboloid")




# --------------------------------------------------------------------------- B-splines

@dataclass(frozen=True)
class BSplineFit:
    """A bicubic tensor-product B-spline: knots ``tx``, ``ty`` and coefficients ``c[i, j]``
    of the basis B_i(x) B_j(y), as scipy builds and evaluates it."""

    tx: np.ndarray
    ty: np.ndarray
    c: np.ndarray
    degree: int = 3


def clamped_knots(axis: np.ndarray, spacing: int, degree: int = 3) -> np.ndarray:
    """Knot vector on [axis[0], axis[-1]] with interior knots at every ``spacing``-th
    sample; ``spacing`` 1 gives the not-a-knot interpolation knots (as many coefficients as
    samples). Knots at samples keep the least-squares problem well conditioned."""
    if spacing == 1:
        half = (degree + 1) // 2
        inner = axis[half:axis.size - half]
    else:
        inner = axis[spacing:axis.size - 1:spacing]
        inner = inner[inner < axis[-1]]
    return np.r_[[axis[0]] * (degree + 1), inner, [axis[-1]] * (degree + 1)]


def _fewest_samples(spacing: int, degree: int) -> int:
    """The fewest samples per axis for which the clamped knots leave no more coefficients
    than samples (the least-squares fit's first condition)."""
    n = degree + 1
    while len(clamped_knots(np.arange(float(n)), spacing, degree)) - degree - 1 > n:
        n += 1
    return n


def fit_bspline(x: np.ndarray, y: np.ndarray, z: np.ndarray, *, knot_spacing: int = 2,
                tx: np.ndarray | None = None, ty: np.ndarray | None = None,
                degree: int = 3) -> BSplineFit:
    """Least-squares bicubic B-spline through gridded samples ``z[j, i]`` = f(x[i], y[j]).

    The interior knots sit at every ``knot_spacing``-th sample along each axis (1: the
    not-a-knot interpolation knots, so the fit interpolates; larger values smooth), unless
    explicit knot vectors ``tx``, ``ty`` (full, with repeated end knots) are given. On a grid the 2D
    least-squares problem separates: the fit along x of every row, then along y of the
    resulting coefficients, is the exact tensor-product least-squares solution.
    """
    x, y, z = (np.asarray(a, float) for a in (x, y, z))
    if z.shape != (y.size, x.size):
        raise TerrainError(f"z must have shape (ny, nx) = ({y.size}, {x.size}), got {z.shape}")
    if knot_spacing < 1:
        raise TerrainError("knot_spacing must be a positive integer")
    if min(x.size, y.size) <= degree:
        raise TerrainError(f"a degree-{degree} fit needs more than {degree} samples per axis")
    given = (tx is not None, ty is not None)
    if tx is None:
        tx = clamped_knots(x, knot_spacing, degree)
    if ty is None:
        ty = clamped_knots(y, knot_spacing, degree)
    try:
        along_x = make_lsq_spline(x, z.T, tx, k=degree).c           # (nbx, ny)
        c = make_lsq_spline(y, along_x.T, ty, k=degree).c.T          # (nbx, nby)
    except (ValueError, np.linalg.LinAlgError) as exc:
        if not any(given) and (len(tx) - degree - 1 > x.size or len(ty) - degree - 1 > y.size):
            least = _fewest_samples(knot_spacing, degree)
            raise TerrainError(
                f"the grid has {x.size} x {y.size} samples: a degree-{degree} B-spline with a "
                f"knot every {knot_spacing} samples needs at least {least} x {least}") from None
        raise TerrainError(f"B-spline fit failed: {exc}") from None
    return BSplineFit(np.asarray(tx), np.asarray(ty), c, degree)


def integer_ratio(values: np.ndarray, axis: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Integer-valued numerators and power-of-two denominators with values = num / den:
    exactly for each value (``axis`` None), or with one denominator along ``axis``, within
    2^-54 of the group's largest magnitude. Integers survive ``floor`` unchanged, which
    is how :func:`bspline_terrain` passes table values through a zero derivative."""
    v = np.asarray(values, float)
    big = np.abs(v) if axis is None else np.max(np.abs(v), axis=axis, keepdims=True)
    _, exponent = np.frexp(np.where(big > 0, big, 1.0))
    den = np.ldexp(1.0, np.clip(53 - exponent, 0, 1000))
    return np.round(v * den), den


def _table(name: str, rows: np.ndarray) -> ca.Function:
    """A lookup of ``rows[i]`` at the integer index i: a linear interpolant on the grid
    0, 1, ..., evaluated only at its nodes, where it returns the row exactly (found in
    constant time, its grid being uniform)."""
    return ca.interpolant(name, "linear", [np.arange(len(rows), dtype=float)], rows.ravel(),
                          {"lookup_mode": ["exact"]})


#: Breaks that lie within this fraction of a spacing of equally spaced ones (inside the end
#: cells, which may be wider) are uniform, as a grid's are; a coordinate within
#: SNAP_TO_BREAK of a spacing below a break is taken to its cell (rounding in the
#: arithmetic index, which would otherwise put a point on a knot in the cell before it:
#: the polynomials agree there up to their second derivatives).
UNIFORM_BREAKS = 1e-12
SNAP_TO_BREAK = 1e-9


def _cell_axis(name: str, breaks: np.ndarray) -> ca.Function:
    """t -> (index, centre, inverse width) of the knot cell of coordinate t along one axis,
    in SX, with derivatives exactly zero (the index is floored). On uniform breaks
    (UNIFORM_BREAKS) the index is arithmetic and the centre and width follow from it; on
    others the index interpolates the breaks linearly (a binary search) and the centre and
    width are looked up, as integer ratios that the floor leaves unchanged
    (:func:`integer_ratio`). A point on a break belongs to the cell it begins, as in
    scipy; beyond the end breaks the end cells extend."""
    t = ca.SX.sym("t")
    cells = len(breaks) - 1
    h = (breaks[-2] - breaks[1]) / (cells - 2) if cells > 2 else 1.0
    inner = breaks[1:-1] - (breaks[1] + h * np.arange(cells - 1))
    if np.max(np.abs(inner), initial=0.0) <= UNIFORM_BREAKS * h:
        index = ca.fmin(ca.fmax(ca.floor((t - breaks[1]) / h + SNAP_TO_BREAK) + 1, 0),
                        cells - 1)
        ends = [breaks[:2], breaks[-2:]]
        centre, inverse = (ca.if_else(index == 0, f(ends[0]), ca.if_else(
            index == cells - 1, f(ends[1]), inside)) for f, inside in (
            (np.mean, breaks[1] + (index - 0.5) * h), (lambda e: 1 / np.diff(e)[0], 1 / h)))
    else:
        position = ca.interpolant(f"{name}_position", "linear", [breaks],
                                  np.arange(cells + 1, dtype=float))
        index = ca.fmin(ca.fmax(ca.floor(position.call([t], False, True)[0]), 0), cells - 1)
        rows = np.column_stack([*integer_ratio(0.5 * (breaks[1:] + breaks[:-1])),
                                *integer_ratio(1 / np.diff(breaks))])
        found = ca.floor(_table(f"{name}_cell", rows).call([index], False, True)[0])
        centre, inverse = found[0] / found[1], found[2] / found[3]
    return ca.Function(name, [t], [index, centre, inverse])


def bspline_terrain(fit: BSplineFit, *, name: str = "bspline") -> Terrain:
    """The CasADi surface of a B-spline fit, as the piecewise polynomial it is.

    Each knot cell holds its polynomial's Taylor coefficients at the cell's centre in
    u = (x - centre) / width and v = (y - centre) / height (both in [-1/2, 1/2]), from
    scipy's own evaluation of the spline's derivatives there. The cell under (x, y) is
    found in SX (:func:`_cell_axis`: arithmetic on a grid's uniform knots), and its
    coefficients are one table lookup (a call of a casadi.interpolant at an integer
    index), as integer ratios (:func:`integer_ratio`) that the SX surface floors, which
    leaves their values unchanged and their derivatives exactly zero. CasADi's automatic
    differentiation then differentiates only the polynomial: the cell is looked up once
    per point for the value and every derivative, and no derivative of the lookup is ever
    evaluated. (As a casadi.bspline call, every derivative of every order was its own
    spline of differentiated coefficients, each with its own knot search: 2.5 to 4x the
    cost of an extremal's right-hand side; as an MX function of knot searches and three
    lookups, 2.8 us a point on the horseshoe DEM against about 1 now, and 0.3 for the
    analytic horseshoe.)

    The domain is the knot box; outside it the edge cells' polynomials extend.
    """
    k = fit.degree
    breaks = [np.unique(fit.tx), np.unique(fit.ty)]
    axes = [_cell_axis(f"axis_{a}", b) for a, b in enumerate(breaks)]
    # The centres and widths as the SX computes them, at each cell's midpoint.
    geometry = [evaluate(mapped(axis, len(b) - 1), 0.5 * (b[1:] + b[:-1]))[1:]
                for axis, b in zip(axes, breaks, strict=True)]
    (cx, width_x), (cy, width_y) = ((c.ravel(), 1 / inv.ravel()) for c, inv in geometry)
    spline = NdBSpline((fit.tx, fit.ty), fit.c, k)
    points = np.stack(np.meshgrid(cx, cy, indexing="ij"), -1).reshape(-1, 2)
    taylor = np.stack([spline(points, nu=(i, j)) * (width_x ** i / factorial(i)).repeat(
        len(cy)) * np.tile(width_y ** j / factorial(j), len(cx))
        for i in range(k + 1) for j in range(k + 1)], axis=1)       # (cells, (k+1)^2)
    numerators, denominator = integer_ratio(taylor, axis=1)
    cells = _table("cells", np.column_stack([numerators, denominator]))
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    (ix, centre_x, inverse_x), (iy, centre_y, inverse_y) = axes[0](x), axes[1](y)
    coefficient = ca.floor(cells.call([ix * len(cy) + iy], False, True)[0])
    lookup = ca.Function("cell", [x, y], [ca.vertcat(centre_x, inverse_x, centre_y,
                                                     inverse_y, coefficient)])
    cell = ca.SX.sym("cell", lookup.numel_out(0))
    u, v = (x - cell[0]) * cell[1], (y - cell[2]) * cell[3]
    z = 0
    for i in range(k, -1, -1):          # Horner in u of Horner in v
        row = 0
        for j in range(k, -1, -1):
            row = row * v + cell[4 + i * (k + 1) + j]
        z = z * u + row
    pieces = PiecewisePolynomial(lookup, ca.Function("polynomial", [x, y, cell],
                                                     [z / cell[-1]]))
    domain = (fit.tx[0], fit.tx[-1], fit.ty[0], fit.ty[-1])
    widths = [np.diff(b) for b in breaks]
    return Terrain(ca.Function(_identifier(name), [x, y], [pieces.polynomial(
        x, y, lookup(x, y))]), tuple(float(v) for v in domain), name,
        float(min(widths[0].min(), widths[1].min())), fit=fit, pieces=pieces)


def sampled_terrain(x: np.ndarray, y: np.ndarray, z: np.ndarray, *, knot_spacing: int = 2,
                    name: str = "bspline") -> Terrain:
    """Least-squares bicubic B-spline terrain fitted to gridded samples (paper section 2)."""
    return bspline_terrain(fit_bspline(x, y, z, knot_spacing=knot_spacing), name=name)


def grid_terrain(grid: Grid, *, knot_spacing: int = 2, mobility_height: float = 100.0,
                 name: str = "grid") -> Terrain:
    """Least-squares bicubic B-spline of a grid, with the grid's CRS and units; a mobility
    map is absorbed as extra elevation ``mobility_height * mobility`` (the fit is linear,
    so fitting the sum equals adding the fits)."""
    z = grid.z if grid.mobility is None else grid.z + mobility_height * grid.mobility
    terrain = bspline_terrain(fit_bspline(grid.x, grid.y, z, knot_spacing=knot_spacing),
                              name=name)
    return dataclasses.replace(terrain, crs=grid.crs, units=grid.units)


def projected_crs(source: str, lat0: float, distortion: float) -> str:
    """How a geographic grid was projected by :func:`equirectangular`: its Terrain.crs."""
    return (f"{source}, projected equirectangularly by planner at latitude {lat0:.6f} deg "
            f"(scale distortion {distortion:.1e})")


def sample(terrain: Terrain, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Elevations on the grid x (nx) by y (ny), shape (ny, nx). A B-spline terrain's come
    from its fit by scipy's tensor-product design matrices, B_y c' B_x' (the same spline:
    on the horseshoe DEM's grid graph 0.8 ms against 21 ms point by point through CasADi,
    whose knot search and coefficient tables cost 1 us a point); others point by point."""
    if terrain.fit is None:
        xx, yy = np.meshgrid(x, y)
        return terrain(xx, yy)
    fit = terrain.fit
    along_x = BSpline.design_matrix(np.asarray(x, float), fit.tx, fit.degree,
                                    extrapolate=True) @ fit.c                 # (nx, nby)
    return BSpline.design_matrix(np.asarray(y, float), fit.ty, fit.degree,
                                 extrapolate=True) @ along_x.T


# --------------------------------------------------------------------------- mobility

def with_mobility(terrain: Terrain, mobility: Terrain | Callable, height: float = 100.0,
                  *, name: str | None = None) -> Terrain:
    """Absorb a mobility map mu(x, y) in [0, 1] as extra elevation ``height * mu`` (paper
    section 1, figure 21): intractable regions (mu near 1) become tall formations that the
    3D path length avoids.

    ``mobility`` is a Terrain (for example a B-spline fit of a sampled map) or a casadi-
    compatible function of (x, y). A B-spline terrain and a B-spline map on the same knots
    give the B-spline of the summed coefficients (the spline is linear in them), so that
    the result keeps its ``fit``: the grid graph's samples from scipy's design matrices,
    the Ritz nodes on its knot lines and the rootfinder's variational states across them
    (:func:`sample`, :func:`planner.ritz.on_knot_lines`). On other knots the sum is a
    function of both, without one.
    """
    if height < 0 or not np.isfinite(height):
        raise TerrainError(f"mobility height must be finite and >= 0, got {height}")
    name = name or f"{terrain.name}+mobility"
    if isinstance(mobility, Terrain) and _same_knots(terrain.fit, mobility.fit):
        base = terrain.fit
        return dataclasses.replace(
            bspline_terrain(BSplineFit(base.tx, base.ty, base.c + height * mobility.fit.c,
                                       base.degree), name=name),
            crs=terrain.crs, units=terrain.units)
    mu = mobility.function if isinstance(mobility, Terrain) else mobility
    mu_symbol = mobility.symbol if isinstance(mobility, Terrain) else ca.MX if isinstance(
        mobility, ca.Function) and not mobility.is_a("SXFunction") else ca.SX
    symbol = ca.MX if ca.MX in (terrain.symbol, mu_symbol) else ca.SX
    domain = terrain.domain
    if isinstance(mobility, Terrain):
        domain = _intersect(domain, mobility.domain)
    scales = [t.feature_scale for t in (terrain, mobility)
              if isinstance(t, Terrain) and t.feature_scale is not None]
    return dataclasses.replace(
        from_function(lambda x, y: terrain.function(x, y) + height * mu(x, y), domain,
                      name=name, symbol=symbol, feature_scale=min(scales, default=None)),
        crs=terrain.crs, units=terrain.units)


def _same_knots(a: BSplineFit | None, b: BSplineFit | None) -> bool:
    """Whether two fits are B-splines of one degree on the same knot vectors."""
    return a is not None and b is not None and a.degree == b.degree and \
        np.array_equal(a.tx, b.tx) and np.array_equal(a.ty, b.ty)


def _intersect(a: Domain, b: Domain) -> Domain:
    d = (max(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), min(a[3], b[3]))
    if not (d[0] < d[1] and d[2] < d[3]):
        raise DomainError("the terrain and the mobility map do not overlap")
    return d
