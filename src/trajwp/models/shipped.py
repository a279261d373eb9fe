"""The checkpoints that ship with trajwp, found by name where models load (``--ckpt shipped``,
``shipped:NAME``), as LeRobot's ``from_pretrained`` resolves a name inside the loader.

``src/trajwp/shipped/`` holds the ``small`` reproduction's models (float32), each a
``model.safetensors`` + ``config.json`` as training wrote it (the navigators name their predictors
relative to themselves, ``../twp``, and carry their ``vocab.json``), its tables and figures
(``tables/``), the train split's vocabulary (``vocab.json``) and ``PROVENANCE.json``: the preset, the
seed, the commit, each stage's record and the sha256 of the full-precision weights they came from.
Beside them: ``large/`` (the predictors at the paper's data scale, ``shipped:large/twp``) and
``encoder/`` (the navigator's view encoder trained on the default benchmark's train scenes,
``--view-encoder shipped:encoder``), each with its own ``PROVENANCE.json``.
``TRAJWP_SHIPPED_DIR`` points ``shipped`` at another folder of that layout (e.g. one ``trajwp ship``
wrote from your own run: :mod:`trajwp.pipeline.ship`).
"""

from __future__ import annotations

import os
from pathlib import Path

from trajwp.errors import TrajwpError
from trajwp.models.weights import WEIGHTS_FILE

SHIPPED_DIR = Path(__file__).resolve().parent.parent / "shipped"
SHIPPED_DIR_VARIABLE = "TRAJWP_SHIPPED_DIR"
SHIPPED = "shipped"
PROVENANCE_FILE = "PROVENANCE.json"
MODELS = ("twp", "cwp_depth", "cwp_rgbd", "ten", "ten_no_trajectory", "ten_cwp")
AGENT_MODELS = {"twp": "ten", "twp-no-guidance": "ten", "twp-no-ten": "ten_no_trajectory", "cwp": "ten_cwp"}


def shipped_dir() -> Path:
    """Where ``shipped`` points: ``$TRAJWP_SHIPPED_DIR``, or the checkpoints inside the package."""
    return Path(os.environ.get(SHIPPED_DIR_VARIABLE) or SHIPPED_DIR)


def shipped_names(root: Path | None = None) -> list[str]:
    """The shipped checkpoints' names (their folders under the shipped folder: ``twp``, ``large/twp``)."""
    root = root or shipped_dir()
    return sorted(str(weights.parent.relative_to(root)) for weights in root.glob(f"**/{WEIGHTS_FILE}"))


def shipped_folder(name: str) -> Path:
    """The shipped model ``name`` (one of ``MODELS``, or another of :func:`shipped_names`).

    Raises:
        TrajwpError: this installation has no shipped checkpoint of that name (the ones it has listed).
    """
    root = shipped_dir()
    folder = root / name
    if Path(name).is_absolute() or ".." in Path(name).parts or not (folder / WEIGHTS_FILE).is_file():
        names = shipped_names(root)
        have = f"it has {', '.join(names)}" if names else "this installation has none"
        raise TrajwpError(
            f"--ckpt shipped: no shipped {name!r} checkpoint in {root} ({have}; "
            "'trajwp reproduce --preset small' trains them and 'trajwp ship --run DIR' writes them there)"
        )
    return folder


def resolve_checkpoint(reference: str | None, agent: str | None = None) -> str | None:
    """``reference`` as a checkpoint folder: ``shipped`` gives the shipped navigator of ``agent`` (the
    TWP for a predictor, ``agent=None``), ``shipped:NAME`` the shipped checkpoint ``NAME`` (``cwp_depth``,
    ``large/twp``); anything else is returned as it is."""
    if reference == SHIPPED:
        return str(shipped_folder(AGENT_MODELS.get(agent, "ten") if agent else "twp"))
    if reference and reference.startswith(f"{SHIPPED}:"):
        return str(shipped_folder(reference.removeprefix(f"{SHIPPED}:")))
    return reference


__all__ = [
    "AGENT_MODELS",
    "MODELS",
    "SHIPPED",
    "SHIPPED_DIR",
    "resolve_checkpoint",
    "shipped_dir",
    "shipped_folder",
    "shipped_names",
]
