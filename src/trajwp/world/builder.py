"""Building a :class:`~trajwp.sim.scene.Scene` object by object (the generator uses it; so can tests
and users who script their own scenes)."""

from __future__ import annotations

import numpy as np

from trajwp.sim.scene import Room, Scene, SceneObject
from trajwp.sim.semantics import SurfaceStyle, surface_style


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

    def add(
        self,
        category: str,
        room: Room | None,
        meshes: list[tuple[np.ndarray, np.ndarray]],
        style: SurfaceStyle | None = None,
        material: str | None = None,
    ) -> int:
        """Add one object; returns its id.

        Args:
            style: its colour, colour name and texture; None takes the category's (and the room's for
                floors and walls) and records no colour name of its own.
            material: the material an instruction may call it by (with ``style``).
        """
        object_id = len(self.objects) + 1
        own = style is not None
        style = style or surface_style(category, room.type if room else None)
        index = self.counts[category] = self.counts.get(category, 0) + 1
        self.objects[object_id] = SceneObject(
            id=object_id,
            category=category,
            room=room.id if room else -1,
            name=f"{category.replace(' ', '_')}_{index}",
            rgb=style.rgb,
            texture=int(style.texture),
            colour=style.colour_name if own else None,
            material=material if own else None,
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
