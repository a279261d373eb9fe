"""The training cache: a shard folder's samples decoded once into memory-mapped ``.npy`` arrays.

Reading one sample from the zipped zarr shards costs ~50 ms (two dozen array lookups and chunk decodes
through zarr's async layer), which held training at 12–17 samples/s against the model's 41/s. The cache
pays the decoding once, a whole array at a time, and then serves a sample as slices of memory-mapped
arrays (well under a millisecond), with exactly the tensors :class:`TWPShardDataset` gives.

At 128² a sample is about 1 MB decoded (the images are 0.98 MB of it), so the cache of the large preset's
~45,000 source poses would be 45 GB; ``image_size`` stores the views at the side the encoders read instead
(64² for the default ``cnn`` encoders: 0.25 MB a sample), resized as the encoders resize (area
averaging; RGB rounded to uint8, depth in float16), in ``SHARDS/train_cache_<size>``.

Layout of ``CACHE`` (default ``SHARDS/train_cache``)::

    manifest.json         format, the shards' index.json sha256, its config (horizon, TSDF grid), counts,
                          and the sha256 of every ``.npy`` (verified when the cache is opened)
    <field>.npy           per-sample fields (N, ...) in index order, as SAMPLE_FIELDS stores them
    waypoint_offsets.npy  (N + 1,) int64: sample i owns rows offsets[i]:offsets[i + 1] of the next ones
    waypoints.npy, <trajectory field>.npy   the per-waypoint fields, flat over every sample

It is built in a temporary folder beside it and renamed into place, so a killed build leaves no
half-made cache; a cache whose manifest names another ``index.json`` (shards collected again) is built
anew. Its arrays are checksummed like the shards: a file changed or damaged since the build is refused
when the cache is opened, named, rather than trained on.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from trajwp.atomic import sha256_of, umask
from trajwp.data.shard_dataset import TWPShardDataset, require_collect_config
from trajwp.data.shards import INDEX_FILE, SAMPLE_FIELDS, ShardError, ShardIndex
from trajwp.data.twp_samples import TRAJECTORY_FIELDS
from trajwp.models.encoders import area_resize

logger = logging.getLogger(__name__)

CACHE_FORMAT = "trajwp-train-cache-2"  # 2: the arrays' sha256 in the manifest (a cache of 1 is built anew)
CACHE_DIR = "train_cache"
MANIFEST = "manifest.json"
WAYPOINT_FIELDS = ("waypoints", *TRAJECTORY_FIELDS)
_ARRAYS = (*SAMPLE_FIELDS, *WAYPOINT_FIELDS, "waypoint_offsets")  # the cache's .npy files
_VERIFIED: set[tuple[str, int, int, str]] = set()  # (path, size, mtime_ns, sha256) checked in this process


def _manifest(folder: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("format") == CACHE_FORMAT else None


def _resized_views(views: np.ndarray, size: int) -> np.ndarray:
    """(n, 12, S, S[, 3]) views at (n, 12, size, size[, 3]) by the encoders' :func:`area_resize`, in
    their own dtype (uint8 rounded)."""
    colour = views.ndim == 5
    x = torch.from_numpy(np.asarray(views, dtype=np.float32))
    x = x.permute(0, 1, 4, 2, 3) if colour else x.unsqueeze(2)
    n, v = x.shape[:2]
    y = area_resize(x.flatten(0, 1), size).unflatten(0, (n, v))
    y = y.permute(0, 1, 3, 4, 2) if colour else y.squeeze(2)
    out = y.numpy()
    return np.clip(np.rint(out), 0, 255).astype(views.dtype) if views.dtype == np.uint8 else out.astype(views.dtype)


def cache_folder(shards: Path, image_size: int | None) -> Path:
    """Where the cache of ``shards`` at ``image_size`` (None: as collected) lives."""
    return shards / (CACHE_DIR if image_size is None else f"{CACHE_DIR}_{image_size}")


def build_training_cache(
    shards: str | Path,
    folder: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    image_size: int | None = None,
) -> Path:
    """Decode every sample of ``shards`` into the cache ``folder`` (default :func:`cache_folder`), unless
    an up-to-date cache is already there; returns the folder.

    Args:
        image_size: store the RGB and depth views at this side (when smaller than the shards'),
            area-averaged as the encoders resize them.

    Raises:
        ShardError: the shards cannot be read or fail their checksums (named), or ``folder`` cannot be
            written.
    """
    shards = Path(shards)
    index = ShardIndex.load(shards)
    if index is not None and image_size is not None and image_size >= int(index.config["resolution"]):
        image_size = None  # the views are no larger already: the cache holds them as collected
    folder = Path(folder) if folder is not None else cache_folder(shards, image_size)
    index_digest = sha256_of(shards / INDEX_FILE) if index is not None else None
    existing = _manifest(folder)
    if existing is not None and existing["index_sha256"] == index_digest and existing.get("image_size") == image_size:
        return folder
    source = TWPShardDataset(shards)  # verifies every shard against index.json
    counts = [len(reader) for reader in source.readers]
    waypoint_counts = [int(reader.array("waypoint_offsets")[-1]) for reader in source.readers]
    totals = {name: sum(counts) for name in SAMPLE_FIELDS} | {name: sum(waypoint_counts) for name in WAYPOINT_FIELDS}
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
        os.chmod(work, 0o777 & ~umask())  # mkdtemp makes it private; give it an ordinary folder's mode
    except OSError as exc:
        raise ShardError(f"{folder}: cannot write the training cache ({exc.strerror})") from exc
    try:
        arrays: dict[str, np.ndarray] = {}  # made at the first shard, from its dtypes and row shapes
        offsets = np.zeros(sum(counts) + 1, np.int64)
        sample_row = waypoint_row = 0
        for number, reader in enumerate(source.readers):
            for name in totals:
                data = reader.array(name)
                if image_size is not None and name in ("rgb", "depth"):
                    data = _resized_views(data, image_size)
                if name not in arrays:
                    shape = (totals[name], *data.shape[1:])
                    arrays[name] = np.lib.format.open_memmap(work / f"{name}.npy", "w+", data.dtype, shape)
                row = sample_row if name in SAMPLE_FIELDS else waypoint_row
                arrays[name][row : row + len(data)] = data
            n = counts[number]
            offsets[sample_row + 1 : sample_row + n + 1] = waypoint_row + reader.array("waypoint_offsets")[1:]
            sample_row, waypoint_row = sample_row + n, waypoint_row + waypoint_counts[number]
            if progress:
                progress(number + 1, len(source.readers))
        for array in arrays.values():
            array.flush()
        np.save(work / "waypoint_offsets.npy", offsets)
        checksums = {name: sha256_of(work / f"{name}.npy") for name in _ARRAYS}
        manifest = {
            "format": CACHE_FORMAT,
            "index_sha256": index_digest,
            "image_size": image_size,
            "config": source.config,
            "samples": int(sum(counts)),
            "waypoints": int(sum(waypoint_counts)),
            "shards": [reader.path.name for reader in source.readers],
            "sha256": checksums,
        }
        (work / MANIFEST).write_text(json.dumps(manifest, indent=1))
        del arrays
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(work, folder)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    logger.info("%s: training cache of %d samples built", folder, sum(counts))
    return folder


def _verify_array(path: Path, expected: object, root: Path) -> None:
    """Check one of a cache's ``.npy`` files against its sha256 in the manifest (hashed once per process
    for a file of unchanged size and time).

    Raises:
        ShardError: the file is missing or not the one built (changed, truncated or damaged), named.
    """
    try:
        info = path.stat()
    except OSError as exc:
        raise ShardError(f"{path}: training cache file is missing ({exc.strerror}); remove {root} to rebuild") from exc
    key = (str(path.resolve()), info.st_size, info.st_mtime_ns, str(expected))
    if key in _VERIFIED:
        return
    if sha256_of(path) != expected:
        raise ShardError(
            f"{path}: training cache file does not match its checksum in {MANIFEST} (changed, truncated or damaged "
            f"since it was built); remove {root} and it is built again from the shards"
        )
    _VERIFIED.add(key)


class TrainingCacheDataset(Dataset):
    """The samples of a training cache, as :class:`TWPShardDataset` gives them (``depth`` float32).

    Args:
        folder: a cache written by :func:`build_training_cache`.
        horizon, tsdf_size, tsdf_resolution: if given, the cached shards' must equal them.

    Raises:
        ShardError: no cache there, one of another horizon or TSDF grid (the field named), or an array
            file that is missing or fails its checksum (named).
    """

    def __init__(
        self,
        folder: str | Path,
        horizon: int | None = None,
        tsdf_size: float | None = None,
        tsdf_resolution: float | None = None,
    ) -> None:
        self.root = Path(folder)
        manifest = _manifest(self.root)
        if manifest is None:
            raise ShardError(f"{self.root / MANIFEST}: no training cache here (build it with build_training_cache)")
        self.config = manifest["config"]
        require_collect_config(self.config, self.root / MANIFEST, horizon, tsdf_size, tsdf_resolution)
        checksums = manifest.get("sha256")
        if not isinstance(checksums, dict):
            raise ShardError(
                f"{self.root / MANIFEST}: no checksums of the cache's arrays; remove {self.root} to rebuild"
            )
        for name in _ARRAYS:
            _verify_array(self.root / f"{name}.npy", checksums.get(name), self.root)
        self.arrays = {name: np.load(self.root / f"{name}.npy", mmap_mode="r") for name in _ARRAYS}
        self._offsets = np.asarray(self.arrays["waypoint_offsets"])

    def __len__(self) -> int:
        return len(self._offsets) - 1

    def indices_of_kind(self, kind: int) -> list[int]:
        """Indices of the samples of one source kind (graph node or demonstration)."""
        return [int(i) for i in np.flatnonzero(np.asarray(self.arrays["kind"]) == kind)]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} out of range [0, {len(self)})")
        lo, hi = int(self._offsets[index]), int(self._offsets[index + 1])
        sample = {name: np.array(self.arrays[name][index]) for name in SAMPLE_FIELDS}
        sample |= {name: np.array(self.arrays[name][lo:hi]) for name in WAYPOINT_FIELDS}
        sample["depth"] = sample["depth"].astype(np.float32)
        # ascontiguousarray, as TWPShardDataset: scalars (kind, node) come out as shape (1,)
        return {name: torch.from_numpy(np.ascontiguousarray(value)) for name, value in sample.items()}
