"""Waypoint-predictor metrics (Table 1 of the paper; definitions in REFERENCE.md), per source node.

Every prediction is a waypoint and the path the agent executes to reach it: the straight line for a
node-centric waypoint, the truncated trajectory for a trajectory waypoint. One rule judges both: the
path, densified to half a cell, is checked against the true navigable space (agent radius) on the
sample's egocentric grid.

- Δ = #predicted − #ground truth per node; |mean Δ| and mean |Δ| are both reported.
- %Open (waypoints): the share of predicted waypoints whose path reaches them in free space, pooled over
  the split (for a straight line this is REFERENCE.md's stepping rule); ``open_waypoints_free`` only asks
  that the waypoint itself lies in free space; ``open_points``: the share of all path points (one per
  0.25 m step or trajectory point) in free space.
- d_C = mean over nodes of ½ (mean over predictions of the distance to the nearest ground truth + mean
  over ground truths of the distance to the nearest prediction); d_H = mean over nodes of the larger of
  the two maxima. Nodes without a prediction or without a ground truth are left out of d_C and d_H.
- ``near_obstacle``: the share of path points where the observed TSDF is below ε (the guidance's J_safe
  criterion).
- The paths' shape, against the ground truth's adjusted trajectories (each to its waypoint's step
  count): ``turn_deg``, the mean angle between consecutive steps (degrees); ``step_m``, the mean step
  length (metres); ``reach``, the mean ratio of a predicted waypoint's distance to its seed's distance
  bin (TWP only: a node-centric waypoint lies on its bin by construction); ``gt_turn_deg``,
  ``gt_step_m`` and ``gt_near_obstacle`` the same of the ground truth.

``reference_decoding`` reproduces the known defect of the reference CWP evaluation (REFERENCE.md): its
decoding of a predicted bin back to (x, z) uses (+sin a, cos a), mirroring the predictions left-right
against the ground truth in d_C and d_H (and only there: %Open steps along the true heading).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from trajwp.geometry.polar import DISTANCE_BIN_SIZE
from trajwp.geometry.polyline import densify_polyline


def path_shape(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turning angles between consecutive steps (degrees) and step lengths (metres) of the path from the
    origin through ``points`` (k, 2); zero-length steps are skipped."""
    steps = np.diff(np.vstack([np.zeros((1, 2)), np.asarray(points, dtype=np.float64).reshape(-1, 2)]), axis=0)
    lengths = np.hypot(steps[:, 0], steps[:, 1])
    steps = steps[lengths > 1e-6]
    headings = np.arctan2(steps[:, 1], steps[:, 0])
    turns = np.abs((np.diff(headings) + np.pi) % (2 * np.pi) - np.pi)
    return np.degrees(turns), lengths[lengths > 1e-6]


