"""TWP training shards: one zarr store per scene, zipped into one file, written atomically, checksummed.

Layout of ``SHARDS``::

    index.json              format, the CollectConfig, the source split, and per shard: file, scene,
                            samples, trajectories, sha256 and its stats (rewritten atomically per shard)
    stats.json              the figures over every shard (see ``SceneStats.summary``)
    apt_0003.zarr.zip       one scene's samples (zarr v3 in a zip store)

Inside a shard, per-sample arrays have a leading sample axis chunked one sample at a time (so reading
sample i reads only its chunks); the per-waypoint arrays are flat over the shard's waypoints, sample i
owning rows ``waypoint_offsets[i] : waypoint_offsets[i + 1]``.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.atomic import naming, remove_orphaned_temp_files, sha256_of, write_bytes_atomic
from trajwp.data.twp_samples import TRAJECTORY_FIELDS, SourceSample
from trajwp.errors import TrajwpError

SHARD_FORMAT = "trajwp-twp-shards-1"
INDEX_FILE = "index.json"
STATS_FILE = "stats.json"

# Per-sample arrays: name -> dtype (the leading axis is the sample).
SAMPLE_FIELDS: dict[str, str] = {
    "kind": "int8",
    "node": "int32",
    "pose": "float64",
    "rgb": "uint8",
    "depth": "float16",  # metres; half precision keeps 4 mm at 5 m and halves the shards
    "tsdf": "float32",
    "navigable": "bool",
    "free_travel": "float32",
    "heatmap": "float32",
}


class ShardError(TrajwpError):
    """A shard or shard index that is missing, corrupt, or from another configuration."""


def shard_file_name(scene_name: str) -> str:
    return f"{scene_name}.zarr.zip"


TEMP_PATTERN = r"\..+\.zarr\.zip\.(?P<pid>\d+)\.tmp"  # a shard being written: .NAME.zarr.zip.<pid>.tmp


def remove_orphaned_shards(folder: Path) -> list[Path]:
    """Remove the temporary shards of writers that died before their rename (``kill -9``, a parent's
    ``SIGTERM`` that took its workers down); a living writer's are left alone."""
    return remove_orphaned_temp_files(folder, TEMP_PATTERN)


_WRITING: set[Path] = set()  # this process's temporary shards, removed by end_on_sigterm


def end_on_sigterm(signum: int, frame: Any) -> None:
    """A SIGTERM handler: remove the shard being written (if any), then end as SIGTERM ends a process."""
    for tmp in list(_WRITING):
        tmp.unlink(missing_ok=True)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.kill(os.getpid(), signal.SIGTERM)


@contextmanager
def _removed_on_sigterm(tmp: Path) -> Iterator[None]:
    """Remove ``tmp`` should the process get SIGTERM in the block: :func:`end_on_sigterm` is installed
    where SIGTERM had its default action (a handler of the program's own is left in place, and may call
    it, as ``collect``'s does in its forked workers)."""
    main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if main else None
    install = main and previous in (signal.SIG_DFL, None)
    _WRITING.add(tmp)
    if install:
        signal.signal(signal.SIGTERM, end_on_sigterm)
    try:
        yield
    finally:
        if install:
            signal.signal(signal.SIGTERM, previous)
        _WRITING.discard(tmp)


def write_shard(path: Path, samples: list[SourceSample], attributes: dict[str, Any]) -> str:
    """Write one shard atomically (a temporary zip beside it, then a rename); returns its sha256. The
    temporary file goes with an error, an interrupt or a SIGTERM; a ``kill -9``'s is removed by the
    next collection into the folder (:func:`remove_orphaned_shards`)."""
    import zarr
    from zarr.storage import ZipStore

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    store = None
    with _removed_on_sigterm(tmp):
        try:
            store = ZipStore(tmp, mode="w")
            root = zarr.open_group(store, mode="w", attributes=attributes)
            for name, dtype in SAMPLE_FIELDS.items():
                data = np.stack([np.asarray(getattr(s, name)) for s in samples]).astype(dtype)
                root.create_array(name, data=data, chunks=(1, *data.shape[1:]))
            counts = [len(s.waypoints) for s in samples]
            offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            root.create_array("waypoint_offsets", data=offsets, chunks=offsets.shape)
            flat = {"waypoints": np.concatenate([s.waypoints for s in samples]).astype(np.float32).reshape(-1, 2)}
            for name, (dtype, _) in TRAJECTORY_FIELDS.items():
                flat[name] = np.concatenate([s.trajectories[name] for s in samples]).astype(dtype)
            for name, data in flat.items():
                root.create_array(name, data=data, chunks=(max(1, len(data)), *data.shape[1:]))
            store.close()
            _normalise_zip(tmp)
            checksum = sha256_of(tmp)
            os.replace(tmp, path)
        except OSError as exc:  # a full disk: one line naming the shard, and nothing left of it
            _discard_zip(store)
            tmp.unlink(missing_ok=True)
            raise naming(exc, path) from exc
        except BaseException:
            _discard_zip(store)
            tmp.unlink(missing_ok=True)
            raise
    return checksum


