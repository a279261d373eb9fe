"""Shared test scenes (an analytic box room and its camera table, an L-shaped corridor, generated apartments),
datasets and shards, the stand-in habitat-sim, the real R2R-CE episode and the bad-input corpus. Test
modules share these (and ``tiny_configs``) rather than import one another."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from trajwp.sim.config import CameraConfig
from trajwp.sim.scene import Room, Scene
from trajwp.world.builder import SceneBuilder
from trajwp.world.furniture import box_mesh, quad_mesh
from trajwp.world.procedural import generate_apartment

WALL = 0.1


@pytest.fixture(autouse=True)
def _seeded_global_generators():
    """Every test starts from the same global torch and ``random`` state, whatever ran before it in this
    process: an untrained model's weights, and so its candidates, do not depend on the test order (the
    library draws NumPy numbers from its own seeded generators only)."""
    import random

    import torch

    random.seed(0)
    torch.manual_seed(0)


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


# The box room seen from (0.5, 0, -1.5), where every wall is at another distance: the depth at the centre of
# each view names its wall (tests/test_camera_conventions.py checks the table against the room's walls).
POSITION = (0.5, 0.0, -1.5)
R3 = math.sqrt(3.0)
# Heading 0, view i facing yaw -30°·i: (wall, depth at the view's centre).
AT_HEADING_0 = [
    ("-z", 1.0),
    ("-z", 2 / R3),
    ("+x", R3),
    ("+x", 1.5),
    ("+x", R3),
    ("+x", 3.0),
    ("+z", 4.0),
    ("+z", 8 / R3),
    ("-x", 5 / R3),
    ("-x", 2.5),
    ("-z", 2.0),
    ("-z", 2 / R3),
]
CAMERA = CameraConfig(resolution=9, threads=1)  # odd: a pixel on the optical axis


def expected_depths(heading_deg: float) -> np.ndarray:
    """A heading of +90° (facing -x) turns view i into what view i - 3 sees at heading 0."""
    shift = round(heading_deg / 30.0)
    return np.array([AT_HEADING_0[(i - shift) % 12][1] for i in range(12)])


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


@pytest.fixture
def fake_habitat(monkeypatch, tmp_path):
    """(the stand-in habitat_sim module, trajwp.sim.habitat imported over it); trajwp's cache folder in
    ``tmp_path/cache``."""
    import importlib
    import sys

    import trajwp.sim
    from fake_habitat_sim import fake_habitat_module

    stub = fake_habitat_module()
    monkeypatch.setenv("TRAJWP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setitem(sys.modules, "habitat_sim", stub)
    monkeypatch.delitem(sys.modules, "trajwp.sim.habitat", raising=False)
    monkeypatch.delattr(trajwp.sim, "habitat", raising=False)
    module = importlib.import_module("trajwp.sim.habitat")
    yield stub, module
    sys.modules.pop("trajwp.sim.habitat", None)
    trajwp.sim.__dict__.pop("habitat", None)


REAL_EPISODE = {  # the real val-unseen episode quoted in REFERENCE.md
    "episode_id": 1,
    "trajectory_id": 4,
    "scene_id": "mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb",
    "start_position": [15.0686, 0.1716, -4.4848],
    "start_rotation": [0, 0.6199, 0, -0.7847],
    "info": {"geodesic_distance": 7.96},
    "goals": [{"position": [13.0464, 0.1716, 1.8740], "radius": 3.0}],
    "reference_path": [
        [15.0686, 0.1716, -4.4848],
        [14.0, 0.1716, -2.0],
        [13.5, 0.1716, 0.0],
        [13.0464, 0.1716, 1.8740],
    ],
    "instruction": {
        "instruction_text": "Exit the bedroom and turn left. Walk straight passing the gray couch and stop near the rug.",
        "instruction_tokens": [5, 6, 7],
    },
}


# -- the bad-input corpus and the one-line-error checks of tests/test_bad_input*.py -------------------


def run_cli(capsys, argv: list[str]) -> tuple[int, str, str]:
    """Run ``trajwp argv`` in-process: (exit code, stdout, stderr)."""
    from trajwp.cli.main import main

    try:
        code = main(argv)
    except SystemExit as exit_info:  # argparse's refusals go through CommandParser.error
        code = exit_info.code
    captured = capsys.readouterr()
    return int(code or 0), captured.out, captured.err


def assert_user_error(code: int, err: str, expected: str = "") -> None:
    """Exit 2, one line, "trajwp: error:", the expected words, no traceback or internal error."""
    lines = err.strip().splitlines()
    assert code == 2, err
    assert "Traceback" not in err and "internal error" not in err, err
    assert len(lines) == 1 and lines[0].startswith("trajwp: error:"), err
    assert expected.lower() in lines[0].lower(), err


def digest(path: Path) -> str:
    """SHA-256 of a file, or of a folder's file names and contents in order."""
    if path.is_dir():
        return hashlib.sha256(
            b"".join(p.name.encode() + p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file())
        ).hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def corpus(small_dataset, small_shards, tmp_path_factory):
    """The bad-input corpus: good inputs to spoil, and spoiled ones (a garbage file, a corrupt checkpoint,
    swapped and damaged shards, configs of the wrong types); one per test module that asks for it."""
    import shutil

    import yaml

    from tiny_configs import TINY_TWP
    from trajwp.models.checkpoint import save_checkpoint
    from trajwp.models.cwp import CWP
    from trajwp.models.predictor_config import CWPConfig, EncoderConfig
    from trajwp.models.twp import TWP
    from trajwp.models.weights import WEIGHTS_FILE

    root = tmp_path_factory.mktemp("bad_input")
    data = small_dataset[0]
    shards = root / "shards"
    shutil.copytree(small_shards[0], shards)
    scene = next((data / "scenes").iterdir())
    twp = root / "twp"
    save_checkpoint(twp, "twp", TWP(TINY_TWP))
    save_checkpoint(root / "cwp", "cwp", CWP(CWPConfig(encoder=EncoderConfig(rgb="none", image_size=16, hidden=32))))
    corrupt = root / "twp_corrupt"
    shutil.copytree(twp, corrupt)
    blob = bytearray((corrupt / WEIGHTS_FILE).read_bytes())
    middle = len(blob) // 2
    blob[middle : middle + 64] = b"\xff" * 64  # 0xffffffff is a float32 NaN
    (corrupt / WEIGHTS_FILE).write_bytes(bytes(blob))
    for name, change in {
        "twp_horizon_text": {"horizon": "twelve"},
        "twp_horizon_half": {"horizon": 12.5},
    }.items():
        shutil.copytree(twp, root / name)
        config = json.loads((twp / "config.json").read_text())
        config["config"] |= change
        (root / name / "config.json").write_text(json.dumps(config))
    shutil.copytree(twp, root / "twp_truncated")
    (root / "twp_truncated" / WEIGHTS_FILE).write_bytes((twp / WEIGHTS_FILE).read_bytes()[:100])
    shutil.copytree(twp, root / "twp_kind")
    config = json.loads((twp / "config.json").read_text())
    (root / "twp_kind" / "config.json").write_text(json.dumps(config | {"model": "transformer"}))
    files = sorted(shards.glob("*.zarr.zip"))
    swapped = root / "shards_swapped"
    shutil.copytree(shards, swapped)
    shutil.copyfile(files[1], swapped / files[0].name)  # a valid shard, but another scene's
    flipped = root / "shards_flipped"
    shutil.copytree(shards, flipped)
    target = flipped / files[0].name
    blob = bytearray(target.read_bytes())
    blob[len(blob) // 3] ^= 0xFF
    target.write_bytes(bytes(blob))
    garbage = root / "garbage.txt"
    garbage.write_text("not what you think\n")
    configs = {
        "iterations_text": {"refinement": {"iterations": "thirty"}},
        "horizon_half": {"horizon": 12.5},
        "epochs_text": {"train": {"epochs": "two"}},
        "lr_list": {"train": {"lr": [1, 2]}},
        "unknown_section": {"optimiser": {"lr": 0.1}},
        "unknown_kind": {"model": {"encoder": {"rgb": "vit"}}},
        "seed_negative": {"seed": -4},
        "lr_nan": {"train": {"lr": float("nan")}},
    }
    for name, content in configs.items():
        (root / f"{name}.yaml").write_text(yaml.safe_dump(content))
    return {
        "root": root,
        "data": data,
        "scene": scene,
        "shards": shards,
        "twp": twp,
        "garbage": garbage,
        "point": _navigable_point(scene),
        "shard_scene": files[0].name.removesuffix(".zarr.zip"),
    }


def _navigable_point(scene: Path) -> list[str]:
    from trajwp.sim.pathfinder import PathFinder
    from trajwp.sim.scene_io import load_scene

    pf = PathFinder(load_scene(scene))
    return [f"{v:.3f}" for v in pf.random_navigable_point(np.random.default_rng(0))]
