"""DEMs as they come (issue 16): GeoTIFF and ESRI ASCII through rasterio (cells of any
width and height, the CRS from the file or a .prj beside it, a UTF-8 BOM), geographic CRSs
projected to metres and checked against PROJ, the hand-written .asc reader as the fallback
without rasterio, and the CRS and units in the JSON."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine
from rasterio.warp import transform as proj_transform

from planner import readers
from planner.errors import TerrainError
from planner.readers import read_grid

UTM_14N = CRS.from_epsg(32614)


def _asc(path, header: str, z: np.ndarray, bom: bool = False) -> None:
    rows = "\n".join(" ".join(f"{v:.17g}" for v in row) for row in z)
    path.write_text(header + rows + "\n", encoding="utf-8-sig" if bom else "utf-8")


def _tif(path, z: np.ndarray, west: float, north: float, dx: float, dy: float,
         crs: CRS | None) -> None:
    with rasterio.open(path, "w", driver="GTiff", height=z.shape[0], width=z.shape[1],
                       count=1, dtype="float64", crs=crs,
                       transform=Affine(dx, 0.0, west, 0.0, -dy, north), nodata=-9999.0) as dst:
        dst.write(z, 1)


Z = np.arange(30.0).reshape(5, 6) ** 1.5            # row 0 is the northern edge


def test_asc_cells_of_any_width_and_height_read_through_rasterio(tmp_path):
    # dx/dy cells were refused ("lacks cellsize"): GDAL reads them, in double precision
    # (its default for ESRI ASCII is float32).
    f = tmp_path / "cells.asc"
    _asc(f, "ncols 6\nnrows 5\nxllcorner 100\nyllcorner 200\ndx 2\ndy 3\n", Z)
    grid = read_grid(f)
    assert np.allclose(grid.x, 101 + 2 * np.arange(6)) and np.allclose(grid.y,
                                                                       201.5 + 3 * np.arange(5))
    assert np.array_equal(grid.z, Z[::-1])                # stored south to north


def test_both_asc_readers_agree_and_the_fallback_says_what_it_lacks(tmp_path, monkeypatch):
    f = tmp_path / "square.asc"
    _asc(f, "NCOLS 6\nNROWS 5\nXLLCENTER -3\nYLLCENTER 4\nCELLSIZE 0.5\nNODATA_value -1\n",
         Z)
    through_gdal = read_grid(f)
    monkeypatch.setattr(readers, "_HAVE_RASTERIO", False)
    by_hand = read_grid(f)
    for axis in ("x", "y", "z"):
        assert np.array_equal(getattr(through_gdal, axis), getattr(by_hand, axis)), axis
    cells = tmp_path / "cells.asc"
    _asc(cells, "ncols 6\nnrows 5\nxllcorner 0\nyllcorner 0\ndx 2\ndy 3\n", Z)
    with pytest.raises(TerrainError, match=r"\(dx, dy\) are read through rasterio"):
        read_grid(cells)


def test_asc_with_a_bom_and_a_prj_keeps_its_crs(tmp_path):
    f = tmp_path / "bom.asc"
    _asc(f, "ncols 6\nnrows 5\nxllcorner 500000\nyllcorner 4000000\ncellsize 30\n", Z,
         bom=True)
    (tmp_path / "bom.prj").write_text(UTM_14N.to_wkt())
    grid = read_grid(f)
    assert grid.crs == "EPSG:32614" and grid.units == "metre"
    assert np.array_equal(grid.z, Z[::-1])


def test_asc_errors_name_what_gdal_would_not(tmp_path):
    short = tmp_path / "short.asc"
    _asc(short, "ncols 6\nnrows 5\nxllcorner 0\nyllcorner 0\ncellsize 1\n", Z[:2])
    with pytest.raises(TerrainError, match=r"expected 5 x 6 = 30 elevations, found 12"):
        read_grid(short)


def test_a_geographic_geotiff_is_projected_to_metres_as_proj_does(tmp_path):
    # It was read with x, y in degrees and z in metres (385 s, then a failure).
    f = tmp_path / "degrees.tif"
    west, north, cell = -84.4, 36.7, 0.001
    _tif(f, Z, west, north, cell, cell, CRS.from_epsg(4326))
    grid = read_grid(f)
    assert grid.units == "metre" and grid.crs.startswith("EPSG:4326, projected")
    lon = west + cell * (np.arange(6) + 0.5)
    lat = north - cell * 5 + cell * (np.arange(5) + 0.5)
    lat0 = float(0.5 * (lat[0] + lat[-1]))
    eqc = CRS.from_proj4(f"+proj=eqc +lat_ts={lat0!r} +lon_0={west!r} +lat_0=0 "
                         f"+R=6371008.8 +units=m")
    xs, _ = proj_transform(CRS.from_epsg(4326), eqc, lon, np.full(6, lat0))
    _, ys = proj_transform(CRS.from_epsg(4326), eqc, np.full(5, west), lat)
    _, y_south = proj_transform(CRS.from_epsg(4326), eqc, [west], [north - cell * 5])
    assert np.allclose(grid.x, xs, rtol=1e-12, atol=1e-9)
    assert np.allclose(grid.y, np.asarray(ys) - y_south[0], rtol=1e-12, atol=1e-9)
    assert float(grid.crs.split("distortion ")[1].rstrip(")")) == pytest.approx(
        abs(math.cos(math.radians(lat[0])) / math.cos(math.radians(lat0)) - 1), rel=0.06)


def test_a_geographic_grid_too_tall_to_project_is_refused_with_the_fix(tmp_path):
    f = tmp_path / "tall.tif"
    _tif(f, Z, 10.0, 60.0, 1.0, 1.0, CRS.from_epsg(4326))        # 5 degrees of latitude
    with pytest.raises(TerrainError, match=r"in degrees .* reproject it to metres first, "
                                           r"for example gdalwarp -t_srs"):
        read_grid(f)


def test_the_json_records_the_crs_and_units(tmp_path):
    f = tmp_path / "utm.tif"
    axis = np.linspace(-1, 1, 21)
    z = 50 * np.exp(-(axis[None, :] ** 2 + axis[::-1, None] ** 2))
    _tif(f, z, 500000.0, 4000000.0, 100.0, 100.0, UTM_14N)
    run = subprocess.run([sys.executable, "-m", "planner", "plan", "--terrain", str(f),
                          "--start-xy", "500300,3998300", "--goal-xy", "501700,3999700",
                          "--json", "-"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["terrain"] == {"name": "utm", "crs": "EPSG:32614",
                                                 "units": "metre"}


def _largest_by_brute_force(missing: np.ndarray, cells: list[tuple[int, int]]) -> int:
    """The area of the largest rectangle of at least 4 x 4 cells, free of ``missing``, that
    holds every (row, col) of ``cells``, by trying them all (0 when there is none)."""
    bad = np.pad(np.cumsum(np.cumsum(missing, 0), 1), ((1, 0), (1, 0)))
    rows, cols = missing.shape
    best = 0
    for top in range(rows):
        for bottom in range(top + 3, rows):
            for left in range(cols):
                for right in range(left + 3, cols):
                    if all(top <= r <= bottom and left <= c <= right for r, c in cells) and \
                            bad[bottom + 1, right + 1] - bad[top, right + 1] - \
                            bad[bottom + 1, left] + bad[top, left] == 0:
                        best = max(best, (bottom - top + 1) * (right - left + 1))
    return best


def test_the_crop_is_the_largest_nodata_free_rectangle_around_both_points():
    from planner.readers import crop_around
    rng = np.random.default_rng(7)
    x, y = np.arange(11.0), np.arange(9.0)
    found = 0
    for _ in range(60):
        missing = rng.random((9, 11)) < 0.06
        (r0, c0), (r1, c1) = rng.integers(0, (9, 11), size=(2, 2))
        missing[r0, c0] = missing[r1, c1] = False
        best = _largest_by_brute_force(missing, [(r0, c0), (r1, c1)])
        try:
            cols, rows = crop_around(x, y, missing, (x[c0], y[r0]), (x[c1], y[r1]))
        except TerrainError:
            assert best == 0
            continue
        assert not missing[rows, cols].any()
        assert (rows.stop - rows.start) * (cols.stop - cols.start) == best
        found += 1
    assert 20 <= found < 60                  # both outcomes were tried


def test_crop_on_the_command_line(tmp_path):
    axis = np.linspace(0.0, 10.0, 41)
    z = 3 * np.exp(-((axis[None, :] - 5) ** 2 + (axis[:, None] - 5) ** 2) / 8)
    z[:6, :6] = np.nan                                     # a NODATA corner
    f = tmp_path / "corner.npz"
    np.savez(f, x=axis, y=axis, z=z)
    args = [sys.executable, "-m", "planner", "plan", "--terrain", str(f), "--start-xy",
            "2,8", "--goal-xy", "9,3", "--json", "-"]
    refused = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "36 of 1681 cells are NODATA" in refused.stderr
    assert "--crop" in refused.stderr
    run = subprocess.run(args + ["--crop"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["converged"]
