"""Run folders that cannot be mixed up: what a run is (``run.json``) and who is writing it (a lock).

Every command that writes a resumable folder (``eval nav``, ``collect``, ``train twp``, ``train ten``)
holds ``FOLDER/.lock`` (an exclusive ``flock``, released by the kernel when the process dies, even by
``kill -9``) while it works, and records in ``FOLDER/run.json`` what the run is: its command and
identity (the agent, the data and split with the split file's hash, the checkpoints with their weights'
hashes, the settings that decide the results). A second process in the same folder is refused and told
who holds it; a resume with a different identity is refused and told the first field that differs,
unless it asks to ``--overwrite`` the old results.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import shutil
import socket
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from trajwp.atomic import ensure_folder, write_bytes_atomic
from trajwp.errors import TrajwpError

logger = logging.getLogger(__name__)

RUN_FILE = "run.json"
LOCK_FILE = ".lock"
RUN_FORMAT = "trajwp-run-1"


class RunFolderError(TrajwpError):
    """A run folder in use by another process, or holding a different run."""


@contextmanager
def locked_run(path: str | os.PathLike[str], command: str) -> Iterator[Path]:
    """Hold ``path``'s lock for the block (the folder is made if missing).

    Raises:
        RunFolderError: another process holds it (its pid, host, command and start time are named).
    """
    folder = ensure_folder(path)
    lock = folder / LOCK_FILE
    handle = open(lock, "a+")
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = lock.read_text().strip() or "another process"
            raise RunFolderError(f"{folder}: in use by {holder}; wait for it to end or use another --out") from None
        handle.seek(0)
        handle.truncate()
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        handle.write(f"pid {os.getpid()} on {socket.gethostname()} ({command}, since {stamp})\n")
        handle.flush()
        yield folder
    finally:
        handle.close()  # closing releases the flock


def file_digest(path: str | os.PathLike[str]) -> str:
    """The sha256 of a file, or "missing"."""
    from trajwp.data.shards import sha256_of

    path = Path(path)
    return sha256_of(path) if path.is_file() else "missing"


def first_difference(expected: Any, found: Any, prefix: str = "") -> str | None:
    """The first field (dotted) whose value differs between two JSON-like values, as a message:
    "model.horizon is 8 there, 12 here" (``found`` is there, ``expected`` here)."""
    if isinstance(expected, dict) and isinstance(found, dict):
        for key in sorted(set(expected) | set(found)):
            difference = first_difference(expected.get(key), found.get(key), f"{prefix}{key}.")
            if difference:
                return difference
        return None
    if expected != found:
        return f"{prefix.rstrip('.')} is {found!r} there, {expected!r} here"
    return None


def claim_run(
    folder: Path,
    command: str,
    identity: dict[str, Any],
    overwrite: bool | None = False,
    outputs: Sequence[str] = (),
    adopt_unrecorded: bool = False,
    recorded: dict[str, Any] | None = None,
) -> bool:
    """Record ``identity`` as the run of ``folder``, or check that a run already there is the same.

    Args:
        folder: the run folder (already locked by :func:`locked_run`).
        command: the command that makes the run ("eval nav", ...).
        identity: JSON-able fields that decide the run's results (hashes rather than paths, so that a
            moved folder still resumes).
        overwrite: remove the ``outputs`` already there (of this run or another) and start the run again;
            None where the command offers no ``--overwrite``.
        outputs: the run's files and folders, relative to ``folder``.
        adopt_unrecorded: record ``identity`` for outputs without a ``run.json`` (a run of an older trajwp)
            instead of refusing them; for commands with their own guard against reuse (training's
            ``--resume``).
        recorded: written beside the identity for the reader (paths, say), not compared.

    Returns:
        True where the folder already held this run (a resume), False for a new one. A record without
        any of the outputs (a run that failed before writing anything) is simply replaced.

    Raises:
        RunFolderError: the folder holds another run, or results without a ``run.json``, and
            ``overwrite`` is not set.
    """
    record = folder / RUN_FILE
    present = [name for name in outputs if (folder / name).exists()]
    wanted = json.loads(json.dumps({"format": RUN_FORMAT, "command": command, "identity": identity}))
    record_text = json.dumps(wanted | {"recorded": recorded or {}}, indent=1, sort_keys=True).encode()
    if present and not overwrite:
        if record.is_file():
            try:
                stored = json.loads(record.read_text())
            except (OSError, ValueError) as exc:
                stored = {"format": f"unreadable ({type(exc).__name__})"}
            if not isinstance(stored, dict):
                stored = {"format": f"not a record ({type(stored).__name__})"}
            difference = first_difference(wanted, {key: stored.get(key) for key in wanted})
            if difference is None:
                return True
            problem = f"holds another run ({difference})"
        elif adopt_unrecorded:
            logger.warning("%s: a run without %s (an older trajwp's); recording it as this run", folder, RUN_FILE)
            write_bytes_atomic(record, record_text)
            return True
        else:
            problem = f"holds {', '.join(present)} but no {RUN_FILE} (an older trajwp's run, or not a run)"
        remedy = "use a new --out" + (", or --overwrite to replace its results" if overwrite is not None else "")
        raise RunFolderError(f"{folder}: {problem}; {remedy}")
    for name in present:
        target = folder / name
        shutil.rmtree(target) if target.is_dir() else target.unlink()
    write_bytes_atomic(record, record_text)
    return False
