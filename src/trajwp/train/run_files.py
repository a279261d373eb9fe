"""The files every training run folder shares: ``log.csv`` (a row per epoch, appended and synced) and
``trainer.pt`` (the optimiser, schedule, random state and progress a resume continues from)."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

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
