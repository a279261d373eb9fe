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
