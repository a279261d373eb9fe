"""What a scene offers an instruction to name: its landmarks (objects by category, with colour, shade,
material, size, height and where they stand in their room) and their distances to a path."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trajwp.data.instructions.phrases import CATEGORY_WORDS
from trajwp.sim.config import LANDMARK_SAME_STOREY
from trajwp.sim.scene import Room, Scene
from trajwp.sim.semantics import FURNITURE_STYLE

LANDMARK_DISTANCE = 1.0  # metres from the path segment to the object's footprint
STOP_DISTANCE = 2.0  # metres from the goal to the object it names


@dataclass(frozen=True)
class _Landmark:
    object_id: int
    category: str
    colour: str
    material: str | None
    centre: np.ndarray  # (x, z)
    rect: tuple[float, float, float, float]
    area: float
    height: float
    shade: str | None  # "dark" / "light" / "bright", from its RGB
    size: str | None  # "large" / "small" against its category's pieces in the scene
    tallness: str | None
    location: str | None  # "corner" / "middle" / "wall" of its room
    floor: float = 0.0  # height of the floor it stands on (its room's)


@dataclass(frozen=True)
class Mention:
    """What one phrase of an instruction refers to: ``relation`` is "pass" (segment ``segment`` of the
    path goes within ``LANDMARK_DISTANCE`` of it, on ``side``) or "stop" (the goal is within
    ``STOP_DISTANCE`` of it)."""

    phrase: str
    object_id: int
    relation: str
    segment: int
    side: str | None
    words: dict[
        str, str
    ]  # attribute -> the word used: category, colour, shade, material, size, height, shape, location


_NEUTRAL = {"white", "black", "gray", "ivory", "cream", "charcoal", "silver", "beige", "tan", "sand", "taupe"}


def shade_of(rgb: tuple[int, int, int], colour: str) -> str | None:
    """ "dark", "light" or "bright" for a chromatic colour by its HSV value and saturation; None otherwise."""
    high, low = max(rgb) / 255.0, min(rgb) / 255.0
    saturation = (high - low) / high if high > 0 else 0.0
    if colour in _NEUTRAL:
        return None
    if high < 0.45:
        return "dark"
    if saturation < 0.35 and high > 0.75:
        return "light"
    if saturation > 0.75 and high > 0.8:
        return "bright"
    return None


def _location(rect: tuple[float, float, float, float], room: Room | None) -> str | None:
    if room is None:
        return None
    x0, z0, x1, z1 = room.rect
    gap_x, gap_z = min(rect[0] - x0, x1 - rect[2]), min(rect[1] - z0, z1 - rect[3])
    if gap_x < 0.3 and gap_z < 0.3:  # walls on both axes, not two opposite walls of a narrow room
        return "corner"
    if min(gap_x, gap_z) < 0.3:
        return "wall"
    return "middle" if min(gap_x, gap_z) > 1.0 else None


def _landmarks(scene: Scene) -> list[_Landmark]:
    raw = []
    for obj in scene.objects.values():
        if obj.category not in CATEGORY_WORDS:
            continue
        lo, hi = scene.object_bounds(obj.id)
        rect = (float(lo[0]), float(lo[2]), float(hi[0]), float(hi[2]))
        raw.append((obj, rect, float(hi[1] - lo[1])))
    rooms = {room.id: room for room in scene.rooms}
    area_of = lambda r: (r[2] - r[0]) * (r[3] - r[1])  # noqa: E731
    kinds: dict[str, list[tuple[float, float]]] = {}  # category -> (area, height) of its pieces
    for obj, rect, height in raw:
        kinds.setdefault(obj.category, []).append((area_of(rect), height))
    # category -> (median area, median height), for categories with at least two pieces to compare
    medians = {c: tuple(np.median(np.array(v), axis=0)) for c, v in kinds.items() if len(v) >= 2}
    marks = []
    for obj, rect, height in raw:
        area = area_of(rect)
        size = tallness = None
        if obj.category in medians:
            median_area, median_height = medians[obj.category]
            size = "large" if area >= 1.15 * median_area else ("small" if area <= 0.85 * median_area else None)
            tallness = "tall" if height >= 1.1 * median_height else ("low" if height <= 0.9 * median_height else None)
        centre = np.array([(rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2])
        room = rooms.get(obj.room)
        style = FURNITURE_STYLE[obj.category]
        colour = obj.colour or style.colour_name
        marks.append(
            _Landmark(
                obj.id,
                obj.category,
                colour,
                obj.material,
                centre,
                rect,
                area,
                height,
                shade_of(obj.rgb, colour),
                size,
                tallness,
                _location(rect, room),
                room.floor if room else scene.floor_height,
            )
        )
    return marks


def _on_storey(mark: _Landmark, height: float) -> bool:
    """Whether a landmark stands on the storey of a point at ``height`` (within a storey's height)."""
    return abs(mark.floor - height) < LANDMARK_SAME_STOREY


def _rect_distance(rect: tuple[float, float, float, float], point: np.ndarray) -> float:
    dx = max(rect[0] - point[0], 0.0, point[0] - rect[2])
    dz = max(rect[1] - point[1], 0.0, point[1] - rect[3])
    return math.hypot(dx, dz)


def segment_distances(rects: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (metres, sampled at 9 points) from the floor segment a-b to footprint rectangles.

    Args:
        rects: (L, 4) axis-aligned rectangles (x0, z0, x1, z1).

    Returns:
        (L,) the least distance from a sample of the segment to each rectangle.
    """
    points = a + np.linspace(0.0, 1.0, 9)[:, None] * (b - a)  # (9, 2)
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 1, 4)
    dx = np.maximum(np.maximum(rects[..., 0] - points[:, 0], 0.0), points[:, 0] - rects[..., 2])
    dz = np.maximum(np.maximum(rects[..., 1] - points[:, 1], 0.0), points[:, 1] - rects[..., 3])
    return np.hypot(dx, dz).min(axis=1)


def segment_distance(rect: tuple[float, float, float, float], a: np.ndarray, b: np.ndarray) -> float:
    """:func:`segment_distances` for one rectangle."""
    return float(segment_distances(np.asarray([rect]), a, b)[0])
