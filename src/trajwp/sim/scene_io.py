"""Reading and writing scenes.

A generated apartment is saved as ``scene.glb`` (one glTF mesh per object, named ``obj_NNNNN``, so a
viewer shows the objects) beside ``scene.json`` (rooms, objects with their category, room, colour and
texture, doors, generator settings); :func:`load_scene` reads it back unchanged. Any other
``.glb/.gltf/.obj/.ply`` mesh (an MP3D or HM3D scan, say) loads into the same type with its own colours
and, without a sidecar, one "unknown" object per mesh in the file.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import SceneError
from trajwp.sim.scene import Room, Scene, SceneObject, outward_normal_y
from trajwp.sim.semantics import ROOM_TYPES, UNKNOWN_STYLE

logger = logging.getLogger(__name__)

# habitat-sim's stage config of a trajwp scene: y up, facing -z, metres (see trajwp.sim.habitat)
HABITAT_STAGE_CONFIG = {"render_asset": "scene.glb", "up": [0, 1, 0], "front": [0, 0, -1], "units_to_meters": 1.0}

SCENE_FORMAT = "trajwp-scene"
SCENE_FORMAT_VERSION = 1
MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply")
UP_AXES = ("y", "z")
# A floor must cover at least this much area (m²) to count.
MIN_FLOOR_AREA = 1.0


def _geometry_name(object_id: int) -> str:
    return f"obj_{object_id:05d}"


def save_scene(scene: Scene, out_dir: str | os.PathLike[str]) -> Path:
    """Write ``out_dir/scene.glb``, ``out_dir/scene.json`` and ``out_dir/scene.stage_config.json`` (the
    y-up frame, for habitat-sim, which would load a bare ``.glb`` as a z-up MP3D mesh) atomically;
    returns the folder."""
    import trimesh

    out = Path(out_dir)
    glb = trimesh.Scene()
    for object_id in scene.objects:
        face_ids = np.flatnonzero(scene.face_object == object_id)
        if len(face_ids) == 0:
            continue
        used, local = np.unique(scene.faces[face_ids], return_inverse=True)
        mesh = trimesh.Trimesh(
            vertices=scene.vertices[used],
            faces=local.reshape(-1, 3),
            face_colors=np.c_[scene.face_colors[face_ids], np.full(len(face_ids), 255, np.uint8)],
            process=False,
        )
        name = _geometry_name(object_id)
        glb.add_geometry(mesh, geom_name=name, node_name=name)
    sidecar = {
        "format": SCENE_FORMAT,
        "version": SCENE_FORMAT_VERSION,
        "floor_height": scene.floor_height,
        "num_faces": len(scene.faces),
        "rooms": [
            {"id": r.id, "type": r.type, "rect": list(r.rect)} | ({"floor": r.floor} if r.floor else {})
            for r in scene.rooms
        ],
        "objects": [
            {
                "id": o.id,
                "category": o.category,
                "room": o.room,
                "name": o.name,
                "rgb": list(o.rgb),
                "texture": o.texture,
                "geometry": _geometry_name(o.id),
                **({"colour": o.colour} if o.colour is not None else {}),
                **({"material": o.material} if o.material is not None else {}),
            }
            for o in scene.objects.values()
        ],
        "doors": scene.doors,
        "metadata": scene.metadata,
    }
    write_bytes_atomic(out / "scene.glb", glb.export(file_type="glb"))
    write_bytes_atomic(out / "scene.json", json.dumps(sidecar, indent=1).encode())
    write_bytes_atomic(out / "scene.stage_config.json", json.dumps(HABITAT_STAGE_CONFIG, indent=1).encode())
    return out


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneError(f"{path}: cannot read scene semantics ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != SCENE_FORMAT:
        raise SceneError(f"{path}: not a trajwp scene file (field 'format' must be {SCENE_FORMAT!r})")
    return data


def _read_meshes(path: Path, up: str) -> list[tuple[str, Any]]:
    """(geometry name, world-frame trimesh.Trimesh) for every triangle mesh in a file."""
    import trimesh

    if not path.is_file():
        raise SceneError(f"scene file not found: {path}")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise SceneError(f"{path}: unsupported mesh type {path.suffix!r} (use one of {', '.join(MESH_SUFFIXES)})")
    if up not in UP_AXES:
        raise SceneError(f"up axis must be one of {UP_AXES}, got {up!r}")
    try:
        loaded = trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:  # trimesh raises many types for a corrupt file; the detail goes to -vv
        logger.debug("%s: trimesh could not load it", path, exc_info=True)
        raise SceneError(
            f"{path}: cannot read the mesh: the file is damaged, truncated or not a {path.suffix.lstrip('.')} file "
            "(-vv shows the reader's detail)"
        ) from exc
    meshes = []
    for node in loaded.graph.nodes_geometry:
        transform, geometry_name = loaded.graph[node]
        mesh = loaded.geometry[geometry_name]
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            continue
        mesh = mesh.copy()
        mesh.apply_transform(transform)
        if up == "z":  # file z-up (x, y, z) -> world y-up (x, z, -y), as Habitat's MP3D stages
            mesh.apply_transform(np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]]))
        meshes.append((geometry_name, mesh))
    if not meshes:
        raise SceneError(f"{path}: mesh has no triangles")
    return meshes


def _mesh_face_colors(mesh: Any) -> np.ndarray:
    """(F, 3) uint8 colours of a trimesh mesh, from its face or vertex colours or texture."""
    try:
        visual = mesh.visual
        if visual.kind == "texture":
            visual = visual.to_color()
        if visual.kind in ("face", "vertex"):
            return np.asarray(visual.face_colors)[:, :3].astype(np.uint8)
    except Exception:  # a broken texture still leaves the geometry usable
        logger.warning("could not read the colours of a mesh; using gray")
    return np.tile(np.array(UNKNOWN_STYLE.rgb, np.uint8), (len(mesh.faces), 1))


def _horizontal_triangles(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per triangle: mean y, area (m²) and whether it is near-horizontal (|n_y| > 0.95)."""
    tri = vertices[faces].astype(np.float64)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    horizontal = np.abs(cross[:, 1]) > 0.95 * np.maximum(double_area, 1e-12)
    return tri[:, :, 1].mean(axis=1), 0.5 * double_area, horizontal


