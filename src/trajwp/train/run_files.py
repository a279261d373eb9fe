"""The files every training run folder shares: ``log.csv`` (a row per epoch, appended and synced) and
``trainer.pt`` (the optimiser, schedule, random state and progress a resume continues from); and the
lock and ``run.json`` a training run holds (:func:`training_run`)."""

from __future__ import annotations

import csv
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from trajwp.errors import TrajwpError
from trajwp.run_folder import claim_run, locked_run

TRAINER_STATE = "trainer.pt"
LOG_FILE = "log.csv"


def append_log_row(path: Path, row: dict[str, Any]) -> None:
    """Append one row to a CSV log (its header first when the file is new), synced to disk."""
    new = not path.exists()
    with open(path, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)
        handle.flush()
        os.fsync(handle.fileno())


def read_torch_file(path: Path, what: str) -> Any:
    """A ``torch.save`` file of the run (``trainer.pt``, a decision cache).

    Raises:
        TrajwpError: the file cannot be read (named), rather than unpickling's own error.
    """
    import torch

    try:
        return torch.load(path, weights_only=False)
    except Exception as exc:  # torch.load raises pickle, zip and runtime errors for a damaged file
        raise TrajwpError(
            f"{path}: cannot read the {what} ({type(exc).__name__}); the file is damaged: remove it to redo its work"
        ) from exc


def environment_count(name: str, default: int, minimum: int = 0) -> int:
    """An integer environment variable of distributed training (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``:
    torchrun sets them), ``default`` where it is unset or empty.

    Raises:
        TrajwpError: it is set to something other than an integer >= ``minimum`` (named, with its value).
    """
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < minimum:
        raise TrajwpError(
            f"environment variable {name}={os.environ[name]!r}: must be an integer >= {minimum} "
            "(torchrun sets it; unset it to train in one process)"
        )
    return value


@contextmanager
def restoring_state(path: Path, what: str = "trainer state") -> Iterator[None]:
    """Put a run's saved state back in the block: a state that does not fit the run (another run's, of
    another model or optimiser, a list, a mapping without a field) is refused naming the file, rather than
    as the loader's own error (torch's ``size mismatch`` runs over many lines).

    Raises:
        TrajwpError: the block raised a ``KeyError``, ``TypeError``, ``ValueError``, ``RuntimeError``,
            ``AttributeError`` or ``IndexError``.
    """
    try:
        yield
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError) as exc:
        detail = " ".join(f"{type(exc).__name__}: {exc}".split())
        raise TrajwpError(
            f"{path}: the {what} does not fit this run ({detail[:200]}); it is another run's or damaged: "
            "remove it to train the run again from its start, or use a new --out"
        ) from exc


def check_optimiser_state(optimiser: Any) -> None:
    """Check that a loaded optimiser state fits the optimiser's parameters: torch loads moments of another
    shape without a word (the group sizes alone are compared), and the first step then fails.

    Raises:
        ValueError: a state tensor whose shape is not its parameter's.
    """
    import torch

    for group in optimiser.param_groups:
        for number, parameter in enumerate(group["params"]):
            for name, value in optimiser.state.get(parameter, {}).items():
                if torch.is_tensor(value) and value.dim() > 0 and value.shape != parameter.shape:
                    raise ValueError(
                        f"the optimiser's {name!r} of parameter {number} has shape {tuple(value.shape)}, "
                        f"the parameter {tuple(parameter.shape)}"
                    )


@contextmanager
def training_run(
    out: Path, command: str, identity: dict[str, Any], recorded: dict[str, Any], main_process: bool = True
) -> Iterator[None]:
    """Hold the run folder's lock and check (or record) what it trains on (``identity``: hashes;
    ``recorded``: the paths, for the reader); under torchrun only the main process does, the others
    share its folder."""
    if not main_process:
        yield
        return
    with locked_run(out, command) as folder:
        outputs = ("config.json", "model.safetensors", TRAINER_STATE, LOG_FILE)
        claim_run(folder, command, identity, None, outputs, adopt_unrecorded=True, recorded=recorded)
        yield
