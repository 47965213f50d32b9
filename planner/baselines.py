"""Baseline planners the paper compares against, each returning a PlanResult in the world
frame (``formulation`` "world"; ``s`` is the 3D arc length along the path, ``state``,
``costate`` and ``dH_du`` are NaN: these planners have none).

* grid-graph shortest paths on elevation samples, 8- and 16-connected, edge weight the 3D
  chord (scipy.sparse.csgraph Dijkstra), and the coarse-to-fine multi-resolution A* that
  Haro and Torres compared;
* an artificial potential field (Khatib) on the obstacle map elevation > threshold;
* Bug2 on the same obstacle map;
* the exact polyhedral geodesic on a triangulated terrain mesh (potpourri3d's
  EdgeFlipGeodesicSolver, optional extra ``[compare]``), the independent ground truth.
"""

from __future__ import annotations

import heapq
import math
import time

import numpy as np
from scipy.ndimage import distance_transform_edt

from . import lattice
from .errors import OptionError
from .lattice import STENCILS, Grid2D
from .result import PlanPath, PlanResult
from .terrain import Point, Terrain


def _result(method: str, x, y, z, ok: bool, message: str, elapsed: float,
            iterations: int = 0, info: dict | None = None) -> PlanResult:
    x, y, z = (np.asarray(v, float) for v in (x, y, z))
    seg = np.sqrt(np.diff(x) ** 2 + np.diff(y) ** 2 + np.diff(z) ** 2)
    s = np.r_[0.0, np.cumsum(seg)]
    heading = np.r_[np.arctan2(np.diff(y), np.diff(x)), np.nan] if x.size > 1 else np.array([])
    nan = np.full(x.shape, np.nan)
    path = PlanPath(s, nan, x, y, z, nan, heading, nan)
    return PlanResult(method, "world", "baseline", ok, message,
                      length=float(s[-1]) if ok else math.nan, iterations=iterations,
                      solve_time_s=elapsed, path=path, info=info or {})


def grid_shortest_path(terrain: Terrain, start: Point, goal: Point, *, spacing: float,
                       connectivity: int = 16, box=None) -> PlanResult:
    """Dijkstra on the lattice graph of elevation samples; edge weight the 3D chord
    (:func:`planner.lattice.shortest_path`)."""
    t0 = time.perf_counter()
    found = lattice.shortest_path(terrain, start, goal, spacing=spacing,
                                  connectivity=connectivity, box=box)
    if found is None:
        return _result(f"grid-{connectivity}", [start[0]], [start[1]], [np.nan], False,
                       "goal not reachable on the grid", time.perf_counter() - t0)
    return _result(f"grid-{connectivity}", found.x, found.y, found.z, True,
                   f"Dijkstra on {found.nodes} nodes, spacing {spacing:g}",
                   time.perf_counter() - t0, info={"nodes": found.nodes})


def multires_astar(terrain: Terrain, start: Point, goal: Point, *, spacing: float,
                   levels: int = 3, corridor: float = 3.0, connectivity: int = 8) -> PlanResult:
    """Coarse-to-fine A* (after Haro and Torres): A* on a grid 2^(levels-1) times coarser,
    then on each finer grid within ``corridor`` coarse cells of the previous path. The
    heuristic is the planar distance to the goal, a lower bound of the 3D length."""
    t0 = time.perf_counter()
    path_xy = None
    expanded = 0
    for level in range(levels - 1, -1, -1):
        h = spacing * 2**level
        grid = Grid2D.around(terrain, start, goal, h)
        allowed = None
        if path_xy is not None:
            xx, yy = np.meshgrid(grid.x, grid.y)
            d = np.min(np.hypot(xx[..., None] - path_xy[0], yy[..., None] - path_xy[1]),
                       axis=-1)
            allowed = d <= corridor * 2 * h
        nodes, n_expanded = _astar(grid, connectivity, allowed)
        expanded += n_expanded
        if nodes is None:
            return _result("multires-astar", [start[0]], [start[1]], [np.nan], False,
                           f"no path at level {level}", time.perf_counter() - t0, expanded)
        x, y, z = grid.world(np.array(nodes))
        path_xy = (x, y)
    return _result("multires-astar", x, y, z, True,
                   f"A* over {levels} levels, {expanded} expansions", time.perf_counter() - t0,
                   expanded)