def estimate_floor_height(
    vertices: np.ndarray, faces: np.ndarray, normal_y: np.ndarray | None = None
) -> tuple[float, float]:
    """The floor's y and the area (m²) of horizontal surfaces there.

    The floor is the lowest 5 cm height bin holding at least half the area of the fullest bin of
    upward-facing near-horizontal triangles (the ground storey of a multi-storey scan, not the slab
    over it); the returned height is their area-weighted mean. A mesh with no upward-facing floor
    (inverted winding) falls back to the fullest bin of any-facing ones in its lower half.

    Args:
        normal_y: (F,) the triangles' :func:`~trajwp.sim.scene.outward_normal_y`, where already known.
    """
    y, area, horizontal = _horizontal_triangles(vertices, faces)
    y_min, y_max = float(vertices[:, 1].min()), float(vertices[:, 1].max())
    normal_y = outward_normal_y(vertices, faces) if normal_y is None else normal_y
    facing_up = horizontal & (normal_y > 0.95)
    if area[facing_up].sum() >= MIN_FLOOR_AREA:
        bins = np.floor((y[facing_up] - y_min) / 0.05).astype(int)
        weights = area[facing_up]
        per_bin = np.bincount(bins, weights=weights)
        lowest = int(np.flatnonzero(per_bin >= 0.5 * per_bin.max())[0])
        near = np.abs(bins - lowest) <= 1
        return float(np.average(y[facing_up][near], weights=weights[near])), float(weights[near].sum())
    candidates = horizontal & (y <= y_min + 0.5 * (y_max - y_min) + 0.05)
    if not np.any(candidates):
        return y_min, 0.0
    bins = np.floor((y[candidates] - y_min) / 0.05).astype(int)
    weights = area[candidates]
    best = int(np.argmax(np.bincount(bins, weights=weights)))
    near = np.abs(bins - best) <= 1
    height = float(np.average(y[candidates][near], weights=weights[near]))
    return height, float(weights[near].sum())


