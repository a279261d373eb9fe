"""The appendix's figure: a source pose's local TSDF with its raw and TSDF-adjusted trajectories."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from trajwp.data.clearance_refinement import SegmentOutcome


def trajectory_points(displacements: np.ndarray, filled: int) -> np.ndarray:
    """(filled + 1, 2) egocentric points of a trajectory: the origin, then the cumulative sums."""
    return np.vstack([np.zeros((1, 2)), np.cumsum(np.asarray(displacements)[:filled], axis=0)])


def draw_tsdf(sample: Mapping[str, np.ndarray], size: float, truncation: float, title: str = ""):
    """A matplotlib figure of one shard sample (``ShardReader.sample``): the TSDF (metres, red inside
    obstacles, blue in free space), the true navigable boundary, every raw (dashed) and adjusted (solid)
    trajectory, its waypoint (star) and the step where it is truncated (dot)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    half = size / 2.0
    fig, ax = plt.subplots(figsize=(7, 6.4))
    image = ax.imshow(
        np.asarray(sample["tsdf"]),
        origin="lower",
        extent=(-half, half, -half, half),
        cmap="RdBu",
        vmin=-truncation,
        vmax=truncation,
    )
    fig.colorbar(image, ax=ax, label="TSDF (m)", shrink=0.8)
    coords = (np.arange(sample["navigable"].shape[0]) + 0.5) * (size / sample["navigable"].shape[0]) - half
    ax.contour(coords, coords, np.asarray(sample["navigable"], float), levels=[0.5], colors="k", linewidths=0.7)
    drawn = set()
    for m, waypoint in enumerate(np.asarray(sample["waypoints"])):
        ax.plot(*waypoint, marker="*", color="gold", markeredgecolor="k", markersize=13, zorder=5)
        if int(sample["outcome"][m]) == SegmentOutcome.COLLISION:
            continue
        filled, steps = int(sample["filled"][m]), int(sample["steps"][m])
        for name, style in (("raw", dict(color="tab:orange", ls="--")), ("adjusted", dict(color="tab:green", ls="-"))):
            points = trajectory_points(sample[name][m], filled)
            label = f"{name}_traj" if name not in drawn else None
            drawn.add(name)
            ax.plot(points[:, 0], points[:, 1], lw=1.8, label=label, **style)
            ax.plot(*points[min(steps, filled)], "o", color=style["color"], markersize=4)
    ax.annotate("", xy=(0, 0.45), xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="k", lw=2))
    ax.plot(0, 0, "ko", markersize=6)
    ax.set_xlabel("right (m)")
    ax.set_ylabel("forward (m)")
    ax.set_title(title or "local TSDF with raw and adjusted trajectories", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_aspect("equal")
    fig.tight_layout()
    return fig