def _astar(grid: Grid2D, connectivity: int, allowed: np.ndarray | None):
    ny, nx = grid.z.shape
    steps = [(di * s, dj * s) for di, dj in STENCILS[connectivity] for s in (1, -1)]
    gj, gi = grid.goal
    gx, gy = grid.x[gi], grid.y[gj]
    start = grid.start
    best = {start: 0.0}
    parent = {start: None}
    heap = [(0.0, start)]
    expanded = 0
    while heap:
        _, node = heapq.heappop(heap)
        if node == grid.goal:
            out = [node]
            while parent[out[-1]] is not None:
                out.append(parent[out[-1]])
            return [grid.node(j, i) for j, i in out[::-1]], expanded
        expanded += 1
        j, i = node
        for di, dj in steps:
            j2, i2 = j + dj, i + di
            if not (0 <= j2 < ny and 0 <= i2 < nx) or (allowed is not None and
                                                       not allowed[j2, i2]):
                continue
            w = math.sqrt((grid.x[i2] - grid.x[i]) ** 2 + (grid.y[j2] - grid.y[j]) ** 2
                          + (grid.z[j2, i2] - grid.z[j, i]) ** 2)
            g = best[node] + w
            if g < best.get((j2, i2), math.inf):
                best[(j2, i2)] = g
                parent[(j2, i2)] = node
                heapq.heappush(heap, (g + math.hypot(grid.x[i2] - gx, grid.y[j2] - gy),
                                      (j2, i2)))
    return None, expanded


def potential_field(terrain: Terrain, start: Point, goal: Point, *, threshold: float,
                    spacing: float = 0.25, k_att: float = 1.0, k_rep: float = 100.0,
                    influence: float = 5.0, step: float = 0.1, max_steps: int = 20000,
                    tol: float = 0.25) -> PlanResult:
    """Gradient descent on U = k_att |p - g|^2 / 2 + k_rep (1/d - 1/d0)^2 / 2 (d < d0),
    d the distance to the obstacle map elevation > ``threshold``. Fails, saying so, when it
    stalls in a local minimum before the goal."""
    t0 = time.perf_counter()
    grid = Grid2D.around(terrain, start, goal, spacing)
    blocked = grid.z > threshold
    hx, hy = grid.x[1] - grid.x[0], grid.y[1] - grid.y[0]
    dist = distance_transform_edt(~blocked, sampling=(hy, hx))
    rep = np.where(dist < influence, 0.5 * k_rep * (1 / np.maximum(dist, 1e-3) - 1 / influence)
                   ** 2, 0.0)
    dUy, dUx = np.gradient(rep, hy, hx)
    p = np.array(start, float)
    g = np.array(goal, float)
    xs, ys = [p[0]], [p[1]]
    recent = []
    for k in range(max_steps):
        if np.linalg.norm(p - g) < tol:
            xs.append(g[0])
            ys.append(g[1])
            z = terrain(np.array(xs), np.array(ys))
            return _result("potential-field", xs, ys, z, True, f"reached the goal in {k} steps",
                           time.perf_counter() - t0, k)
        i = int(np.clip(round((p[0] - grid.x[0]) / hx), 0, grid.x.size - 1))
        j = int(np.clip(round((p[1] - grid.y[0]) / hy), 0, grid.y.size - 1))
        force = -k_att * (p - g) - np.array([dUx[j, i], dUy[j, i]])
        norm = np.linalg.norm(force)
        if norm < 1e-9:
            break
        p = p + step * force / norm
        xs.append(p[0])
        ys.append(p[1])
        recent.append(p.copy())
        if len(recent) > 200:
            recent.pop(0)
            if np.linalg.norm(recent[-1] - recent[0]) < 2 * step:
                break
    z = terrain(np.array(xs), np.array(ys))
    return _result("potential-field", xs, ys, z, False,
                   f"stalled in a local minimum at ({p[0]:.3g}, {p[1]:.3g}), "
                   f"{np.linalg.norm(p - g):.3g} from the goal", time.perf_counter() - t0,
                   len(xs))