def _check_floor(path: Path, scene: Scene, floor_height: float | None) -> float:
    vertices, faces = scene.vertices, scene.faces
    estimated, area = estimate_floor_height(vertices, faces, scene.outward_normal_y)
    if floor_height is None:
        if area < MIN_FLOOR_AREA:
            raise SceneError(
                f"{path}: no floor found (horizontal surfaces in the lower half cover {area:.2f} m²); "
                "is the up axis right? try --up z or --up y"
            )
        return estimated
    y, areas, horizontal = _horizontal_triangles(vertices, faces)
    if areas[horizontal & (np.abs(y - floor_height) < 0.1)].sum() < MIN_FLOOR_AREA:
        raise SceneError(
            f"{path}: no floor at the expected height y={floor_height:.2f} m "
            f"(the largest low horizontal surface is at y={estimated:.2f}); check --floor-height and --up"
        )
    return floor_height


def _scene_from_sidecar(glb_path: Path, json_path: Path) -> Scene:
    data = _read_json(json_path)
    by_name = dict(_read_meshes(glb_path, "y"))
    vertices, faces, face_object, colors, textures = [], [], [], [], []
    objects: dict[int, SceneObject] = {}
    offset = 0
    for i, entry in enumerate(data.get("objects", [])):
        try:
            obj = SceneObject(
                id=int(entry["id"]),
                category=str(entry["category"]),
                room=int(entry["room"]),
                name=str(entry["name"]),
                rgb=tuple(int(c) for c in entry["rgb"]),
                texture=int(entry["texture"]),
                colour=None if entry.get("colour") is None else str(entry["colour"]),
                material=None if entry.get("material") is None else str(entry["material"]),
            )
            geometry = entry["geometry"]
        except (KeyError, TypeError, ValueError) as exc:
            raise SceneError(f"{json_path}: objects[{i}] has a missing or bad field ({exc!r})") from exc
        objects[obj.id] = obj
        mesh = by_name.get(geometry)
        if mesh is None:
            continue
        n = len(mesh.faces)
        vertices.append(np.asarray(mesh.vertices, np.float32))
        faces.append(np.asarray(mesh.faces) + offset)
        offset += len(mesh.vertices)
        face_object.append(np.full(n, obj.id, np.int32))
        colors.append(np.tile(np.array(obj.rgb, np.uint8), (n, 1)))
        textures.append(np.full(n, obj.texture, np.uint8))
    if not faces:
        raise SceneError(f"{glb_path}: none of the objects named in {json_path.name} is in the mesh")
    if sum(len(f) for f in faces) != data.get("num_faces"):
        raise SceneError(f"{glb_path}: triangle count does not match num_faces in {json_path.name}")
    rooms = []
    for i, entry in enumerate(data.get("rooms", [])):
        try:
            rooms.append(
                Room(
                    int(entry["id"]),
                    str(entry["type"]),
                    tuple(float(v) for v in entry["rect"]),
                    float(entry.get("floor", 0.0)),
                )
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise SceneError(f"{json_path}: rooms[{i}] has a missing or bad field ({exc!r})") from exc
        if rooms[-1].type not in ROOM_TYPES:
            raise SceneError(f"{json_path}: rooms[{i}].type {rooms[-1].type!r} is not one of {ROOM_TYPES}")
    return Scene(
        vertices=np.concatenate(vertices),
        faces=np.concatenate(faces),
        face_object=np.concatenate(face_object),
        face_colors=np.concatenate(colors),
        face_texture=np.concatenate(textures),
        objects=objects,
        rooms=rooms,
        floor_height=float(data.get("floor_height", 0.0)),
        doors=list(data.get("doors", [])),
        metadata=dict(data.get("metadata", {})),
    )


def load_mesh(path: str | os.PathLike[str], up: str = "y", floor_height: float | None = None) -> Scene:
    """Load any ``.glb/.gltf/.obj/.ply`` mesh as a scene without room semantics.

    Args:
        path: the mesh file.
        up: the file's up axis, "y" (glTF's specification) or "z" (MP3D / HM3D scans, many Habitat stages).
        floor_height: y of the floor in the world frame (metres) after the up-axis conversion; None
            estimates it from the largest low horizontal surface.

    Raises:
        SceneError: the file is missing, unreadable, has no triangles, or has no floor at the height.
    """
    path = Path(path)
    meshes = _read_meshes(path, up)
    vertices, faces, face_object, colors = [], [], [], []
    objects: dict[int, SceneObject] = {}
    offset = 0
    for object_id, (name, mesh) in enumerate(meshes, start=1):
        objects[object_id] = SceneObject(object_id, "unknown", -1, str(name))
        vertices.append(np.asarray(mesh.vertices, np.float32))
        faces.append(np.asarray(mesh.faces) + offset)
        offset += len(mesh.vertices)
        face_object.append(np.full(len(mesh.faces), object_id, np.int32))
        colors.append(_mesh_face_colors(mesh))
    all_faces = np.concatenate(faces)
    scene = Scene(
        vertices=np.concatenate(vertices),
        faces=all_faces,
        face_object=np.concatenate(face_object),
        face_colors=np.concatenate(colors),
        face_texture=np.zeros(len(all_faces), np.uint8),
        objects=objects,
        metadata={"source": str(path), "up": up},
    )
    scene.floor_height = height = _check_floor(path, scene, floor_height)
    upper = upper_floor_area(scene)
    if upper >= MIN_FLOOR_AREA:
        logger.info("%s: %.1f m² of floor 1.5 m or more above y=%.2f: a layered navigable space", path, upper, height)
        scene.metadata["navigable_space"] = "layered"
    return scene


def upper_floor_area(scene: Scene, cell: float = 0.2) -> float:
    """m² of upward-facing near-horizontal surface 1.5 m or more above the floor (another storey, a
    landing) wide enough to stand on (strips narrower than 3 cells, 0.6 m, such as wall tops, do not count):
    where a scan has it, one floor height cannot describe it."""
    from scipy import ndimage

    from trajwp.sim.navgrid import surface_points

    y, _, horizontal = _horizontal_triangles(scene.vertices, scene.faces)
    up = scene.outward_normal_y > 0.95
    chosen = horizontal & up & (y >= scene.floor_height + 1.5)
    if not chosen.any():
        return 0.0
    points = surface_points(scene.vertices[scene.faces[chosen]], cell / 2)[:, [0, 2]]
    cells = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    grid = np.zeros(cells.max(axis=0) + 1, bool)
    grid[cells[:, 0], cells[:, 1]] = True
    wide = ndimage.binary_erosion(grid, np.ones((3, 3), bool))
    return float(wide.sum()) * cell**2


def load_scene(path: str | os.PathLike[str], up: str = "y", floor_height: float | None = None) -> Scene:
    """Load a scene: a generated scene folder (``scene.glb`` + ``scene.json``), a ``.glb`` with a
    trajwp sidecar of the same stem, or any mesh file (see :func:`load_mesh`)."""
    path = Path(path)
    if path.is_dir():
        glb, sidecar = path / "scene.glb", path / "scene.json"
        if not glb.is_file() or not sidecar.is_file():
            raise SceneError(f"{path}: a scene folder must hold scene.glb and scene.json")
    else:
        glb, sidecar = path, path.with_suffix(".json")
        if path.suffix.lower() != ".glb" or not sidecar.is_file():
            return load_mesh(path, up=up, floor_height=floor_height)
    if floor_height is not None:
        raise SceneError(
            f"{path}: a floor height is given, but {sidecar.name} already fixes the scene's floor "
            "(the floor height applies to bare mesh files)"
        )
    return _scene_from_sidecar(glb, sidecar)


def scene_up_axis(scene_path: Path) -> str:
    """The up axis of a scene file: "y" for a trajwp scene (a ``scene.json`` sidecar of the same stem), "z" for an MP3D /
    HM3D scan."""
    sidecar = scene_path.with_suffix(".json")
    try:
        return "y" if sidecar.is_file() and "format" in json.loads(sidecar.read_text()) else "z"
    except (OSError, ValueError):
        return "z"


def load_episode_scene(path: str | os.PathLike[str]) -> Scene:
    """The scene an episode's ``scene_id`` names: a trajwp scene as saved, a bare scan turned y-up as
    habitat-sim turns MP3D's and HM3D's (:func:`scene_up_axis`), so the episode's coordinates land on it."""
    path = Path(path)
    return load_scene(path, up=scene_up_axis(path))