def _discard_zip(store: Any) -> None:
    """Close a failed shard's zip without writing its central directory: ``ZipFile.close`` would write it,
    and fail again on a full disk (from ``ZipFile.__del__``, as a traceback on stderr)."""
    archive = getattr(store, "_zf", None)
    handle = getattr(archive, "fp", None)
    if handle is None:
        return
    archive.fp = None  # what close() leaves: ZipFile.__del__ then has nothing to write
    try:
        handle.close()
    except OSError:  # its buffered tail cannot be written either
        pass


def _normalise_zip(path: Path) -> None:
    """Rewrite a zip with its members sorted and a fixed timestamp, so that the same samples give the
    same bytes (and checksum) whenever they are collected."""
    with zipfile.ZipFile(path) as source:
        members = {info.filename: source.read(info) for info in source.infolist()}
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as target:
        for name in sorted(members):
            target.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), members[name])


_VERIFIED: set[tuple[str, int, int, str]] = set()  # (path, size, mtime_ns, sha256) checked in this process


def verify_shard(path: Path, entry: dict[str, Any]) -> None:
    """Check a shard file against its ``index.json`` entry: it exists, and its sha256 is the recorded one
    (hashed once per process for a file of unchanged size and time).

    Raises:
        ShardError: the file is missing, or not the one indexed (changed, swapped or damaged), named.
    """
    path = Path(path)
    try:
        info = path.stat()
    except OSError as exc:
        raise ShardError(f"{path}: shard listed in {INDEX_FILE} is missing ({exc.strerror})") from exc
    key = (str(path.resolve()), info.st_size, info.st_mtime_ns, str(entry.get("sha256")))
    if key in _VERIFIED:
        return
    if sha256_of(path) != entry.get("sha256"):
        raise ShardError(
            f"{path}: shard does not match its checksum in {INDEX_FILE} (changed, swapped or damaged since it was "
            f"collected); rerun `trajwp collect` with the same --out to collect it again"
        )
    _VERIFIED.add(key)


