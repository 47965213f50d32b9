"""Plan across the real Jacksboro fault DEM and plot the path on a hillshade and in 3D.

    python benchmarks/demo_jacksboro.py [OUT.png]
"""

import sys

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LightSource

from planner import baselines
from planner.geodesic import plan_geodesic
from planner.output import write_figure
from planner.scenarios import jacksboro, jacksboro_grid

START, GOAL = (4000.0, 5000.0), (26000.0, 27000.0)


def main(out: str = "results/jacksboro.png") -> None:
    grid, terrain = jacksboro_grid(), jacksboro()
    guess = baselines.grid_shortest_path(terrain, START, GOAL, spacing=200)
    result = plan_geodesic(terrain, START, GOAL, guess=(guess.path.x, guess.path.y))
    mesh = baselines.mesh_geodesic(terrain, START, GOAL, spacing=100)
    print(f"geodesic {result.length:.1f} m ({result.message}); mesh geodesic "
          f"{mesh.length:.1f} m; grid graph {guess.length:.1f} m")
    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1)
    shade = LightSource(azdeg=315, altdeg=45).shade(grid.z, cmap=plt.cm.gist_earth,
                                                    vert_exag=2, blend_mode="overlay")
    ax.imshow(shade, origin="lower", extent=(grid.x[0], grid.x[-1], grid.y[0], grid.y[-1]))
    for r, style, label in ((result, "r-", "planner"), (mesh, "c--", "mesh geodesic"),
                            (guess, "y:", "grid graph")):
        ax.plot(r.path.x, r.path.y, style, lw=2, label=f"{label} {r.length:.0f} m")
    ax.plot(*START, "ko")
    ax.plot(*GOAL, "ks")
    ax.set(xlabel="east (m)", ylabel="north (m)", title="Jacksboro fault, hillshade")
    ax.legend(fontsize=8)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    step = 4
    X, Y = np.meshgrid(grid.x[::step], grid.y[::step])
    ax3.plot_surface(X, Y, grid.z[::step, ::step], cmap="gist_earth", alpha=0.7, linewidth=0)
    ax3.plot(result.path.x, result.path.y, result.path.z + 5, "r-", lw=2)
    ax3.set(xlabel="east (m)", ylabel="north (m)", zlabel="elevation (m)")
    fig.tight_layout()
    write_figure(fig, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(*sys.argv[1:])
