"""The paper's Figure 4 case: graph nodes whose straight lines to their ground-truth waypoints pass over
geometry that is visible but cannot be walked over (a low wall, a kitchen island, a railing).

A node is in the low-obstacle subset when, within ``reach`` metres of it along the straight line to one
of its ground-truth waypoints, the highest surface below ``high`` metres above the node's floor is at
least ``low`` metres above it. Those are the lines a node-centric predictor would draw over an obstacle
the depth camera sees, where a trajectory has to bend round it. Heights are found by casting rays
straight down from ``high`` above the floor at every ``spacing`` metres of the line: a ray that starts
inside a tall piece (a wardrobe, a wall) meets its bottom at the floor and does not count.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from trajwp.errors import require, require_finite_fields
from trajwp.geometry.polar import egocentric_to_world
from trajwp.sim.raycast import RayCaster

SUBSETS = ("low-obstacles", "rest")  # Table 1 split by the paper's Figure 4 case, and the other nodes


@dataclass(frozen=True)
class LowObstacleRule:
    """Which nodes are in the low-obstacle subset (issue 26's rule).

    Attributes:
        low, high: the obstacle heights above the node's floor, metres (0.2-1.25: above a threshold
            or a rug, below the camera's 1.25 m).
        reach: how far along each straight line from the node, metres (1.0).
        spacing: the distance between the points tested along a line, metres.
    """

    low: float = 0.2
    high: float = 1.25
    reach: float = 1.0
    spacing: float = 0.05

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require(0 <= self.low < self.high, owner, "low", self.low, f"in [0, high = {self.high}) metres")
        require(self.reach > 0, owner, "reach", self.reach, "> 0 metres")
        require(self.spacing > 0, owner, "spacing", self.spacing, "> 0 metres")


def surface_heights(caster: RayCaster, points_xz: np.ndarray, floor_y: float, rule: LowObstacleRule) -> np.ndarray:
    """The height above ``floor_y`` of the first surface below ``floor_y + rule.high`` at each floor point
    (N, 2) [x, z] world metres -> (N,) metres (0 where a ray meets nothing above the floor)."""
    top = floor_y + rule.high
    origins = np.column_stack([points_xz[:, 0], np.full(len(points_xz), top), points_xz[:, 1]]).astype(np.float32)
    directions = np.tile(np.array([0.0, -1.0, 0.0], dtype=np.float32), (len(points_xz), 1))
    distances, _ = caster.cast(origins, directions)
    heights = rule.high - np.asarray(distances, dtype=np.float64)
    return np.where(np.isfinite(heights), np.clip(heights, 0.0, rule.high), 0.0)


def crosses_low_geometry(
    caster: RayCaster,
    pose: np.ndarray,
    waypoints: np.ndarray,
    rule: LowObstacleRule | None = None,
) -> bool:
    """Whether a node is in the low-obstacle subset.

    Args:
        caster: the scene's ray caster.
        pose: (4,) the node's world [x, y, z, heading] (a sample's ``pose``; y its floor).
        waypoints: (M, 2) its ground-truth waypoints, egocentric [right, forward] metres.
        rule: the subset's heights and reach (default: issue 26's).
    """
    rule = rule or LowObstacleRule()
    waypoints = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    if not len(waypoints):
        return False
    lines = []
    for waypoint in waypoints:
        length = min(float(np.hypot(*waypoint)), rule.reach)
        offsets = np.arange(rule.spacing, length + 1e-9, rule.spacing)
        lines.append(offsets[:, None] * (waypoint / max(float(np.hypot(*waypoint)), 1e-9)))
    ego = np.concatenate(lines)
    if not len(ego):
        return False
    world = egocentric_to_world(ego, np.asarray(pose[[0, 2]], dtype=np.float64), float(pose[3]))
    heights = surface_heights(caster, world, float(pose[1]), rule)
    return bool((heights >= rule.low).any())


def low_obstacle_flags(
    poses: np.ndarray, waypoints: list[np.ndarray], scene_path: str | Path, rule: LowObstacleRule | None = None
) -> np.ndarray:
    """Per node of one scene (poses (N, 4), each node's waypoints (M_i, 2)), whether it is in the
    low-obstacle subset: (N,) bool."""
    from trajwp.sim.scene_io import load_episode_scene

    caster = RayCaster(load_episode_scene(Path(scene_path)), threads=1)
    return np.array([crosses_low_geometry(caster, p, w, rule) for p, w in zip(poses, waypoints, strict=True)], bool)


def in_subset(
    poses: np.ndarray,
    waypoints: list[np.ndarray],
    scene_path: str | Path,
    subset: str,
    rule: LowObstacleRule | None = None,
) -> np.ndarray:
    """Per node of one scene (as :func:`low_obstacle_flags` takes them), whether it is in ``subset`` of
    :data:`SUBSETS`: (N,) bool."""
    require(subset in SUBSETS, "in_subset", "subset", subset, f"one of {SUBSETS}")
    low = low_obstacle_flags(poses, waypoints, scene_path, rule)
    return low if subset == "low-obstacles" else ~low