def chamfer_and_hausdorff(predicted: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(d_C, d_H) of two point sets (n, 2), (m, 2), both non-empty (metres)."""
    distances = np.linalg.norm(predicted[:, None, :] - truth[None, :, :], axis=-1)
    to_truth, to_prediction = distances.min(axis=1), distances.min(axis=0)
    return 0.5 * (to_truth.mean() + to_prediction.mean()), max(to_truth.max(), to_prediction.max())


def reference_decoded(waypoints: np.ndarray) -> np.ndarray:
    """Egocentric waypoints (n, 2) [right, forward] as the reference evaluation decodes them: right negated."""
    mirrored = np.array(waypoints, dtype=np.float64, copy=True).reshape(-1, 2)
    mirrored[:, 0] *= -1.0
    return mirrored


def grid_lookup(grid: np.ndarray, points: np.ndarray, size: float, fill) -> np.ndarray:
    """Values of an egocentric (H, W) grid (rows forward, columns right, ``size`` metres, agent at the
    centre) at points (..., 2), nearest cell; ``fill`` off the grid."""
    n = grid.shape[0]
    cell = size / n
    cols = np.floor((points[..., 0] + size / 2) / cell).astype(np.int64)
    rows = np.floor((points[..., 1] + size / 2) / cell).astype(np.int64)
    inside = (rows >= 0) & (rows < n) & (cols >= 0) & (cols < n)
    out = np.full(points.shape[:-1], fill, dtype=grid.dtype)
    out[inside] = grid[rows[inside], cols[inside]]
    return out


SHAPE_KEYS = ("turn_deg", "step_m", "reach", "gt_turn_deg", "gt_step_m", "gt_near_obstacle")


@dataclass
class PredictorMetrics:
    """Accumulates the metrics over source nodes; :meth:`summary` gives the figures."""

    size: float = 6.4
    epsilon: float = 0.3
    reference_decoding: bool = False
    nodes: int = 0
    deltas: list[int] = field(default_factory=list)
    chamfer: list[float] = field(default_factory=list)
    hausdorff: list[float] = field(default_factory=list)
    waypoints: int = 0
    open_waypoints: int = 0
    open_waypoints_free: int = 0
    points: int = 0
    open_points: int = 0
    near_obstacle_points: int = 0
    shape: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in SHAPE_KEYS})

    def add(
        self,
        sample: Mapping[str, np.ndarray],
        waypoints: np.ndarray,
        paths: Sequence[np.ndarray],
        seed_steps: Sequence[int] | None = None,
    ) -> None:
        """One source node: its sample (``navigable``, ``tsdf``, ``waypoints``; ``adjusted`` and ``steps``
        for the ground truth's shape), the predicted waypoints (n, 2), per waypoint its executed path
        points after the origin (k, 2) ending at it, and (TWP) its seed's distance bin in steps."""
        waypoints = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
        truth = np.asarray(sample["waypoints"], dtype=np.float64).reshape(-1, 2)
        navigable, tsdf = np.asarray(sample["navigable"]), np.asarray(sample["tsdf"])
        cell = self.size / navigable.shape[0]
        self.nodes += 1
        self.deltas.append(len(waypoints) - len(truth))
        if len(waypoints) and len(truth):
            scored = reference_decoded(waypoints) if self.reference_decoding else waypoints
            d_c, d_h = chamfer_and_hausdorff(scored, truth)
            self.chamfer.append(d_c)
            self.hausdorff.append(d_h)
        for waypoint, path in zip(waypoints, paths, strict=True):
            path = np.asarray(path, dtype=np.float64).reshape(-1, 2)
            dense = np.array(densify_polyline(np.vstack([np.zeros((1, 2)), path]), cell / 2))
            self.waypoints += 1
            self.open_waypoints += int(grid_lookup(navigable, dense, self.size, False).all())
            self.open_waypoints_free += int(grid_lookup(navigable, waypoint[None], self.size, False)[0])
            self.points += len(path)
            self.open_points += int(grid_lookup(navigable, path, self.size, False).sum())
            # Bilinear would be smoother; nearest cell is enough for a share of points.
            self.near_obstacle_points += int((grid_lookup(tsdf, path, self.size, -np.inf) < self.epsilon).sum())
            turns, lengths = path_shape(path)
            self.shape["turn_deg"] += turns.tolist()
            self.shape["step_m"] += lengths.tolist()
        for waypoint, steps in zip(waypoints, seed_steps or (), strict=False):
            self.shape["reach"].append(float(np.hypot(*waypoint)) / (max(int(steps), 1) * DISTANCE_BIN_SIZE))
        if "adjusted" in sample and "steps" in sample:
            for deltas, steps in zip(np.asarray(sample["adjusted"]), np.asarray(sample["steps"]), strict=True):
                points = np.cumsum(deltas[: int(steps)], axis=0)
                turns, lengths = path_shape(points)
                self.shape["gt_turn_deg"] += turns.tolist()
                self.shape["gt_step_m"] += lengths.tolist()
                near = grid_lookup(tsdf, points, self.size, -np.inf) < self.epsilon
                self.shape["gt_near_obstacle"] += (100.0 * near).tolist()  # its mean: a share in %

    def summary(self) -> dict[str, float]:
        deltas = np.array(self.deltas, dtype=np.float64)
        return {
            "nodes": self.nodes,
            "abs_mean_delta": float(abs(deltas.mean())) if len(deltas) else float("nan"),
            "mean_abs_delta": float(np.abs(deltas).mean()) if len(deltas) else float("nan"),
            "mean_delta": float(deltas.mean()) if len(deltas) else float("nan"),
            "open_waypoints": 100.0 * self.open_waypoints / max(1, self.waypoints),
            "open_waypoints_free": 100.0 * self.open_waypoints_free / max(1, self.waypoints),
            "open_points": 100.0 * self.open_points / max(1, self.points),
            "d_c": float(np.mean(self.chamfer)) if self.chamfer else float("nan"),
            "d_h": float(np.mean(self.hausdorff)) if self.hausdorff else float("nan"),
            "near_obstacle": 100.0 * self.near_obstacle_points / max(1, self.points),
            "predicted_waypoints": self.waypoints,
            "nodes_scored": len(self.chamfer),
        } | {key: float(np.mean(values)) if values else float("nan") for key, values in self.shape.items()}
