"""Pure maths every other part may use: frames, headings, the panorama convention."""

from trajwp.geometry.frames import (
    NUM_PANORAMA_VIEWS,
    PANORAMA_VIEW_SPACING,
    heading_direction,
    heading_from_quaternion,
    heading_towards,
    panorama_view_headings,
    quaternion_from_heading,
    wrap_angle,
    yaw_rotation_matrix,
)

__all__ = [
    "NUM_PANORAMA_VIEWS",
    "PANORAMA_VIEW_SPACING",
    "heading_direction",
    "heading_from_quaternion",
    "heading_towards",
    "panorama_view_headings",
    "quaternion_from_heading",
    "wrap_angle",
    "yaw_rotation_matrix",
]
