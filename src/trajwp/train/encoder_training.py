"""Training the navigator's view encoder (``trajwp train encoder``) on labelled views of the train scenes.

The views are rendered once (:mod:`trajwp.data.view_samples`: ``OUT/views/train/`` and, held out,
``OUT/views/val_unseen/``), then the encoder learns the concepts of each view (binary cross-entropy per
concept). Every epoch writes ``model.safetensors`` + ``config.json`` (model "view_encoder"),
``trainer.pt`` (the weights again with the optimiser, the random state and the epochs done) and a
``log.csv`` row (train loss, held-out loss and F1 per label group); ``--resume`` continues at the last
finished epoch, with the weights an unbroken run ends with. ``OUT/accuracy.json`` holds the held-out
measures of the last epoch (:func:`concept_measures`).
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from trajwp.atomic import save_torch_atomic, write_bytes_atomic
from trajwp.config_fields import config_to_json
from trajwp.data.view_samples import ViewSampleConfig, build_view_samples, load_view_samples
from trajwp.errors import TrajwpError, require, require_finite_fields, require_seed
from trajwp.models.checkpoint import CONFIG_FILE, read_checkpoint_config, save_checkpoint, trained_state
from trajwp.models.factory import build_model
from trajwp.models.view_encoder import ViewEncoder, ViewEncoderConfig, concept_loss
from trajwp.run_folder import file_digest, resume_changes, trim_log
from trajwp.sim.view_labels import GROUP_SLICES, LABEL_GROUPS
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
ACCURACY_FILE = "accuracy.json"


@dataclass(frozen=True)
class EncoderTrainConfig:
    """Settings of ``trajwp train encoder``.

    Attributes:
        panoramas_per_scene: train panoramas rendered per train scene (12 views each).
        val_panoramas_per_scene: held-out panoramas per val_unseen scene (0: no held-out measures).
        val_scenes: val_unseen scenes rendered (None: all).
        epochs: passes over the train views.
        batch_size: views per step.
        lr, weight_decay: AdamW's (the rate follows a cosine over ``epochs``).
        resolution: the render's side (the navigator's panoramas).
        workers: processes rendering the views.
        threads: torch CPU threads of the training.
        seed: the poses, the initialisation and the shuffling.
    """

    panoramas_per_scene: int = 40
    val_panoramas_per_scene: int = 12
    val_scenes: int | None = None
    epochs: int = 6
    batch_size: int = 64
    lr: float = 2e-3
    weight_decay: float = 1e-4
    resolution: int = 128
    workers: int = 2
    threads: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require_seed(owner, self.seed)
        for name in ("panoramas_per_scene", "epochs", "batch_size", "workers", "threads"):
            require(getattr(self, name) >= 1, owner, name, getattr(self, name), ">= 1")
        require(
            self.val_panoramas_per_scene >= 0, owner, "val_panoramas_per_scene", self.val_panoramas_per_scene, ">= 0"
        )
        require(self.val_scenes is None or self.val_scenes >= 1, owner, "val_scenes", self.val_scenes, ">= 1 or None")
        require(self.lr > 0, owner, "lr", self.lr, "> 0")
        require(self.weight_decay >= 0, owner, "weight_decay", self.weight_decay, ">= 0")

    def samples(self, image_size: int, val: bool = False) -> ViewSampleConfig:
        """How the train (or held-out) views are rendered for an encoder of input side ``image_size``."""
        count = self.val_panoramas_per_scene if val else self.panoramas_per_scene
        return ViewSampleConfig(count, self.resolution, min(image_size, self.resolution), self.seed + int(val))


def concept_measures(probabilities: np.ndarray, labels: np.ndarray, rooms: np.ndarray) -> dict[str, float]:
    """Held-out measures of concept probabilities (N, C) against multi-hot labels (N, C) and dominant
    rooms (N,) (-1: none): per label group its micro precision, recall and F1 at 0.5 and its per-entry
    accuracy, and ``room_top1``, how often the most probable room type is the view's dominant one."""
    predicted = probabilities >= 0.5
    truth = labels.astype(bool)
    out: dict[str, float] = {}
    for group, part in GROUP_SLICES.items():
        p, t = predicted[:, part], truth[:, part]
        hits = float((p & t).sum())
        precision = hits / max(1.0, float(p.sum()))
        recall = hits / max(1.0, float(t.sum()))
        out[f"{group}_precision"] = precision
        out[f"{group}_recall"] = recall
        out[f"{group}_f1"] = 2 * precision * recall / max(1e-12, precision + recall)
        out[f"{group}_accuracy"] = float((p == t).mean())
    known = rooms >= 0
    room_scores = probabilities[:, GROUP_SLICES["room"]]
    out["room_top1"] = float((room_scores[known].argmax(axis=1) == rooms[known]).mean()) if known.any() else 0.0
    return out


