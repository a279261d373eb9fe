"""Evaluating a waypoint predictor checkpoint on TWP shards (the graph-node samples of a split)."""

from __future__ import annotations

import logging
import time
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Subset

from trajwp.data.low_obstacles import SUBSETS, in_subset
from trajwp.data.shard_dataset import TWPShardDataset, collate_samples
from trajwp.data.shards import INDEX_FILE, ShardError
from trajwp.data.twp_samples import GRAPH_SOURCE
from trajwp.errors import TrajwpError, require
from trajwp.eval.predictor_metrics import PredictorMetrics
from trajwp.geometry.polyline import straight_line_path
from trajwp.models.checkpoint import load_checkpoint, read_checkpoint_config
from trajwp.models.shipped import resolve_checkpoint

logger = logging.getLogger(__name__)

# (shard sha256, its sample indices, subset) -> membership: the tables of one benchmark ask for the same
# shards' subsets once per predictor, and the answer depends on the shard's content alone.
_SUBSET_MEMBERSHIP: dict[tuple[str, tuple[int, ...], str], list[bool]] = {}


def subset_nodes(dataset: TWPShardDataset, nodes: list[int], subset: str) -> list[int]:
    """The graph nodes of ``nodes`` (dataset indices) in ``subset`` of :data:`SUBSETS`, from each node's
    pose, its ground-truth waypoints and its shard's scene (computed once per shard's content).

    Raises:
        ShardError: a shard whose recorded scene file is gone (named, with its index).
    """
    by_shard: dict[int, list[int]] = {}
    for index in nodes:
        by_shard.setdefault(dataset.locate(index)[0], []).append(index)
    kept: set[int] = set()
    for shard, indices in by_shard.items():
        local = tuple(dataset.locate(i)[1] for i in indices)
        key = (dataset.shard_digests[shard], local, subset)
        if key not in _SUBSET_MEMBERSHIP:
            scene = dataset.scene_paths[shard]
            if not scene or not Path(scene).is_file():
                raise ShardError(
                    f"{dataset.root / INDEX_FILE}: shard {shard}'s field 'scene_path' is {scene!r}, not a scene "
                    "file here: the low-obstacle subset reads the scene's geometry; collect the shards on this machine"
                )
            samples = [dataset.readers[shard].sample(i) for i in local]
            poses, waypoints = np.array([s["pose"] for s in samples]), [s["waypoints"] for s in samples]
            _SUBSET_MEMBERSHIP[key] = in_subset(poses, waypoints, scene, subset).tolist()
        kept.update(i for i, member in zip(indices, _SUBSET_MEMBERSHIP[key], strict=True) if member)
    return [i for i in nodes if i in kept]


def seen_scenes(checkpoint: Path, dataset: TWPShardDataset, scored: set[str]) -> list[str]:
    """The ``scored`` shard scenes that are, byte for byte, scenes the checkpoint trained on (its
    ``train_scenes``; a checkpoint saved before it recorded them gives none), logged as a warning:
    a held-out figure over them would be a training figure."""
    trained_on = read_checkpoint_config(checkpoint).get("train_scenes")
    if not isinstance(trained_on, dict):
        return []
    known = set(trained_on.values())
    seen = sorted(name for name, digest in dataset.scene_digests().items() if name in scored and digest in known)
    if seen:
        logger.warning(
            "%s: %d of the %d scenes scored are scenes %s trained on (%s); --exclude-scenes %s leaves them out",
            dataset.root,
            len(seen),
            len(scored),
            checkpoint,
            ", ".join(seen),
            ",".join(seen),
        )
    return seen


