"""The egocentric floor frame and the waypoint predictors' polar grid (the one place that decides them).

Egocentric frame: the agent's pose at a decision step; floor-plane metres with **x to the agent's right
and y forward** (so a top-down plot with y up shows the agent looking up the page). Trajectories are
T displacements in this frame and their points are the cumulative sums.

Polar grid (REFERENCE.md): 120 direction bins x 12 distance bins. Direction bin a is the heading
a·3° **clockwise** from the agent's facing, the order of the panorama's views, so view i is centred on
bin 10·i; its unit vector in the egocentric frame is (sin α, cos α). Distance bin d is the radius
(d + 1)·0.25 m; a point at radius r lies in bin ⌊r / 0.25⌋ − 1, valid for r in [0.25, 3.25).
"""

from __future__ import annotations

import math

import numpy as np

NUM_DIRECTION_BINS = 120
NUM_DISTANCE_BINS = 12
DISTANCE_BIN_SIZE = 0.25  # metres: one VLN-CE forward step
DIRECTION_BIN_SIZE = 2.0 * math.pi / NUM_DIRECTION_BINS  # 3°, radians


def egocentric_axes(heading: float) -> tuple[np.ndarray, np.ndarray]:
    """World floor-plane (x, z) unit vectors of the agent's right and forward at a Habitat yaw ``heading``."""
    forward = np.array([-math.sin(heading), -math.cos(heading)])
    right = np.array([math.cos(heading), -math.sin(heading)])
    return right, forward


def world_to_egocentric(xz: np.ndarray, agent_xz: np.ndarray, heading: float) -> np.ndarray:
    """World floor points (..., 2) [x, z] -> egocentric (..., 2) [right, forward] metres."""
    right, forward = egocentric_axes(heading)
    delta = np.asarray(xz, dtype=np.float64) - np.asarray(agent_xz, dtype=np.float64)
    return np.stack([delta @ right, delta @ forward], axis=-1)


def egocentric_to_world(ego: np.ndarray, agent_xz: np.ndarray, heading: float) -> np.ndarray:
    """Egocentric points (..., 2) [right, forward] -> world floor points (..., 2) [x, z]."""
    right, forward = egocentric_axes(heading)
    ego = np.asarray(ego, dtype=np.float64)
    return np.asarray(agent_xz, dtype=np.float64) + ego[..., :1] * right + ego[..., 1:2] * forward


def direction_bin_angles(num_bins: int = NUM_DIRECTION_BINS) -> np.ndarray:
    """(num_bins,) clockwise angles from the agent's facing of the direction bins, radians."""
    return np.arange(num_bins) * (2.0 * math.pi / num_bins)


def direction_vectors(angles: np.ndarray) -> np.ndarray:
    """Egocentric unit vectors (..., 2) of clockwise angles (radians) from the agent's facing."""
    angles = np.asarray(angles, dtype=np.float64)
    return np.stack([np.sin(angles), np.cos(angles)], axis=-1)


def clockwise_angle(ego: np.ndarray) -> np.ndarray:
    """Clockwise angle in [0, 2π) from the agent's facing of egocentric points (..., 2)."""
    ego = np.asarray(ego, dtype=np.float64)
    return np.mod(np.arctan2(ego[..., 0], ego[..., 1]), 2.0 * math.pi)


def polar_bin_centre(direction_bin: np.ndarray, distance_bin: np.ndarray) -> np.ndarray:
    """Egocentric points (..., 2) of polar bins: heading a·3° clockwise at radius (d + 1)·0.25 m."""
    radius = (np.asarray(distance_bin, dtype=np.float64) + 1.0) * DISTANCE_BIN_SIZE
    return direction_vectors(np.asarray(direction_bin) * DIRECTION_BIN_SIZE) * radius[..., None]


def polar_bin_of(ego: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The polar bin of egocentric points (..., 2).

    Returns:
        direction bins (...) int (nearest 3° bin, wrapping at 360°), distance bins (...) int
        (⌊r / 0.25⌋ − 1), and whether each point lies in the grid's radius range [0.25, 3.25).
    """
    ego = np.asarray(ego, dtype=np.float64)
    radius = np.linalg.norm(ego, axis=-1)
    direction = np.rint(clockwise_angle(ego) / DIRECTION_BIN_SIZE).astype(np.int64) % NUM_DIRECTION_BINS
    # The small tolerance keeps points an exact multiple of 0.25 m away in that multiple's bin.
    distance = np.floor(radius / DISTANCE_BIN_SIZE + 1e-9).astype(np.int64) - 1
    valid = (distance >= 0) & (distance < NUM_DISTANCE_BINS)
    return direction, distance, valid
