"""What trajwp hands habitat-sim, kept apart from the backend so that it is tested where habitat-sim
does not install: the stage frame of trajwp's y-up scenes and habitat-sim's collision rule."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import SceneError
from trajwp.sim.scene_io import HABITAT_STAGE_CONFIG

# habitat-sim's collision rule (object_controls.py ObjectControls.action): a body action collided where
# the squared distance moved after the navmesh filter, plus this epsilon, is below the squared distance
# asked for.
COLLISION_EPS = 1e-5


def habitat_collided(start: np.ndarray, requested: np.ndarray, reached: np.ndarray) -> bool:
    """habitat-sim's collision flag of one filtered step (see :data:`COLLISION_EPS`)."""
    before = float(np.sum((np.asarray(requested) - start) ** 2))
    after = float(np.sum((np.asarray(reached) - start) ** 2))
    return after + COLLISION_EPS < before


def ensure_y_up_stage(scene_path: Path) -> Path:
    """The stage config that makes habitat-sim load ``scene_path`` y-up.

    habitat-sim treats a bare ``.glb`` stage as an MP3D mesh with gravity along -Z
    (``StageAttributesManager::setDefaultAssetNameBasedAttributes``), right for MP3D, wrong for trajwp's
    y-up scenes; it reads ``<stem>.stage_config.json`` beside the file first
    (``AbstractAttributesManager::createFromJsonOrDefaultInternal``), so that file names the y-up frame.
    """
    config = scene_path.with_name(f"{scene_path.stem}.stage_config.json")
    wanted = HABITAT_STAGE_CONFIG | {"render_asset": scene_path.name}  # save_scene writes it for scene.glb
    try:
        current = json.loads(config.read_text()) if config.is_file() else None
    except (OSError, ValueError):  # a damaged one is written again
        current = None
    if current != wanted:
        try:
            write_bytes_atomic(config, json.dumps(wanted, indent=1).encode())
        except OSError as exc:
            raise SceneError(f"{config}: cannot write habitat-sim's stage config ({exc.strerror})") from exc
    return config
