"""One epoch of the navigator's training over cached decisions (:func:`train_epoch`): the shuffle, the
global batches and each process's slice, environmental dropout, the loss
(:func:`trajwp.models.ten.navigation_loss`; with ``instruction_contrast`` the contrast of each
decision under its own instruction against another episode's; with ``masked_word_loss`` the hidden
words' prediction) and the optimiser's step. The stages and
the caches are :mod:`trajwp.train.navigator_training`'s."""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import torch

from trajwp.errors import TrajwpError
from trajwp.models.ten import instruction_contrast_loss, masked_word_loss, navigation_loss, progress_loss
from trajwp.nav.nav_state import LOSS_WEIGHT, collate_states
from trajwp.nav.navigator import NavigatorActingConfig
from trajwp.train.augmentation import (
    CachedDecision,
    concept_words,
    drop_feature_channels,
    mask_words,
    mismatched_instructions,
)
from trajwp.train.distributed import DistributedContext


class EpochSettings(Protocol):
    """What an epoch reads of :class:`trajwp.train.navigator_train_config.NavigatorTrainConfig`."""

    batch_size: int
    feature_dropout: float
    soft_targets: float
    distance_loss: float
    instruction_contrast: float
    progress_loss: float
    masked_word_loss: float
    masked_word_rate: float
    masked_word_kind: str
    device: str


def warmup_factor(step: int, warmup: int = 50) -> float:
    """A linear warm-up, then constant (the DAgger rounds go on at the same rate, as ETPNav's)."""
    return min(1.0, (step + 1) / warmup)


def batch_to_device(batch: dict[str, Any], device: str | torch.device) -> dict[str, Any]:
    """``batch`` with its tensors on ``device`` (the texts and other values as they are)."""
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def _collated(
    items: list[CachedDecision],
    cfg: EpochSettings,
    dropout: torch.Generator,
    sentence_end: int,
    whole_words: torch.Tensor | None,
) -> tuple[dict[str, Any], torch.Tensor | None]:
    """The decisions as a batch on the device, with environmental dropout and, with
    ``masked_word_loss``, their words hidden (then also the hidden words' ids (B, L), -1 elsewhere;
    only the words of ``whole_words``, each with its every mention, where it is given)."""
    batch = collate_states([s for s, _, _ in items], [t for _, t, _ in items], [k for _, _, k in items])
    hidden = None
    if cfg.masked_word_loss > 0:
        rate = cfg.masked_word_rate
        tokens, hidden = mask_words(batch["tokens"], rate, dropout, (sentence_end,), whole_words)
        batch, hidden = batch | {"tokens": tokens}, hidden.to(cfg.device)
    return batch_to_device(drop_feature_channels(batch, cfg.feature_dropout, dropout), cfg.device), hidden


