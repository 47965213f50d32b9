"""Elevation grids from files: ``.npz`` (arrays x, y, z[, mobility]) and ESRI ASCII ``.asc``.

Every problem with a file is reported as a TerrainError with one line saying what is wrong.
"""

from __future__ import annotations

import importlib.util
import zipfile
from pathlib import Path

import numpy as np
from scipy.interpolate import griddata

from .errors import OptionError, TerrainError
from .scenarios import SCENARIOS, scenario_terrain
from .terrain import UNBOUNDED, Grid, Terrain, bspline_terrain, fit_bspline, from_function

#: How NODATA cells may be filled: scipy.interpolate's nearest-neighbour or linear
#: (Delaunay) interpolation of the valid cells, nearest beyond their convex hull.
FILLS = ("nearest", "linear")


def read_grid(path: str | Path, *, fill: str | None = None) -> Grid:
    """Read a ``.npz``, ``.asc`` or GeoTIFF (``.tif``, with rasterio) elevation grid.

    NODATA cells (the file's NODATA value, or NaN) are a TerrainError that counts them and
    gives their bounding box, unless ``fill`` ("nearest" or "linear", :data:`FILLS`) fills
    them from the valid cells."""
    if fill is not None and fill not in FILLS:
        raise OptionError(f"fill must be one of {FILLS}, got {fill!r}")
    path = Path(path)
    if not path.is_file():
        raise TerrainError(f"terrain file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        x, y, z, mobility = _read_npz(path)
    elif suffix == ".asc":
        x, y, z = _read_asc(path)
        mobility = None
    elif suffix in (".tif", ".tiff"):
        x, y, z = _read_geotiff(path)
        mobility = None
    else:
        raise TerrainError(f"unknown terrain file type {suffix!r}: expected .npz, .asc or "
                           f".tif")
    return Grid(x, y, _filled(x, y, z, fill, path.name), mobility)


def _filled(x: np.ndarray, y: np.ndarray, z: np.ndarray, fill: str | None,
            name: str) -> np.ndarray:
    """``z`` with its NaN (NODATA) cells filled by ``fill``; without one, a TerrainError
    that says how many there are and where."""
    missing = np.isnan(z)
    if not missing.any() or z.shape != (y.size, x.size):
        return z
    rows, cols = np.nonzero(missing)
    if fill is None:
        raise TerrainError(
            f"{name}: {int(missing.sum())} of {z.size} cells are NODATA, in x "
            f"[{x[cols.min()]:g}, {x[cols.max()]:g}], y [{y[rows.min()]:g}, "
            f"{y[rows.max()]:g}]: fill them (--fill nearest|linear) or clip the file")
    if missing.all():
        raise TerrainError(f"{name}: every cell is NODATA")
    xx, yy = np.meshgrid(x, y)
    known = np.column_stack([xx[~missing], yy[~missing]])
    wanted = np.column_stack([xx[missing], yy[missing]])
    values = griddata(known, z[~missing], wanted, method=fill)
    outside = np.isnan(values)                   # linear: beyond the valid cells' hull
    if outside.any():
        values[outside] = griddata(known, z[~missing], wanted[outside], method="nearest")
    out = z.copy()
    out[missing] = values
    return out


def _read_npz(path: Path) -> tuple[np.ndarray, ...]:
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = {"x", "y", "z"} - set(data.files)
            if missing:
                raise TerrainError(f"{path.name}: missing arrays {sorted(missing)} "
                                   f"(needs x, y, z, optional mobility)")
            raw = {k: np.asarray(data[k]) for k in ("x", "y", "z")}
            complex_ = [k for k, v in raw.items() if np.iscomplexobj(v)]
            if complex_:
                raise TerrainError(f"{path.name}: arrays {complex_} are complex; "
                                   f"elevations and coordinates must be real")
            arrays = {k: v.astype(float) for k, v in raw.items()}
            mobility = np.asarray(data["mobility"], float) if "mobility" in data.files else None
    except TerrainError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError, TypeError) as exc:
        raise TerrainError(f"{path.name}: not a readable .npz grid ({exc})") from None
    return arrays["x"].ravel(), arrays["y"].ravel(), arrays["z"], mobility


_ASC_KEYS = ("ncols", "nrows", "xllcorner", "xllcenter", "yllcorner", "yllcenter",
             "cellsize", "nodata_value")


