"""Elevation grids from files: ``.npz`` (arrays x, y, z[, mobility]), ESRI ASCII ``.asc``
and GeoTIFF ``.tif``.

Every problem with a file is reported as a TerrainError with one line saying what is wrong.
"""

from __future__ import annotations

import importlib.util
import zipfile
from pathlib import Path

import numpy as np
from scipy.interpolate import griddata

from .errors import DomainError, OptionError, TerrainError
from .scenarios import SCENARIOS, scenario_terrain
from .terrain import (
    MAX_PROJECTION_DISTORTION,
    MIN_SAMPLES,
    UNBOUNDED,
    Grid,
    Point,
    Terrain,
    equirectangular,
    from_function,
    grid_terrain,
    projected_crs,
)

#: Whether rasterio (GDAL) reads .tif and .asc; without it .asc has its own reader.
_HAVE_RASTERIO = importlib.util.find_spec("rasterio") is not None

#: How NODATA cells may be filled: scipy.interpolate's nearest-neighbour or linear
#: (Delaunay) interpolation of the valid cells, nearest beyond their convex hull.
FILLS = ("nearest", "linear")


def read_grid(path: str | Path, *, fill: str | None = None,
              crop: tuple[Point, Point] | None = None) -> Grid:
    """Read a ``.npz``, ``.asc`` or GeoTIFF (``.tif``) elevation grid. GeoTIFF and ESRI
    ASCII go through rasterio when it is installed (any cell width and height, and the CRS,
    from the file or a ``.prj`` beside it; a geographic CRS is projected to metres, stated
    in ``Grid.crs``); without it ``.asc`` has a reader of its own (square cells).

    NODATA cells (the file's NODATA value, or NaN) are a TerrainError that counts them and
    gives their bounding box, unless ``crop`` (a start and a goal, world points) cuts the
    grid to the largest rectangle of valid cells around them (:func:`crop_around`), or
    ``fill`` ("nearest" or "linear", :data:`FILLS`) fills them from the valid cells (those
    the crop kept, when both are given)."""
    if fill is not None and fill not in FILLS:
        raise OptionError(f"fill must be one of {FILLS}, got {fill!r}")
    path = Path(path)
    if not path.is_file():
        raise TerrainError(f"terrain file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    crs = units = mobility = None
    if suffix == ".npz":
        x, y, z, mobility = _read_npz(path)
    elif suffix == ".asc" and not _HAVE_RASTERIO:
        x, y, z = _read_asc(path)
    elif suffix in (".asc", ".tif", ".tiff"):
        if suffix == ".asc":
            _check_asc(path)
        x, y, z, crs, units = _read_raster(path)
    else:
        raise TerrainError(f"unknown terrain file type {suffix!r}: expected .npz, .asc or "
                           f".tif")
    if crop is not None:
        cols, rows = crop_around(x, y, np.isnan(z), *crop, name=path.name)
        x, y, z = x[cols], y[rows], z[rows, cols]
        mobility = None if mobility is None else mobility[rows, cols]
    return Grid(x, y, _filled(x, y, z, fill, path.name), mobility, crs=crs, units=units)


def crop_around(x: np.ndarray, y: np.ndarray, missing: np.ndarray, start: Point, goal: Point,
                *, name: str = "grid") -> tuple[slice, slice]:
    """(columns, rows) of the largest rectangle of grid cells free of ``missing`` that holds
    the cells of ``start`` and ``goal`` (world points). Exact: every rectangle holds the
    two points' bounding box of cells, and for the columns [L, R] around it the tallest
    one is fixed by the fewest valid cells above and below that box in those columns, so
    the largest is found over all (L, R) at once."""
    def cell(v: float, axis: np.ndarray, what: str) -> int:
        if not axis[0] <= v <= axis[-1]:
            raise DomainError(f"{name}: the {what} {v:.12g} is outside the grid "
                              f"[{axis[0]:.12g}, {axis[-1]:.12g}]")
        return int(np.argmin(np.abs(axis - v)))
    (c0, c1), (r0, r1) = (sorted(cell(p[k], axis, f"{'start' if p is start else 'goal'} "
                                                  f"{'xy'[k]}") for p in (start, goal))
                          for k, axis in ((0, x), (1, y)))
    valid = ~missing
    core = valid[r0:r1 + 1].all(axis=0)             # columns valid through the box's rows
    if not core[c0:c1 + 1].all():
        raise TerrainError(f"{name}: NODATA cells lie between the start and the goal, in "
                           f"the rectangle they span: no NODATA-free crop holds both "
                           f"(fill them instead)")
    above = np.cumprod(valid[r1 + 1:], axis=0).sum(axis=0)        # valid runs beyond the box
    below = np.cumprod(valid[:r0][::-1], axis=0).sum(axis=0)
    # Columns reachable from the box without crossing a column invalid in its rows.
    left = c0 - (np.argmin(core[c0::-1]) if not core[:c0 + 1].all() else c0 + 1) + 1
    right = c1 + (np.argmin(core[c1:]) if not core[c1:].all() else core.size - c1) - 1
    Ls, Rs = np.arange(left, c0 + 1), np.arange(c1, right + 1)

    def run_min(values: np.ndarray) -> np.ndarray:
        """min over [L, c0] for each L, and over [c1, R] for each R, with the box's own."""
        box = values[c0:c1 + 1].min()
        to_left = np.minimum.accumulate(values[Ls][::-1])[::-1]
        to_right = np.minimum.accumulate(values[Rs])
        return np.minimum(np.minimum(to_left[:, None], to_right[None, :]), box)
    up, down = run_min(above), run_min(below)
    width, height = Rs[None, :] - Ls[:, None] + 1, r1 - r0 + 1 + up + down
    area = np.where((width >= MIN_SAMPLES) & (height >= MIN_SAMPLES), width * height, 0)
    i, j = np.unravel_index(int(np.argmax(area)), area.shape)
    if area[i, j] == 0:
        raise TerrainError(f"{name}: no NODATA-free rectangle around the start and the goal "
                           f"has the {MIN_SAMPLES} x {MIN_SAMPLES} cells a fit needs (fill "
                           f"the NODATA cells instead)")
    L, R = int(Ls[i]), int(Rs[j])
    return slice(L, R + 1), slice(r0 - int(down[i, j]), r1 + int(up[i, j]) + 1)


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
            f"{y[rows.max()]:g}]: fill them (--fill nearest|linear), or crop to the "
            f"largest rectangle free of them around the start and goal (--crop)")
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
             "cellsize", "dx", "dy", "nodata_value")
