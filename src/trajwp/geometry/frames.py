"""The one place that decides frames, headings and the panorama's view order.

World frame (Habitat's): metres, +y up; an agent at identity rotation faces -z, its right hand is +x.
Floor-plane code works in (x, z).

Heading φ (radians) is a Habitat yaw: a rotation about +y, so positive φ turns the agent to the left
(counter-clockwise seen from above). The facing direction is (-sin φ, -cos φ) in (x, z):
φ = 0 faces -z, φ = +π/2 faces -x.

Rotations are quaternions in the R2R-CE order [x, y, z, w]; a pure yaw is [0, sin(φ/2), 0, cos(φ/2)].

Panorama: 12 views at 30°. View 0 faces the agent's heading and the views go **clockwise** seen from
above (view 3 looks to the agent's right), the order in which the CWP / ETPNav waypoint predictors take
their images ("reverse the order of input images to clockwise") and in which the 120-bin polar grid
counts its directions, so view i is centred on direction bin 10·i.
"""

from __future__ import annotations

import math

import numpy as np

NUM_PANORAMA_VIEWS = 12
PANORAMA_VIEW_SPACING = 2.0 * math.pi / NUM_PANORAMA_VIEWS  # 30°, radians


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap radians to [-π, π); works on floats and arrays alike."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def heading_direction(heading: float) -> np.ndarray:
    """Unit facing direction (dx, dz) on the floor plane of a Habitat yaw ``heading`` (radians)."""
    return np.array([-math.sin(heading), -math.cos(heading)])


def heading_towards(dx: float, dz: float) -> float:
    """The Habitat yaw (radians, [-π, π]) that faces the floor-plane direction (dx, dz)."""
    return math.atan2(-dx, -dz)


def heading_from_quaternion(quaternion_xyzw: np.ndarray | list[float]) -> float:
    """Yaw of an R2R-CE rotation [x, y, z, w] (pure yaw assumed): φ = 2·atan2(q_y, q_w), wrapped."""
    q = np.asarray(quaternion_xyzw, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f"a rotation must be 4 finite numbers [x, y, z, w], got {q.tolist()}")
    return float(wrap_angle(2.0 * math.atan2(q[1], q[3])))


def quaternion_from_heading(heading: float) -> list[float]:
    """The R2R-CE rotation [x, y, z, w] of a Habitat yaw (radians)."""
    return [0.0, math.sin(heading / 2.0), 0.0, math.cos(heading / 2.0)]


def yaw_rotation_matrix(heading: float) -> np.ndarray:
    """3x3 rotation about +y by ``heading``: maps the camera frame (x right, y up, -z forward) to world."""
    c, s = math.cos(heading), math.sin(heading)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def panorama_view_headings(heading: float, num_views: int = NUM_PANORAMA_VIEWS) -> np.ndarray:
    """World yaws (radians) of the panorama's views: view i = heading - i·(2π / num_views), clockwise."""
    return heading - np.arange(num_views) * (2.0 * math.pi / num_views)
