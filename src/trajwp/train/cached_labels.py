"""The teacher's labels as a navigator run reads its decision caches.

Each cached decision is ``(state, instruction, tokens)`` with ``state["target"]`` the teacher's slot
and, in caches recorded since the teacher kept them, ``state["goal_distance"]`` (N,): each slot's
geodesic distance to the goal in metres (STOP's slot: the agent's own). The train settings that read
those distances (``soft_targets``, ``distance_loss``, ``stop_radius``) are checked here, and
``stop_radius`` rewrites the labels it widens.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.errors import TrajwpError
from trajwp.nav.nav_state import STOP_SLOT

logger = logging.getLogger(__name__)

CachedDecision = tuple[dict[str, Any], str, np.ndarray]


def require_goal_distances(folder: Path, items: list[CachedDecision]) -> None:
    """Refuse ``soft_targets``, ``distance_loss`` or ``stop_radius`` on a cache recorded before the
    teacher kept each slot's goal distance, naming the first such file."""
    for state, _, _ in items:
        if "goal_distance" not in state:
            file = folder / f"{state['episode_id']}.pt"
            raise TrajwpError(
                f"{file}: train.soft_targets, train.distance_loss and train.stop_radius need each decision's "
                "'goal_distance', which this cache was recorded without; delete the folder to record it again"
            )


def relabel_stops(items: list[CachedDecision], radius: float) -> int:
    """Label STOP every decision of ``items`` whose own goal distance (``goal_distance[STOP_SLOT]``,
    geodesic metres) is at most ``radius``, in place; returns how many labels changed."""
    changed = 0
    for state, _, _ in items:
        if state["target"] != STOP_SLOT and state["goal_distance"][STOP_SLOT] <= radius:
            state["target"] = STOP_SLOT
            changed += 1
    return changed


def prepare_labels(folder: Path, items: list[CachedDecision], reads_distances: bool, stop_radius: float | None) -> None:
    """Check the decisions just read from ``folder`` for the goal distances the run's settings read
    (``reads_distances``, or any ``stop_radius``), and relabel their STOPs within ``stop_radius``
    metres (None: the teacher's labels kept)."""
    if reads_distances or stop_radius is not None:
        require_goal_distances(folder, items)
    if stop_radius is not None:
        changed = relabel_stops(items, stop_radius)
        logger.info("%s: %d decisions relabelled STOP (within %.2f m)", folder, changed, stop_radius)
