"""Training the waypoint predictors (TWP and the CWP baseline) on TWP shards.

AdamW with a linear warm-up and a cosine decay over all steps (or a constant rate, which a run can
extend); validation on a second shard folder (val_unseen) after every epoch; a checkpoint after every
epoch and every ``checkpoint_every`` steps inside one (``model.safetensors`` + ``config.json`` with the model config, and ``trainer.pt`` with the
optimiser, the schedule, the random states and the epoch's step and running losses), so a killed run
resumes at its last checkpoint and ends with the weights an unbroken run ends with; ``log.csv`` gets one
row per epoch (cut back on a resume to the epochs ``trainer.pt`` holds, so that a run killed between a
row and its state does not repeat the row). A resume takes the run's settings: see :class:`TrainConfig`.
After the last epoch the NMS threshold is calibrated on training samples so that the mean number of
predicted waypoints matches the ground truth's (the same rule for every model, never on the evaluation
split).
"""

from __future__ import annotations

import functools
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Subset

from trajwp.atomic import save_torch_atomic
from trajwp.config_fields import config_to_json
from trajwp.data.shard_dataset import TWPShardDataset, collate_samples
from trajwp.data.shards import INDEX_FILE, ShardIndex, ShardReader
from trajwp.data.subsets import evenly_spaced
from trajwp.data.training_cache import TrainingCacheDataset, build_training_cache
from trajwp.data.twp_samples import GRAPH_SOURCE
from trajwp.errors import TrajwpError, require, require_finite_fields, require_seed
from trajwp.models.checkpoint import CONFIG_FILE, load_checkpoint, read_checkpoint_config, save_checkpoint
from trajwp.models.factory import build_model
from trajwp.models.location_prior import box_nms
from trajwp.run_folder import file_digest, resume_changes, trim_log
from trajwp.train.run_files import (
    LOG_FILE,
    TRAINER_STATE,
    append_log_row,
    check_optimiser_state,
    read_torch_file,
    restoring_state,
    training_run,
)

logger = logging.getLogger(__name__)