def evaluate_predictor(
    checkpoint: str | Path,
    shards: str | Path,
    guidance: bool = True,
    overrides: dict[str, Any] | None = None,
    limit: int | None = None,
    batch_size: int = 16,
    seed: int = 0,
    threads: int = 2,
    reference_decoding: bool = False,
    subset: str | None = None,
    exclude_scenes: Collection[str] = (),
) -> dict[str, Any]:
    """The predictor metrics of a checkpoint over the graph-node samples of ``shards``.

    Args:
        guidance: TSDF guidance on (TWP only).
        overrides: config fields changed at load (e.g. ``{"guidance": {...}}``).
        limit: evaluate the first ``limit`` graph-node samples only.
        reference_decoding: score d_C / d_H with the reference evaluation's mirrored decoding
            (:func:`~trajwp.eval.predictor_metrics.reference_decoded`).
        subset: "low-obstacles" (the nodes whose straight lines to their ground-truth waypoints pass
            over geometry 0.2-1.25 m tall within 1 m: :mod:`trajwp.data.low_obstacles`), "rest" (the
            others) or None (every node); ``limit`` applies first.
        exclude_scenes: shard scene names (``apt_0063``) left out: scenes the model was trained on.

    Raises:
        TrajwpError: a name of ``exclude_scenes`` that no shard has.
    """
    torch.set_num_threads(threads)
    folder = resolve_checkpoint(str(checkpoint))
    kind, model = load_checkpoint(folder, overrides, expect=("twp", "cwp"))
    horizon = getattr(model.config, "horizon", None)
    dataset = TWPShardDataset(shards, horizon=horizon)
    size = float(dataset.config["tsdf"]["size"])
    epsilon = model.config.guidance.epsilon if kind == "twp" else 0.3
    metrics = PredictorMetrics(size=size, epsilon=epsilon, reference_decoding=reference_decoding)
    require(limit is None or limit >= 1, "evaluate_predictor", "limit", limit, "None or >= 1 samples")
    require(subset is None or subset in SUBSETS, "evaluate_predictor", "subset", subset, f"None or one of {SUBSETS}")
    excluded = set(exclude_scenes)
    unknown = sorted(excluded - set(dataset.scenes))
    if unknown:
        raise TrajwpError(
            f"{shards}: no shard of scene {unknown[0]!r} to exclude (scenes: {', '.join(dataset.scenes)})"
        )
    nodes = dataset.indices_of_kind(GRAPH_SOURCE)
    nodes = [i for i in nodes if dataset.scenes[dataset.locate(i)[0]] not in excluded][:limit]
    seen = seen_scenes(folder, dataset, {dataset.scenes[dataset.locate(i)[0]] for i in nodes})
    if not nodes:
        raise ShardError(f"{shards}: no graph-node samples to evaluate")
    if subset is not None:  # may leave none: the metrics of no nodes are NaN
        nodes = subset_nodes(dataset, nodes, subset)
    node_samples = Subset(dataset, nodes)
    generator = torch.Generator().manual_seed(seed)
    started = time.perf_counter()
    for batch in DataLoader(node_samples, batch_size=batch_size, collate_fn=collate_samples):
        rgb = batch["rgb"] if model.config.encoder.rgb != "none" else None
        if kind == "twp":
            candidates = model.predict(rgb, batch["depth"], batch["tsdf"], size, guidance, generator)
            predictions = [
                (np.array([c.waypoint for c in cs]).reshape(-1, 2), [c.points for c in cs], [c.steps for c in cs])
                for cs in candidates
            ]
        else:
            predictions = [
                (w, [straight_line_path(p) for p in w], None) for w in model.predict_waypoints(rgb, batch["depth"])
            ]
        for i, (waypoints, paths, seed_steps) in enumerate(predictions):
            count = int(batch["waypoint_mask"][i].sum())
            sample = {
                "waypoints": batch["waypoints"][i, :count].numpy(),
                "navigable": batch["navigable"][i].numpy(),
                "tsdf": batch["tsdf"][i].numpy(),
                "adjusted": batch["adjusted"][i, :count].numpy(),
                "steps": batch["steps"][i, :count].numpy(),
            }
            metrics.add(sample, waypoints, paths, seed_steps)
    seconds = time.perf_counter() - started
    return metrics.summary() | {
        "model": kind,
        "checkpoint": str(checkpoint),
        "guidance": bool(guidance and kind == "twp"),
        "reference_decoding": reference_decoding,
        "subset": subset,
        "excluded_scenes": sorted(excluded),
        "seen_scenes": seen,
        "seconds": seconds,
        "ms_per_node": 1000 * seconds / max(1, metrics.nodes),
    }