_BOM = b"\xef\xbb\xbf"


def _asc_header(path: Path) -> tuple[list[str], dict[str, float], int]:
    """The lines of an ESRI ASCII grid (a UTF-8 BOM dropped), its header (ncols, nrows,
    xll{corner|center}, yll{corner|center}, cellsize or dx and dy, optional NODATA_value;
    keys in lower case) and the index of the first line of values. An unknown key or a bad
    value is a TerrainError naming it (GDAL would take the line as the first row)."""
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
    return lines, header, k


def _check_asc(path: Path) -> None:
    """What GDAL would not say by name: an unknown header key, a bad value, a missing
    size, too few or too many values."""
    lines, header, k = _asc_header(path)
    for key in ("ncols", "nrows"):
        if key not in header:
            raise TerrainError(f"{path.name}: .asc header lacks {key}")
    ncols, nrows = header["ncols"], header["nrows"]
    if ncols != int(ncols) or nrows != int(nrows) or ncols < 1 or nrows < 1:
        raise TerrainError(f"{path.name}: ncols, nrows must be positive integers")
    if "cellsize" not in header and not {"dx", "dy"} <= set(header):
        raise TerrainError(f"{path.name}: .asc header lacks cellsize (or dx and dy)")
    for axis in "xy":
        if not {f"{axis}llcorner", f"{axis}llcenter"} & set(header):
            raise TerrainError(f"{path.name}: .asc header lacks {axis}llcorner or "
                               f"{axis}llcenter")
    expected = int(header["ncols"]) * int(header["nrows"])
    found = sum(len(line.split()) for line in lines[k:])
    if found != expected:
        raise TerrainError(f"{path.name}: expected {int(header['nrows'])} x "
                           f"{int(header['ncols'])} = {expected} elevations, found {found}")


