"""Scenes: the generator's promises, determinism, the glb round trip, mesh loading and its errors."""

from collections import Counter

import numpy as np
import pytest
import trimesh

from trajwp.errors import SceneError
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.scene_io import load_mesh, load_scene, save_scene
from trajwp.sim.semantics import FURNITURE_CATEGORIES, ROOM_TYPES
from trajwp.world.procedural import ApartmentConfig, generate_apartment

GENERATOR_SEEDS = range(12)


@pytest.fixture(scope="module")
def many_apartments():
    return [generate_apartment(seed) for seed in GENERATOR_SEEDS]


def test_same_seed_same_scene_other_seed_other_scene():
    a, b, c = generate_apartment(3), generate_apartment(3), generate_apartment(4)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.face_object, b.face_object)
    assert a.rooms == b.rooms and a.objects == b.objects
    assert a.vertices.shape != c.vertices.shape or not np.array_equal(a.vertices, c.vertices)


def test_apartments_keep_the_generator_promises(many_apartments):
    categories, room_types = Counter(), Counter()
    cfg = ApartmentConfig.preset("cluttered")
    for scene in many_apartments:
        assert cfg.min_rooms <= len(scene.rooms) <= cfg.max_rooms
        lo, hi = scene.bounds
        assert hi[0] - lo[0] <= cfg.max_footprint[0] + 1e-3 and hi[2] - lo[2] <= cfg.max_footprint[1] + 1e-3
        assert 2.5 - 1e-6 <= scene.metadata["wall_height"] <= 3.0 + 1e-6
        assert hi[1] == pytest.approx(scene.metadata["wall_height"], abs=1e-4)
        for door in scene.doors:
            width = door["span"][1] - door["span"][0]
            assert 0.8 - 1e-6 <= width <= 1.2 + 1e-6 or (door.get("open_plan") and width > 1.2)
        categories.update(o.category for o in scene.objects.values())
        room_types.update(r.type for r in scene.rooms)
        # Every triangle has an object, hence a category and a room.
        assert set(np.unique(scene.face_object)) <= set(scene.objects)
        assert np.all(scene.face_category_id > 0)
        assert np.all(scene.face_room >= 0)
    assert set(room_types) == set(ROOM_TYPES)
    furniture = set(categories) & set(FURNITURE_CATEGORIES)
    assert len(furniture) >= 14, sorted(furniture)


def test_every_room_is_reachable_through_its_doors(many_apartments):
    for scene in many_apartments[:6]:
        pf = PathFinder(scene)
        main = pf.largest_island
        for room in scene.rooms:
            x0, z0, x1, z1 = room.rect
            rows, cols = np.indices(pf.shape)
            xs = pf.origin[0] + (cols + 0.5) * pf.cell_size
            zs = pf.origin[1] + (rows + 0.5) * pf.cell_size
            inside = (xs > x0) & (xs < x1) & (zs > z0) & (zs < z1)
            assert np.any(pf.islands[inside] == main), f"seed {scene.metadata['seed']}: {room.type} unreachable"


def test_low_obstacles_make_visible_but_unreachable_regions(many_apartments):
    enclosed = 0
    for scene in many_apartments:
        if not any(o.category == "low wall" for o in scene.objects.values()):
            continue
        pf = PathFinder(scene)
        small = [
            i + 1
            for i, size in enumerate(pf.island_sizes)
            if i + 1 != pf.largest_island and size * pf.cell_size**2 > 1.0
        ]
        enclosed += bool(small)
    assert enclosed >= 1


def test_glb_round_trip_keeps_geometry_and_semantics(tmp_path):
    scene = generate_apartment(5)
    save_scene(scene, tmp_path / "s")
    loaded = load_scene(tmp_path / "s")
    for name in ("vertices", "faces", "face_object", "face_colors", "face_texture"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(scene, name), err_msg=name)
    assert loaded.objects == scene.objects
    assert loaded.rooms == scene.rooms
    assert loaded.doors == scene.doors
    assert loaded.floor_height == scene.floor_height and loaded.metadata == scene.metadata
    # The glb alone is a normal mesh file: one named mesh per object.
    raw = trimesh.load(tmp_path / "s" / "scene.glb", force="scene")
    assert len(raw.geometry) == len(scene.objects)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
def test_any_mesh_file_loads_without_semantics(tmp_path, box_room, suffix):
    mesh = trimesh.Trimesh(box_room.vertices, box_room.faces, process=False)
    path = tmp_path / f"room{suffix}"
    mesh.export(path)
    scene = load_mesh(path)
    assert scene.floor_height == pytest.approx(0.0, abs=1e-4)
    assert len(scene.faces) == len(box_room.faces)
    assert {o.category for o in scene.objects.values()} == {"unknown"}
    assert PathFinder(scene).is_navigable([0.0, 0.0, 0.0])


def test_z_up_meshes_load_with_up_z(tmp_path, box_room):
    # A z-up file: world (x, y, z) stored as (x, -z, y).
    v = box_room.vertices
    z_up = np.c_[v[:, 0], -v[:, 2], v[:, 1]]
    path = tmp_path / "zup.ply"
    trimesh.Trimesh(z_up, box_room.faces, process=False).export(path)
    scene = load_mesh(path, up="z")
    np.testing.assert_allclose(scene.vertices, box_room.vertices, atol=1e-5)
    assert PathFinder(scene).is_navigable([0.5, 0.0, -1.0])
    with pytest.raises(SceneError, match="no floor at the expected height"):
        load_mesh(path, up="y", floor_height=0.0)  # read the wrong way up, nothing horizontal at y = 0


def test_missing_corrupt_and_floorless_meshes_are_clear_errors(tmp_path):
    with pytest.raises(SceneError, match="not found"):
        load_scene(tmp_path / "nothing.glb")
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF not really")
    with pytest.raises(SceneError, match=r"broken\.glb"):
        load_scene(bad)
    wall_only = tmp_path / "wall.obj"
    trimesh.creation.box((0.1, 3.0, 4.0)).export(wall_only)
    with pytest.raises(SceneError, match="no floor"):
        load_scene(wall_only)
    with pytest.raises(SceneError, match="expected height"):
        load_mesh(wall_only, floor_height=5.0)
    with pytest.raises(SceneError, match="unsupported"):
        (tmp_path / "x.stl").write_text("solid")
        load_scene(tmp_path / "x.stl")


def test_scene_folder_without_sidecar_is_an_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SceneError, match=r"scene\.glb and scene\.json"):
        load_scene(tmp_path / "empty")


def test_scene_validates_its_arrays(box_room):
    from dataclasses import replace

    with pytest.raises(SceneError, match="face_object"):
        replace(box_room, face_object=box_room.face_object[:-1])
    with pytest.raises(SceneError, match="not in its objects"):
        replace(box_room, face_object=np.full_like(box_room.face_object, 999))
    with pytest.raises(SceneError, match="NaN"):
        replace(box_room, vertices=np.where(np.arange(len(box_room.vertices))[:, None] == 0, np.nan, box_room.vertices))