def _read_asc(path: Path) -> Grid:
    """ESRI ASCII grid: a header of ncols, nrows, xll{corner|center}, yll{corner|center},
    cellsize and optional NODATA_value, then nrows rows from north to south."""
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise TerrainError(f"{path.name}: cannot read ({exc})") from None
    header: dict[str, float] = {}
    k = 0
    while k < len(lines):
        parts = lines[k].split()
        if len(parts) == 2 and parts[0][:1].isalpha() and parts[0].lower() not in _ASC_KEYS:
            raise TerrainError(f"{path.name}: unknown .asc header key {parts[0]!r} on line "
                               f"{k + 1} (expected {', '.join(_ASC_KEYS)})")
        if len(parts) == 2 and parts[0].lower() in _ASC_KEYS:
            try:
                header[parts[0].lower()] = float(parts[1])
            except ValueError:
                raise TerrainError(f"{path.name}: bad header value {lines[k]!r}") from None
            k += 1
        else:
            break
    for key in ("ncols", "nrows", "cellsize"):
        if key not in header:
            raise TerrainError(f"{path.name}: .asc header lacks {key}")
    ncols, nrows, cell = header["ncols"], header["nrows"], header["cellsize"]
    if ncols != int(ncols) or nrows != int(nrows) or ncols < 1 or nrows < 1 or not cell > 0:
        raise TerrainError(f"{path.name}: ncols, nrows must be positive integers and "
                           f"cellsize positive")
    ncols, nrows = int(ncols), int(nrows)
    x0, y0 = (_first_centre(header, axis, cell, path.name) for axis in "xy")
    try:
        values = np.array(" ".join(lines[k:]).split(), dtype=float)
    except ValueError:
        raise TerrainError(f"{path.name}: elevation rows contain non-numbers") from None
    if values.size != ncols * nrows:
        raise TerrainError(f"{path.name}: expected {nrows} x {ncols} = {nrows * ncols} "
                           f"elevations, found {values.size}")
    z = values.reshape(nrows, ncols)[::-1].copy()   # rows run north to south in the file
    if "nodata_value" in header:
        z[z == header["nodata_value"]] = np.nan
    return x0 + cell * np.arange(ncols), y0 + cell * np.arange(nrows), z


