"""Building a :class:`~trajwp.sim.scene.Scene` object by object (the generator uses it; so can tests
and users who script their own scenes)."""

from __future__ import annotations

import numpy as np

from trajwp.sim.scene import Room, Scene, SceneObject
from trajwp.sim.semantics import surface_style


class SceneBuilder:
    """Accumulates objects, each a list of (vertices, faces) parts with one category, room and style.

    Example (a box room)::

        builder = SceneBuilder()
        builder.add("floor", room, [quad_mesh(-2, -2, 2, 2, 0.0, up=True)])
        scene = builder.build([room], doors=[], metadata={})
    """

    def __init__(self) -> None:
        self.vertices: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.face_object: list[np.ndarray] = []
        self.objects: dict[int, SceneObject] = {}
        self.offset = 0
        self.counts: dict[str, int] = {}

    def add(self, category: str, room: Room | None, meshes: list[tuple[np.ndarray, np.ndarray]]) -> int:
        object_id = len(self.objects) + 1
        style = surface_style(category, room.type if room else None)
        index = self.counts[category] = self.counts.get(category, 0) + 1
        self.objects[object_id] = SceneObject(
            id=object_id,
            category=category,
            room=room.id if room else -1,
            name=f"{category.replace(' ', '_')}_{index}",
            rgb=style.rgb,
            texture=int(style.texture),
        )
        for verts, faces in meshes:
            self.vertices.append(verts)
            self.faces.append(faces + self.offset)
            self.face_object.append(np.full(len(faces), object_id, np.int32))
            self.offset += len(verts)
        return object_id

    def build(self, rooms: list[Room], doors: list[dict], metadata: dict) -> Scene:
        face_object = np.concatenate(self.face_object)
        lut_rgb = np.zeros((len(self.objects) + 1, 3), np.uint8)
        lut_tex = np.zeros(len(self.objects) + 1, np.uint8)
        for obj in self.objects.values():
            lut_rgb[obj.id], lut_tex[obj.id] = obj.rgb, obj.texture
        return Scene(
            vertices=np.concatenate(self.vertices),
            faces=np.concatenate(self.faces),
            face_object=face_object,
            face_colors=lut_rgb[face_object],
            face_texture=lut_tex[face_object],
            objects=self.objects,
            rooms=rooms,
            floor_height=0.0,
            doors=doors,
            metadata=metadata,
        )
