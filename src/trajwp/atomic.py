"""File helpers: writing files so that a crash never leaves a half-written one (write beside it, then
rename), the checks that an output path can be written before any work is done, and a file's sha256."""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from pathlib import Path

from trajwp.errors import TrajwpError


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (a temporary file in the same folder, then ``os.replace``).

    Raises:
        OSError: the write failed (a full disk, say): the temporary file is gone, and the error names
            ``path`` (a failed ``write`` names no file of its own).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~umask())  # mkstemp makes it private; give it an ordinary file's mode
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise naming(exc, path) from exc
        raise
    return path


def naming(exc: OSError, path: str | os.PathLike[str]) -> OSError:
    """``exc`` itself where it names a file, else the same error naming ``path``: a ``write`` or ``close``
    that fails (``ENOSPC``, ``EIO``) names none, and the user would not know which file was refused."""
    if exc.filename is not None:
        return exc
    return OSError(exc.errno, exc.strerror or str(exc), str(path)) if exc.errno else OSError(f"{path}: {exc}")


class _Writes:
    """A file handle that remembers the first ``OSError`` its ``write`` raised: ``torch.save`` turns it
    into a ``RuntimeError`` of its own ("unexpected pos ...")."""

    def __init__(self, handle) -> None:
        self.handle = handle
        self.error: OSError | None = None

    def write(self, data) -> int:
        try:
            return self.handle.write(data)
        except OSError as exc:
            self.error = self.error or exc
            raise

    def flush(self) -> None:
        self.handle.flush()


def save_torch_atomic(obj: object, path: str | os.PathLike[str]) -> Path:
    """``torch.save(obj)`` to ``path`` atomically (a temporary file beside it, then ``os.replace``).

    Raises:
        OSError: the write failed (a full disk, say): the temporary file is gone and the error names
            ``path``, rather than torch's own error from inside its zip writer.
    """
    import torch

    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as handle:
            writes = _Writes(handle)
            try:
                torch.save(obj, writes)
            except RuntimeError:
                if writes.error is not None:
                    raise writes.error from None
                raise
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise naming(exc, path) from exc
        raise
    return path


def link_or_copy(source: str | os.PathLike[str], target: str | os.PathLike[str]) -> Path:
    """Hard-link ``source`` as ``target`` or, across file systems, copy it there atomically (beside the
    target, then ``os.replace``): either way a reader never sees half a file."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(source, target)
    except OSError:
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
        os.close(fd)
        try:
            shutil.copy2(source, tmp)
            os.replace(tmp, target)
        except OSError as exc:
            Path(tmp).unlink(missing_ok=True)
            raise naming(exc, target) from exc
    return target


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` runs on this machine (a zombie, which writes nothing more, does not)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's: alive
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True  # no /proc (macOS): os.kill said it is there


def remove_orphaned_temp_files(folder: str | os.PathLike[str], pattern: str, folders: bool = False) -> list[Path]:
    """Remove the temporary files in ``folder`` that a writer killed before its rename left behind:
    those whose name matches ``pattern`` (a regular expression with a group ``pid``, the writer's) and
    whose writer is no longer alive (with ``folders``, temporary folders too). Returns what was removed."""
    removed = []
    try:
        entries = sorted(Path(folder).iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = re.fullmatch(pattern, entry.name)
        if match is None or pid_alive(int(match.group("pid"))):
            continue
        try:
            if entry.is_dir() and not entry.is_symlink():
                if not folders:
                    continue
                shutil.rmtree(entry)
            else:
                entry.unlink()
        except OSError:
            continue
        removed.append(entry)
    return removed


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


def sha256_of(path: str | os.PathLike[str]) -> str:
    """The sha256 of a file's bytes, read 1 MiB at a time (hex)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
