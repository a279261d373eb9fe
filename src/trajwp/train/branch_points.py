"""The branch points of the teacher's decisions, weighted up: Just Train Twice (Liu et al., ICML 2021).

The navigators fit most of their labels from the graph's shape: the teacher's slot is mostly the forward
continuation, which the geometry alone picks about half of the time, and the words are then needed only
at the branch points, which weigh little in the loss. JTT's answer to such a shortcut: train a model
that can only take it, and weigh up the examples it gets wrong. Here that model is a TEN that reads
neither words nor views (:func:`geometry_only`: every word UNK; the node, trajectory and map features
zero; the topological branch alone), trained on the stage's decisions for a few epochs
(:func:`geometry_errors`). The decisions it then gets wrong are those where the positions, kinds and
trajectories of the candidates do not tell the teacher's choice; :func:`weigh_decisions` gives them a
``loss_weight`` that :func:`trajwp.models.ten.navigation_loss` reads.
"""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import TrajwpError
from trajwp.models.factory import build_model
from trajwp.models.navigator_config import TENConfig
from trajwp.nav.nav_state import LOSS_WEIGHT, collate_states
from trajwp.train.augmentation import UNKNOWN_WORD, CachedDecision
from trajwp.train.navigator_epoch import EpochSettings, batch_to_device, train_epoch, warmup_factor
from trajwp.train.navigator_train_config import NavigatorTrainConfig

logger = logging.getLogger(__name__)

BRANCH_POINTS_FILE = "branch_points.json"  # in the run folder: the errors found, for a resume
VISUAL_FIELDS = ("node_features", "traj_features", "bev_features")  # what a state holds of the views


def geometry_only(item: CachedDecision) -> CachedDecision:
    """The decision with every word UNK (the instruction's length kept) and its views' features zero:
    the candidates' positions, kinds, graph distances, steps and trajectory points are what is left."""
    state, text, tokens = item
    tokens = np.where(np.asarray(tokens) > 0, UNKNOWN_WORD, 0)
    return state | {k: np.zeros_like(state[k]) for k in VISUAL_FIELDS}, text, tokens


def geometry_navigator(
    pool: list[CachedDecision], config: TENConfig, cfg: EpochSettings, epochs: int, seed: int, lr: float
) -> torch.nn.Module:
    """A navigator of ``config`` with the topological branch alone, trained ``epochs`` epochs on
    :func:`geometry_only` of ``pool`` at ``lr`` (AdamW, the training's warm-up, ``cfg``'s batch size and
    device; no extra term, no dropout), in eval mode.

    The global torch random state is left as it was (the run's own training draws the same with and
    without this pass); ``seed`` seeds the model and the shuffles.
    """
    items = [geometry_only(item) for item in pool]
    plain = NavigatorTrainConfig(batch_size=cfg.batch_size, device=cfg.device)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = build_model("ten", replace(config, metric_branch=False))
        optimiser = torch.optim.AdamW(model.parameters(), lr=lr)
        schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, warmup_factor)
        for epoch in range(epochs):
            losses = train_epoch(model, optimiser, schedule, items, plain, seed + epoch)
            logger.info("geometry-only navigator, epoch %d: %s", epoch + 1, losses)
    return model.eval()


def wrong_decisions(model: torch.nn.Module, items: list[CachedDecision], size: int = 64) -> np.ndarray:
    """(len(items),) bool: where ``model``, reading :func:`geometry_only` of each decision, does not
    choose the teacher's slot."""
    device = next(model.parameters()).device
    wrong = [np.zeros(0, bool)]
    with torch.no_grad():
        for start in range(0, len(items), size):
            chunk = [geometry_only(item) for item in items[start : start + size]]
            batch = collate_states([s for s, _, _ in chunk], [t for _, t, _ in chunk], [k for _, _, k in chunk])
            batch = batch_to_device(batch, device)
            wrong.append((model(batch)["logits"].argmax(dim=1) != batch["target"]).cpu().numpy())
    return np.concatenate(wrong)


def geometry_errors(
    pool: list[CachedDecision], config: TENConfig, cfg: EpochSettings, epochs: int, seed: int, lr: float
) -> np.ndarray:
    """Which decisions of ``pool`` the :func:`geometry_navigator` trained on them gets wrong afterwards:
    (len(pool),) bool (JTT's error set)."""
    return wrong_decisions(geometry_navigator(pool, config, cfg, epochs, seed, lr), pool)


def weigh_decisions(pool: list[CachedDecision], wrong: np.ndarray, weight: float) -> None:
    """Give each state of ``pool`` whose decision is ``wrong`` the loss weight ``weight`` and every other
    one 1, in place (the states are the run's own, loaded from its cache)."""
    for (state, _, _), hard in zip(pool, wrong, strict=True):
        state[LOSS_WEIGHT] = weight if hard else 1.0


def read_or_find_branch_points(
    record: Path, pool: list[CachedDecision], config: TENConfig, cfg: NavigatorTrainConfig
) -> np.ndarray:
    """The geometry-only navigator's errors on ``pool`` (:func:`geometry_errors` with ``cfg``'s
    ``branch_epochs``, seed and learning rate), read from ``record`` (JSON: the pool's size and the
    indices of the wrong decisions) where an earlier start of the run wrote them, else found and written
    there atomically: a resumed run weighs the same decisions without training the pass again.

    Raises:
        TrajwpError: ``record`` holds another pool's size (the cache changed under the run).
    """
    if record.exists():
        saved = json.loads(record.read_text())
        if saved["decisions"] != len(pool):
            raise TrajwpError(
                f"{record}: branch points of {saved['decisions']} decisions, the stage has {len(pool)}; "
                "delete the file to find them again"
            )
        wrong = np.zeros(len(pool), bool)
        wrong[saved["wrong"]] = True
        return wrong
    wrong = geometry_errors(pool, config, cfg, cfg.branch_epochs, cfg.seed, cfg.lr)
    text = json.dumps({"decisions": len(pool), "wrong": np.flatnonzero(wrong).tolist()})
    write_bytes_atomic(record, text.encode())
    return wrong
