"""Top-down maps of a scene: navigable space, objects coloured by category, room names, paths.

Seen from above with +x to the right and +z down (the Habitat top-down map's orientation).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from trajwp.atomic import ensure_output_file
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.render import Panorama
from trajwp.sim.scene import Scene

SKIPPED_CATEGORIES = {"floor", "ceiling", "wall", "unknown"}


def navigability_image(pathfinder: PathFinder) -> np.ndarray:
    """(rows, cols, 3) float RGB of the grid: white off the floor, grey floor, pale navigable space,
    dark obstacles; show with ``extent=(x0, x1, z1, z0), origin="upper"``."""
    image = np.full((*pathfinder.shape, 3), 1.0)
    image[pathfinder.floor] = (0.86, 0.86, 0.86)
    image[pathfinder.navigable] = (0.97, 0.99, 0.95)
    image[pathfinder.occupied] = (0.35, 0.35, 0.38)
    return image


def object_outline(scene: Scene, object_id: int) -> np.ndarray:
    """(K, 2) floor-plane (x, z) convex hull of one object's vertices: a yawed box stays a rotated
    rectangle, a round table a polygon (the bounding box where the hull is degenerate)."""
    from scipy.spatial import ConvexHull, QhullError

    xz = scene.vertices[np.unique(scene.faces[scene.face_object == object_id])][:, [0, 2]].astype(np.float64)
    try:
        return xz[ConvexHull(xz).vertices]
    except (QhullError, ValueError):
        lo, hi = xz.min(axis=0), xz.max(axis=0)
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def draw_topdown(
    scene: Scene,
    pathfinder: PathFinder,
    paths: dict[str, np.ndarray] | None = None,
    start: np.ndarray | None = None,
    goal: np.ndarray | None = None,
    goal_radius: float | None = None,
    title: str | None = None,
    heights: tuple[float, float] | None = None,
):
    """A matplotlib figure of the map; ``paths`` maps a legend label to an (N, 3) polyline.

    Args:
        heights: (low, high) walking heights of one storey of a layered space (its
            :meth:`~trajwp.sim.layered_pathfinder.LayeredPathFinder.storey_band`): only that storey's
            navigable space, objects and rooms are drawn.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    if heights is not None:
        pathfinder = pathfinder.on_storey(heights)
    image = navigability_image(pathfinder)
    x0, x1, z0, z1 = pathfinder.extent
    width, depth = x1 - x0, z1 - z0
    fig, ax = plt.subplots(figsize=(min(12.0, 2.0 + 0.6 * width), min(10.0, 1.5 + 0.6 * depth)), dpi=110)
    ax.imshow(image, extent=(x0, x1, z1, z0), origin="upper", interpolation="nearest")
    seen: set[str] = set()
    rooms = {room.id: room for room in scene.rooms}
    for obj in scene.objects.values():
        if obj.category in SKIPPED_CATEGORIES:
            continue
        if heights is not None and not heights[0] <= (rooms[obj.room].floor if obj.room in rooms else 0.0) < heights[1]:
            continue
        label = obj.category if obj.category not in seen else None
        seen.add(obj.category)
        ax.add_patch(
            Polygon(
                object_outline(scene, obj.id),
                closed=True,
                facecolor=np.array(obj.rgb) / 255.0,
                edgecolor="black",
                linewidth=0.5,
                alpha=0.85,
                label=label,
            )
        )
    for room in scene.rooms:
        if heights is not None and not heights[0] <= room.floor < heights[1]:
            continue
        cx, cz = room.center
        ax.text(
            cx,
            cz,
            room.type,
            ha="center",
            va="center",
            fontsize=8,
            color="black",
            alpha=0.8,
            bbox={"facecolor": "white", "alpha": 0.6, "edgecolor": "none", "pad": 1},
        )
    for (label, path), colour in zip(
        (paths or {}).items(), ("tab:blue", "tab:red", "tab:green", "tab:orange"), strict=False
    ):
        path = np.asarray(path)
        if len(path):
            ax.plot(path[:, 0], path[:, 2], "-", color=colour, linewidth=2, label=label)
    if goal is not None:
        if goal_radius:
            ax.add_patch(Circle((goal[0], goal[2]), goal_radius, fill=False, linestyle="--", color="tab:red"))
        ax.plot(
            goal[0],
            goal[2],
            marker="*",
            markersize=14,
            color="tab:red",
            markeredgecolor="black",
            linestyle="none",
            label="goal",
        )
    if start is not None:
        ax.plot(
            start[0],
            start[2],
            marker="o",
            markersize=9,
            color="tab:green",
            markeredgecolor="black",
            linestyle="none",
            label="start",
        )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_xlim(x0, x1)
    ax.set_ylim(z1, z0)
    ax.set_aspect("equal")
    if title:
        ax.set_title(title, fontsize=9, wrap=True)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    fig.tight_layout()
    return fig


def save_figure(fig, out: str | os.PathLike[str]) -> Path:
    """Save a figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    out = ensure_output_file(out, "figure")
    tmp = out.with_name(f".{out.name}.tmp")
    fig.savefig(tmp, format="png")
    plt.close(fig)
    os.replace(tmp, out)
    return out


def panorama_strip(panorama: Panorama) -> np.ndarray:
    """(2N, V*N, 3) uint8 image: the RGB views left to right (view 0 first, clockwise) above the depth."""
    rgb = np.concatenate(list(panorama.rgb), axis=1)
    depth = np.concatenate(list(panorama.depth), axis=1)
    scale = max(float(depth.max()), 1e-6)
    grey = (255 * (1.0 - depth / scale)).astype(np.uint8)
    return np.concatenate([rgb, np.repeat(grey[..., None], 3, axis=2)], axis=0)
