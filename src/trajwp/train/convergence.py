"""When a training run has converged: its validation loss flat for ``patience`` epochs (issue 26's rule
for training the predictors "to the end"), read from the run's ``log.csv``. ``benchmarks/converge.sh``
extends the runs an epoch at a time (``train: {schedule: constant}``) until this says so."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

from trajwp.errors import TrajwpError, require
from trajwp.train.run_files import LOG_FILE


def epochs_without_improvement(losses: Sequence[float], tolerance: float) -> int:
    """How many of the last epochs in a row did not lower ``losses`` (one per epoch, oldest first) below
    the best loss of every epoch before them by more than ``tolerance`` times that best (a relative
    margin, >= 0). The first epoch has nothing to improve on and is never counted."""
    require(tolerance >= 0, "epochs_without_improvement", "tolerance", tolerance, ">= 0")
    flat = 0
    for i in range(len(losses) - 1, 0, -1):
        best_before = min(losses[:i])
        if losses[i] < best_before - tolerance * abs(best_before):
            break
        flat += 1
    return flat


def log_column(run: Path, column: str) -> list[float]:
    """The values of one column of ``RUN/log.csv``, one per epoch.

    Raises:
        TrajwpError: no log, no such column, or a value that is not a finite number (named, with its row).
    """
    path = Path(run) / LOG_FILE
    if not path.is_file():
        raise TrajwpError(f"{path}: no training log (is {run} a training run folder?)")
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    values = []
    for number, row in enumerate(rows, start=2):  # line 1 is the header
        if column not in row or row[column] in (None, ""):
            raise TrajwpError(f"{path}: line {number} has no {column!r} (a run trained without validation shards?)")
        try:
            value = float(row[column])
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise TrajwpError(f"{path}: line {number}: {column} is {row[column]!r}, not a finite number")
        values.append(value)
    return values


def has_converged(run: Path, column: str = "val_loss", patience: int = 2, tolerance: float = 0.005) -> bool:
    """Whether ``RUN/log.csv``'s ``column`` has not improved by more than ``tolerance`` (relative) for the
    last ``patience`` (>= 1) epochs (:func:`epochs_without_improvement`)."""
    require(patience >= 1, "has_converged", "patience", patience, ">= 1")
    return epochs_without_improvement(log_column(run, column), tolerance) >= patience
