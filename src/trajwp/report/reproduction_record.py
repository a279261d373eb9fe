"""The record a reproduction keeps (``DIR/reproduce.json``: its preset, seed, commit and each stage's
settings, durations and output checksums), read here for the report and by the reproduction itself
(:mod:`trajwp.pipeline.reproduce`, which writes it)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from trajwp.errors import TrajwpError

RECORD_FILE = "reproduce.json"


def read_record(root: Path) -> dict[str, Any] | None:
    """``DIR/reproduce.json`` (None when there is none).

    Raises:
        TrajwpError: a file that is not a reproduction record.
    """
    path = root / RECORD_FILE
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except ValueError as exc:
        raise TrajwpError(f"{path}: not a reproduction record ({exc}); remove it to start again") from exc
    if not isinstance(record, dict):
        raise TrajwpError(
            f"{path}: not a reproduction record (a {type(record).__name__}, not a mapping of fields); "
            "remove it to start again"
        )
    if not isinstance(record.get("stages"), dict):
        raise TrajwpError(f"{path}: not a reproduction record (no 'stages' mapping); remove it to start again")
    for field, kinds, words in _RECORD_FIELDS:
        value = record.get(field)
        if not isinstance(value, kinds) or isinstance(value, bool):
            raise TrajwpError(f"{path}: field {field!r} must be {words}, got {value!r:.80}; remove it to start again")
    for name, entry in record["stages"].items():
        if not isinstance(entry, dict):
            raise TrajwpError(
                f"{path}: field 'stages.{name}' must be a mapping of the stage's record, got {entry!r:.80}; "
                "remove it to start again"
            )
    return record


_RECORD_FIELDS = (  # (field, types, in words) of a reproduction record besides its stages
    ("preset", (str,), "a preset name"),
    ("seed", (int,), "an integer"),
    ("commit", (str, type(None)), "a string or null"),
)
