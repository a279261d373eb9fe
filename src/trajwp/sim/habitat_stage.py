"""What trajwp hands habitat-sim, kept apart from the backend so that it is tested where habitat-sim
does not install: the stage frame of trajwp's y-up scenes, written into trajwp's own cache folder, and
habitat-sim's collision rule."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import SceneError
from trajwp.sim.scene_io import HABITAT_STAGE_CONFIG

CACHE_ENV = "TRAJWP_CACHE_DIR"
STAGES_DIR = "habitat_stages"

# habitat-sim's collision rule (object_controls.py ObjectControls.action): a body action collided where
# the squared distance moved after the navmesh filter, plus this epsilon, is below the squared distance
# asked for.
COLLISION_EPS = 1e-5


def habitat_collided(start: np.ndarray, requested: np.ndarray, reached: np.ndarray) -> bool:
    """habitat-sim's collision flag of one filtered step (see :data:`COLLISION_EPS`)."""
    before = float(np.sum((np.asarray(requested) - start) ** 2))
    after = float(np.sum((np.asarray(reached) - start) ** 2))
    return after + COLLISION_EPS < before


def cache_dir() -> Path:
    """trajwp's own cache folder: ``$TRAJWP_CACHE_DIR``, else ``$XDG_CACHE_HOME/trajwp``, else
    ``~/.cache/trajwp`` (the XDG base directory rules: a relative ``XDG_CACHE_HOME`` is ignored).

    Raises:
        SceneError: neither variable is set and there is no home folder.
    """
    own = os.environ.get(CACHE_ENV, "").strip()
    if own:
        return Path(own).expanduser().absolute()
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    if xdg and Path(xdg).is_absolute():
        return Path(xdg) / "trajwp"
    try:
        return Path.home() / ".cache" / "trajwp"
    except RuntimeError as exc:
        raise SceneError(f"no home folder for trajwp's cache folder: set {CACHE_ENV}") from exc


def stage_config_path(scene_path: Path) -> Path:
    """Where :func:`ensure_y_up_stage` writes the stage config of ``scene_path``: in the cache folder,
    under a key of the scene's absolute path, with the scene's own stem (habitat-sim's stage name)."""
    scene = Path(scene_path).absolute()
    key = hashlib.sha256(str(scene).encode()).hexdigest()[:16]
    return cache_dir() / STAGES_DIR / key / f"{scene.stem}.stage_config.json"


def ensure_y_up_stage(scene_path: Path) -> Path:
    """The stage config that makes habitat-sim load ``scene_path`` y-up, in trajwp's cache folder
    (:func:`stage_config_path`); nothing is written beside the scene.

    habitat-sim treats a bare ``.glb`` stage as an MP3D mesh with gravity along -Z
    (``StageAttributesManager::setDefaultAssetNameBasedAttributes``), right for MP3D, wrong for trajwp's
    y-up scenes, so the config names the y-up frame. A config beside the scan would be read for that
    file by every later habitat-sim load of it (``AbstractAttributesManager::createFromJsonOrDefaultInternal``
    looks for ``<stem>.stage_config.json`` first), so it is kept out of the user's folder. Its
    ``render_asset`` and ``nav_asset`` are absolute paths (habitat-sim joins a relative one to the
    config's folder), ``nav_asset`` only where a ``<stem>.navmesh`` lies beside the scene (habitat-sim
    would look for it beside the config).

    Raises:
        SceneError: the cache folder cannot be written.
    """
    scene = Path(scene_path).absolute()
    config = stage_config_path(scene)
    wanted = HABITAT_STAGE_CONFIG | {"render_asset": str(scene)}
    navmesh = scene.with_suffix(".navmesh")
    if navmesh.is_file():
        wanted["nav_asset"] = str(navmesh)
    try:
        current = json.loads(config.read_text()) if config.is_file() else None
    except (OSError, ValueError):  # a damaged one is written again
        current = None
    if current != wanted:
        try:
            config.parent.mkdir(parents=True, exist_ok=True)
            write_bytes_atomic(config, json.dumps(wanted, indent=1).encode())
        except OSError as exc:
            raise SceneError(
                f"{config}: cannot write habitat-sim's stage config into trajwp's cache folder "
                f"({exc.strerror or exc}; {CACHE_ENV} chooses another)"
            ) from exc
    return config