def _batches(
    views: dict[str, np.ndarray], order: np.ndarray, size: int
) -> Iterator[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """(rgb (B, s, s, 3) uint8, depth (B, s, s) m, labels (B, C)) of the views ``order`` names, ``size`` at a time."""
    for start in range(0, len(order), size):
        index = np.sort(order[start : start + size])
        yield (
            torch.from_numpy(views["rgb"][index]),
            torch.from_numpy(views["depth"][index].astype(np.float32)),
            torch.from_numpy(views["labels"][index].astype(np.float32)),
        )


def concept_logits(model: torch.nn.Module, views: dict[str, np.ndarray], batch_size: int = 256) -> torch.Tensor:
    """(N, C) concept logits of stored views."""
    model.eval()
    out = [torch.zeros((0, views["labels"].shape[1]))]
    with torch.no_grad():
        for rgb, depth, _ in _batches(views, np.arange(len(views["labels"])), batch_size):
            out.append(model(rgb, depth))
    return torch.cat(out)


def held_out_measures(model: torch.nn.Module, views: dict[str, np.ndarray]) -> dict[str, float]:
    """The held-out loss and :func:`concept_measures` of ``model`` on stored views."""
    logits = concept_logits(model, views)
    loss = float(concept_loss(logits, torch.from_numpy(views["labels"].astype(np.float32))))
    return {"loss": loss} | concept_measures(torch.sigmoid(logits).numpy(), views["labels"], views["rooms"])


def _cosine(step: int, total: int) -> float:
    return 0.5 * (1.0 + math.cos(math.pi * min(step, total) / max(1, total)))


def train_view_encoder(
    data: str | Path,
    out: str | Path,
    model_config: ViewEncoderConfig | None = None,
    train_config: EncoderTrainConfig | None = None,
    resume: bool = False,
    progress: Callable[[str, int, int, dict[str, float]], None] | None = None,
) -> dict[str, Any]:
    """Render the labelled views, train the view encoder, measure it on val_unseen; returns the last
    ``log.csv`` row.

    Raises:
        TrajwpError: ``out`` holds a run and ``resume`` is not set; a setting of a resumed run differs.
        RunFolderError: ``out`` is in use, or holds a run on another dataset.
    """
    out, cfg = Path(out), train_config or EncoderTrainConfig()
    torch.manual_seed(cfg.seed)  # the initialisation (a resumed run takes its saved weights)
    model = build_model("view_encoder", model_config or ViewEncoderConfig())  # a bad folder: refused before the claim
    identity = {"train_split_sha256": file_digest(Path(data) / "train" / "train.json.gz")}
    with training_run(out, "train encoder", identity, {"data": str(Path(data).resolve())}):
        return _train(str(data), out, model, cfg, resume, progress)


def _train(
    data: str,
    out: Path,
    model: ViewEncoder,
    cfg: EncoderTrainConfig,
    resume: bool,
    progress: Callable[[str, int, int, dict[str, float]], None] | None,
) -> dict[str, Any]:
    model_cfg = model.config
    if (out / CONFIG_FILE).exists() and not resume:
        raise TrajwpError(f"{out}: already holds a run (use --resume to continue it, or a new --out)")
    state_file = out / TRAINER_STATE
    if resume and (out / CONFIG_FILE).is_file():
        saved = read_checkpoint_config(out)
        wanted = {"model": config_to_json(model_cfg), "train": asdict(cfg)}
        saved_sections = {"model": saved["config"], "train": saved.get("train")}
        resume_changes(out, saved_sections, wanted, ("train.workers", "train.threads"))
    torch.set_num_threads(cfg.threads)
    report = (lambda stage, i, n, row: progress(stage, i, n, row)) if progress else (lambda *a: None)
    train_files = build_view_samples(
        data, "train", out / "views" / "train", cfg.samples(model_cfg.image_size), cfg.workers,
        progress=lambda i, n: report("render train views", i, n, {}),
    )  # fmt: skip
    val_views = None
    if cfg.val_panoramas_per_scene:
        val_files = build_view_samples(
            data, "val_unseen", out / "views" / "val_unseen", cfg.samples(model_cfg.image_size, val=True),
            cfg.workers, cfg.val_scenes, progress=lambda i, n: report("render val_unseen views", i, n, {}),
        )  # fmt: skip
        val_views = load_view_samples(val_files)
    views = load_view_samples(train_files)
    params = [p for p in model.parameters() if p.requires_grad]
    optimiser = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(views["labels"]) / cfg.batch_size)
    total = steps_per_epoch * cfg.epochs
    schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda step: _cosine(step, total))
    epochs_done = 0
    if resume and state_file.is_file():
        saved_state = read_torch_file(state_file, "trainer state")
        with restoring_state(state_file):
            missing, unexpected = model.load_state_dict(saved_state["model"], strict=False)
            frozen = tuple(model.frozen_prefixes)
            if unexpected or any(not (frozen and key.startswith(frozen)) for key in missing):
                raise TrajwpError(f"{state_file}: another model's trainer state ({(unexpected or missing)[0]!r})")
            optimiser.load_state_dict(saved_state["optimiser"])
            check_optimiser_state(optimiser)
            schedule.load_state_dict(saved_state["schedule"])
            torch.set_rng_state(saved_state["rng"])
            epochs_done = int(saved_state["epochs"])
        logger.info("%s: resuming after %d epochs", out, epochs_done)
    trim_log(out / LOG_FILE, lambda row: int(row.get("epoch") or 0) <= epochs_done, ("epoch",))
    extra = {"train": asdict(cfg), "concept_groups": {k: list(v) for k, v in LABEL_GROUPS.items()}}
    logged = list(csv.DictReader((out / LOG_FILE).open())) if (out / LOG_FILE).is_file() else []
    row: dict[str, Any] = dict(logged[-1]) if logged else {}  # a finished run's last row
    while epochs_done < cfg.epochs:
        model.train()
        order = np.random.default_rng([cfg.seed, epochs_done]).permutation(len(views["labels"]))
        loss_sum, seen = 0.0, 0
        for step, (rgb, depth, labels) in enumerate(_batches(views, order, cfg.batch_size), start=1):
            loss = concept_loss(model(rgb, depth), labels)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            schedule.step()
            loss_sum, seen = loss_sum + float(loss.detach()) * len(labels), seen + len(labels)
            report(f"epoch {epochs_done + 1}", step, steps_per_epoch, {"loss": loss_sum / seen})
        epochs_done += 1
        row = {"epoch": epochs_done, "views": len(views["labels"]), "train_loss": loss_sum / max(1, seen)}
        measures = held_out_measures(model, val_views) if val_views is not None else {}
        row |= {f"val_{k}": v for k, v in measures.items() if k == "loss" or k.endswith("_f1") or k == "room_top1"}
        save_checkpoint(out, "view_encoder", model, extra)
        append_log_row(out / LOG_FILE, row)
        save_torch_atomic(
            {
                "model": trained_state(model),
                "optimiser": optimiser.state_dict(),
                "schedule": schedule.state_dict(),
                "rng": torch.get_rng_state(),
                "epochs": epochs_done,
            },
            state_file,
        )
        if measures:
            payload = {"split": "val_unseen", "views": len(val_views["labels"]), "epoch": epochs_done} | measures
            write_bytes_atomic(out / ACCURACY_FILE, json.dumps(payload, indent=1).encode())
        logger.info("view encoder epoch %d: %s", epochs_done, json.dumps(row))
    return row