def bug2(terrain: Terrain, start: Point, goal: Point, *, threshold: float,
         step: float = 0.1, max_steps: int = 50000) -> PlanResult:
    """Bug2: follow the start-goal line (m-line); on hitting an obstacle (elevation >
    ``threshold``) follow its boundary, obstacle on the left, until the m-line is met again
    closer to the goal."""
    t0 = time.perf_counter()
    p, g = np.array(start, float), np.array(goal, float)
    line = g - p
    line_len = float(np.linalg.norm(line))

    def blocked(q: np.ndarray) -> bool:
        return (not bool(terrain.contains(q[0], q[1]))) or float(terrain(q[0], q[1])) > threshold

    def on_mline(q: np.ndarray) -> bool:
        rel = q - np.array(start)
        return abs(line[0] * rel[1] - line[1] * rel[0]) / line_len < step

    xs, ys = [p[0]], [p[1]]
    mode, hit_dist, heading = "line", math.inf, 0.0
    for k in range(max_steps):
        to_goal = g - p
        if np.linalg.norm(to_goal) <= step:
            xs.append(g[0])
            ys.append(g[1])
            return _result("bug2", xs, ys, terrain(np.array(xs), np.array(ys)), True,
                           f"reached the goal in {k} steps", time.perf_counter() - t0, k)
        if mode == "line":
            nxt = p + step * to_goal / np.linalg.norm(to_goal)
            if blocked(nxt):
                mode, hit_dist = "wall", float(np.linalg.norm(to_goal))
                heading = math.atan2(to_goal[1], to_goal[0]) - math.pi / 2   # wall on the left
                continue
        else:
            # From the direction toward the wall (left), turn right to the first free one.
            for turn in np.radians(np.arange(90, -271, -10)):
                a = heading + turn
                nxt = p + step * np.array([math.cos(a), math.sin(a)])
                if not blocked(nxt):
                    heading = a
                    break
            else:
                return _result("bug2", xs, ys, terrain(np.array(xs), np.array(ys)), False,
                               "trapped", time.perf_counter() - t0, k)
            if on_mline(nxt) and np.linalg.norm(g - nxt) < hit_dist - step:
                mode = "line"
        p = nxt
        xs.append(p[0])
        ys.append(p[1])
    return _result("bug2", xs, ys, terrain(np.array(xs), np.array(ys)), False,
                   f"no arrival in {max_steps} steps", time.perf_counter() - t0, max_steps)


def mesh_geodesic(terrain: Terrain, start: Point, goal: Point, *, spacing: float,
                  box=None) -> PlanResult:
    """Exact polyhedral geodesic on the terrain's height-map mesh (vertices on the surface,
    two triangles per cell), start and goal being mesh vertices; potpourri3d's edge-flip
    solver straightens the Dijkstra edge path to the locally shortest path. The mesh
    covers ``box``, by default the box that holds every path shorter than the grid-graph
    path at this spacing (:attr:`planner.lattice.LatticePath.covering_box`): on the
    start-goal box alone, from inside the horseshoe's ring to beyond it, the mesh geodesic
    had been 43.74 where the shortest path is 26.04."""
    try:
        import potpourri3d as pp3d
    except ImportError:
        raise OptionError("the mesh geodesic needs potpourri3d: pip install 'planner[compare]'") \
            from None
    t0 = time.perf_counter()
    if box is None:
        found = lattice.shortest_path(terrain, start, goal, spacing=spacing)
        box = None if found is None else found.covering_box
    grid = Grid2D.around(terrain, start, goal, spacing, box)
    ny, nx = grid.z.shape
    xx, yy = np.meshgrid(grid.x, grid.y)
    V = np.column_stack([xx.ravel(), yy.ravel(), grid.z.ravel()])
    jj, ii = np.mgrid[0:ny - 1, 0:nx - 1]
    a = (jj * nx + ii).ravel()
    b, c, d = a + 1, a + nx, a + nx + 1
    F = np.r_[np.column_stack([a, b, d]), np.column_stack([a, d, c])]
    solver = pp3d.EdgeFlipGeodesicSolver(V, F)
    pts = solver.find_geodesic_path(grid.node(*grid.start), grid.node(*grid.goal))
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    result = _result("mesh-geodesic", pts[:, 0], pts[:, 1], pts[:, 2], True,
                     f"edge-flip geodesic on {V.shape[0]} vertices",
                     time.perf_counter() - t0, info={"vertices": int(V.shape[0]),
                                                     "spacing": spacing})
    result.length = float(seg.sum())
    return result


def richardson(lengths: list[float], spacings: list[float], order: float = 2.0) -> float:
    """Extrapolate the two finest lengths of a sequence converging as h^order."""
    (l1, h1), (l2, h2) = sorted(zip(lengths, spacings, strict=True), key=lambda v: v[1])[:2]
    ratio = (h2 / h1) ** order
    return l1 + (l1 - l2) / (ratio - 1)

