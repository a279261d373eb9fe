"""A PyTorch ``Dataset`` over TWP shards, loading one sample's chunks at a time.

Each item is a dict of tensors: the per-sample fields of :data:`~trajwp.data.shards.SAMPLE_FIELDS`
(``depth`` as float32 metres) and, per ground-truth waypoint, ``waypoints`` (M, 2) and the fields of
:data:`~trajwp.data.twp_samples.TRAJECTORY_FIELDS`. :func:`collate_samples` pads the waypoint axis of
a batch and adds ``waypoint_mask`` (B, M_max).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from trajwp.data.shards import INDEX_FILE, ShardError, ShardIndex, ShardReader
from trajwp.data.twp_samples import TRAJECTORY_FIELDS
from trajwp.run_folder import file_digest


def require_collect_config(
    config: dict[str, Any],
    source: Path,
    horizon: int | None = None,
    tsdf_size: float | None = None,
    tsdf_resolution: float | None = None,
) -> None:
    """Check a collection's config (of an ``index.json`` or a training cache's manifest) against what a
    model needs: the trajectory horizon and the TSDF grid, where given.

    Raises:
        ShardError: a field differs (``source`` and the field named).
    """
    expected = {
        "horizon": (horizon, config["horizon"]),
        "tsdf.size": (tsdf_size, config["tsdf"]["size"]),
        "tsdf.resolution": (tsdf_resolution, config["tsdf"]["resolution"]),
    }
    for field, (wanted, found) in expected.items():
        if wanted is not None and abs(float(wanted) - float(found)) > 1e-9:
            raise ShardError(f"{source}: shards have {field} = {found}, expected {wanted}")


class TWPShardDataset(Dataset):
    """The samples of every shard listed in ``root/index.json``, in index order.

    Args:
        root: a shard folder written by ``trajwp collect``.
        horizon: if given, the shards' trajectory horizon T must equal it.
        tsdf_size, tsdf_resolution: if given, the shards' TSDF grid must equal them (metres).

    Raises:
        ShardError: no index, shards of another horizon or grid (naming the index and the field), or a
            shard missing or failing its checksum (named).
    """

    def __init__(
        self,
        root: str | Path,
        horizon: int | None = None,
        tsdf_size: float | None = None,
        tsdf_resolution: float | None = None,
    ) -> None:
        self.root = Path(root)
        index = ShardIndex.load(self.root)
        if index is None:
            raise ShardError(f"{self.root / INDEX_FILE}: no shard index (run `trajwp collect` first)")
        self.config = index.config
        require_collect_config(index.config, self.root / INDEX_FILE, horizon, tsdf_size, tsdf_resolution)
        entries = [entry for _, entry in sorted(index.shards.items())]
        self.readers = [ShardReader.indexed(self.root, entry) for entry in entries]
        self.scenes = [str(entry.get("scene", name)) for name, entry in sorted(index.shards.items())]  # per shard
        self.scene_paths = [entry.get("scene_path") for entry in entries]  # per shard, as collected
        self._scene_digests = [entry.get("scene_sha256") for entry in entries]
        self.shard_digests = [str(entry["sha256"]) for entry in entries]  # per shard: its content
        counts = [entry["samples"] for entry in entries]
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    def scene_digests(self) -> dict[str, str]:
        """Scene name -> sha256 of the shard's scene file: recorded at collection, or (shards collected
        before it was) read from the recorded ``scene_path``; a scene no longer there is left out."""
        digests = {}
        for name, recorded, path in zip(self.scenes, self._scene_digests, self.scene_paths, strict=True):
            if recorded:
                digests[name] = str(recorded)
            elif path and Path(path).is_file():
                digests[name] = file_digest(path)
        return digests

    def __len__(self) -> int:
        return int(self._starts[-1])

    def indices_of_kind(self, kind: int) -> list[int]:
        """Dataset indices of the samples of one source kind (graph node or demonstration)."""
        found = []
        for shard, reader in enumerate(self.readers):
            start = int(self._starts[shard])
            found.extend(start + int(i) for i in np.flatnonzero(reader.array("kind") == kind))
        return found

    def locate(self, index: int) -> tuple[int, int]:
        """(shard number, sample within it) of a dataset index."""
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} out of range [0, {len(self)})")
        shard = int(np.searchsorted(self._starts, index, side="right") - 1)
        return shard, index - int(self._starts[shard])

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        shard, local = self.locate(index)
        sample = self.readers[shard].sample(local)
        sample["depth"] = sample["depth"].astype(np.float32)
        return {name: torch.from_numpy(np.ascontiguousarray(value)) for name, value in sample.items()}


def collate_samples(batch: list[dict[str, torch.Tensor]]) -> dict[str, Any]:
    """Stack a batch, padding the per-waypoint fields to the batch's largest M (zeros) with a mask."""
    per_waypoint = {"waypoints", *TRAJECTORY_FIELDS}
    out: dict[str, Any] = {}
    for name in batch[0]:
        if name not in per_waypoint:
            out[name] = torch.stack([item[name] for item in batch])
    counts = [len(item["waypoints"]) for item in batch]
    longest = max(counts)
    for name in per_waypoint:
        first = batch[0][name]
        padded = torch.zeros((len(batch), longest, *first.shape[1:]), dtype=first.dtype)
        for i, item in enumerate(batch):
            padded[i, : counts[i]] = item[name]
        out[name] = padded
    out["waypoint_mask"] = torch.arange(longest)[None, :] < torch.tensor(counts)[:, None]
    return out


def synthetic_batch(batch: int = 2, waypoints: int = 3, resolution: int = 16, seed: int = 0) -> dict[str, torch.Tensor]:
    """A random batch in the layout :func:`collate_samples` gives, with the fields TWP's losses read:
    ``batch`` panoramas of 12 views at ``resolution``², a 128² TSDF, the 120 × 12 prior heatmap and
    ``waypoints`` full trajectories (all valid, all 12 points filled) per sample; seeded, for tests and
    benchmarks that need no shards."""
    g = torch.Generator().manual_seed(seed)
    return {
        "rgb": torch.randint(0, 255, (batch, 12, resolution, resolution, 3), dtype=torch.uint8, generator=g),
        "depth": torch.rand((batch, 12, resolution, resolution), generator=g) * 5,
        "tsdf": torch.rand((batch, 128, 128), generator=g) - 0.2,
        "heatmap": torch.rand((batch, 120, 12), generator=g),
        "waypoint_mask": torch.ones((batch, waypoints), dtype=torch.bool),
        "filled": torch.full((batch, waypoints), 12, dtype=torch.int16),
        "adjusted": torch.randn((batch, waypoints, 12, 2), generator=g) * 0.1,
        "direction_bin": torch.randint(0, 120, (batch, waypoints), generator=g).to(torch.int16),
        "steps": torch.randint(1, 13, (batch, waypoints), generator=g).to(torch.int16),
    }
