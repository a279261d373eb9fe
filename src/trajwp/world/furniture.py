"""Furniture built from boxes (and a sphere for foliage), in a local frame.

Local frame: metres, y up, the footprint centred on the origin, ``width`` along x and ``depth`` along
z, the back at +z (the side that goes against a wall). Parts are axis-aligned boxes
(x0, y0, z0, x1, y1, z1) or (vertices, faces) meshes. A placement turns the frame by quarter turns
(placed boxes stay axis-aligned: the ``clean`` scenes) plus any extra yaw (placed boxes become rotated
boxes: the ``cluttered`` scenes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Box = tuple[float, float, float, float, float, float]
Part = Box | tuple[np.ndarray, np.ndarray]

_BOX_FACES = np.array(
    [
        [0, 2, 1], [0, 3, 2],  # bottom (y0)
        [4, 5, 6], [4, 6, 7],  # top (y1)
        [0, 1, 5], [0, 5, 4],  # z0 side
        [2, 3, 7], [2, 7, 6],  # z1 side
        [1, 2, 6], [1, 6, 5],  # x1 side
        [3, 0, 4], [3, 4, 7],  # x0 side
    ],
    dtype=np.int32,
)  # fmt: skip


def box_mesh(box: Box) -> tuple[np.ndarray, np.ndarray]:
    """(8, 3) vertices and (12, 3) outward-wound faces of an axis-aligned box."""
    x0, y0, z0, x1, y1, z1 = box
    verts = np.array(
        [
            [x0, y0, z0],
            [x1, y0, z0],
            [x1, y0, z1],
            [x0, y0, z1],
            [x0, y1, z0],
            [x1, y1, z0],
            [x1, y1, z1],
            [x0, y1, z1],
        ],
        dtype=np.float32,
    )
    return verts, _BOX_FACES.copy()


def quad_mesh(x0: float, z0: float, x1: float, z1: float, y: float, up: bool) -> tuple[np.ndarray, np.ndarray]:
    """A horizontal rectangle at height ``y`` facing up (a floor) or down (a ceiling)."""
    verts = np.array([[x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]], dtype=np.float32)
    faces = np.array([[0, 2, 1], [0, 3, 2]] if up else [[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    return verts, faces


def sphere_mesh(center: tuple[float, float, float], radius: float) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere (80 triangles)."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=1, radius=radius)
    return (np.asarray(sphere.vertices) + np.asarray(center)).astype(np.float32), np.asarray(sphere.faces, np.int32)


# Pieces with a round footprint (placed as discs; a drawn width is their diameter).
ROUND_CATEGORIES = frozenset(
    {
        "round table", "pillar", "stool", "ottoman", "bin", "lamp", "plant", "coat rack", "laundry basket",
        "umbrella stand", "vase",
    }
)  # fmt: skip
# Pieces hung on a wall: their own height (metres) below the top height they are placed at.
WALL_HUNG = {"painting": 0.6, "mirror": 0.8, "clock": 0.3, "radiator": 0.55}


def cylinder_mesh(
    centre: tuple[float, float], radius: float, y0: float, y1: float, segments: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    """A closed vertical cylinder (or a ``segments``-sided prism) from ``y0`` to ``y1``, outward-wound.

    Returns:
        (2·segments + 2, 3) vertices and (4·segments, 3) faces.
    """
    angles = np.arange(segments) * (2 * np.pi / segments)
    ring = np.stack([centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles)], axis=1)
    bottom = np.column_stack([ring[:, 0], np.full(segments, y0), ring[:, 1]])
    top = np.column_stack([ring[:, 0], np.full(segments, y1), ring[:, 1]])
    verts = np.vstack([bottom, top, [[centre[0], y0, centre[1]], [centre[0], y1, centre[1]]]]).astype(np.float32)
    i = np.arange(segments)
    j = (i + 1) % segments
    cb, ct = 2 * segments, 2 * segments + 1
    faces = np.concatenate(
        [
            np.stack([i, segments + j, j], axis=1),  # sides
            np.stack([i, segments + i, segments + j], axis=1),
            np.stack([np.full(segments, cb), i, j], axis=1),  # bottom cap, facing down
            np.stack([np.full(segments, ct), segments + j, segments + i], axis=1),  # top cap, facing up
        ]
    ).astype(np.int32)
    return verts, faces


def _legs(w: float, d: float, top: float, leg: float = 0.06) -> list[Box]:
    hx, hz = w / 2 - 0.03, d / 2 - 0.03
    return [
        (sx * hx - leg / 2, 0.0, sz * hz - leg / 2, sx * hx + leg / 2, top, sz * hz + leg / 2)
        for sx in (-1, 1)
        for sz in (-1, 1)
    ]


def furniture_parts(category: str, w: float, d: float, h: float) -> list[Part]:
    """The parts of one piece of ``category`` with footprint ``w`` x ``d`` and height ``h`` (metres)."""
    hw, hd = w / 2, d / 2
    if category in ("table", "desk"):
        return [(-hw, h - 0.05, -hd, hw, h, hd), *_legs(w, d, h - 0.05)]
    if category == "bench":
        return [(-hw, h - 0.06, -hd, hw, h, hd), *_legs(w, d, h - 0.06)]
    if category == "chair":
        seat = 0.45
        return [
            (-hw, seat - 0.05, -hd, hw, seat, hd),
            (-hw, seat, hd - 0.05, hw, h, hd),
            *_legs(w, d, seat - 0.05),
        ]
    if category == "bed":
        return [
            (-hw, 0.0, -hd, hw, h, hd),
            (-hw, 0.0, hd - 0.08, hw, h + 0.45, hd),
            (-hw + 0.1, h, hd - 0.5, hw - 0.1, h + 0.12, hd - 0.12),
        ]
    if category == "sofa":
        arm = 0.18
        return [
            (-hw, 0.0, -hd, hw, 0.42, hd),
            (-hw, 0.0, hd - 0.2, hw, h, hd),
            (-hw, 0.0, -hd, -hw + arm, 0.6, hd),
            (hw - arm, 0.0, -hd, hw, 0.6, hd),
        ]
    if category == "toilet":
        return [(-hw + 0.05, 0.0, -hd, hw - 0.05, 0.42, hd - 0.15), (-hw, 0.0, hd - 0.2, hw, h, hd)]
    if category == "bathtub":
        t = 0.07
        return [
            (-hw, 0.0, -hd, hw, 0.1, hd),
            (-hw, 0.0, -hd, hw, h, -hd + t),
            (-hw, 0.0, hd - t, hw, h, hd),
            (-hw, 0.0, -hd, -hw + t, h, hd),
            (hw - t, 0.0, -hd, hw, h, hd),
        ]
    if category == "sink":
        return [
            (-hw, 0.0, -hd, hw, h - 0.1, hd),
            (-hw, h - 0.1, -hd, hw, h, -hd + 0.05),
            (-hw, h - 0.1, hd - 0.05, hw, h, hd),
            (-hw, h - 0.1, -hd, -hw + 0.05, h, hd),
            (hw - 0.05, h - 0.1, -hd, hw, h, hd),
        ]
    if category == "shelf":
        parts: list[Part] = [
            (-hw, 0.0, hd - 0.03, hw, h, hd),
            (-hw, 0.0, -hd, -hw + 0.03, h, hd),
            (hw - 0.03, 0.0, -hd, hw, h, hd),
        ]
        parts += [(-hw, y, -hd, hw, y + 0.03, hd) for y in np.linspace(0.0, h - 0.03, 5)]
        return parts
    if category == "tv stand":
        return [(-hw, 0.0, -hd, hw, h, hd), (-hw * 0.8, h, 0.0, hw * 0.8, h + 0.6, 0.05)]
    if category == "plant":
        pot = min(hw, hd)
        return [
            (-pot * 0.6, 0.0, -pot * 0.6, pot * 0.6, 0.35, pot * 0.6),
            sphere_mesh((0.0, 0.35 + pot, 0.0), pot),
        ]
    if category == "round table":
        r = min(hw, hd)
        return [
            cylinder_mesh((0.0, 0.0), r, h - 0.04, h, 20),
            cylinder_mesh((0.0, 0.0), 0.05, 0.0, h - 0.04, 8),
            cylinder_mesh((0.0, 0.0), 0.6 * r, 0.0, 0.03, 12),
        ]
    if category in ("pillar", "bin", "ottoman", "laundry basket", "umbrella stand", "vase"):
        return [cylinder_mesh((0.0, 0.0), min(hw, hd), 0.0, h, 16)]
    if category == "coat rack":
        return [cylinder_mesh((0.0, 0.0), min(hw, hd), 0.0, 0.03, 10), cylinder_mesh((0.0, 0.0), 0.025, 0.0, h, 6)]
    if category in WALL_HUNG:  # h is the top; hung on the wall at the back of the frame
        return [(-hw, h - WALL_HUNG[category], -hd, hw, h, hd)]
    if category == "stool":
        r = min(hw, hd)
        return [cylinder_mesh((0.0, 0.0), r, h - 0.05, h, 12), cylinder_mesh((0.0, 0.0), 0.04, 0.0, h - 0.05, 6)]
    if category == "lamp":
        r = min(hw, hd)
        return [
            cylinder_mesh((0.0, 0.0), r * 0.6, 0.0, 0.03, 10),
            cylinder_mesh((0.0, 0.0), 0.02, 0.0, h - 0.3, 6),
            cylinder_mesh((0.0, 0.0), r, h - 0.3, h, 12),
        ]
    if category == "armchair":
        arm = 0.15
        return [
            (-hw, 0.0, -hd, hw, 0.42, hd),
            (-hw, 0.0, hd - 0.18, hw, h, hd),
            (-hw, 0.0, -hd, -hw + arm, 0.62, hd),
            (hw - arm, 0.0, -hd, hw, 0.62, hd),
        ]
    if category == "railing":
        posts = max(2, int(round(w / 0.5)) + 1)
        parts = [(-hw, h - 0.05, -0.03, hw, h, 0.03)]
        parts += [
            (x - 0.025, 0.0, -0.025, x + 0.025, h - 0.05, 0.025) for x in np.linspace(-hw + 0.025, hw - 0.025, posts)
        ]
        return parts
    return [(-hw, 0.0, -hd, hw, h, hd)]  # fridge, counter, rug, low wall, partition, island, box: solid boxes


@dataclass(frozen=True)
class Placement:
    """Where a local frame goes: centre (x, z) in the world, quarter turns ``k`` (local +z -> world
    +z, +x, -z, -x for k = 0, 1, 2, 3) and an extra ``yaw`` in radians, turning the same way."""

    x: float
    z: float
    k: int
    yaw: float = 0.0

    @property
    def angle(self) -> float:
        """The whole turn in radians: local (x, z) -> (x·cos + z·sin, −x·sin + z·cos)."""
        return self.k * np.pi / 2 + self.yaw

    def apply(self, points_xz: np.ndarray) -> np.ndarray:
        x, z = points_xz[..., 0], points_xz[..., 1]
        if self.yaw == 0.0:  # exact quarter turns: no rounding
            rotated = [(x, z), (z, -x), (-x, -z), (-z, x)][self.k % 4]
        else:
            c, s = np.cos(self.angle), np.sin(self.angle)
            rotated = (x * c + z * s, -x * s + z * c)
        return np.stack([rotated[0] + self.x, rotated[1] + self.z], axis=-1)


def place_parts(parts: list[Part], placement: Placement) -> list[tuple[np.ndarray, np.ndarray]]:
    """World-frame (vertices, faces) of every part."""
    meshes = []
    for part in parts:
        if len(part) == 6 and placement.yaw == 0.0:
            x0, y0, z0, x1, y1, z1 = part  # type: ignore[misc]
            corners = placement.apply(np.array([[x0, z0], [x1, z1]]))
            lo, hi = corners.min(axis=0), corners.max(axis=0)
            meshes.append(box_mesh((lo[0], y0, lo[1], hi[0], y1, hi[1])))
        else:
            verts, faces = box_mesh(part) if len(part) == 6 else part  # type: ignore[arg-type,misc]
            moved = verts.copy()
            moved[:, [0, 2]] = placement.apply(verts[:, [0, 2]])
            meshes.append((moved.astype(np.float32), faces))
    return meshes
