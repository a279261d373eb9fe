"""Checkpoints: ``model.safetensors`` (weights, the TWP's normaliser included) + ``config.json``.

``config.json`` holds the model kind ("twp", "cwp", "ten" or "view_encoder") and its config; loading rebuilds the model
from the config and checks every tensor's shape against it, naming the first that does not fit. A
model's ``frozen_prefixes`` (pretrained backbones loaded from their own folder, such as the navigator's
text model) are neither saved nor expected.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from torch import nn

from trajwp.atomic import write_bytes_atomic
from trajwp.config_fields import config_from_json, config_in_file, config_to_json
from trajwp.errors import TrajwpError
from trajwp.models.factory import MODEL_KINDS, build_model, config_class
from trajwp.models.weights import WEIGHTS_FILE, read_weights, require_finite

CONFIG_FILE = "config.json"
# What a TWP checkpoint saved before the multi-step guidance existed guides with: one gradient step per
# guided denoising step, uncapped (its results, and the navigators trained on its candidates, stay as
# they were; new checkpoints save the fields).
LEGACY_GUIDANCE = {"substeps": 1, "max_shift": None}


def trained_state(model: nn.Module) -> dict[str, Any]:
    """The weights a checkpoint holds: all but a model's ``frozen_prefixes`` (pretrained backbones
    loaded from their own folder)."""
    frozen = tuple(getattr(model, "frozen_prefixes", ()))
    return {k: v for k, v in model.state_dict().items() if not (frozen and k.startswith(frozen))}


def save_checkpoint(folder: str | Path, kind: str, model: nn.Module, extra: dict[str, Any] | None = None) -> Path:
    """Write the weights and the config atomically into ``folder``."""
    from safetensors.torch import save

    folder = Path(folder)
    state = {k: v.detach().contiguous() for k, v in trained_state(model).items()}
    write_bytes_atomic(folder / WEIGHTS_FILE, save(state))
    payload = {"model": kind, "config": config_to_json(model.config)} | (extra or {})
    write_bytes_atomic(folder / CONFIG_FILE, json.dumps(payload, indent=1).encode())
    return folder


def read_checkpoint_config(folder: str | Path) -> dict[str, Any]:
    """A checkpoint's ``config.json``, its model kind and config checked (types included).

    Raises:
        TrajwpError: a missing or unparsable file, an unknown model kind, or a config field of the wrong
            type or value (the file and field named).
    """
    path = Path(folder) / CONFIG_FILE
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise TrajwpError(f"{path}: not a trajwp checkpoint config ({exc})") from exc
    if not isinstance(data, dict) or "model" not in data or "config" not in data:
        raise TrajwpError(f"{path}: not a trajwp checkpoint config (it needs the fields 'model' and 'config')")
    kind = data["model"]
    if kind not in MODEL_KINDS:
        raise TrajwpError(f"{path}: field 'model' is {kind!r}, not one of {', '.join(MODEL_KINDS)}")
    with config_in_file(path):
        config_from_json(config_class(kind), data["config"], "config")
    return data


def _merged(config: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``config`` with ``overrides`` laid over it, section by section (a partial ``guidance`` keeps the
    checkpoint's other guidance fields)."""
    out = dict(config)
    for key, value in overrides.items():
        out[key] = _merged(out[key], value) if isinstance(out.get(key), dict) and isinstance(value, dict) else value
    return out


def load_checkpoint(
    folder: str | Path, overrides: dict[str, Any] | None = None, expect: tuple[str, ...] = MODEL_KINDS
) -> tuple[str, nn.Module]:
    """The model of a checkpoint folder, in eval mode.

    Args:
        overrides: config fields to change at load (inference-only ones such as ``guidance``).
        expect: the model kinds the caller can use.

    Raises:
        TrajwpError: a missing file, a model of another kind, or a tensor missing, unexpected, of the
            wrong shape or holding NaN / inf (named).
    """
    folder = Path(folder)
    data = read_checkpoint_config(folder)
    kind = data["model"]
    if kind not in expect:
        raise TrajwpError(f"{folder}: a {kind!r} checkpoint, expected {' or '.join(map(repr, expect))}")
    saved = data["config"]
    if kind == "twp" and isinstance(saved, dict) and isinstance(saved.get("guidance"), dict):
        saved = saved | {"guidance": LEGACY_GUIDANCE | saved["guidance"]}
    merged = _merged(saved, overrides or {})
    with config_in_file(folder / CONFIG_FILE):
        config = config_from_json(config_class(kind), merged, "config")
    model = build_model(kind, config)
    weights = folder / WEIGHTS_FILE
    state = read_weights(weights)
    own = trained_state(model)
    for name, tensor in state.items():
        if name not in own:
            raise TrajwpError(f"{weights}: tensor {name!r} is not in a {kind} model of this config")
        if tuple(tensor.shape) != tuple(own[name].shape):
            raise TrajwpError(
                f"{weights}: tensor {name!r} has shape {tuple(tensor.shape)}, the config gives {tuple(own[name].shape)}"
            )
    missing = sorted(set(own) - set(state))
    if missing:
        raise TrajwpError(f"{weights}: tensor {missing[0]!r} is missing ({len(missing)} in all)")
    require_finite(state, str(weights))
    model.load_state_dict(state, strict=False)
    return kind, model.eval()


def checkpoint_identity(folder: str | Path) -> dict[str, str]:
    """What a run records of a checkpoint it uses: its files' sha256."""
    from trajwp.run_folder import file_digest

    folder = Path(folder)
    return {
        "weights_sha256": file_digest(folder / WEIGHTS_FILE),
        "config_sha256": file_digest(folder / CONFIG_FILE),
    }


def require_checkpoint_kind(folder: str | Path, expected: str, owner: str) -> None:
    """Refuse a folder that is not a checkpoint of model kind ``expected`` (before a run claims a folder).

    Raises:
        TrajwpError: no ``config.json`` there, or a checkpoint of another kind (``owner`` names the option).
    """
    folder = Path(folder)
    if not (folder / CONFIG_FILE).is_file():
        raise TrajwpError(f"{owner}: the {expected} checkpoint {folder} does not exist (no {CONFIG_FILE})")
    kind = read_checkpoint_config(folder)["model"]
    if kind != expected:
        raise TrajwpError(f"{owner}: {folder} is a {kind!r} checkpoint, expected {expected!r}")
