"""Terrains against scipy's own B-spline evaluation and against known functions."""

import dataclasses

import casadi as ca
import numpy as np
import pytest
from scipy.interpolate import NdBSpline

from planner.errors import TerrainError
from planner.readers import grid_terrain, load_terrain, read_grid, write_asc
from planner.terrain import (
    LANES,
    VECTOR_POINTS,
    Grid,
    VectorProgram,
    at_points,
    bspline_terrain,
    evaluate,
    fit_bspline,
    from_function,
    paraboloid,
    sample,
    sampled_terrain,
    with_mobility,
)


def _bumpy_samples():
    x = np.linspace(-6, 8, 43)
    y = np.linspace(-5, 4, 31)
    xx, yy = np.meshgrid(x, y)
    return x, y, np.sin(xx) * np.cos(0.7 * yy) + 0.05 * xx**2 + 0.3 * np.exp(-((yy - 1) ** 2))


@pytest.mark.parametrize("knot_spacing", [1, 2, 3, "uneven"])
def test_casadi_bspline_equals_scipy_evaluation(knot_spacing):
    """Value and every derivative the solvers use (up to the third, which the shooting's
    sensitivities need), at random points and at knots and domain corners. Grids' knots are
    uniform, and their cells are found by arithmetic; "uneven" knots by a search."""
    x, y, z = _bumpy_samples()
    if knot_spacing == "uneven":
        fit = fit_bspline(x, y, z, tx=np.r_[[x[0]] * 4, x[[3, 4, 9, 17, 30, 31]], [x[-1]] * 4],
                          ty=np.r_[[y[0]] * 4, y[[2, 8, 11, 25]], [y[-1]] * 4])
    else:
        fit = fit_bspline(x, y, z, knot_spacing=knot_spacing)
    terrain = bspline_terrain(fit)
    reference = NdBSpline((fit.tx, fit.ty), fit.c, fit.degree)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(x[0], x[-1], 200), rng.uniform(y[0], y[-1], 200)])
    on_knots = np.column_stack([fit.tx[4:-4], rng.uniform(y[0], y[-1], len(fit.tx) - 8)])
    pts = np.vstack([pts, [[x[0], y[0]], [x[-1], y[-1]], [fit.tx[5], fit.ty[6]]], on_knots,
                     np.column_stack([rng.uniform(x[0], x[-1], len(fit.ty) - 8),
                                      fit.ty[4:-4]])])
    X, Y = ca.SX.sym("x"), ca.SX.sym("y")
    f = terrain.function(X, Y)
    orders = [(i, j) for i in range(4) for j in range(4 - i)]
    derivative = {(0, 0): f}
    for i, j in orders[1:]:
        derivative[i, j] = ca.jacobian(derivative[i - 1, j], X) if i else \
            ca.jacobian(derivative[i, j - 1], Y)
    jet = ca.Function("jet", [X, Y], [derivative[o] for o in orders]).map(len(pts))
    ours = jet(pts[:, 0][None, :], pts[:, 1][None, :])
    scale = np.max(np.abs(z))
    for (i, j), value in zip(orders, ours, strict=True):
        theirs = reference(pts, nu=(i, j))
        assert np.max(np.abs(value.full().ravel() - theirs)) <= 1e-12 * scale * 10 ** (i + j)
    grad = terrain.gradient(pts[:, 0], pts[:, 1])
    assert np.allclose(grad[:, 0], reference(pts, nu=(1, 0)), rtol=1e-12, atol=1e-12)


def test_a_bspline_grid_is_sampled_from_its_fit_as_scipy_evaluates_it():
    # The grid graph's elevations: tensor-product design matrices of the fit, against
    # scipy's NdBSpline and the CasADi polynomial point by point; a terrain without a fit
    # (the spline plus a mobility map) is sampled point by point.
    x, y, z = _bumpy_samples()
    fit = fit_bspline(x, y, z, knot_spacing=2)
    terrain = bspline_terrain(fit)
    assert terrain.fit is fit
    gx, gy = np.linspace(x[0], x[-1], 57), np.linspace(y[0], y[-1], 23)
    grid = sample(terrain, gx, gy)
    xx, yy = np.meshgrid(gx, gy)
    reference = NdBSpline((fit.tx, fit.ty), fit.c, fit.degree)
    scale = np.max(np.abs(z))
    assert grid.shape == (23, 57)
    assert np.max(np.abs(grid - reference(np.stack([xx, yy], -1)))) <= 1e-13 * scale
    assert np.max(np.abs(grid - terrain(xx, yy))) <= 1e-12 * scale
    hill = with_mobility(terrain, lambda a, b: ca.exp(-(a**2 + b**2)), 10.0)
    assert hill.fit is None
    assert np.array_equal(sample(hill, gx, gy), hill(xx, yy))


