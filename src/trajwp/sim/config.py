"""Typed settings of the embedded simulator, with the VLN-CE values as defaults.

Every dataclass validates itself at construction and names the bad field and value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from trajwp.errors import require as _require
from trajwp.errors import require_finite_fields as _require_finite_fields


@dataclass(frozen=True)
class AgentConfig:
    """The VLN-CE agent.

    Attributes:
        radius: body radius in metres (0.1 in VLN-CE); navigability keeps this clearance from geometry.
        height: body height in metres (1.5); geometry between ``max_climb`` and this height blocks.
        max_climb: highest step in metres the agent walks over (a flat rug, a threshold); 0.2 as Habitat.
        forward_step: MOVE_FORWARD distance in metres (0.25).
        turn_angle_deg: TURN_LEFT / TURN_RIGHT angle in degrees (15).
        allow_sliding: slide along walls on a collision (VLN-CE's default) instead of stopping at them.
        max_steps: low-level actions before an episode ends by itself (500, STOP included).
    """

    radius: float = 0.1
    height: float = 1.5
    max_climb: float = 0.2
    forward_step: float = 0.25
    turn_angle_deg: float = 15.0
    allow_sliding: bool = True
    max_steps: int = 500

    def __post_init__(self) -> None:
        _require_finite_fields(self)
        name = type(self).__name__
        _require(self.radius > 0, name, "radius", self.radius, "> 0 metres")
        _require(self.height > self.max_climb, name, "height", self.height, "> max_climb")
        _require(self.max_climb >= 0, name, "max_climb", self.max_climb, ">= 0 metres")
        _require(self.forward_step > 0, name, "forward_step", self.forward_step, "> 0 metres")
        _require(0 < self.turn_angle_deg < 180, name, "turn_angle_deg", self.turn_angle_deg, "in (0, 180)")
        _require(self.max_steps > 0, name, "max_steps", self.max_steps, "> 0")

    @property
    def turn_angle(self) -> float:
        """The turn angle in radians."""
        return math.radians(self.turn_angle_deg)


# Storeys. Two different questions about heights, each with its own constant (metres):
# - how far apart storeys' floors are: the navigator keeps one metric map per storey and counts the
#   storey it is on as round(height above the episode's start / STOREY_SPACING) (MP3D's storeys and the
#   two-storey homes' are about 3 m apart);
# - how large a height difference still counts as the same storey when comparing two points: nodes of
#   the navigator's topological map are on the same storey while their floor heights differ by at most
#   NODE_SAME_STOREY (a ramp or a few stairs stay one storey), a landmark is on the instruction point's
#   storey while its floor is less than LANDMARK_SAME_STOREY above or below the point.
STOREY_SPACING = 3.0
NODE_SAME_STOREY = 1.0
LANDMARK_SAME_STOREY = 1.5

MAX_RESOLUTION = 1024


@dataclass(frozen=True)
class CameraConfig:
    """The panoramic RGB-D-semantic sensor rig (12 views at 30°, VLN-CE's setting).

    Attributes:
        resolution: square image side in pixels (128 for the embedded benchmark; VLN-CE uses 224 for RGB
            and 256 for depth), at most :data:`MAX_RESOLUTION` (a 12-view panorama at 1024 px is already
            12.6 M rays and ~0.5 GB of images).
        hfov_deg: horizontal field of view in degrees (90); the images are square, so also the vertical.
        height: camera height above the floor in metres (1.25).
        num_views: views in the panorama (12, spaced 360° / num_views, clockwise from the heading).
        min_depth: depth below this is clipped up to it, metres (0).
        max_depth: depth above this is clipped down to it, metres (10).
        threads: threads the ray caster splits the rays over (embreex releases the GIL).
    """

    resolution: int = 128
    hfov_deg: float = 90.0
    height: float = 1.25
    num_views: int = 12
    min_depth: float = 0.0
    max_depth: float = 10.0
    threads: int = 2

    def __post_init__(self) -> None:
        _require_finite_fields(self)
        name = type(self).__name__
        _require(
            isinstance(self.resolution, int) and 0 < self.resolution <= MAX_RESOLUTION,
            name,
            "resolution",
            self.resolution,
            f"an integer in [1, {MAX_RESOLUTION}] pixels",
        )
        _require(0 < self.hfov_deg < 180, name, "hfov_deg", self.hfov_deg, "in (0, 180)")
        _require(self.height > 0, name, "height", self.height, "> 0 metres")
        _require(self.num_views > 0, name, "num_views", self.num_views, "> 0")
        _require(0 <= self.min_depth < self.max_depth, name, "max_depth", self.max_depth, "> min_depth >= 0")
        _require(self.threads > 0, name, "threads", self.threads, "> 0")


@dataclass(frozen=True)
class NavGridConfig:
    """Rasterisation of a scene into the navigability grid.

    Attributes:
        cell_size: grid cell side in metres (0.05).
        floor_tolerance: a floor surface counts where it lies within this many metres of the floor height.
        sample_spacing: spacing in metres of the points sampled on triangles to rasterise obstacles;
            half a cell keeps the rasterisation conservative.
    """

    cell_size: float = 0.05
    floor_tolerance: float = 0.2
    sample_spacing: float = 0.025

    def __post_init__(self) -> None:
        _require_finite_fields(self)
        name = type(self).__name__
        _require(self.cell_size > 0, name, "cell_size", self.cell_size, "> 0 metres")
        _require(self.floor_tolerance > 0, name, "floor_tolerance", self.floor_tolerance, "> 0 metres")
        _require(
            0 < self.sample_spacing <= self.cell_size,
            name,
            "sample_spacing",
            self.sample_spacing,
            "in (0, cell_size]",
        )
