"""Weights files at the lowest level: reading a ``model.safetensors`` with an error that says what is
wrong, and refusing tensors that hold NaN or inf. Nothing of the package but its errors is imported
here, so every model module (encoders, the text encoder, the checkpoint loader) can use it."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path

import torch

from trajwp.errors import TrajwpError

logger = logging.getLogger(__name__)

WEIGHTS_FILE = "model.safetensors"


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


def read_weights(path: Path) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file, by name.

    Raises:
        TrajwpError: the file is missing, a folder, unreadable, damaged or not a safetensors file (named;
            safetensors itself says "No such file" of a file it may not read).
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    problem = unreadable(path)
    if problem:
        raise TrajwpError(f"{path}: {problem}")
    try:
        return load_file(path)
    except FileNotFoundError as exc:
        raise TrajwpError(f"{path}: the checkpoint has no weights file") from exc
    except (OSError, SafetensorError) as exc:
        logger.debug("%s: safetensors could not read it", path, exc_info=True)
        raise TrajwpError(
            f"{path}: cannot read the weights: the file is damaged, truncated or not a safetensors file "
            "(-vv shows the reader's detail)"
        ) from exc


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
