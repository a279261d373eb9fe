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

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.atomic import write_bytes_atomic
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


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_shard(path: Path, samples: list[SourceSample], attributes: dict[str, Any]) -> str:
    """Write one shard atomically (a temporary zip beside it, then a rename); returns its sha256."""
    import zarr
    from zarr.storage import ZipStore

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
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
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return checksum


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
            if data.get("format") != SHARD_FORMAT:
                raise ShardError(f"{path}: format {data.get('format')!r}, expected {SHARD_FORMAT!r}")
            return cls(Path(root), data["config"], data["source"], data["shards"])
        except (OSError, ValueError, KeyError) as exc:
            raise ShardError(f"{path}: not a shard index ({exc})") from exc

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
