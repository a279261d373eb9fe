"""The scene type: a triangle mesh whose every triangle carries its object, category and room.

Files are read and written by :mod:`trajwp.sim.scene_io`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from trajwp.errors import SceneError
from trajwp.sim.semantics import CATEGORY_ID, UNKNOWN_STYLE, Texture

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Room:
    """An axis-aligned room: ``rect`` = (x0, z0, x1, z1) in metres on the floor plane, its floor at
    height ``floor`` (the upper storey's rooms of a house stand above the ground storey's)."""

    id: int
    type: str
    rect: tuple[float, float, float, float]
    floor: float = 0.0

    def contains(self, x: float, z: float) -> bool:
        x0, z0, x1, z1 = self.rect
        return x0 <= x <= x1 and z0 <= z <= z1

    @property
    def center(self) -> tuple[float, float]:
        x0, z0, x1, z1 = self.rect
        return (0.5 * (x0 + x1), 0.5 * (z0 + z1))

    @property
    def area(self) -> float:
        x0, z0, x1, z1 = self.rect
        return (x1 - x0) * (z1 - z0)


@dataclass(frozen=True)
class SceneObject:
    """One object instance: its id (> 0), category name, room id (-1 for none) and surface style;
    ``colour`` and ``material`` name the style in words where it differs from its category's (the
    ``cluttered`` scenes draw them per piece), None where the category's own applies."""

    id: int
    category: str
    room: int
    name: str
    rgb: tuple[int, int, int] = UNKNOWN_STYLE.rgb
    texture: int = int(Texture.PLAIN)
    colour: str | None = None
    material: str | None = None


@dataclass
class Scene:
    """A triangle mesh with per-triangle semantics, in the world frame (metres, y up).

    Attributes:
        vertices: (V, 3) float32 positions.
        faces: (F, 3) int32 vertex indices.
        face_object: (F,) int32 object id of every triangle (a key of ``objects``).
        face_colors: (F, 3) uint8 base colour of every triangle.
        face_texture: (F,) uint8 :class:`Texture` code of every triangle.
        objects: object id -> :class:`SceneObject`.
        rooms: the rooms (empty for a scan without semantics).
        floor_height: y of the walkable floor in metres.
        doors: door openings, each {"rooms": [a, b], "axis": "x"|"z", "line": float, "span": [lo, hi]}.
        metadata: free-form provenance (seed, generator version, source file, up axis).
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_object: np.ndarray
    face_colors: np.ndarray
    face_texture: np.ndarray
    objects: dict[int, SceneObject]
    rooms: list[Room] = field(default_factory=list)
    floor_height: float = 0.0
    doors: list[dict[str, Any]] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32)
        self.face_object = np.asarray(self.face_object, dtype=np.int32)
        self.face_colors = np.asarray(self.face_colors, dtype=np.uint8)
        self.face_texture = np.asarray(self.face_texture, dtype=np.uint8)
        n = len(self.faces)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise SceneError(f"scene vertices must have shape (V, 3), got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or n == 0:
            raise SceneError(f"scene faces must have shape (F, 3) with F > 0, got {self.faces.shape}")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise SceneError("scene faces index vertices out of range")
        if not np.all(np.isfinite(self.vertices)):
            raise SceneError("scene vertices contain NaN or infinite coordinates")
        for name, arr in (("face_object", self.face_object), ("face_texture", self.face_texture)):
            if arr.shape != (n,):
                raise SceneError(f"scene {name} must have shape ({n},), got {arr.shape}")
        if self.face_colors.shape != (n, 3):
            raise SceneError(f"scene face_colors must have shape ({n}, 3), got {self.face_colors.shape}")
        unknown = set(np.unique(self.face_object).tolist()) - set(self.objects)
        if unknown:
            raise SceneError(f"scene faces name objects {sorted(unknown)[:5]} that are not in its objects")

    @cached_property
    def face_category_id(self) -> np.ndarray:
        """(F,) int32 category id (see ``semantics.CATEGORIES``) of every triangle."""
        return self.object_category_lut[self.face_object]

    @cached_property
    def face_room(self) -> np.ndarray:
        """(F,) int32 room id of every triangle, -1 outside any room."""
        lut = np.full(max(self.objects) + 1, -1, dtype=np.int32)
        for obj in self.objects.values():
            lut[obj.id] = obj.room
        return lut[self.face_object]

    @cached_property
    def object_category_lut(self) -> np.ndarray:
        """(max_id + 2,) int32 category id by object id; the last entry (index -1) is 0 for "nothing"."""
        lut = np.zeros(max(self.objects) + 2, dtype=np.int32)
        for obj in self.objects.values():
            lut[obj.id] = CATEGORY_ID.get(obj.category, 0)
        return lut

    @cached_property
    def outward_normal_y(self) -> np.ndarray:
        """(F,) float64 y of every triangle's unit normal, closed parts wound inward turned outward
        (:func:`outward_normal_y`): which surfaces face up, whatever a box's winding."""
        return outward_normal_y(self.vertices, self.faces)

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(F, 3) float32 unit normals (zero for degenerate triangles)."""
        tri = self.vertices[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0).astype(np.float32)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corners in metres."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def object_bounds(self, object_id: int) -> np.ndarray:
        """(2, 3) min and max corners of one object's triangles."""
        verts = self.vertices[self.faces[self.face_object == object_id].ravel()]
        if len(verts) == 0:
            raise KeyError(f"object {object_id} has no triangles")
        return np.stack([verts.min(axis=0), verts.max(axis=0)])

    def room_at(self, x: float, z: float, y: float | None = None) -> Room | None:
        """The room containing floor point (x, z), or None; with a height ``y``, the room of the
        highest floor at most 0.5 m above it (of storeys over one plan, the one the point is on)."""
        found: Room | None = None
        for room in self.rooms:
            if not room.contains(x, z):
                continue
            if y is None:
                return room
            if room.floor <= y + 0.5 and (found is None or room.floor > found.floor):
                found = room
        return found


def outward_normal_y(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) the y of every triangle's unit normal, turned outward for closed parts wound inward.

    A closed part (triangles joined by shared vertices, every edge shared by two of them: a box, a
    cylinder) whose signed volume is negative is wound inward, and its normals are flipped; an open
    surface (a floor, a scan) keeps its winding, which scans and exporters orient towards the viewer.
    """
    from scipy import sparse
    from scipy.sparse import csgraph

    faces = np.asarray(faces, dtype=np.int64)
    n_vertices = len(vertices)
    links = sparse.coo_matrix(
        (np.ones(2 * len(faces)), (np.r_[faces[:, 0], faces[:, 1]], np.r_[faces[:, 1], faces[:, 2]])),
        shape=(n_vertices, n_vertices),
    )
    _, vertex_part = csgraph.connected_components(links, directed=False)
    part = vertex_part[faces[:, 0]]
    tri = np.asarray(vertices)[faces].astype(np.float64)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1)
    normal_y = np.divide(normal[:, 1], length, out=np.zeros(len(faces)), where=length > 0)
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    volume = np.bincount(part, weights=signed, minlength=vertex_part.max() + 1)
    edges = np.sort(np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1).reshape(-1, 2), axis=1)
    _, edge_index, counts = np.unique(edges[:, 0] * n_vertices + edges[:, 1], return_inverse=True, return_counts=True)
    open_edge = counts[edge_index.ravel()] != 2
    is_open = np.bincount(np.repeat(part, 3), weights=open_edge, minlength=len(volume)) > 0
    sign = np.where(~is_open & (volume < 0), -1.0, 1.0)
    return normal_y * sign[part]