def train_epoch(
    model: torch.nn.Module,
    optimiser: torch.optim.Optimizer,
    schedule,
    pool: list[CachedDecision],
    cfg: EpochSettings,
    epoch_seed: int,
    ctx: DistributedContext | None = None,
    progress: Callable[[int, int, dict[str, float]], None] | None = None,
    acting: NavigatorActingConfig | None = None,
    words: list[str] | None = None,
) -> dict[str, float]:
    """One epoch over ``pool`` in global batches of ``batch_size`` (each process takes its slice), with
    ``cfg.feature_dropout``; returns the mean loss and accuracy (of this process's slices), with
    ``cfg.progress_loss`` > 0 the sentence-progress term and its accuracy (``progress``,
    ``progress_accuracy``: :func:`trajwp.models.ten.progress_loss`, the decisions' ``progress_target``), with
    ``cfg.masked_word_loss`` > 0 the masked words' term and accuracy (``masked_words``,
    ``masked_word_accuracy``: :func:`trajwp.models.ten.masked_word_loss`), and with
    ``cfg.instruction_contrast`` > 0 the contrast term as ``contrast`` (each slice's decisions read
    under the next one's instruction, :func:`trajwp.train.augmentation.mismatched_instructions`, whose
    node features ``acting`` says how to recompute; required then), the slice and its mismatched copy
    in one forward pass of twice the batch. ``words``: the navigator's vocabulary, which
    ``masked_word_kind`` "concepts" reads the concept words from.

    Raises:
        TrajwpError: ``instruction_contrast`` without ``acting``, ``masked_word_kind`` "concepts"
            without ``words``.
    """
    contrast = cfg.instruction_contrast
    if contrast > 0 and acting is None:
        raise TrajwpError("train_epoch: instruction_contrast needs the agent's acting settings (acting)")
    whole_words = None
    if cfg.masked_word_loss > 0 and cfg.masked_word_kind == "concepts":
        if words is None:
            raise TrajwpError("train_epoch: masked_word_kind 'concepts' needs the navigator's vocabulary (words)")
        whole_words = concept_words(words)
    ctx = ctx or DistributedContext()
    order = list(range(len(pool)))
    random.Random(epoch_seed).shuffle(order)
    dropout = torch.Generator().manual_seed(epoch_seed)  # the epoch's own: a resumed run draws the same
    model.train()
    sums, seen = {"loss": 0.0, "accuracy": 0.0} | ({"contrast": 0.0} if contrast > 0 else {}), 0
    if cfg.progress_loss > 0:
        sums |= {"progress": 0.0, "progress_accuracy": 0.0}
    if cfg.masked_word_loss > 0:
        sums |= {"masked_words": 0.0, "masked_word_accuracy": 0.0}
    sentence_end = getattr(model, "module", model).config.text.sentence_end_token  # (DDP wraps the model)
    mentioned: dict[str, np.ndarray] = {}
    steps = math.ceil(len(order) / cfg.batch_size)
    for step in range(steps):
        chunk = order[step * cfg.batch_size : (step + 1) * cfg.batch_size]
        if len(chunk) < ctx.world:  # a tail too short to give every process a share: every process skips it
            continue
        mine = chunk[ctx.rank :: ctx.world]
        items = [pool[i] for i in mine]
        others, differs = mismatched_instructions(items, acting, mentioned) if contrast > 0 else ([], None)
        # one forward pass through the DDP wrapper, if any: the decisions, then (contrast) the same
        # decisions under the other instructions
        batch, hidden_words = _collated(items + others, cfg, dropout, sentence_end, whole_words)
        out = model(batch)
        mine_out = {k: v[: len(items)] for k, v in out.items()}
        target, goal_distance = batch["target"][: len(items)], batch.get("goal_distance")
        goal_distance = None if goal_distance is None else goal_distance[: len(items)]
        weight = batch.get(LOSS_WEIGHT)
        weight = None if weight is None else weight[: len(items)]
        losses = navigation_loss(mine_out, target, goal_distance, cfg.soft_targets, cfg.distance_loss, weight)
        if contrast > 0:
            contrasted = torch.from_numpy(differs).to(cfg.device)
            term = instruction_contrast_loss(mine_out["logits"], out["logits"][len(items) :], target, contrasted)
            losses["loss"] = losses["loss"] + contrast * term
            losses["contrast"] = term.detach()
        if cfg.progress_loss > 0:
            if "progress" not in out:
                raise TrajwpError("train.progress_loss needs a navigator with model.sentence_progress")
            targets = batch.get("progress_target", torch.zeros_like(out["progress"]))  # none known: a zero term
            term = progress_loss(mine_out["progress"], targets[: len(items)])
            losses["loss"] = losses["loss"] + cfg.progress_loss * term["loss"]
            losses["progress"], losses["progress_accuracy"] = term["loss"].detach(), term["accuracy"]
        if cfg.masked_word_loss > 0:
            if "masked_words" not in out:
                raise TrajwpError("train.masked_word_loss needs a navigator with model.masked_words")
            term = masked_word_loss(mine_out["masked_words"], hidden_words[: len(items)])
            losses["loss"] = losses["loss"] + cfg.masked_word_loss * term["loss"]
            losses["masked_words"], losses["masked_word_accuracy"] = term["loss"].detach(), term["accuracy"]
        optimiser.zero_grad(set_to_none=True)
        losses["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimiser.step()
        schedule.step()
        for key in sums:
            sums[key] += float(losses[key].detach()) * len(mine)
        seen += len(mine)
        if progress:
            progress(step + 1, steps, {k: v / seen for k, v in sums.items()})
    return {k: v / max(1, seen) for k, v in sums.items()}
