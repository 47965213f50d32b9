"""The paper's experiments as named scenarios: terrains and cases.

The paper gives no formulas for its synthetic terrains; the definitions here are the
project's reconstructions (figures 9, 12 to 23). Lengths are in the units of x and y.
Every scenario also exists as a least-squares bicubic B-spline fitted to its samples
(``NAME:bspline``), which runs the paper's terrain pipeline end to end.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .errors import TerrainError
from .terrain import (
    Grid,
    Terrain,
    equirectangular,
    from_function,
    grid_terrain,
    paraboloid,
    projected_crs,
    sample,
    sampled_terrain,
    with_mobility,
)

#: Horseshoe parameters (figures 9 and 17 to 20).
HORSESHOE = dict(H=20.0, R=5.5, w=1.0, sigma=0.5)


def horseshoe(H: float = HORSESHOE["H"], R: float = HORSESHOE["R"], w: float = HORSESHOE["w"],
              sigma: float = HORSESHOE["sigma"], half_width: float = 40.0) -> Terrain:
    """A ring ridge with an opening facing theta = 0:
    z = H exp(-((rho - R)/w)^2) (1 - exp(-(2 - 2 x/rho)/sigma^2)).

    At rho = 0, where the ring factor vanishes, 1 - x/rho is taken as 0, so that the
    function is finite everywhere (a grid through the origin samples no NaN).
    """
    def f(x, y):
        rho2 = x**2 + y**2
        rho = ca.sqrt(rho2)
        one_minus_cos = ca.if_else(rho2 > 0, 1 - x / ca.if_else(rho2 > 0, rho, 1), 0)
        ring = H * ca.exp(-((rho - R) / w) ** 2)
        return ring * (1 - ca.exp(-2 * one_minus_cos / sigma**2))

    return from_function(f, (-half_width, half_width, -half_width, half_width),
                         name="horseshoe")


def _bump(x, y, cx: float, cy: float, radius: float):
    """1 / (1 + (d^2 / rho^2)^4): about 1 inside a disc, falling off sharply outside."""
    d2 = (x - cx) ** 2 + (y - cy) ** 2
    return 1 / (1 + (d2 / radius**2) ** 4)


#: The three intractable discs of figure 21: (centre x, centre y, radius).
FORBIDDEN_DISCS = ((2.5, 12.0, 3.0), (-1.0, 20.0, 3.5), (3.5, 25.0, 3.0))


def forbidden_mobility(x, y):
    """mu = 1 - prod_i (1 - b_i) over the discs: ~1 inside any disc, ~0 far from all."""
    free = 1
    for cx, cy, radius in FORBIDDEN_DISCS:
        free = free * (1 - _bump(x, y, cx, cy, radius))
    return 1 - free


def forbidden(height: float = 100.0, half_width: float = 45.0) -> Terrain:
    """A gentle bowl 0.01 (x^2 + y^2) with the discs absorbed as ``height * mu`` (fig. 21)."""
    bowl = from_function(lambda x, y: 0.01 * (x**2 + y**2),
                         (-half_width, half_width, -half_width, half_width), name="bowl")
    return with_mobility(bowl, forbidden_mobility, height, name="forbidden")


#: Haro and Torres (2006) obstacle sets, as the paper placed them (figs. 22 and 23).
HARO_OBSTACLES = {
    "haro-1": ((25.0, 0.0, 5.0),),
    "haro-2": ((25.0, 9.0, 5.0),),
    "haro-3": ((25.0, 4.5, 5.0), (25.0, -4.5, 5.0)),
}


def haro(case: str, height: float = 50.0) -> Terrain:
    """Flat ground with obstacles z = height / (1 + (d^2/rho^2)^4)."""
    obstacles = HARO_OBSTACLES[case]

    def f(x, y):
        return sum(height * _bump(x, y, cx, cy, r) for cx, cy, r in obstacles)

    return from_function(f, (-5.0, 60.0, -30.0, 30.0), name=case)


def jacksboro_grid() -> Grid:
    """The Jacksboro fault DEM that matplotlib ships, in metres.

    The file holds ``elevation`` (344 rows, 403 columns, metres) with bounds in degrees;
    its quirk is that ``ymin`` holds the northern bound and ``ymax`` the southern one
    (ymin > ymax), and row 0 is the northern edge (as an image). Columns run west to east.
    Cell centres are projected equirectangularly at the bounds' mean latitude
    (:func:`planner.terrain.equirectangular`): x east and y north, in metres from the
    south-west corner of the grid.
    """
    from matplotlib import cbook

    with cbook.get_sample_data("jacksboro_fault_dem.npz") as data:
        z = np.asarray(data["elevation"], float)
        west, east = float(data["xmin"]), float(data["xmax"])
        north, south = max(float(data["ymin"]), float(data["ymax"])), \
            min(float(data["ymin"]), float(data["ymax"]))
        dx, dy = float(data["dx"]), float(data["dy"])
    rows, cols = z.shape
    if not (math.isclose(cols * dx, east - west, rel_tol=1e-3)
            and math.isclose(rows * dy, north - south, rel_tol=1e-3)):
        raise TerrainError("jacksboro: the bounds do not match the grid size")
    x, y, lat0, distortion = equirectangular(
        west + (np.arange(cols) + 0.5) * dx, south + (np.arange(rows) + 0.5) * dy, west,
        south, lat0=0.5 * (north + south))
    return Grid(x, y, z[::-1].copy(),            # rows south to north
                crs=projected_crs("EPSG:4326 (WGS 84)", lat0, distortion), units="metre")


def jacksboro(knot_spacing: int = 8) -> Terrain:
    """The Jacksboro fault DEM as a least-squares bicubic B-spline (x east, y north, m), one
    interior knot every ``knot_spacing`` samples (8: about 600 m, smoothing the 74 m
    roughness that makes local geodesics on the raw samples innumerable)."""
    return grid_terrain(jacksboro_grid(), knot_spacing=knot_spacing, name="jacksboro")


#: The Coast Mountains window of matplotlib's topobathy sample: longitudes (degrees east,
#: 0-360) and latitudes from these on, to the grid's north-east corner.
COAST_MOUNTAINS_FROM = (236.9, 49.3)


def coast_mountains_grid() -> Grid:
    """The Coast Mountains north of Vancouver, from the second real DEM matplotlib ships
    (``topobathy.npz``: topography and bathymetry of the Salish Sea region, ``topo`` in
    metres on a Mercator grid: 2 arcminutes in longitude, latitudes evenly spaced in
    Mercator y, 80 to 77 arcseconds apart), in metres.

    The window east of 236.9 deg E (123.1 W) and north of 49.3 deg N, 33 x 32 samples, is
    land but for two cells at -1 m. The file stores its axes in float32; they are rebuilt
    evenly spaced (longitude, and Mercator y for latitude) between their first and last
    values, then projected equirectangularly at the window's mean latitude
    (:func:`planner.terrain.equirectangular`, scale distortion 7e-3): x east and y north,
    in metres from its south-west cell corner.
    """
    from matplotlib import cbook

    with cbook.get_sample_data("topobathy.npz") as data:
        z = np.asarray(data["topo"], float)
        lon, lat = (np.asarray(data[k], float) for k in ("longitude", "latitude"))
    cols, rows = lon >= COAST_MOUNTAINS_FROM[0], lat >= COAST_MOUNTAINS_FROM[1]
    lon = np.linspace(lon[cols][0], lon[cols][-1], int(cols.sum()))
    mercator = np.log(np.tan(np.pi / 4 + np.radians(lat[rows][[0, -1]]) / 2))
    lat = np.degrees(2 * np.arctan(np.exp(np.linspace(*mercator, int(rows.sum())))) - np.pi / 2)
    west, south = lon[0] - 0.5 * (lon[1] - lon[0]), lat[0] - 0.5 * (lat[1] - lat[0])
    x, y, lat0, distortion = equirectangular(lon, lat, west, south)
    return Grid(x, y, z[np.ix_(rows, cols)],
                crs=projected_crs("EPSG:4326 (WGS 84)", lat0, distortion), units="metre")


def coast_mountains(knot_spacing: int = 2) -> Terrain:
    """The Coast Mountains DEM as a least-squares bicubic B-spline (x east, y north, m), one
    interior knot every ``knot_spacing`` samples (2: about 5 km)."""
    return grid_terrain(coast_mountains_grid(), knot_spacing=knot_spacing,
                        name="coast-mountains")


#: The random DEMs' extent (world units, both axes) and samples per axis.
RANDOM_DEM_SIDE, RANDOM_DEM_SAMPLES = 64.0, 129


def random_dem(seed: int, smoothing: float, relief: float) -> Terrain:
    """A DEM nobody tuned for: a Gaussian random field (numpy's generator from ``seed``) of
    RANDOM_DEM_SAMPLES^2 samples over [0, RANDOM_DEM_SIDE]^2, smoothed by a Gaussian
    filter of ``smoothing`` samples (scipy.ndimage) and scaled by ``relief``, fitted as
    every sampled DEM is (a least-squares bicubic B-spline)."""
    from scipy.ndimage import gaussian_filter
    rng = np.random.default_rng(seed)
    axis = np.linspace(0.0, RANDOM_DEM_SIDE, RANDOM_DEM_SAMPLES)
    field = gaussian_filter(rng.normal(size=(axis.size, axis.size)), smoothing) * relief
    return sampled_terrain(axis, axis, field, name=f"random-dem-{seed}")


@dataclass(frozen=True)
class Case:
    """One planning case: polar start and goal (r, theta in degrees) about the origin."""

    start: tuple[float, float]
    goal: tuple[float, float]
    figure: str = ""

    @property
    def start_rad(self) -> tuple[float, float]:
        return (self.start[0], math.radians(self.start[1]))

    @property
    def goal_rad(self) -> tuple[float, float]:
        return (self.goal[0], math.radians(self.goal[1]))


@dataclass(frozen=True)
class Scenario:
    name: str
    build: Callable[[], Terrain]
    cases: tuple[Case, ...]
    description: str
    extra_cases: tuple[Case, ...] = field(default=())


SCENARIOS: dict[str, Scenario] = {
    "paraboloid": Scenario(
        "paraboloid", paraboloid,
        (Case((1, 0), (21.5, 45), "12"), Case((1, 0), (21.5, 90), "13"),
         Case((1, 180), (21, 180), "14"), Case((5, 45), (25, 270), "16")),
        "z = x^2 + y^2; the cartesian figure 6 case is (0, 0) -> (20, 20)"),
    "horseshoe": Scenario(
        "horseshoe", horseshoe,
        (Case((1, 0), (21.5, 45), "17"), Case((1, 0), (21.5, 90), "18"),
         Case((1, 0), (21.5, 135), "19"), Case((3, 0), (22.5, 315), "20")),
        "ring ridge H=20, R=5.5, w=1 with an opening of sigma=0.5 facing theta = 0",
        tuple(Case((r, 0), (33, 180), "9") for r in range(1, 12))),
    "forbidden": Scenario(
        "forbidden", forbidden,
        (Case((5, 45), (31, 100), "21 (variant)"), Case((5, 45), (31, 180), "21")),
        "bowl 0.01 r^2 plus three intractable discs absorbed with height 100"),
    "jacksboro": Scenario(
        "jacksboro", jacksboro, (),
        "real DEM of the Jacksboro fault (matplotlib sample data), metres; plan with "
        "--start-xy/--goal-xy, for example 4000,5000 to 26000,27000"),
    "coast-mountains": Scenario(
        "coast-mountains", coast_mountains, (),
        "real DEM of the Coast Mountains north of Vancouver (matplotlib sample data), "
        "metres; plan with --start-xy/--goal-xy, for example 10000,10000 to 65000,60000"),
    **{name: Scenario(name, (lambda n=name: haro(n)), (Case((5, 0), (45, 0), "22/23"),),
                      f"flat ground, obstacles {HARO_OBSTACLES[name]} (x, y, radius), "
                      f"height 50")
       for name in HARO_OBSTACLES},
}


def scenario_terrain(spec: str, *, samples: int = 161) -> Terrain:
    """The terrain of ``NAME`` or ``NAME:bspline`` (a least-squares bicubic B-spline fitted
    to ``samples`` x ``samples`` samples over the scenario's domain)."""
    name, _, variant = spec.partition(":")
    if name not in SCENARIOS:
        raise TerrainError(f"unknown scenario {name!r}: expected one of {sorted(SCENARIOS)}")
    terrain = SCENARIOS[name].build()
    if not variant:
        return terrain
    if variant != "bspline":
        raise TerrainError(f"unknown terrain variant {variant!r}: expected NAME:bspline")
    xmin, xmax, ymin, ymax = terrain.domain
    x, y = np.linspace(xmin, xmax, samples), np.linspace(ymin, ymax, samples)
    return sampled_terrain(x, y, sample(terrain, x, y), knot_spacing=1, name=spec)
