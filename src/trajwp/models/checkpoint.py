"""Checkpoints: ``model.safetensors`` (weights, the TWP's normaliser included) + ``config.json``.

``config.json`` holds the model kind ("twp", "cwp" or "ten") and its config; loading rebuilds the model
from the config and checks every tensor's shape against it, naming the first that does not fit. A
model's ``frozen_prefixes`` (pretrained backbones loaded from their own folder, such as the navigator's
text model) are neither saved nor expected.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from trajwp.atomic import write_bytes_atomic
from trajwp.config_fields import config_from_json, config_in_file
from trajwp.errors import TrajwpError
from trajwp.models.config import CWPConfig, TWPConfig, config_to_json

logger = logging.getLogger(__name__)

WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
MODEL_KINDS = ("twp", "cwp", "ten")


def build_model(kind: str, config: Any) -> nn.Module:
    from trajwp.models.cwp import CWP
    from trajwp.models.ten import TEN
    from trajwp.models.twp import TWP

    if kind not in MODEL_KINDS:
        raise TrajwpError(f"unknown model {kind!r} (choose from: {', '.join(MODEL_KINDS)})")
    return {"twp": TWP, "cwp": CWP, "ten": TEN}[kind](config)


def config_class(kind: str) -> type:
    from trajwp.models.navigator_config import TENConfig

    if kind not in MODEL_KINDS:
        raise TrajwpError(f"unknown model {kind!r} (choose from: {', '.join(MODEL_KINDS)})")
    return {"twp": TWPConfig, "cwp": CWPConfig, "ten": TENConfig}[kind]


def _saved_state(model: nn.Module) -> dict[str, Any]:
    frozen = tuple(getattr(model, "frozen_prefixes", ()))
    return {k: v for k, v in model.state_dict().items() if not (frozen and k.startswith(frozen))}


def save_checkpoint(folder: str | Path, kind: str, model: nn.Module, extra: dict[str, Any] | None = None) -> Path:
    """Write the weights and the config atomically into ``folder``."""
    from safetensors.torch import save

    folder = Path(folder)
    state = {k: v.detach().contiguous() for k, v in _saved_state(model).items()}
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
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = Path(folder)
    data = read_checkpoint_config(folder)
    kind = data["model"]
    if kind not in expect:
        raise TrajwpError(f"{folder}: a {kind!r} checkpoint, expected {' or '.join(map(repr, expect))}")
    merged = _merged(data["config"], overrides or {})
    with config_in_file(folder / CONFIG_FILE):
        config = config_from_json(config_class(kind), merged, "config")
    model = build_model(kind, config)
    weights = folder / WEIGHTS_FILE
    problem = unreadable(weights)  # safetensors says "No such file" of a file it may not read
    if problem:
        raise TrajwpError(f"{weights}: {problem}")
    try:
        state = load_file(weights)
    except FileNotFoundError as exc:
        raise TrajwpError(f"{weights}: the checkpoint has no weights file") from exc
    except (OSError, SafetensorError) as exc:
        logger.debug("%s: safetensors could not read it", weights, exc_info=True)
        raise TrajwpError(
            f"{weights}: cannot read the weights: the file is damaged, truncated or not a safetensors file "
            "(-vv shows the reader's detail)"
        ) from exc
    own = _saved_state(model)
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


def unreadable(path: Path) -> str | None:
    """What keeps a weights file from being read, in words (None: nothing): missing, a folder, or a file
    this process may not read (its permissions)."""
    if not path.exists():
        return "the checkpoint has no weights file" + (" (a broken link)" if path.is_symlink() else "")
    if path.is_dir():
        return "is a folder, not a weights file"
    if not os.access(path, os.R_OK):
        return "the weights file cannot be read (permission denied: see its permissions)"
    try:
        with open(path, "rb"):
            pass
    except OSError as exc:
        return f"the weights file cannot be read ({exc.strerror or exc})"
    return None


def require_finite(tensors: Mapping[str, torch.Tensor], source: str) -> None:
    """Refuse weights holding NaN or inf, naming the first such tensor: nothing downstream may compute
    with a damaged file's values (in the guidance's autograd they crash the process).

    Raises:
        TrajwpError: a floating-point tensor with a non-finite value.
    """
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            bad = int((~torch.isfinite(tensor)).sum())
            raise TrajwpError(
                f"{source}: tensor {name!r} holds {bad} non-finite values (NaN or inf): the file is damaged "
                "or the run diverged"
            )


def checkpoint_identity(folder: str | Path) -> dict[str, str]:
    """What a run records of a checkpoint it uses: its files' sha256."""
    from trajwp.run_folder import file_digest

    folder = Path(folder)
    return {
        "weights_sha256": file_digest(folder / WEIGHTS_FILE),
        "config_sha256": file_digest(folder / CONFIG_FILE),
    }
