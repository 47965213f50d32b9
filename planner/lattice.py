"""The grid-graph shortest path on elevation samples, and the globally informed start it
gives every solver.

A lattice of terrain samples with the start and goal on nodes, 16-connected (8 also), edge
weight the 3D chord, solved by Dijkstra (scipy.sparse.csgraph): about 0.1 s, and never
caught by a local optimum. Mapped into a chart, it tells the solvers which way round the
obstacles the shortest path goes (its turn, its initial slope, its whole shape as a
collocation guess), and whether the chart can represent it at all: a lattice path whose
independent variable reverses by more than a few lattice steps means the shortest path is
not monotone in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline, make_lsq_spline
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from .errors import OptionError
from .problem import Problem
from .terrain import Point, Terrain, sample

#: Lattice spacing of the informed start: the start-goal distance over this.
INFORMED_RESOLUTION = 100
#: Lattice nodes per interval of the least-squares spline that smooths the lattice path.
SMOOTHING_NODES = 4
#: Significant digits (decimals for the path) kept of the informed start.
START_DECIMALS = 9
#: A lattice path reverses the chart's independent variable when it falls back by more
#: than this many lattice spacings (single steps of the stencil zigzag by less).
REVERSAL_STEPS = 3

#: The lattice's other routes (:func:`other_routes`): at most ROUTE_EXCESS longer than its
#: shortest path (the 16-stencil misjudges a straight route by up to 1 / cos(13.3 deg) - 1
#: = 2.8e-2, half the angle between its neighbouring directions), their plateau at least
#: ROUTE_PLATEAU of its length, each at least ROUTE_SEPARATION of the start-goal distance
#: away from the shortest path and from the others somewhere, and at most MAX_ROUTES.
ROUTE_EXCESS = 3e-2
ROUTE_PLATEAU = 0.25
ROUTE_SEPARATION = 0.05
MAX_ROUTES = 3

STENCILS = {
    8: [(1, 0), (0, 1), (1, 1), (1, -1)],
    16: [(1, 0), (0, 1), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1)],
}


Box = tuple[float, float, float, float]


def default_box(start: Point, goal: Point, spacing: float) -> Box:
    """The start-goal box widened by half its larger side (at least two spacings)."""
    pad = 0.5 * max(abs(goal[0] - start[0]), abs(goal[1] - start[1]), 4 * spacing)
    return (float(min(start[0], goal[0]) - pad), float(max(start[0], goal[0]) + pad),
            float(min(start[1], goal[1]) - pad), float(max(start[1], goal[1]) + pad))


def within(domain: Box, box: Box) -> Box:
    """``box`` cut to ``domain``."""
    return (float(max(box[0], domain[0])), float(min(box[1], domain[1])),
            float(max(box[2], domain[2])), float(min(box[3], domain[3])))


def ellipse_box(start: Point, goal: Point, length: float) -> Box:
    """The bounding box of the ellipse of the points p with |p - start| + |p - goal| <=
    ``length``: it holds every path between the points whose plane length is at most
    ``length``."""
    centre = ((start[0] + goal[0]) / 2, (start[1] + goal[1]) / 2)
    focal = math.dist(start, goal) / 2
    a = max(length / 2, focal)
    b = math.sqrt(max(a * a - focal * focal, 0.0))
    ux, uy = ((goal[0] - start[0]) / (2 * focal), (goal[1] - start[1]) / (2 * focal)) \
        if focal > 0 else (1.0, 0.0)
    hx, hy = math.hypot(a * ux, b * uy), math.hypot(a * uy, b * ux)
    return (float(centre[0] - hx), float(centre[0] + hx), float(centre[1] - hy),
            float(centre[1] + hy))


@dataclass(frozen=True)
class Grid2D:
    """A lattice of world points with the start and goal on nodes, inside a box."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray            # (ny, nx)
    start: tuple[int, int]   # (j, i)
    goal: tuple[int, int]

    @classmethod
    def around(cls, terrain: Terrain, start: Point, goal: Point, spacing: float,
               box: tuple[float, float, float, float] | None = None) -> Grid2D:
        """Nodes every ~``spacing`` over ``box`` (default: the start-goal box widened by half
        its size, inside the domain), spaced so that start and goal are nodes exactly."""
        if not spacing > 0:
            raise OptionError(f"grid spacing must be positive, got {spacing}")
        for point, what in ((start, "start"), (goal, "goal")):
            terrain.require_inside(*point, what)
        box = within(terrain.domain, default_box(start, goal, spacing) if box is None else box)
        axes, index = [], []
        for a, b, lo, hi in ((start[0], goal[0], box[0], box[1]),
                             (start[1], goal[1], box[2], box[3])):
            n = round(abs(b - a) / spacing)
            h = abs(b - a) / n if n >= 1 else spacing    # nearly equal: one shared node
            # At least 0: an end point on the domain's edge (to its edge tolerance) may lie
            # a rounding outside the box, and must stay a node.
            k_lo = max(0, math.floor((min(a, b) - lo) / h + 1e-9))
            k_hi = max(0, math.floor((hi - max(a, b)) / h + 1e-9))
            axis = min(a, b) + h * np.arange(-k_lo, n + k_hi + 1)
            axes.append(axis)
            index.append((int(np.argmin(np.abs(axis - a))), int(np.argmin(np.abs(axis - b)))))
        z = sample(terrain, *axes)
        return cls(axes[0], axes[1], z, (index[1][0], index[0][0]), (index[1][1], index[0][1]))

    def node(self, j: int, i: int) -> int:
        return j * self.x.size + i

    def world(self, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        j, i = np.divmod(nodes, self.x.size)
        return self.x[i], self.y[j], self.z[j, i]


def graph(grid: Grid2D, connectivity: int, blocked: np.ndarray | None = None):
    """The lattice's edges (each once, weight the 3D chord) as a CSR matrix; edges touching
    a ``blocked`` node are left out. Each stencil offset pairs two rectangular blocks of
    the lattice (slices, not index masks: half the time)."""
    if connectivity not in STENCILS:
        raise OptionError(f"connectivity must be 8 or 16, got {connectivity}")
    ny, nx = grid.z.shape
    index = np.arange(nx * ny).reshape(ny, nx)
    rows, cols, weights = [], [], []
    for di, dj in STENCILS[connectivity]:
        # (j, i) -> (j + dj, i + di) for every pair inside the lattice (di >= 0).
        ja, jb = slice(max(0, -dj), ny - max(0, dj)), slice(max(0, dj), ny - max(0, -dj))
        ia, ib = slice(0, nx - di), slice(di, nx)
        dx = (grid.x[ib] - grid.x[ia])[None, :]
        dy = (grid.y[jb] - grid.y[ja])[:, None]
        w = np.sqrt(dx**2 + dy**2 + (grid.z[jb, ib] - grid.z[ja, ia]) ** 2)
        a, b = index[ja, ia], index[jb, ib]
        if blocked is not None:
            keep = ~(blocked[ja, ia] | blocked[jb, ib])
            a, b, w = a[keep], b[keep], w[keep]
        rows.append(a.ravel())
        cols.append(b.ravel())
        weights.append(w.ravel())
    r, c, w = (np.concatenate(v) for v in (rows, cols, weights))
    n = nx * ny
    return coo_matrix((w, (r, c)), shape=(n, n)).tocsr()


@dataclass(frozen=True)
class LatticeRoute:
    """Another route of the lattice between the points (:func:`other_routes`): its nodes in
    the world from the start to the goal, the length of its chords, and its plateau's
    share of that length."""

    x: np.ndarray
    y: np.ndarray
    length: float
    plateau: float


@dataclass(frozen=True)
class LatticePath:
    """A shortest path on the lattice: world points, the 3D length of its chords, the
    lattice size, and ``surface_length``: the length of the path on the surface that runs
    straight in the plane between the nodes (z = f along it), a real path and so an upper
    bound of the shortest one, where the chords' length is not (chords cut under a convex
    surface)."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    length: float
    nodes: int
    spacing: float
    surface_length: float
    #: A box (xmin, xmax, ymin, ymax) that holds every path no longer than this one
    #: (:func:`covering_box`).
    covering_box: Box
    #: The lattice's other routes between the points (:func:`other_routes`), where asked
    #: for.
    routes: tuple[LatticeRoute, ...] = ()

    @property
    def tunnelling(self) -> float:
        """How far (relative) its chords fall short of its surface length: on a lattice
        that resolves the terrain a few 1e-3 at most (2.5e-3 on Jacksboro, 2.2e-3 on the
        horseshoe DEM), more where the path crosses features narrower than the spacing
        between nodes, which the chords cut under and Dijkstra takes for cheap."""
        return self.surface_length / self.length - 1 if self.length > 0 else 0.0

    @property
    def real_length(self) -> float | None:
        """Its surface length where that is the length of a real path on the surface, None
        where it falls short of its chords by more than SURFACE_SHORTFALL: no curve between
        two points is shorter than their chord, so the terrain jumps between the nodes where
        its derivatives do not see it (across a step made by ``if_else`` 50 high, 19.8 on
        the surface)."""
        return None if self.surface_length < self.length * (1 - SURFACE_SHORTFALL) else \
            self.surface_length

    def smoothed(self) -> tuple[np.ndarray, np.ndarray]:
        """The path's (x, y) as their least-squares cubic spline in the plane's arc length
        (:func:`smoothing_spline`), sampled 8 times per node, its ends the start and goal;
        the nodes themselves when they are too few for a cubic. A direct solver started on
        the lattice's corners starts far from consistent: the geodesic's NLP from them had
        crossed the horseshoe's ring ridge (66 iterations to a 66.9 path where the
        lattice's is 40.38), and from the spline it takes 22 to the geodesic."""
        arc = np.r_[0, np.cumsum(np.hypot(np.diff(self.x), np.diff(self.y)))]
        keep = np.r_[True, np.diff(arc) > 0]       # an end point on its lattice node
        if np.count_nonzero(keep) < 4:
            return self.x, self.y
        t = np.linspace(0, arc[-1], 8 * self.x.size)
        xy = smoothing_spline(arc[keep], np.column_stack([self.x, self.y])[keep],
                              pin_ends=True)(t)
        xy[[0, -1]] = (self.x[0], self.y[0]), (self.x[-1], self.y[-1])
        return xy[:, 0], xy[:, 1]

#: How far a lattice path's surface length may fall short of its chords, relative, from its
#: Gauss rules' error, and still be a real path's length (:attr:`LatticePath.real_length`).
SURFACE_SHORTFALL = 1e-6
#: The Gauss rule of :func:`_surface_length` on each piece of a segment.
_SURFACE_GAUSS = np.polynomial.legendre.leggauss(8)


def _surface_length(terrain: Terrain, x: np.ndarray, y: np.ndarray) -> float:
    """:attr:`LatticePath.surface_length` of the nodes (x, y). Each segment is split into
    pieces no longer than the terrain's feature length, each with an 8-point Gauss rule:
    one rule per segment had missed most of a ridge narrower than the lattice spacing,
    and the bound had fallen below the shortest path (0.28 % on a ridge of width 0.02,
    lattice spacing 0.41)."""
    gauss, weights = _SURFACE_GAUSS
    dx, dy = np.diff(x), np.diff(y)
    feature = terrain.feature_length
    longest = float(np.max(np.hypot(dx, dy), initial=0.0))
    pieces = 1 if feature is None else max(1, math.ceil(longest / feature))
    t = ((np.arange(pieces)[:, None] + (gauss[None, :] + 1) / 2) / pieces).ravel()
    px = x[:-1, None] + dx[:, None] * t[None, :]
    py = y[:-1, None] + dy[:, None] * t[None, :]
    grad = terrain.gradient(px, py)
    dz = grad[..., 0] * dx[:, None] + grad[..., 1] * dy[:, None]
    speed = np.sqrt(dx[:, None] ** 2 + dy[:, None] ** 2 + dz**2)
    return float(np.sum(speed * np.tile(weights, pieces)[None, :]) / (2 * pieces))


#: The weight of the end nodes in a smoothing spline that passes through them.
PINNED_WEIGHT = 1e6


def smoothing_spline(t: np.ndarray, values: np.ndarray, pin_ends: bool = False) -> BSpline:
    """The least-squares cubic spline of ``values`` (along the first axis) at the increasing
    ``t`` of a lattice path's nodes, a knot every SMOOTHING_NODES nodes: the path without
    its stencil's zigzag; ``pin_ends``: through the first and last nodes (to 1e-6 of their
    residual, PINNED_WEIGHT), so that the ends need no correction that kinks it."""
    inner = t[SMOOTHING_NODES:-SMOOTHING_NODES:SMOOTHING_NODES]
    weights = np.ones(t.size)
    if pin_ends:
        weights[[0, -1]] = PINNED_WEIGHT
    return make_lsq_spline(t, values, np.r_[[t[0]] * 4, inner, [t[-1]] * 4], k=3,
                           w=weights)


def shortest_path(terrain: Terrain, start: Point, goal: Point, *, spacing: float,
                  connectivity: int = 16, box: Box | None = None,
                  routes: bool = False) -> LatticePath | None:
    """Dijkstra on the lattice graph of elevation samples (edge weight the 3D chord); None
    when the goal cannot be reached. The path's end points are the start and the goal
    themselves: where the two are nearer than half a spacing along an axis they share one
    lattice line (:meth:`Grid2D.around`), and the lattice's own end node is up to half a
    spacing from the goal (a path 8e-5 shorter than the straight line between the points
    had been taken for evidence of a shorter path).

    Without a ``box`` the lattice covers every path that could be shorter than its own. A
    path no longer than L on the surface, between ends whose elevations differ by dz, is
    no longer than sqrt(L^2 - dz^2) in the plane (Minkowski's inequality), and so lies in
    the ellipse of that plane length about the ends (:func:`ellipse_box`). Where the
    default box (:func:`default_box`, within the domain) does not hold that ellipse for
    the path's surface length (:func:`covering_box`), the path is found again on the
    ellipse's box, at a spacing widened so that it has at most MAX_LATTICE_NODES nodes.
    From inside the horseshoe's ring to beyond it, the default box had cut off the way
    round through the ring's opening: its path 43.9 long where the shortest is 26.04, and
    the default planner and the geodesic formulation had both certified an extremal of
    43.75. ``routes``: with the lattice's other routes (:func:`other_routes`)."""
    found = _dijkstra_path(terrain, start, goal, spacing, connectivity, box, routes)
    if box is not None or found is None:
        return found
    needed = found.covering_box
    if needed == within(terrain.domain, default_box(start, goal, spacing)):
        return found
    area = (needed[1] - needed[0]) * (needed[3] - needed[2])
    wider = max(spacing, math.sqrt(area / MAX_LATTICE_NODES))
    return _dijkstra_path(terrain, start, goal, wider, connectivity, needed, routes) or found


def covering_box(terrain: Terrain, start: Point, goal: Point, spacing: float, length: float,
                 climb: float) -> Box:
    """The default box (:func:`default_box`) where it holds every path between the points
    no longer than ``length`` on the surface, whose ends differ in elevation by ``climb``,
    else the box of the ellipse that does (:func:`ellipse_box`, of plane length
    sqrt(length^2 - climb^2)); within the domain."""
    held = within(terrain.domain, default_box(start, goal, spacing))
    plane = math.sqrt(max(length**2 - climb**2, 0.0))
    needed = within(terrain.domain, ellipse_box(start, goal, plane))
    inside = needed[0] >= held[0] and needed[1] <= held[1] and needed[2] >= held[2] and \
        needed[3] <= held[3]
    return held if inside else needed


def _dijkstra_path(terrain: Terrain, start: Point, goal: Point, spacing: float,
                   connectivity: int, box: Box | None, routes: bool = False
                   ) -> LatticePath | None:
    """:func:`shortest_path` on the lattice over ``box`` (the default box when None); with
    ``routes``, its :func:`other_routes`."""
    grid = Grid2D.around(terrain, start, goal, spacing, box)
    src, dst = grid.node(*grid.start), grid.node(*grid.goal)
    edges = graph(grid, connectivity)
    dist, pred = dijkstra(edges, directed=False, indices=src, return_predecessors=True)
    if not np.isfinite(dist[dst]):
        return None
    nodes = _tree_path(pred, dst, src)[::-1]
    others = other_routes(grid, edges, dist, pred, nodes, (start, goal)) if routes else ()
    x, y, z = grid.world(nodes)
    (x[0], y[0]), (x[-1], y[-1]) = start, goal
    z[[0, -1]] = terrain(x[[0, -1]], y[[0, -1]])
    chords = float(np.sum(np.sqrt(np.diff(x) ** 2 + np.diff(y) ** 2 + np.diff(z) ** 2)))
    surface_length = _surface_length(terrain, x, y)
    return LatticePath(x, y, z, chords, int(grid.z.size), spacing, surface_length,
                       covering_box(terrain, start, goal, spacing, surface_length,
                                    float(z[-1] - z[0])), others)


def _tree_path(pred: np.ndarray, node: int, root: int) -> np.ndarray:
    """The nodes from ``node`` up a shortest-path tree (its predecessors) to its root."""
    nodes = [node]
    while nodes[-1] != root:
        nodes.append(pred[nodes[-1]])
    return np.array(nodes)


def other_routes(grid: Grid2D, edges: csr_matrix, dist: np.ndarray, pred: np.ndarray,
                 shortest: np.ndarray, ends: tuple[Point, Point]) -> tuple[LatticeRoute, ...]:
    """The lattice's other routes between its start and goal, by their plateaus (Camvit's
    choice routing; Abraham, Delling, Goldberg and Werneck, "Alternative routes in road
    networks", 2013): an edge in both the start's shortest-path tree (``dist``, ``pred``
    of the graph ``edges``) and the goal's lies on the shortest path through it,
    s -> u -> v -> g, and a chain of such edges, its plateau, is a stretch along which
    that route is a shortest path itself: a route that is locally shortest, not a detour.
    Every node of a plateau has the same d_s + d_g, the route's length. ``shortest``:
    the shortest path's nodes; ``ends``: the start and goal, the routes' first and last
    points.

    The routes are those no more than ROUTE_EXCESS longer than the shortest path, with a
    plateau of at least ROUTE_PLATEAU of its length, each somewhere at least
    ROUTE_SEPARATION of the start-goal distance from the shortest path and from every
    route taken before it, the shortest first, at most MAX_ROUTES. The lattice's chords
    misjudge a route by up to the stencil's angular error, and where two routes' smooth
    optima differ by less the lattice may prefer the longer: between two hills beside the
    line between the points its shortest path leads to an extremal 1.1e-2 longer than
    the route round one of them, whose lattice path is 5e-4 longer.

    The goal's tree is grown only over the nodes v with d_s(v) + |v - g| (the distance
    in space, at most d_g(v)) within ROUTE_EXCESS of the shortest path's length: a tenth
    to a quarter of the lattice on the comparison cases, a quarter of the time of the
    whole (on the paraboloid, whose climb dwarfs any detour, four fifths). It holds every node
    of every route that short, with its d_g exact: each node u of the shortest path from
    such a v to the goal has d_s(u) + d_g(u) <= d_s(v) + d_g(v)."""
    src, dst = int(shortest[0]), int(shortest[-1])
    shortest_length = dist[dst]
    longest = shortest_length * (1 + ROUTE_EXCESS)
    px, py, pz = grid.world(np.arange(dist.size))
    kept = np.nonzero(dist + np.sqrt((px - px[dst]) ** 2 + (py - py[dst]) ** 2
                                     + (pz - pz[dst]) ** 2) <= longest)[0]
    to_goal, goal_pred = dijkstra(edges[kept][:, kept], directed=False,
                                  indices=int(np.searchsorted(kept, dst)),
                                  return_predecessors=True)
    dg = np.full(dist.size, np.inf)
    dg[kept] = to_goal
    toward_goal = np.full(dist.size, -9999)
    toward_goal[kept] = np.where(goal_pred >= 0, kept[np.maximum(goal_pred, 0)], -9999)
    child = kept[pred[kept] >= 0]
    child = child[toward_goal[pred[child]] == child]
    through = dist[child] + dg[child]
    near = (through <= longest) & (through > shortest_length * (1 + 1e-9))
    child, through = child[near], through[near]
    if child.size == 0:
        return ()
    # A plateau's nodes share their route's length (to rounding).
    lengths, plateau = np.unique(np.round(through / shortest_length, 10),
                                 return_inverse=True)
    lengths *= shortest_length
    begin = np.full(lengths.size, np.inf)
    end = np.zeros(lengths.size)
    np.minimum.at(begin, plateau, dist[pred[child]])
    np.maximum.at(end, plateau, dist[child])
    extent = (end - begin) / shortest_length
    separation = ROUTE_SEPARATION * math.dist(*ends)
    taken = [cKDTree(np.column_stack(grid.world(shortest)[:2]))]
    # A route is at least as far from the shortest path as its plateau's nodes.
    away = np.zeros(lengths.size)
    np.maximum.at(away, plateau, taken[0].query(np.column_stack(grid.world(child)[:2]))[0])
    first = np.unique(plateau, return_index=True)[1]        # each plateau's first node
    found = []
    for k in np.nonzero((extent >= ROUTE_PLATEAU) & (away >= separation))[0]:   # shortest first
        via = int(child[first[k]])
        nodes = np.r_[_tree_path(pred, via, src)[::-1], _tree_path(toward_goal, via, dst)[1:]]
        x, y, _ = grid.world(nodes)
        (x[0], y[0]), (x[-1], y[-1]) = ends
        points = np.column_stack([x, y])
        if all(np.max(other.query(points)[0]) >= separation for other in taken[1:]):
            taken.append(cKDTree(points))
            found.append(LatticeRoute(x, y, float(through[first[k]]), float(extent[k])))
            if len(found) == MAX_ROUTES:
                break
    return tuple(found)


#: A lattice path that tunnels more than this (:attr:`LatticePath.tunnelling`) is solved
#: again on a finer lattice: four times the 2.5e-3 seen on lattices that resolve their
#: terrain.
LATTICE_TUNNELLING = 1e-2
#: The most nodes a lattice refined against tunnelling may have (about 1 s of Dijkstra).
MAX_LATTICE_NODES = 2**19


def resolving_path(terrain: Terrain, start: Point, goal: Point, *,
                   spacing: float, routes: bool = False) -> LatticePath | None:
    """:func:`shortest_path` at ``spacing``, then on lattices of half the spacing while its
    path tunnels more than LATTICE_TUNNELLING, each halving at least halves the tunnelling
    and the finer lattice has at most MAX_LATTICE_NODES nodes; the last path that did.
    A lattice that cuts under narrow ridges leads every solver started from it astray:
    over two crossing ridges 0.15 wide, at spacing 0.18, its path tunnelled by 6.9e-2 (its
    real length 21.17 where the shortest path's is 19.75), and the geodesic from it ended
    on a certified extremal of 20.67. At spacing 0.092 it tunnels by 1.7e-2, at 0.046
    (318 000 nodes, 0.3 s for the three lattices) by 2.3e-4, and the geodesic from that
    path is the shortest path, in 0.5 s where it had taken 4 s. A ridge narrower than any
    lattice within reach (0.06 or 0.02 wide across a 40-long path: 8.6e-2 at spacing 0.41
    and 0.21 alike) costs one finer lattice. ``routes``: with the lattice's other routes
    (:func:`other_routes`)."""
    found = shortest_path(terrain, start, goal, spacing=spacing, routes=routes)
    while found is not None and found.tunnelling > LATTICE_TUNNELLING and \
            4 * found.nodes <= MAX_LATTICE_NODES:
        finer = shortest_path(terrain, start, goal, spacing=found.spacing / 2, routes=routes)
        if finer is None or finer.tunnelling > found.tunnelling / 2:
            break
        found = finer
    return found


@dataclass(frozen=True)
class InformedStart:
    """The grid-graph shortest path between a problem's points, in its chart.

    ``s`` and ``q`` are a least-squares cubic spline of the lattice path's q(s) (a knot
    every SMOOTHING_NODES nodes) in increasing s
    (None when the path reverses s or the lattice has no path); ``slope`` its dq/ds at the
    first point; ``turn`` its change of q; ``reversal`` '' or where s reverses; ``length``
    the lattice path's length on the surface, a real path's and so an upper bound of the
    shortest path's (:attr:`LatticePath.real_length`; None where it is not one).
    """

    lattice: LatticePath | None
    length: float | None = None
    s: np.ndarray | None = None
    q: np.ndarray | None = None
    slope: float = math.nan
    turn: float = math.nan
    reversal: str = ""

    @property
    def usable(self) -> bool:
        return self.s is not None

    def shorter_than(self, length: float, tolerance: float) -> bool:
        """Whether the grid-graph path is shorter than ``length`` by more than the relative
        ``tolerance``: False where its length is no real path's."""
        return self.length is not None and length > self.length * (1 + tolerance)


def informed_start(problem: Problem, resolution: int = INFORMED_RESOLUTION) -> InformedStart:
    """The grid-graph path between the problem's points at 1/``resolution`` of their
    distance (finer where that one tunnels: :func:`resolving_path`), mapped to the chart
    and smoothed (:func:`in_chart`), with the lattice's other routes
    (:func:`other_routes`)."""
    chart = problem.chart
    first, last = (tuple(float(v) for v in chart.to_world(*p)) for p in problem.forward)
    found = resolving_path(problem.formulation.terrain, first, last,
                           spacing=math.dist(first, last) / resolution, routes=True)
    if found is None:
        return InformedStart(None, reversal="the grid graph finds no path")
    return in_chart(problem, found.x, found.y, found.spacing, found, found.real_length)


def in_chart(problem: Problem, x: np.ndarray, y: np.ndarray, spacing: float,
             lattice: LatticePath | None = None, length: float | None = None
             ) -> InformedStart:
    """A lattice route (x, y), from the problem's first point in increasing s to its last,
    in the chart: its q(s) as a least-squares cubic spline (a knot every SMOOTHING_NODES
    nodes) sampled on 201 points, or why not (``reversal``: where s falls back by more
    than REVERSAL_STEPS lattice ``spacing``s, the route is not s-monotone)."""
    chart = problem.chart
    (s0, q0), (s1, q1) = problem.forward
    s, q = chart.to_chart(x, y)
    if chart.period:
        q = np.unwrap(q)
        q = q - q[0] + q0
    s[0], s[-1] = s0, s1
    fallback = np.maximum.accumulate(s) - s
    k = int(np.argmax(fallback))
    if fallback[k] > REVERSAL_STEPS * spacing:
        top = int(np.argmax(s[: k + 1]))
        return InformedStart(lattice, length, reversal=(
            f"the grid-graph shortest path reverses {chart.s_label}: it falls from "
            f"{s[top]:.6g} back to {s[k]:.6g} near (x, y) = ({x[k]:.6g}, "
            f"{y[k]:.6g}), so the shortest path is not {chart.s_label}-monotone: the "
            f"{chart.s_label}-monotone restriction binds"))
    s = np.maximum.accumulate(s)
    keep = np.r_[True, np.diff(s) > 1e-9 * max(1.0, abs(s1))]
    s, q = s[keep], q[keep]
    if s.size < 5:
        return InformedStart(lattice, length, reversal="the grid-graph path has too few points")
    spline = smoothing_spline(s, q)
    grid_s = np.linspace(s0, s1, 201)
    # Rounded so that the start, and so the solvers' results to the last digit, do not
    # depend on the summation order of the fit (BLAS threads differ between processes).
    smooth = np.round(spline(grid_s), START_DECIMALS)
    smooth[0], smooth[-1] = q0, q[-1]
    slope = float(f"{float(spline.derivative()(s0)):.{START_DECIMALS}g}")
    return InformedStart(lattice, length, grid_s, smooth, slope, float(q[-1] - q0))
