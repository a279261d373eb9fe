"""Writing files so that a crash never leaves a half-written one (write beside it, then rename), and the
checks that an output path can be written before any work is done."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from trajwp.errors import TrajwpError


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (a temporary file in the same folder, then ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~umask())  # mkstemp makes it private; give it an ordinary file's mode
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def umask() -> int:
    """The process's file-mode creation mask (read without changing it)."""
    current = os.umask(0)
    os.umask(current)
    return current


def ensure_folder(path: str | os.PathLike[str], what: str = "--out") -> Path:
    """``path`` as a writable folder, made if missing.

    Raises:
        TrajwpError: ``path`` is an existing file, or cannot be made or written (named).
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise TrajwpError(f"{what} {folder}: is a file, not a folder (nothing was written)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TrajwpError(f"{what} {folder}: cannot make the folder ({exc.strerror})") from exc
    if not os.access(folder, os.W_OK | os.X_OK):
        raise TrajwpError(f"{what} {folder}: the folder is not writable")
    return folder


def ensure_output_file(path: str | os.PathLike[str], what: str = "--out", suffixes: tuple[str, ...] = ()) -> Path:
    """``path`` as a file that can be written: not a folder, of one of ``suffixes`` (when given), in a
    writable folder (made if missing).

    Raises:
        TrajwpError: the path is a folder, has another suffix, or its folder cannot be written (named).
    """
    file = Path(path)
    if file.is_dir():
        raise TrajwpError(f"{what} {file}: is a folder; give a file name (nothing was written)")
    if suffixes and file.suffix.lower() not in suffixes:
        raise TrajwpError(f"{what} must end in {' or '.join(suffixes)}, got {file}")
    ensure_folder(file.parent, f"{what} {file}: its folder")
    return file