def test_bspline_derivatives_never_differentiate_the_cell_lookup():
    """The surface's third derivatives contain one call (the cell lookup) and no
    derivative of it: the polynomial alone is differentiated."""
    x, y, z = _bumpy_samples()
    terrain = sampled_terrain(x, y, z)
    X, Y = ca.SX.sym("x"), ca.SX.sym("y")
    third = ca.jacobian(ca.hessian(terrain.function(X, Y), ca.vertcat(X, Y))[0], X)
    f = ca.Function("third", [X, Y], [third])
    calls = [f.instruction_id(k) for k in range(f.n_instructions())].count(ca.OP_CALL)
    assert calls == 1
    assert "fwd" not in str(third) and "adj" not in str(third)


def test_least_squares_fit_is_a_fit_not_an_interpolant():
    x, y, z = _bumpy_samples()
    xx, yy = np.meshgrid(x, y)
    coarse = sampled_terrain(x, y, z, knot_spacing=4)
    residual = coarse(xx, yy) - z
    assert 1e-4 < np.sqrt(np.mean(residual**2)) < 0.2
    fine = sampled_terrain(x, y, z, knot_spacing=1)
    assert np.sqrt(np.mean((fine(xx, yy) - z) ** 2)) < np.sqrt(np.mean(residual**2))


def test_cubic_spline_reproduces_the_paraboloid():
    axis = np.linspace(-10, 10, 21)
    exact = paraboloid()
    spline = sampled_terrain(axis, axis, sample(exact, axis, axis))
    rng = np.random.default_rng(2)
    px, py = rng.uniform(-10, 10, (2, 100))
    assert np.allclose(spline(px, py), px**2 + py**2, rtol=1e-12, atol=1e-10)
    assert np.allclose(spline.gradient(px, py), np.column_stack([2 * px, 2 * py]), atol=1e-9)


def test_analytic_gradient_is_automatic_differentiation():
    t = from_function(lambda x, y: ca.sin(x) * ca.exp(0.1 * y), (-5, 5, -5, 5))
    g = t.gradient(np.array([0.3]), np.array([-1.2]))
    assert np.allclose(g[0], [np.cos(0.3) * np.exp(-0.12), 0.1 * np.sin(0.3) * np.exp(-0.12)],
                       rtol=1e-14)


def test_mobility_is_absorbed_as_proportional_elevation():
    base = paraboloid()
    mu = from_function(lambda x, y: 1 / (1 + ((x - 1) ** 2 + y**2) ** 4), (-60, 60, -60, 60))
    terrain = with_mobility(base, mu, height=100.0)
    assert terrain(1.0, 0.0) == pytest.approx(1.0 + 100.0)
    assert terrain(5.0, 5.0) == pytest.approx(50.0 + 100 / (1 + (16 + 25) ** 4))


