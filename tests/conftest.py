"""Shared test scenes: an analytic box room, an L-shaped corridor, generated apartments."""

from __future__ import annotations

import numpy as np
import pytest

from trajwp.sim.builder import SceneBuilder
from trajwp.sim.furniture import box_mesh, quad_mesh
from trajwp.sim.procedural import generate_apartment
from trajwp.sim.scene import Room, Scene

WALL = 0.1


def walls_around(polygon: list[tuple[float, float]], height: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Wall boxes just outside every axis-aligned edge of ``polygon`` (x, z), so that the inner wall
    faces lie exactly on the edges; each box runs on by one wall thickness to close the corners."""
    from matplotlib.path import Path

    outline = Path(polygon)
    meshes = []
    for (x0, z0), (x1, z1) in zip(polygon, [*polygon[1:], polygon[0]], strict=True):
        mx, mz = 0.5 * (x0 + x1), 0.5 * (z0 + z1)
        if abs(z0 - z1) < 1e-9:  # along x
            outward = 1.0 if not outline.contains_point((mx, mz + 0.01)) else -1.0
            a, b = sorted((z0, z0 + outward * WALL))
            lo, hi = sorted((x0, x1))
            meshes.append(box_mesh((lo - WALL, 0.0, a, hi + WALL, height, b)))
        else:  # along z
            outward = 1.0 if not outline.contains_point((mx + 0.01, mz)) else -1.0
            a, b = sorted((x0, x0 + outward * WALL))
            lo, hi = sorted((z0, z1))
            meshes.append(box_mesh((a, 0.0, lo - WALL, b, height, hi + WALL)))
    return meshes


def build_scene(
    floors: list[tuple[float, float, float, float]],
    polygon: list[tuple[float, float]],
    height: float = 3.0,
    extra: list[tuple[str, tuple | list]] | None = None,
) -> Scene:
    """Floors (x0, z0, x1, z1), walls around ``polygon``, a ceiling, and extra objects: (category, box) or
    (category, [(vertices, faces), ...])."""
    room = Room(
        0,
        "living room",
        (
            min(p[0] for p in polygon),
            min(p[1] for p in polygon),
            max(p[0] for p in polygon),
            max(p[1] for p in polygon),
        ),
    )
    builder = SceneBuilder()
    builder.add("floor", room, [quad_mesh(*f, 0.0, up=True) for f in floors])
    builder.add("ceiling", room, [quad_mesh(*f, height, up=False) for f in floors])
    if polygon:
        builder.add("wall", room, walls_around(polygon, height))
    for category, shape in extra or []:
        builder.add(category, room, shape if isinstance(shape, list) else [box_mesh(shape)])
    return builder.build([room], doors=[], metadata={})


BOX_ROOM = (-2.0, -2.5, 2.0, 2.5)  # x0, z0, x1, z1
BOX_HEIGHT = 3.0


@pytest.fixture(scope="session")
def box_room() -> Scene:
    x0, z0, x1, z1 = BOX_ROOM
    return build_scene([BOX_ROOM], [(x0, z0), (x1, z0), (x1, z1), (x0, z1)], height=BOX_HEIGHT)


L_POLYGON = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (8.0, 10.0), (8.0, 2.0), (0.0, 2.0)]


@pytest.fixture(scope="session")
def l_corridor() -> Scene:
    return build_scene([(0.0, 0.0, 10.0, 2.0), (8.0, 2.0, 10.0, 10.0)], L_POLYGON)


@pytest.fixture(scope="session")
def apartments() -> dict[int, Scene]:
    return {seed: generate_apartment(seed) for seed in range(4)}


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """A small embedded benchmark: 2 train scenes, 1 val_unseen scene."""
    from trajwp.data.dataset import DatasetConfig, generate_dataset

    out = tmp_path_factory.mktemp("dataset")
    config = DatasetConfig(
        train_scenes=2, val_unseen_scenes=1, episodes_per_scene=8, val_seen_per_scene=3, seed=3, two_storey_share=0.0
    )
    manifest = generate_dataset(out, config, workers=2)
    return out, manifest


def _small_collect_config():
    from trajwp.data.demonstrations import DemonstrationConfig
    from trajwp.data.twp_samples import CollectConfig

    return CollectConfig(resolution=32, demonstrations=DemonstrationConfig(sources_per_scene=2))


SMALL_COLLECT = _small_collect_config()


@pytest.fixture(scope="session")
def small_shards(small_dataset, tmp_path_factory):
    """TWP shards of the small benchmark's train split at 32² (and the collect stats)."""
    from trajwp.data.collect import collect

    out = tmp_path_factory.mktemp("shards")
    stats = collect(small_dataset[0], "train", out, SMALL_COLLECT, workers=2)
    return out, stats


@pytest.fixture(scope="session")
def tiny_reproduction(tmp_path_factory):
    """``trajwp reproduce --preset tiny`` run once, uninterrupted: (folder, record, stage flags)."""
    from trajwp.pipeline.presets import PRESETS
    from trajwp.pipeline.reproduce import reproduce

    out = tmp_path_factory.mktemp("reproduce") / "tiny"
    reached: list[tuple[str, bool]] = []
    record = reproduce(out, PRESETS["tiny"], on_stage=lambda i, stage, skipped: reached.append((stage.name, skipped)))
    return out, record, reached
