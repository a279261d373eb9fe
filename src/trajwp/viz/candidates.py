"""Figure 3 of the paper: waypoint candidates over a scene, node-centric against trajectory waypoints.

Candidate endpoints are yellow where the agent reaches them by executing their path (the straight line
for a node-centric waypoint, the trajectory for a TWP one) on the navigable space, blue where it does
not; the TWP's trajectories are drawn in green.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from trajwp.geometry.polar import egocentric_to_world
from trajwp.geometry.polyline import densify_polyline
from trajwp.sim.pathfinder import PathFinder
from trajwp.viz.topdown import navigability_image

REACHABLE, UNREACHABLE = "gold", "tab:blue"


def path_is_reachable(pathfinder: PathFinder, points_xz: np.ndarray) -> bool:
    """Whether the polyline (k, 2) world [x, z], densified to half a cell, stays on the navigable space."""
    dense = np.array(densify_polyline(points_xz, pathfinder.cell_size / 2))
    return bool(pathfinder.navigable_xz(dense).all())


def draw_candidates(
    pathfinder: PathFinder,
    poses: Sequence[np.ndarray],
    panels: dict[str, Sequence[Sequence[np.ndarray]]],
    title: str = "",
):
    """One panel per predictor over the scene's map.

    Args:
        poses: per source, its world pose [x, y, z, heading].
        panels: predictor name -> per source, its candidates' egocentric paths ((k, 2) each, from the
            first point after the source to the waypoint).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x0, x1, z0, z1 = pathfinder.extent
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 6.5 * (z1 - z0) / (x1 - x0) + 1.0), dpi=110)
    axes = np.atleast_1d(axes)
    image = navigability_image(pathfinder)
    for ax, (name, per_source) in zip(axes, panels.items(), strict=True):
        ax.imshow(image, extent=(x0, x1, z1, z0), origin="upper", interpolation="nearest")
        reached = total = 0
        for pose, paths in zip(poses, per_source, strict=True):
            origin = np.asarray(pose[[0, 2]], dtype=np.float64)
            ax.plot(*origin, "k.", markersize=5)
            for path in paths:
                world = np.vstack([origin, egocentric_to_world(np.asarray(path), origin, float(pose[3]))])
                ok = path_is_reachable(pathfinder, world)
                reached, total = reached + ok, total + 1
                straight = len(path) and np.allclose(np.diff(np.diff(world, axis=0), axis=0), 0, atol=1e-6)
                ax.plot(world[:, 0], world[:, 1], "-", color="0.6" if straight else "tab:green", lw=0.9)
                ax.plot(
                    *world[-1],
                    "o",
                    color=REACHABLE if ok else UNREACHABLE,
                    markersize=5,
                    markeredgecolor="k",
                    markeredgewidth=0.4,
                )
        ax.set_title(f"{name}: {reached}/{total} reachable ({100.0 * reached / max(1, total):.1f}%)", fontsize=9)
        ax.set_xlim(x0, x1)
        ax.set_ylim(z1, z0)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
