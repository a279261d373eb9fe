"""Run folders that cannot be mixed up: what a run is (``run.json``) and who is writing it (a lock).

Every command that writes a resumable folder (``eval nav``, ``collect``, ``train twp``, ``train ten``)
holds ``FOLDER/.lock`` (an exclusive ``flock``, released by the kernel when the process dies, even by
``kill -9``) while it works, and records in ``FOLDER/run.json`` what the run is: its command and
identity (the agent, the data and split with the split file's hash, the checkpoints with their weights'
hashes, the settings that decide the results). A second process in the same folder is refused and told
who holds it; a resume with a different identity is refused and told the first field that differs,
unless it asks to ``--overwrite`` the old results.

A training run's resume is also checked against the settings the run saved (:func:`resume_changes`): a
setting that decides the weights is refused when it differs (the field, its saved and its new value
named), a setting that only says where the run works (threads, worker processes, the device) or one
that may legitimately grow (more epochs) is accepted and recorded; and its ``log.csv`` is cut back to
the rows the saved trainer state covers (:func:`trim_log`), so that a run killed between a row and its
state does not repeat the row.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import logging
import os
import shutil
import socket
import time
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from trajwp.atomic import ensure_folder, sha256_of, write_bytes_atomic
from trajwp.errors import TrajwpError

logger = logging.getLogger(__name__)

RUN_FILE = "run.json"
LOCK_FILE = ".lock"
RUN_FORMAT = "trajwp-run-1"


class RunFolderError(TrajwpError):
    """A run folder in use by another process, or holding a different run."""


@contextmanager
def locked_run(path: str | os.PathLike[str], command: str, scaffolding: Collection[str] = ()) -> Iterator[Path]:
    """Hold ``path``'s lock for the block (the folder is made if missing).

    A folder this call made is removed again, with the parent folders it made, when the block fails
    before any work is in it (a refusal after the lock was taken): when it holds nothing but the lock,
    ``run.json``, the files of ``scaffolding`` (the command's own bookkeeping, e.g. collect's index of no
    shards yet) and empty files or folders. A folder that was there before is left as it is.

    Raises:
        RunFolderError: another process holds it (its pid, host, command and start time are named).
    """
    made = _missing_folders(Path(path))
    folder = ensure_folder(path)
    lock = folder / LOCK_FILE
    handle = open(lock, "a+")
    failed = False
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
    except BaseException:
        failed = True
        raise
    finally:
        handle.close()  # closing releases the flock
        if failed and made:
            _remove_unused(folder, made, {LOCK_FILE, RUN_FILE, *scaffolding})


def _missing_folders(path: Path) -> list[Path]:
    """``path`` and its parents that do not exist yet, deepest first (what ``mkdir(parents=True)`` makes)."""
    missing = []
    while not path.exists() and not path.is_symlink() and path != path.parent:
        missing.append(path)
        path = path.parent
    return missing


def _holds_no_work(folder: Path, scaffolding: Collection[str], top: bool = True) -> bool:
    for entry in folder.iterdir():
        if entry.is_symlink():
            return False
        if entry.is_dir():
            if not _holds_no_work(entry, scaffolding, top=False):
                return False
        elif not (top and entry.name in scaffolding) and entry.stat().st_size > 0:
            return False
    return True


def _remove_unused(folder: Path, made: list[Path], scaffolding: Collection[str]) -> None:
    """Remove a run folder this process made (``made``: it and its new parents, deepest first) if it holds
    no work (see :func:`locked_run`); best effort, a folder that cannot be read or removed is left."""
    try:
        if not _holds_no_work(folder, scaffolding):
            return
        shutil.rmtree(folder)
        for parent in made[1:]:
            parent.rmdir()  # only while empty: OSError otherwise
    except OSError as exc:
        logger.debug("%s: left in place (%s)", folder, exc)
        return
    logger.info("%s: removed the run folder this refused command had made", folder)


def file_digest(path: str | os.PathLike[str]) -> str:
    """The sha256 of a file, or "missing"."""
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


def differences(saved: Any, wanted: Any, prefix: str = "") -> Iterator[tuple[str, Any, Any]]:
    """(dotted field, saved value, wanted value) of every leaf that differs, in :func:`first_difference`'s
    order; a field the saved record lacks (a setting an older trajwp did not record) is not one."""
    if isinstance(saved, dict) and isinstance(wanted, dict):
        for key in sorted(set(saved) | set(wanted)):
            if key in saved and key in wanted:
                yield from differences(saved[key], wanted[key], f"{prefix}{key}.")
    elif saved != wanted:
        yield prefix.rstrip("."), saved, wanted


def resume_changes(
    folder: Path,
    saved: dict[str, Any],
    wanted: dict[str, Any],
    runtime: Collection[str] = (),
    extensible: Mapping[str, str | None] | None = None,
) -> dict[str, list[Any]]:
    """Check the settings of a resumed training run against those it saved; returns the accepted changes
    (``{"train.epochs": [6, 8]}``) for the caller to record.

    Args:
        folder: the run folder (for the message).
        saved, wanted: the run's saved settings and the command's, as JSON-like dicts of sections
            (``{"model": ..., "train": ...}``); compared field by field.
        runtime: dotted fields that say where and how fast the run works, not what it trains (threads,
            worker processes, the device): accepted with any value.
        extensible: dotted fields that may grow (more epochs), each with None where it may grow now, or the
            reason it may not (the run is past the point where more would be the same run).

    Raises:
        RunFolderError: any other field differs, or an extensible one shrinks or may not grow now: one
            line naming the field, its saved and its new value.
    """
    extensible = extensible or {}
    accepted: dict[str, list[Any]] = {}
    for name, before, after in differences(json.loads(json.dumps(saved)), json.loads(json.dumps(wanted))):
        if name in runtime:
            accepted[name] = [before, after]
            continue
        grows = isinstance(before, int) and isinstance(after, int) and after > before
        if name in extensible and grows and extensible[name] is None:
            accepted[name] = [before, after]
            continue
        if name in extensible and grows:
            why = f"; it may not grow now: {extensible[name]}"
        elif name in extensible:
            why = "; it may only grow"
        else:
            why = ""
        raise RunFolderError(
            f"{folder}: the run being resumed has other settings ({name} is {before!r} there, {after!r} here){why}; "
            "resume with its settings, or use a new --out"
        )
    return accepted


def trim_log(path: Path, covered: Callable[[dict[str, str]], bool], key: Sequence[str] = ("epoch",)) -> int:
    """Cut a training run's CSV log back to the rows its saved trainer state covers; returns the rows kept.

    A run appends a row, then saves its state: one killed in between resumes from the state before and
    writes that row again. Every row ``covered`` refuses (work the state does not hold) is dropped, a torn
    last line too, and of rows with the same ``key`` only the last is kept (a log repeated by an older
    trajwp); the file is rewritten (atomically) only if that changes it, and removed if no row is left.
    """
    if not path.is_file():
        return 0
    with open(path, newline="") as handle:
        text = handle.read()
    whole = text if text.endswith("\n") else text[: text.rfind("\n") + 1]  # a torn last line is not a row
    reader = csv.DictReader(io.StringIO(whole, newline=""))
    rows = list(reader)
    latest: dict[tuple[str | None, ...], int] = {}
    for index, row in enumerate(rows):
        try:
            keep = covered(row)
        except (TypeError, ValueError):  # a field that does not parse: not a row the state covers
            keep = False
        if keep:
            latest[tuple(row.get(k) for k in key)] = index
    kept = [rows[i] for i in sorted(latest.values())]
    if len(kept) == len(rows) and whole == text:
        return len(kept)
    if not kept:
        path.unlink()
    else:
        out = io.StringIO(newline="")
        writer = csv.DictWriter(out, fieldnames=list(reader.fieldnames or []), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(kept)
        write_bytes_atomic(path, out.getvalue().encode())
    logger.info("%s: kept the %d rows the trainer state covers (of %d)", path, len(kept), len(rows))
    return len(kept)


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