def _read_asc(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ESRI ASCII grid without rasterio: square cells, rows from north to south."""
    lines, header, k = _asc_header(path)
    if "cellsize" not in header and {"dx", "dy"} & set(header):
        raise TerrainError(f"{path.name}: cells of their own width and height (dx, dy) are "
                           f"read through rasterio: pip install 'planner[geotiff]'")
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


def _read_raster(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, str | None,
                                      str | None]:
    """A GeoTIFF or ESRI ASCII grid through rasterio (GDAL; optional extra ``[geotiff]``):
    band 1 of a north-up raster, cells of any width and height, NODATA as NaN. Returns
    cell centres (x, y) increasing, z, the CRS and the units. A geographic CRS (degrees) is
    projected to metres by :func:`planner.terrain.equirectangular`, stated in the CRS; one
    spanning too many latitudes for that is refused with how to fix the file."""
    if not _HAVE_RASTERIO:
        raise TerrainError(f"reading {path.suffix} needs rasterio: pip install "
                           f"'planner[geotiff]'")
    import rasterio
    from rasterio.crs import CRS
    from rasterio.io import MemoryFile
    try:
        data = path.read_bytes()
        bom = data.startswith(_BOM)       # which GDAL does not read: given from memory
        memory = MemoryFile(data[len(_BOM):]) if bom else None
        # GDAL reads ESRI ASCII values as float32 unless told otherwise.
        options = {"DATATYPE": "Float64"} if path.suffix.lower() == ".asc" else {}
        with (memory.open(**options) if bom else rasterio.open(path, **options)) as src:
            band = src.read(1, masked=True)
            t, crs = src.transform, src.crs
        prj = path.with_suffix(".prj")
        if bom and prj.is_file():
            crs = CRS.from_wkt(prj.read_text(encoding="utf-8-sig"))
    except Exception as exc:  # rasterio raises its own and GDAL's error types
        raise TerrainError(f"{path.name}: not a readable raster ({exc})") from None
    if np.iscomplexobj(band):
        raise TerrainError(f"{path.name}: the elevations are complex; they must be real")
    if t.b != 0 or t.d != 0 or t.a <= 0 or t.e >= 0:
        raise TerrainError(f"{path.name}: only north-up rasters without rotation are read")
    z = band.astype(float).filled(np.nan)[::-1].copy()       # rows south to north
    rows, cols = z.shape
    x = t.c + t.a * (np.arange(cols) + 0.5)
    y = (t.f + t.e * (np.arange(rows) + 0.5))[::-1].copy()
    if crs is None:
        return x, y, z, None, None
    name = crs.to_string()
    if not crs.is_geographic:
        return x, y, z, name, crs.linear_units or None
    x, y, lat0, distortion = equirectangular(x, y, t.c, t.f + t.e * rows)
    if distortion > MAX_PROJECTION_DISTORTION:
        raise TerrainError(
            f"{path.name}: the grid is in degrees ({name}) and spans too many latitudes to "
            f"be projected equirectangularly (scale distortion {distortion:.1e} > "
            f"{MAX_PROJECTION_DISTORTION:g}): reproject it to metres first, for example "
            f"gdalwarp -t_srs EPSG:326NN (its UTM zone) {path.name} out.tif")
    return x, y, z, projected_crs(name, lat0, distortion), "metre"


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


#: Grid files: one interior B-spline knot every this many samples, unless told otherwise.
KNOT_SPACING = 2
#: Grid files: the elevation added where the mobility map is 1, unless told otherwise.
MOBILITY_HEIGHT = 100.0


def load_terrain(spec: str, *, knot_spacing: int | None = None,
                 mobility_height: float | None = None, fill: str | None = None,
                 crop: tuple[Point, Point] | None = None) -> Terrain:
    """A terrain from a specification: a scenario name (``paraboloid``, ``horseshoe``, ...,
    or ``NAME:bspline`` for its B-spline fit), a grid file (``FILE.npz``, ``FILE.asc``) or
    ``FILE.py:FUNC``, a Python function f(x, y) written with casadi operations (its module
    may define ``DOMAIN = (xmin, xmax, ymin, ymax)``).

    ``knot_spacing`` (default KNOT_SPACING), ``mobility_height`` (default
    MOBILITY_HEIGHT), ``fill`` and ``crop`` (of NODATA cells, :func:`read_grid`) apply to
    grid files only; given for anything else, they are an OptionError rather than silently
    ignored."""
    grid_file = spec.lower().endswith((".npz", ".asc", ".tif", ".tiff"))
    if not grid_file:
        given = [name for name, v in (("knot_spacing", knot_spacing),
                                      ("mobility_height", mobility_height), ("fill", fill),
                                      ("crop", crop))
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
            read_grid(spec, fill=fill, crop=crop),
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