class ShardReader:
    """Lazy reader of one shard: opens the zip on first use (and again in a forked worker)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._root: Any = None
        self._pid = -1
        self._offsets: np.ndarray | None = None

    def _open(self) -> Any:
        if self._root is None or self._pid != os.getpid():
            import zarr
            from zarr.storage import ZipStore

            try:
                self._root = zarr.open_group(ZipStore(self.path, mode="r"), mode="r")
                self._offsets = np.asarray(self._root["waypoint_offsets"][:])
            except Exception as exc:  # zarr and zipfile raise many types for a damaged file
                raise ShardError(
                    f"{self.path}: not a readable shard (damaged, truncated or not written by trajwp collect; "
                    f"{type(exc).__name__})"
                ) from exc
            self._pid = os.getpid()
        return self._root

    @property
    def attributes(self) -> dict[str, Any]:
        return dict(self._open().attrs)

    def __len__(self) -> int:
        self._open()
        assert self._offsets is not None
        return len(self._offsets) - 1

    def array(self, name: str) -> np.ndarray:
        """A whole array of the shard (per-sample or per-waypoint), e.g. ``kind`` or ``adjusted``."""
        return np.asarray(self._open()[name][:])

    def sample(self, index: int) -> dict[str, np.ndarray]:
        """Sample ``index`` as numpy arrays: the per-sample fields, ``waypoints`` (M, 2) and the
        per-waypoint fields of :data:`TRAJECTORY_FIELDS` (M, ...)."""
        root = self._open()
        assert self._offsets is not None
        lo, hi = int(self._offsets[index]), int(self._offsets[index + 1])
        try:
            out = {name: np.asarray(root[name][index]).reshape(root[name].shape[1:]) for name in SAMPLE_FIELDS}
            out["waypoints"] = np.asarray(root["waypoints"][lo:hi])
            for name in TRAJECTORY_FIELDS:
                out[name] = np.asarray(root[name][lo:hi])
        except (KeyError, ValueError, OSError, zipfile.BadZipFile) as exc:
            raise ShardError(f"{self.path}: sample {index} cannot be read ({type(exc).__name__}: {exc})") from exc
        return out

    @classmethod
    def indexed(cls, root: Path, entry: dict[str, Any]) -> ShardReader:
        """The reader of an ``index.json`` entry of the folder ``root``, its file verified first."""
        path = Path(root) / entry["file"]
        verify_shard(path, entry)
        return cls(path)


_ENTRY_FIELDS: dict[str, tuple[type, str]] = {  # an index entry's fields: type, in words
    "file": (str, "a string"),
    "samples": (int, "an integer"),
    "sha256": (str, "a string"),
    "stats": (dict, "a mapping"),
}


def _check_collect_config(path: Path, config: dict[str, Any]) -> None:
    """An index's ``config``: the fields of a :class:`~trajwp.data.twp_samples.CollectConfig` it has, of
    their types and values (a field this trajwp does not know, an older one's, is left to the comparison
    a resume makes).

    Raises:
        ShardError: a field of the wrong type or value, named with the file.
    """
    from trajwp.data.twp_samples import CollectConfig

    try:
        CollectConfig.from_json(_known_fields(CollectConfig, config))
    except TrajwpError as exc:
        raise ShardError(f"{path}: field 'config' is not a collection's ({exc})") from exc


def _known_fields(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` without the keys that are not fields of the dataclass ``cls`` (nested ones too)."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls) if f.init}
    out = {}
    for key, value in data.items():
        if key in known:
            nested = hints[key]
            out[key] = (
                _known_fields(nested, value) if dataclasses.is_dataclass(nested) and isinstance(value, dict) else value
            )
    return out


def _check_entry(path: Path, name: str, entry: Any) -> None:
    """One ``shards`` entry of an index: a mapping whose ``file`` is a path inside the folder, ``samples``
    a count, ``sha256`` a string and ``stats`` the collection's figures.

    Raises:
        ShardError: a missing field or one of the wrong type, named with the file and the shard.
    """
    from trajwp.config_fields import config_from_json
    from trajwp.data.collection_stats import SceneStats

    where = f"{path}: shards.{name}"
    if not isinstance(entry, dict):
        raise ShardError(f"{where} must be a mapping of the shard's fields, got {entry!r:.80}")
    for field, (kind, words) in _ENTRY_FIELDS.items():
        value = entry.get(field)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ShardError(f"{where}.{field} must be {words}, got {value!r:.80}")
    file = Path(entry["file"])
    if file.is_absolute() or ".." in file.parts or not file.parts:
        raise ShardError(f"{where}.file must name a file in the shard folder, got {entry['file']!r}")
    if entry["samples"] < 0:
        raise ShardError(f"{where}.samples must be >= 0, got {entry['samples']!r}")
    try:
        config_from_json(SceneStats, entry["stats"], "stats")
    except TrajwpError as exc:
        raise ShardError(f"{where}.{exc}") from exc


@dataclass
class ShardIndex:
    """The ``index.json`` of a shard folder."""

    root: Path
    config: dict[str, Any]
    source: dict[str, Any]
    shards: dict[str, dict[str, Any]]

    @classmethod
    def load(cls, root: Path) -> ShardIndex | None:
        """The index of ``root``, or None where there is none yet."""
        path = Path(root) / INDEX_FILE
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ShardError(f"{path}: not a shard index ({exc})") from exc
        if not isinstance(data, dict):
            raise ShardError(f"{path}: not a shard index (a {type(data).__name__}, not a mapping of fields)")
        if data.get("format") != SHARD_FORMAT:
            raise ShardError(f"{path}: format {data.get('format')!r}, expected {SHARD_FORMAT!r}")
        for name in ("config", "source", "shards"):
            if name not in data:
                raise ShardError(f"{path}: not a shard index (no field {name!r})")
            if not isinstance(data[name], dict):
                raise ShardError(f"{path}: field {name!r} must be a mapping, got {data[name]!r:.80}")
        _check_collect_config(path, data["config"])
        for name, entry in data["shards"].items():
            _check_entry(path, name, entry)
        return cls(Path(root), data["config"], data["source"], data["shards"])

    def save(self) -> None:
        payload = {"format": SHARD_FORMAT, "config": self.config, "source": self.source, "shards": self.shards}
        write_bytes_atomic(self.root / INDEX_FILE, json.dumps(payload, indent=1, sort_keys=True).encode())

    def verify(self) -> list[str]:
        """Drop the shards whose file is missing or whose checksum is wrong; returns their names."""
        bad = []
        for name, entry in list(self.shards.items()):
            try:
                verify_shard(self.root / entry["file"], entry)
            except ShardError:
                bad.append(name)
                del self.shards[name]
        return bad
