"""Evaluating a waypoint predictor checkpoint on TWP shards (the graph-node samples of a split)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Subset

from trajwp.data.shard_dataset import TWPShardDataset, collate_samples
from trajwp.data.shards import ShardError
from trajwp.data.twp_samples import GRAPH_SOURCE
from trajwp.errors import require
from trajwp.eval.predictor_metrics import PredictorMetrics
from trajwp.geometry.polyline import straight_line_path
from trajwp.models.checkpoint import load_checkpoint
from trajwp.models.shipped import resolve_checkpoint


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
) -> dict[str, Any]:
    """The predictor metrics of a checkpoint over the graph-node samples of ``shards``.

    Args:
        guidance: TSDF guidance on (TWP only).
        overrides: config fields changed at load (e.g. ``{"guidance": {...}}``).
        limit: evaluate the first ``limit`` graph-node samples only.
        reference_decoding: score d_C / d_H with the reference evaluation's mirrored decoding
            (:func:`~trajwp.eval.predictor_metrics.reference_decoded`).
    """
    torch.set_num_threads(threads)
    kind, model = load_checkpoint(resolve_checkpoint(str(checkpoint)), overrides, expect=("twp", "cwp"))
    horizon = getattr(model.config, "horizon", None)
    dataset = TWPShardDataset(shards, horizon=horizon)
    size = float(dataset.config["tsdf"]["size"])
    epsilon = model.config.guidance.epsilon if kind == "twp" else 0.3
    metrics = PredictorMetrics(size=size, epsilon=epsilon, reference_decoding=reference_decoding)
    require(limit is None or limit >= 1, "evaluate_predictor", "limit", limit, "None or >= 1 samples")
    nodes = dataset.indices_of_kind(GRAPH_SOURCE)[:limit]
    if not nodes:
        raise ShardError(f"{shards}: no graph-node samples to evaluate")
    subset = Subset(dataset, nodes)
    generator = torch.Generator().manual_seed(seed)
    started = time.perf_counter()
    for batch in DataLoader(subset, batch_size=batch_size, collate_fn=collate_samples):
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
        "seconds": seconds,
        "ms_per_node": 1000 * seconds / max(1, metrics.nodes),
    }