def _read_geotiff(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GeoTIFF through rasterio (optional extra ``[geotiff]``): band 1, north-up rasters
    only; cell centres in the raster's own coordinates (no reprojection)."""
    try:
        import rasterio
    except ImportError:
        raise TerrainError("reading GeoTIFF needs rasterio: pip install 'planner[geotiff]'") \
            from None
    try:
        with rasterio.open(path) as src:
            z = src.read(1).astype(float)
            t = src.transform
            nodata = src.nodata
    except Exception as exc:  # rasterio raises its own and GDAL's error types
        raise TerrainError(f"{path.name}: not a readable GeoTIFF ({exc})") from None
    if t.b != 0 or t.d != 0 or t.a <= 0 or t.e >= 0:
        raise TerrainError(f"{path.name}: only north-up rasters without rotation are read")
    if nodata is not None:
        z[z == nodata] = np.nan
    rows, cols = z.shape
    x = t.c + t.a * (np.arange(cols) + 0.5)
    y = t.f + t.e * (np.arange(rows) + 0.5)        # decreasing: row 0 is north
    return x, y[::-1].copy(), z[::-1].copy()


def _first_centre(header: dict[str, float], axis: str, cell: float, name: str) -> float:
    """The first cell centre along ``axis`` from an xll/yll corner or centre."""
    if f"{axis}llcorner" in header:
        return header[f"{axis}llcorner"] + cell / 2
    if f"{axis}llcenter" in header:
        return header[f"{axis}llcenter"]
    raise TerrainError(f"{name}: .asc header lacks {axis}llcorner or {axis}llcenter")


def write_asc(path: str | Path, grid: Grid) -> None:
    """Write a grid with uniform equal spacing as ESRI ASCII (cell centres)."""
    dx, dy = np.diff(grid.x), np.diff(grid.y)
    cell = dx[0]
    if not (np.allclose(dx, cell) and np.allclose(dy, cell)):
        raise TerrainError("ESRI ASCII needs a uniform grid with equal x and y spacing")
    rows = "\n".join(" ".join(f"{v:.17g}" for v in row) for row in grid.z[::-1])
    Path(path).write_text(
        f"ncols {grid.x.size}\nnrows {grid.y.size}\nxllcenter {grid.x[0]:.17g}\n"
        f"yllcenter {grid.y[0]:.17g}\ncellsize {cell:.17g}\n{rows}\n")


def grid_terrain(grid: Grid, *, knot_spacing: int = 2, mobility_height: float = 100.0,
                 name: str = "grid") -> Terrain:
    """Least-squares bicubic B-spline of a grid; a mobility map is absorbed as extra
    elevation ``mobility_height * mobility`` (the fit is linear, so fitting the sum equals
    adding the fits)."""
    z = grid.z if grid.mobility is None else grid.z + mobility_height * grid.mobility
    return bspline_terrain(fit_bspline(grid.x, grid.y, z, knot_spacing=knot_spacing), name=name)


#: Grid files: one interior B-spline knot every this many samples, unless told otherwise.
KNOT_SPACING = 2
#: Grid files: the elevation added where the mobility map is 1, unless told otherwise.
MOBILITY_HEIGHT = 100.0


def load_terrain(spec: str, *, knot_spacing: int | None = None,
                 mobility_height: float | None = None, fill: str | None = None) -> Terrain:
    """A terrain from a specification: a scenario name (``paraboloid``, ``horseshoe``, ...,
    or ``NAME:bspline`` for its B-spline fit), a grid file (``FILE.npz``, ``FILE.asc``) or
    ``FILE.py:FUNC``, a Python function f(x, y) written with casadi operations (its module
    may define ``DOMAIN = (xmin, xmax, ymin, ymax)``).

    ``knot_spacing`` (default KNOT_SPACING), ``mobility_height`` (default
    MOBILITY_HEIGHT) and ``fill`` (of NODATA cells, :func:`read_grid`) apply to grid files
    only; given for anything else, they are an OptionError rather than silently ignored."""
    grid_file = spec.lower().endswith((".npz", ".asc", ".tif", ".tiff"))
    if not grid_file:
        given = [name for name, v in (("knot_spacing", knot_spacing),
                                      ("mobility_height", mobility_height), ("fill", fill))
                 if v is not None]
        if given:
            raise OptionError(f"{' and '.join(given)} appl{'y' if len(given) > 1 else 'ies'} "
                              f"to grid files only; the terrain {spec!r} does not use "
                              f"{'them' if len(given) > 1 else 'it'}")
    if spec.partition(":")[0] in SCENARIOS:
        return scenario_terrain(spec)
    if ".py:" in spec:
        return _python_terrain(*spec.rsplit(":", 1))
    if grid_file:
        return grid_terrain(
            read_grid(spec, fill=fill),
            knot_spacing=KNOT_SPACING if knot_spacing is None else knot_spacing,
            mobility_height=MOBILITY_HEIGHT if mobility_height is None else mobility_height,
            name=Path(spec).stem)
    raise TerrainError(f"unknown terrain {spec!r}: expected one of {sorted(SCENARIOS)} "
                       f"(or NAME:bspline), FILE.npz, FILE.asc or FILE.py:FUNC")


def _python_terrain(file: str, func: str) -> Terrain:
    path = Path(file)
    if not path.is_file():
        raise TerrainError(f"terrain module {file!r} does not exist")
    module_spec = importlib.util.spec_from_file_location(f"planner_user_{path.stem}", path)
    module = importlib.util.module_from_spec(module_spec)
    try:
        module_spec.loader.exec_module(module)
    except SystemExit as exc:  # sys.exit in the module must not end the planner
        raise TerrainError(f"cannot import {file!r}: it calls sys.exit({exc.code!r})") \
            from None
    except Exception as exc:  # the user's module may fail in any way
        raise TerrainError(f"cannot import {file!r}: {type(exc).__name__}: {exc}") from None
    f = getattr(module, func, None)
    if not callable(f):
        raise TerrainError(f"{file!r} has no function {func!r}")
    domain = getattr(module, "DOMAIN", UNBOUNDED)
    try:
        domain = tuple(float(v) for v in domain)
    except (TypeError, ValueError):
        raise TerrainError(f"{file!r}: DOMAIN must be four numbers") from None
    return from_function(f, domain, name=func)