TRAINING_STAGES = ("joint", "two_stage")
SCHEDULES = ("cosine", "constant")


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings.

    Attributes:
        epochs: passes over the training shards.
        batch_size: source poses per step.
        lr, weight_decay: AdamW's.
        warmup_steps: linear warm-up before the cosine decay (or the constant rate).
        schedule: "cosine" (decay to zero over all the run's steps, the default) or "constant" (the rate
            after the warm-up kept: a run extended with more epochs ends where a run planned that long
            from the start ends; see below).
        val_samples: validation samples per epoch (at most; 0: no validation).
        calibration_samples: graph-node training samples, spread over the split, the NMS threshold is
            calibrated on.
        seed: initialisation, shuffling and noise.
        threads: torch CPU threads.
        cache: train on the shards decoded once into ``SHARDS/train_cache_<size>`` (memory-mapped, the
            views at the ``cnn`` encoders' input size; see :mod:`trajwp.data.training_cache`) instead of
            decoding the zipped shards every epoch.
        stages: "joint" (every part trained together every epoch, the default) or "two_stage" (TWP
            only): the first ``stage1_epochs`` train the panorama encoder and the location prior on the
            prior's loss; then they are frozen, F_env is computed once per training sample, and the
            remaining epochs train the denoiser and E_loc on the cached F_env (no image is read or
            encoded again).
        stage1_epochs: the first stage's epochs (two_stage).
        checkpoint_every: also save the run every this many optimiser steps inside an epoch (0: at the
            ends of epochs only); an epoch of the large preset is ~2,800 steps and 20-40 minutes on 2
            cores, which a killed run would otherwise lose.

    A resume (``--resume``) takes the run's settings, from its ``config.json``: a resume whose model or
    train settings differ is refused, naming the first field that differs with its saved and its new
    value; except ``threads`` and ``checkpoint_every`` (how the run works, not what it trains; the weights
    are exact for the same threads), and ``epochs`` when it grows: the run goes on for the added epochs,
    under the cosine schedule over the new total from the step it resumes at (so not to the weights of a
    run started with that many; with ``schedule: constant`` to exactly those weights, since no rate
    depends on the planned length). Those are accepted, written to ``config.json`` and recorded there
    under ``resumed`` (where the run was and each field's saved and new value).
    """

    epochs: int = 6
    batch_size: int = 16
    lr: float = 5e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 50
    schedule: str = "cosine"
    val_samples: int = 256
    calibration_samples: int = 256
    seed: int = 0
    threads: int = 2
    cache: bool = True
    stages: str = "joint"
    stage1_epochs: int = 3
    checkpoint_every: int = 500

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require_seed(owner, self.seed)
        for name in ("epochs", "batch_size", "threads"):
            require(getattr(self, name) > 0, owner, name, getattr(self, name), "> 0")
        require(self.lr > 0, owner, "lr", self.lr, "> 0")
        require(self.weight_decay >= 0, owner, "weight_decay", self.weight_decay, ">= 0")
        require(self.checkpoint_every >= 0, owner, "checkpoint_every", self.checkpoint_every, ">= 0 (0: per epoch)")
        require(self.stages in TRAINING_STAGES, owner, "stages", self.stages, f"one of {TRAINING_STAGES}")
        require(self.schedule in SCHEDULES, owner, "schedule", self.schedule, f"one of {SCHEDULES}")
        require(
            self.stages == "joint" or 1 <= self.stage1_epochs < self.epochs,
            owner,
            "stage1_epochs",
            self.stage1_epochs,
            "in [1, epochs) for two_stage",
        )


def _lr_factor(step: int, total: int, warmup: int, schedule: str = "cosine") -> float:
    """The learning rate's factor at optimiser step ``step`` of ``total``: a linear warm-up over
    ``warmup`` steps, then a cosine decay to zero at ``total`` or, with ``schedule`` "constant", 1."""
    if step < warmup:
        return (step + 1) / warmup
    if schedule == "constant":
        return 1.0
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def training_samples(shards: str | Path, horizon: int | None, cached: bool, image_size: int | None = None) -> Dataset:
    """The samples of a shard folder: from its training cache (built on first use; with the views at
    ``image_size`` where that is smaller than the shards') or the shards."""
    if not cached:
        return TWPShardDataset(shards, horizon=horizon)
    return TrainingCacheDataset(build_training_cache(shards, image_size=image_size), horizon=horizon)


def encoder_input_size(model_config) -> int | None:
    """The side the model's encoders resize the views to, where a cache may store them at it (the
    ``cnn`` encoders); None for the pretrained ones (they resize to their own input)."""
    encoder = model_config.encoder
    return encoder.image_size if encoder.rgb in ("cnn", "none") and encoder.depth == "cnn" else None


def training_displacements(shards: Path) -> np.ndarray:
    """Every adjusted, non-collided ground-truth trajectory (N, T, 2) of a shard folder (for the
    normaliser), read from the flat per-waypoint arrays without touching the images."""
    index = ShardIndex.load(shards)
    if index is None:
        raise TrajwpError(f"{shards}: no shard index")
    parts = []
    for _, entry in sorted(index.shards.items()):
        reader = ShardReader.indexed(shards, entry)
        adjusted, filled = reader.array("adjusted"), reader.array("filled")
        parts.append(adjusted[filled > 0])
    return np.concatenate(parts)


class FeatureSamples(Dataset):
    """Stage 2 of two-stage training: per training sample its F_env (12, H), computed once by the frozen
    encoder, with the sample's per-waypoint fields (no images)."""

    def __init__(self, items: list[dict[str, torch.Tensor]]) -> None:
        self.items = items

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return self.items[index]


IMAGE_FIELDS = ("rgb", "depth", "tsdf", "navigable", "free_travel")


def encode_training_set(model, dataset, batch_size: int) -> FeatureSamples:
    """Freeze the TWP's panorama encoder and location prior and compute F_env for every sample of
    ``dataset`` once (stage 2 of two-stage training trains the denoiser on it)."""
    model.encoder.requires_grad_(False)
    model.prior.requires_grad_(False)
    was_training = model.training
    model.eval()
    items: list[dict[str, torch.Tensor]] = []
    with torch.no_grad():
        for start in range(0, len(dataset), batch_size):
            samples = [dataset[i] for i in range(start, min(start + batch_size, len(dataset)))]
            batch = collate_samples(samples)
            f_env = model.encoder(batch["rgb"], batch["depth"])
            for sample, feature in zip(samples, f_env, strict=True):
                items.append({k: v for k, v in sample.items() if k not in IMAGE_FIELDS} | {"f_env": feature})
    model.train(was_training)
    logger.info("stage 2: F_env of %d training samples cached", len(items))
    return FeatureSamples(items)


def _batches(dataset, batch_size: int, shuffle: bool, seed: int, skip: int = 0) -> DataLoader:
    """Batches in the order ``seed`` shuffles (or index order), from batch ``skip`` on; the loader has
    its own generator, so iterating it leaves the global random state alone."""
    generator = torch.Generator().manual_seed(seed)
    order = list(range(len(dataset)))
    if shuffle:  # the order DataLoader(shuffle=True) drew, whose iterator takes a worker seed first
        torch.empty((), dtype=torch.int64).random_(generator=generator)
        order = torch.randperm(len(dataset), generator=generator).tolist()
    rest = Subset(dataset, order[skip * batch_size :])
    return DataLoader(rest, batch_size=batch_size, collate_fn=collate_samples, generator=generator)


def _inputs(model_kind: str, model, batch: dict[str, Any]) -> dict[str, Any]:
    if model_kind == "cwp" and model.config.encoder.rgb == "none":
        return batch | {"rgb": None}
    return batch


def validate(model, kind: str, dataset, cfg: TrainConfig) -> dict[str, float]:
    """Mean losses over (a prefix of) a validation dataset, with fixed noise."""
    if cfg.val_samples <= 0 or dataset is None:
        return {}
    subset = Subset(dataset, range(min(len(dataset), cfg.val_samples)))
    model.eval()
    sums: dict[str, float] = {}
    count = 0
    generator = torch.Generator().manual_seed(cfg.seed + 1)
    with torch.no_grad():
        for batch in _batches(subset, cfg.batch_size, False, cfg.seed):
            losses = model.losses(_inputs(kind, model, batch), generator)
            n = len(batch["pose"])
            for name, value in losses.items():
                sums[name] = sums.get(name, 0.0) + float(value) * n
            count += n
    model.train()
    return {f"val_{k}": v / max(1, count) for k, v in sums.items()}


def calibration_indices(dataset, count: int) -> list[int]:
    """The training samples the NMS threshold is calibrated on: ``count`` graph-node samples (the kind
    the benchmark scores; a demonstration source has ``waypoints_per_source`` waypoints by construction),
    spread evenly over the split, or any samples where it has none."""
    pool = dataset.indices_of_kind(GRAPH_SOURCE) if hasattr(dataset, "indices_of_kind") else []
    return evenly_spaced(pool or list(range(len(dataset))), count)


def calibrate_threshold(model, kind: str, dataset, cfg: TrainConfig) -> float:
    """The NMS threshold (on the prior's probabilities or the CWP heatmap) for which the mean number of
    predicted waypoints over training samples (:func:`calibration_indices`) is closest to the mean
    number of ground-truth ones."""
    subset = Subset(dataset, calibration_indices(dataset, cfg.calibration_samples))
    scores, truth = [], []
    model.eval()
    with torch.no_grad():
        for batch in _batches(subset, cfg.batch_size, False, cfg.seed):
            b = _inputs(kind, model, batch)
            maps = (
                model.location_prior(b["rgb"], b["depth"])[1] if kind == "twp" else model.heatmap(b["rgb"], b["depth"])
            )
            for m in maps:
                picks = box_nms(m, model.config.max_candidates, model.config.nms_window, float("-inf"))
                scores.append([p.score for p in picks])
            truth.extend(batch["waypoint_mask"].sum(dim=1).tolist())
    model.train()
    target = float(np.mean(truth))
    candidates = sorted({s for row in scores for s in row})
    best, best_gap = 0.0, math.inf
    for threshold in [-math.inf, *candidates]:
        mean_count = float(np.mean([sum(s > threshold for s in row) for row in scores]))
        if abs(mean_count - target) < best_gap:
            best, best_gap = threshold, abs(mean_count - target)
    return float(best if math.isfinite(best) else min(candidates, default=0.0) - 1.0)


def _history_field(history: list[dict[str, Any]]) -> dict[str, Any]:
    """``config.json``'s record of the settings resumes changed (none: no field)."""
    return {"resumed": history} if history else {}


RUNTIME_SETTINGS = ("train.threads", "train.checkpoint_every")  # how the run works, not what it trains


def _resumed_settings(out: Path, kind: str, model_config, cfg: TrainConfig) -> list[dict[str, Any]]:
    """Check a resume's settings against the run's ``config.json`` (see :class:`TrainConfig`); returns the
    run's record of accepted changes, this resume's appended.

    Raises:
        TrajwpError: the run trained another model kind. RunFolderError: a setting differs that decides
            the weights (named, with both values).
    """
    saved_run = read_checkpoint_config(out)
    if saved_run["model"] != kind:
        raise TrajwpError(
            f"{out}: the run being resumed trained {saved_run['model']!r}, not {kind!r}; "
            "resume with its settings, or use a new --out"
        )
    calibrated = {"nms_threshold": None}  # set by the run's end, not by the user
    saved = {"model": saved_run["config"] | calibrated, "train": saved_run.get("train")}
    saved = {section: fields for section, fields in saved.items() if isinstance(fields, dict)}
    saved.get("train", {}).setdefault("schedule", "cosine")  # (runs from before it existed decayed)
    wanted = {"model": config_to_json(model_config) | calibrated, "train": asdict(cfg)}
    changed = resume_changes(out, saved, wanted, RUNTIME_SETTINGS, {"train.epochs": None})
    history = saved_run.get("resumed")
    history = list(history) if isinstance(history, list) else []
    if changed:
        logger.info("%s: resuming with %s", out, ", ".join(f"{k} {a!r} -> {b!r}" for k, (a, b) in changed.items()))
        history.append(
            {"after_epoch": saved_run.get("epoch"), "after_step": saved_run.get("step", 0)} | {"changed": changed}
        )
    return history


@functools.lru_cache(maxsize=4)
def train_scene_digests(shards) -> dict[str, str]:
    """Scene name -> sha256 of every training scene (the checkpoint's ``train_scenes``: an evaluation
    names the scenes it scores that the model trained on, byte for byte)."""
    return TWPShardDataset(shards).scene_digests()


def _save_run(
    out: Path, kind: str, model, cfg: TrainConfig, shards, optimiser, schedule, epoch: int, within, history=()
) -> None:
    """Checkpoint a run after ``epoch`` finished epochs and, inside the next one, ``within``'s ``step``
    steps (with its running loss sums, sample count and noise generator state; empty at an epoch's end);
    ``history``: the settings resumes changed (:func:`_resumed_settings`)."""
    extra = {"train": asdict(cfg), "epoch": epoch, "shards": str(shards), "train_scenes": train_scene_digests(shards)}
    extra |= {"step": within["step"]} if within else {}
    extra |= _history_field(list(history))
    save_checkpoint(out, kind, model, extra)
    state = {"model": model.state_dict(), "optimiser": optimiser.state_dict(), "schedule": schedule.state_dict()}
    state["rng"] = torch.get_rng_state()
    save_torch_atomic(state | {"epoch": epoch} | within, out / TRAINER_STATE)  # a full disk: named, no .tmp left


def train_predictor(
    kind: str,
    shards: str | Path,
    out: str | Path,
    model_config,
    train_config: TrainConfig | None = None,
    val_shards: str | Path | None = None,
    resume: bool = False,
    progress: Callable[[int, int, dict[str, float]], None] | None = None,
) -> dict[str, Any]:
    """Train a predictor; returns the final log row (with the calibrated threshold).

    Raises:
        TrajwpError: ``out`` already holds a run and ``resume`` is not set, or shards of another horizon.
        RunFolderError: ``out`` is in use, or holds a run of another model kind or on other shards.
    """
    identity = {
        "model": kind,
        "shards_index_sha256": file_digest(Path(shards) / INDEX_FILE),
        "val_index_sha256": file_digest(Path(val_shards) / INDEX_FILE) if val_shards else None,
    }
    recorded = {"shards": str(Path(shards).resolve()), "val_shards": val_shards and str(Path(val_shards).resolve())}
    with training_run(Path(out), f"train {kind}", identity, recorded):
        return _train_predictor(kind, shards, out, model_config, train_config, val_shards, resume, progress)


def _train_predictor(
    kind: str,
    shards: str | Path,
    out: str | Path,
    model_config,
    train_config: TrainConfig | None,
    val_shards: str | Path | None,
    resume: bool,
    progress: Callable[[int, int, dict[str, float]], None] | None,
) -> dict[str, Any]:
    cfg = train_config or TrainConfig()
    out = Path(out)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    horizon = getattr(model_config, "horizon", None)
    if (out / CONFIG_FILE).exists() and not resume:
        raise TrajwpError(f"{out}: already holds a run (use --resume to continue it, or a new --out)")
    history = _resumed_settings(out, kind, model_config, cfg) if resume and (out / CONFIG_FILE).is_file() else []
    model = build_model(kind, model_config)  # pretrained weights checked before the cache is built
    size = encoder_input_size(model_config)
    train_set = training_samples(shards, horizon, cfg.cache, size)
    val_set = training_samples(val_shards, horizon, cfg.cache, size) if val_shards else None
    start_epoch = 0
    state_file = out / TRAINER_STATE
    out.mkdir(parents=True, exist_ok=True)
    if kind == "twp":
        model.fit_normaliser(training_displacements(Path(shards)))
    params = [p for p in model.parameters() if p.requires_grad]
    optimiser = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(train_set) / cfg.batch_size)
    total = steps_per_epoch * cfg.epochs
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimiser, lambda s: _lr_factor(s, total, cfg.warmup_steps, cfg.schedule)
    )
    if resume and state_file.is_file():
        _, loaded = load_checkpoint(out, expect=(kind,))  # checked tensor by tensor against the config
        state = read_torch_file(state_file, "trainer state")
        with restoring_state(state_file):  # another run's state (another model, a list) named, not a traceback
            # the weights saved with the optimiser (after a kill between the two files, these match it)
            model.load_state_dict(state.get("model", loaded.state_dict()))
            optimiser.load_state_dict(state["optimiser"])
            check_optimiser_state(optimiser)
            schedule.load_state_dict(state["schedule"])
            torch.set_rng_state(state["rng"])
            start_epoch = int(state["epoch"])
        logger.info("%s: resuming after epoch %d, step %d", out, start_epoch, state.get("step", 0))
    else:
        state = {}
    # the rows of the epochs the state holds: a run killed between a row and its state repeats none
    trim_log(out / LOG_FILE, lambda row: int(row["epoch"]) <= start_epoch)
    generator = torch.Generator()
    row: dict[str, Any] = {}
    model.train()
    two_stage = cfg.stages == "two_stage"
    if two_stage and kind != "twp":
        raise TrajwpError("train.stages 'two_stage' is for the TWP (the CWP has no denoiser to train on features)")
    features: FeatureSamples | None = None
    for epoch in range(start_epoch, cfg.epochs):
        skip = state.get("step", 0) if epoch == start_epoch else 0  # steps of this epoch done before a resume
        sums, seen = (dict(state["sums"]), state["seen"]) if skip else ({}, 0)
        started, seen_before = time.perf_counter(), seen
        generator.manual_seed(cfg.seed + 7 * epoch)  # a resumed run draws the noise an unbroken one draws
        if skip:
            generator.set_state(state["noise"])
        stage2 = two_stage and epoch >= cfg.stage1_epochs
        if stage2 and features is None:
            features = encode_training_set(model, train_set, cfg.batch_size)
        batches = _batches(features if stage2 else train_set, cfg.batch_size, True, cfg.seed + epoch, skip)
        for step, batch in enumerate(batches, start=skip):
            if stage2:
                diffusion = model.diffusion_loss(batch["f_env"], batch, generator)
                losses = {"diffusion": diffusion, "loss": diffusion}
            elif two_stage:
                prior = model.prior_loss(model.encoder(batch["rgb"], batch["depth"]), batch)
                losses = {"prior": prior, "loss": prior}
            else:
                losses = model.losses(_inputs(kind, model, batch), generator)
            optimiser.zero_grad(set_to_none=True)
            losses["loss"].backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            optimiser.step()
            schedule.step()
            n = len(batch["pose"])
            seen += n
            for name, value in losses.items():
                sums[name] = sums.get(name, 0.0) + float(value.detach()) * n
            if cfg.checkpoint_every and (step + 1) % cfg.checkpoint_every == 0 and step + 1 < steps_per_epoch:
                within = {"step": step + 1, "sums": sums, "seen": seen, "noise": generator.get_state()}
                _save_run(out, kind, model, cfg, shards, optimiser, schedule, epoch, within, history)
            if progress:
                progress(epoch * steps_per_epoch + step + 1, total, {k: v / seen for k, v in sums.items()})
        seconds = time.perf_counter() - started
        row = {"epoch": epoch + 1, "lr": schedule.get_last_lr()[0], "samples_per_s": (seen - seen_before) / seconds}
        row |= {f"train_{k}": v / seen for k, v in sums.items()} | validate(model, kind, val_set, cfg)
        append_log_row(out / LOG_FILE, row)
        _save_run(out, kind, model, cfg, shards, optimiser, schedule, epoch + 1, {}, history)
        logger.info("epoch %d: %s", epoch + 1, json.dumps(row))
    threshold = calibrate_threshold(model, kind, train_set, cfg)
    model.config = replace(model.config, nms_threshold=threshold)
    extra = {
        "train": asdict(cfg),
        "epoch": cfg.epochs,
        "shards": str(shards),
        "train_scenes": train_scene_digests(shards),
    }
    extra |= _history_field(history)
    save_checkpoint(out, kind, model, extra)
    return row | {"nms_threshold": threshold}
