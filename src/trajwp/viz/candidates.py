"""Figure 3 of the paper: waypoint candidates over a scene, node-centric against trajectory waypoints.

Candidate endpoints are yellow where the agent reaches them by executing their path (the straight line
for a node-centric waypoint, the trajectory for a TWP one) on the navigable space, blue where it does
not; the TWP's trajectories are drawn in green.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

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
    truth: Sequence[np.ndarray] | None = None,
    focus: float | None = None,
):
    """One panel per predictor over the scene's map.

    Args:
        poses: per source, its world pose [x, y, z, heading].
        panels: predictor name -> per source, its candidates' egocentric paths ((k, 2) each, from the
            first point after the source to the waypoint).
        truth: per source, its ground-truth waypoints (M, 2) egocentric, drawn as black crosses.
        focus: a window of this half-width (metres) round the first source instead of the whole map.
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
        for pose, waypoints in zip(poses, truth or (), strict=False):
            world = egocentric_to_world(np.asarray(waypoints).reshape(-1, 2), pose[[0, 2]], float(pose[3]))
            ax.plot(world[:, 0], world[:, 1], "kx", markersize=6, markeredgewidth=1.2)
        ax.set_title(f"{name}: {reached}/{total} reachable ({100.0 * reached / max(1, total):.1f}%)", fontsize=9)
        if focus is not None:
            cx, cz = float(poses[0][0]), float(poses[0][2])
            ax.set_xlim(cx - focus, cx + focus)
            ax.set_ylim(cz + focus, cz - focus)
        else:
            ax.set_xlim(x0, x1)
            ax.set_ylim(z1, z0)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def candidates_figure(
    shards: str | os.PathLike[str],
    scene: str,
    twp: str | os.PathLike[str],
    cwp: str | os.PathLike[str] | None = None,
    sources: int = 12,
    guidance: bool = True,
    subset: str | None = None,
    node: int | None = None,
    overrides: dict | None = None,
):
    """Figure 3 for one scene of a shard folder: the CWP's straight lines (when ``cwp`` is given) beside
    the TWP's trajectories from the scene's first ``sources`` graph-node samples.

    Args:
        subset: only the nodes of this subset of :data:`trajwp.data.low_obstacles.SUBSETS` (the
            low-obstacle nodes of the paper's Figure 4, or the rest).
        node: only this one of those nodes (its index among them), drawn close up with its
            ground-truth waypoints.
        overrides: the TWP's config fields changed at load (its ``guidance``, say).

    Raises:
        TrajwpError: no shard for ``scene``; a checkpoint of the wrong kind.
    """
    import torch

    from trajwp.data.low_obstacles import in_subset
    from trajwp.data.shards import ShardIndex, ShardReader
    from trajwp.data.twp_samples import GRAPH_SOURCE
    from trajwp.errors import TrajwpError
    from trajwp.geometry.polyline import straight_line_path
    from trajwp.models.checkpoint import load_checkpoint
    from trajwp.sim.scene_io import load_episode_scene

    index = ShardIndex.load(Path(shards))
    if index is None or scene not in index.shards:
        raise TrajwpError(f"{shards}: no shard for scene {scene!r}")
    entry = index.shards[scene]
    reader = ShardReader.indexed(Path(shards), entry)
    samples = [s for s in (reader.sample(i) for i in range(len(reader))) if int(s["kind"]) == GRAPH_SOURCE]
    if subset is not None:
        poses, waypoints = np.array([s["pose"] for s in samples]), [s["waypoints"] for s in samples]
        member = in_subset(poses, waypoints, entry["scene_path"], subset)
        samples = [s for s, keep in zip(samples, member, strict=True) if keep]
    if node is not None:
        if not 0 <= node < len(samples):
            raise TrajwpError(
                f"{scene}: node {node} out of range: {len(samples)} graph nodes" + (f" in {subset}" if subset else "")
            )
        samples = samples[node : node + 1]
    samples = samples[:sources]
    rgb = torch.from_numpy(np.stack([s["rgb"] for s in samples]))
    depth = torch.from_numpy(np.stack([s["depth"] for s in samples]).astype(np.float32))
    tsdf = torch.from_numpy(np.stack([s["tsdf"] for s in samples]))
    panels = {}
    if cwp:
        _, baseline = load_checkpoint(cwp, expect=("cwp",))
        waypoints = baseline.predict_waypoints(rgb if baseline.config.encoder.rgb != "none" else None, depth)
        panels["node-centric (CWP)"] = [[straight_line_path(w) for w in ws] for ws in waypoints]
    _, predictor = load_checkpoint(twp, overrides, expect=("twp",))
    candidates = predictor.predict(rgb, depth, tsdf, guidance=guidance, generator=torch.Generator().manual_seed(0))
    panels["trajectory waypoints (TWP)"] = [[c.points for c in cs] for cs in candidates]
    pathfinder = PathFinder(load_episode_scene(entry["scene_path"]))
    poses = [s["pose"] for s in samples]
    if node is not None:
        title = f"{scene}: graph node {node}" + (f" of the {subset} subset" if subset else "") + " (x: ground truth)"
        return draw_candidates(pathfinder, poses, panels, title, [s["waypoints"] for s in samples], focus=2.5)
    return draw_candidates(pathfinder, poses, panels, f"{scene}: {len(samples)} source nodes")