def test_a_bspline_map_on_a_bspline_terrains_knots_keeps_the_fit():
    """A B-spline mobility map on the DEM's own knots is absorbed into one B-spline (the
    summed coefficients), which scipy's evaluation of the two fits confirms, value and
    derivatives; the grid graph samples it from the fit, and it keeps the DEM's crs. On
    other knots the sum has no fit, and agrees all the same."""
    x, y, z = _bumpy_samples()
    xx, yy = np.meshgrid(x, y)
    mu = 1 / (1 + ((xx - 1) ** 2 + (yy + 1) ** 2) ** 2)
    dem = sampled_terrain(x, y, z, knot_spacing=2)
    dem = dataclasses.replace(dem, crs="EPSG:32614", units="metre")
    combined = with_mobility(dem, sampled_terrain(x, y, mu, knot_spacing=2), 20.0)
    assert combined.fit is not None and combined.crs == "EPSG:32614"
    rng = np.random.default_rng(5)
    px, py = rng.uniform(-6, 8, 200), rng.uniform(-5, 4, 200)
    splines = [NdBSpline((f.tx, f.ty), f.c, f.degree)
               for f in (dem.fit, fit_bspline(x, y, mu, knot_spacing=2))]
    for nu in ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)):
        expected = splines[0](np.column_stack([px, py]), nu=nu) + 20.0 * splines[1](
            np.column_stack([px, py]), nu=nu)
        z_, grad, hess = combined.derivatives(px, py)
        got = {(0, 0): z_, (1, 0): grad[:, 0], (0, 1): grad[:, 1], (2, 0): hess[:, 0],
               (1, 1): hess[:, 1], (0, 2): hess[:, 2]}[nu]
        np.testing.assert_allclose(got, expected, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(sample(combined, x[::3], y[::2]),
                               combined(*np.meshgrid(x[::3], y[::2])), rtol=1e-12, atol=1e-12)
    coarse = fit_bspline(x, y, mu, knot_spacing=3)
    other = with_mobility(dem, bspline_terrain(coarse), 20.0)
    assert other.fit is None and other.crs == "EPSG:32614"
    np.testing.assert_allclose(other(px, py), splines[0](np.column_stack([px, py])) + 20.0 *
                               NdBSpline((coarse.tx, coarse.ty), coarse.c, 3)(
                                   np.column_stack([px, py])), rtol=1e-11, atol=1e-11)


def test_non_casadi_function_is_a_terrain_error():
    import math
    with pytest.raises(TerrainError, match="casadi"):
        from_function(lambda x, y: math.exp(x) + y)


def test_npz_and_asc_round_trip(tmp_path):
    axis = np.linspace(-4, 4, 9)
    xx, yy = np.meshgrid(axis, axis + 1)
    z = 0.5 * xx**2 + yy
    mobility = np.zeros_like(z)
    mobility[4, 4] = 1.0
    np.savez(tmp_path / "g.npz", x=axis, y=axis + 1, z=z, mobility=mobility)
    grid = read_grid(tmp_path / "g.npz")
    assert grid.z.shape == (9, 9) and grid.mobility[4, 4] == 1.0
    write_asc(tmp_path / "g.asc", Grid(axis, axis + 1, z))
    back = read_grid(tmp_path / "g.asc")
    assert np.array_equal(back.z, z) and np.allclose(back.y, axis + 1)
    # The file lists rows north to south: the first data row is the largest y.
    first_row = (tmp_path / "g.asc").read_text().splitlines()[5].split()
    assert float(first_row[0]) == pytest.approx(z[-1, 0])
    plain = load_terrain(str(tmp_path / "g.asc"), knot_spacing=1)
    assert plain(1.0, 2.0) == pytest.approx(0.5 + 2.0, abs=1e-9)
    with_mu = grid_terrain(grid, knot_spacing=1, mobility_height=50.0)
    assert with_mu(0.0, 1.0) - plain(0.0, 1.0) > 20.0


def test_python_function_terrain(tmp_path):
    (tmp_path / "hill.py").write_text(
        "import casadi\nDOMAIN = (-9, 9, -9, 9)\n"
        "def hill(x, y):\n    return 3 * casadi.exp(-(x**2 + y**2) / 4)\n")
    terrain = load_terrain(f"{tmp_path / 'hill.py'}:hill")
    assert terrain(0.0, 0.0) == pytest.approx(3.0)
    assert terrain.domain == (-9, 9, -9, 9)


@pytest.mark.parametrize("content, match", [
    ("ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2 3\n4 5\n", "expected 2 x 3"),
    ("ncols 3\nnrows x\n", "bad header"),
    ("ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\n1 2 3\n4 5 6\n", "cellsize"),
])
def test_malformed_asc_is_one_clear_error(tmp_path, content, match):
    (tmp_path / "bad.asc").write_text(content)
    with pytest.raises(TerrainError, match=match):
        read_grid(tmp_path / "bad.asc")


def test_bad_grids_are_terrain_errors(tmp_path):
    axis = np.linspace(0, 1, 5)
    with pytest.raises(TerrainError, match="NaN"):
        Grid(axis, axis, np.full((5, 5), np.nan))
    with pytest.raises(TerrainError, match="increasing"):
        Grid(axis[::-1], axis, np.zeros((5, 5)))
    with pytest.raises(TerrainError, match="shape"):
        Grid(axis, axis, np.zeros((4, 5)))
    with pytest.raises(TerrainError, match=r"\[0, 1\]"):
        Grid(axis, axis, np.zeros((5, 5)), mobility=np.full((5, 5), 2.0))
    (tmp_path / "t.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(TerrainError):
        read_grid(tmp_path / "t.npz")


def test_geotiff_round_trip(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    axis = np.linspace(0, 70, 8)                     # cell centres, spacing 10
    xx, yy = np.meshgrid(axis, axis + 100)
    z = 0.1 * xx + 0.02 * yy**2 / 100
    north_first = z[::-1]
    with rasterio.open(tmp_path / "g.tif", "w", driver="GTiff", height=8, width=8, count=1,
                       dtype="float64", transform=rasterio.Affine(10, 0, -5, 0, -10, 175)) as dst:
        dst.write(north_first, 1)
    grid = read_grid(tmp_path / "g.tif")
    assert np.allclose(grid.x, axis) and np.allclose(grid.y, axis + 100)
    assert np.allclose(grid.z, z)
    terrain = load_terrain(str(tmp_path / "g.tif"), knot_spacing=1)
    assert terrain(35.0, 135.0) == pytest.approx(0.1 * 35 + 0.02 * 135**2 / 100, abs=1e-9)
    (tmp_path / "bad.tif").write_bytes(b"II*\x00 not a tiff")
    with pytest.raises(TerrainError):
        read_grid(tmp_path / "bad.tif")


def test_evaluate_gives_what_a_call_gives():
    """The buffer evaluation against CasADi's own call: a structural zero filled in, a
    (2, 1) output in its shape, the single-call argument of a map repeated; an argument
    of the wrong size is an error, not a silent misread."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("f", [x, y], [x * y, ca.vertcat(ca.sin(x), y),
                                  ca.SX(ca.Sparsity.triplet(2, 1, [1], [0]), x)])
    mapped = f.map(5)
    xs = np.linspace(0.1, 2, 5)
    got = evaluate(mapped, xs, 0.5)
    expected = [np.asarray(v) for v in mapped(xs[None, :], 0.5)]
    assert not mapped.sparsity_out(2).is_dense()
    for g, e in zip(got, expected, strict=True):
        assert g.shape == e.shape and np.array_equal(g, e)
    with pytest.raises(ValueError, match="elements"):
        evaluate(mapped, xs[:3], 0.5)


@pytest.mark.parametrize("n", [1, LANES - 1, LANES, 3 * LANES + 5, VECTOR_POINTS + 7])
def test_at_points_gives_what_a_map_gives(n):
    """The lane-batched evaluation, and from VECTOR_POINTS the vector program, against a
    plain map of the same function, bit for bit: fewer points than a block, one block,
    and a last block padded; an argument of one point's worth repeated (the (2, 1)
    input), a structural zero and a (2, 1) output in their shapes; and a function that is
    not SX (MX, mapped as it is)."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y", 2)
    f = ca.Function("f", [x, y], [x * y[0] + y[1], ca.vertcat(ca.sin(x), y[1] * x),
                                  ca.SX(ca.Sparsity.triplet(2, 1, [1], [0]), x)])
    xm, ym = ca.MX.sym("x"), ca.MX.sym("y", 2)
    g = ca.Function("g", [xm, ym], [ca.exp(xm) * ym[1]])
    xs = np.linspace(0.1, 2, n)
    for function in (f, g):
        got = at_points(function, n, xs, [0.5, -1.5])
        expected = evaluate(function.map(n), xs, [0.5, -1.5])
        for a, b in zip(got, expected, strict=True):
            assert a.shape == b.shape and np.array_equal(a, b)


def test_the_vector_program_gives_casadis_values_for_every_operation():
    """Each elementwise operation an SX function may hold, and calls of other functions
    (two of them, one of two inputs and a (2, 1) output, as a B-spline's lookups are
    called), run over VECTOR_POINTS and more points at once, against CasADi's own map of
    it at random points and at 0, -0, 1, -1, NaN and the infinities: bit for bit for the
    arithmetic, sqrt, rounding and comparisons, to 2 ulp and with the same NaNs and
    infinities for the elementary functions (numpy's AVX-512 versions differ from the C
    library's by 1 or 2 ulp), to 1e-13 for the calls, which compose them. tanh (3 ulp)
    and a call with a row output are left to CasADi, with CasADi's values all the same.
    A B-spline DEM's elevations, run as a program, are CasADi's bit for bit."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    exact = [-x, x**2, 2 * x, 1 / x, ca.sqrt(x), ca.fabs(x), ca.sign(x), ca.floor(x),
             ca.ceil(x), ca.logic_not(x), x + y, x - y, x * y, x / y, ca.fmin(x, y),
             ca.fmax(x, y), ca.hypot(x, y), ca.fmod(x, y), ca.copysign(x, y),
             ca.if_else(x < y, x * y, 0), ca.if_else(x, y, 0), x < y, x <= y, x == y, x != y,
             ca.logic_and(x, y), ca.logic_or(x, y)]
    elementary = [ca.exp(x), ca.log(x), ca.sin(x), ca.cos(x), ca.tan(x), ca.asin(x),
                  ca.acos(x), ca.atan(x), ca.sinh(x), ca.cosh(x), ca.asinh(x), ca.acosh(x),
                  ca.atanh(x), ca.log1p(x), ca.expm1(x), x**2.5, x**y, ca.atan2(x, y)]
    special = [0.0, -0.0, 1.0, -1.0, 0.5, np.nan, np.inf, -np.inf]
    n = VECTOR_POINTS + 100
    rng = np.random.default_rng(3)
    xs = np.r_[rng.uniform(-3, 3, n - 64), np.repeat(special, 8)]
    ys = np.r_[rng.uniform(-3, 3, n - 64), np.tile(special, 8)]
    never = {"never_inline": True}
    inner = ca.Function("inner", [x], [ca.sin(x) * x], never)
    pair = ca.Function("pair", [x, y], [ca.vertcat(x * y, ca.exp(y) - x)], never)
    row = ca.Function("row", [x], [ca.horzcat(x, 2 * x)], never)
    calls = [inner(x * y) + 1, inner(pair(x, y)[1]) * pair(y, x)[0]]
    casadis = [ca.tanh(x), ca.sum2(row(x))]
    programs = [*exact, *elementary, *calls]
    for k, expression in enumerate([*programs, *casadis]):
        f = ca.Function(f"op{k}", [x, y], [expression])
        assert (VectorProgram.of(f) is None) == (k >= len(programs))
        got, = at_points(f, n, xs, ys)
        expected, = evaluate(f.map(n), xs, ys)
        if k < len(exact) or k >= len(programs):
            assert np.array_equal(got, expected, equal_nan=True), expression
            continue
        finite = np.isfinite(expected)
        assert np.array_equal(finite, np.isfinite(got)), expression
        assert np.array_equal(got[~finite], expected[~finite], equal_nan=True), expression
        if k < len(exact) + len(elementary):
            np.testing.assert_array_max_ulp(got[finite], expected[finite], maxulp=2)
        else:           # the calls: an ulp of exp(y) - x moves sin of it by 20
            np.testing.assert_allclose(got[finite], expected[finite], rtol=1e-13, atol=0)
    dem = load_terrain("horseshoe:bspline")
    assert VectorProgram.of(dem.function) is not None
    px, py = rng.uniform(-20, 20, n), rng.uniform(-20, 20, n)
    expected, = evaluate(dem.function.map(n), px, py)
    assert np.array_equal(dem(px, py), expected.ravel())


def test_what_evaluation_keeps_of_a_function_goes_with_it():
    # The vector program, the layout and the lane-batched form are held by weak keys: a
    # value that referred to its own key had kept every fresh terrain's functions alive
    # (82 MB over 1000 plans, benchmarks/test_memory.py).
    import gc
    import weakref
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [ca.sin(x) * x])
    for n in (LANES + 1, VECTOR_POINTS + 1):
        at_points(f, n, np.linspace(0, 1, n))
    gone = weakref.ref(f)
    del f
    gc.collect()
    assert gone() is None


def test_common_subexpressions_are_eliminated_without_meeting_the_cell_lookup(monkeypatch):
    # The Ritz method's L and derivatives share the metric's subexpressions across their
    # six outputs, on the analytic horseshoe and on its DEM alike. On the DEM the
    # elimination sees the cell's constants as symbols: never the lookup's call node,
    # whose table it would hash (0.12 s a Function), and which is made once per point.
    from planner.charts import PolarChart
    from planner.problem import Formulation

    def instructions(terrain) -> tuple[int, int]:
        f = Formulation(terrain, PolarChart()).running_cost_derivatives
        ids = [f.instruction_id(k) for k in range(f.n_instructions())]
        return len(ids), ids.count(ca.OP_CALL)

    for name, calls in (("horseshoe", 0), ("horseshoe:bspline", 1)):
        eliminated = instructions(load_terrain(name))
        with monkeypatch.context() as patch:
            patch.setattr(ca, "cse", lambda expressions: expressions)
            plain = instructions(load_terrain(name))
        assert eliminated[1] == plain[1] == calls
        assert eliminated[0] < 0.7 * plain[0]
    dem = load_terrain("horseshoe:bspline")
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    surface = dem.surface(x, y)
    open_z = ca.Function("z", [x, y, surface.cell], [surface.z])
    assert surface.eliminate and open_z.n_instructions() > 0 and not open_z.get_function()
    # A terrain whose SX calls another's lookup, with no pieces of its own, is not
    # eliminated at all.
    hill = with_mobility(dem, lambda a, b: ca.exp(-(a**2 + b**2)), 10.0)
    assert not hill.surface(x, y).eliminate
