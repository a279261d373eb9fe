"""The teacher's labels as a navigator run reads its decision caches.

Each cached decision is ``(state, instruction, tokens)`` with ``state["target"]`` the teacher's slot
and, in caches recorded since the teacher kept them, ``state["goal_distance"]`` (N,): each slot's
geodesic distance to the goal in metres (STOP's slot: the agent's own). The train settings that read
those distances (``soft_targets``, ``distance_loss``, ``stop_radius``) are checked here, and
``stop_radius`` rewrites the labels it widens. ``progress_loss`` labels each decision, under the
instruction it is read with, with the sentence it carries out (:func:`with_progress_targets`, from the
dataset's sentence alignment: :mod:`trajwp.data.instruction_alignment`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.data.instruction_alignment import alignment_path, path_segment, progress_target, read_alignment
from trajwp.data.instruction_paraphrases import paraphrase_alignments
from trajwp.errors import TrajwpError
from trajwp.nav.nav_state import STOP_SLOT
from trajwp.sim.episodes import Episode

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


Alignments = dict[tuple[int, str], tuple[int, ...]]  # (episode id, instruction) -> its sentences' path segments


def training_alignments(
    data: Path, episodes: list[Episode], paraphrases: dict[int, list[str]], seed: int
) -> Alignments:
    """The sentence alignment of every train instruction a run reads: each episode's own (the dataset's
    ``train/train_alignment.json.gz``) and its ``paraphrases`` (described again with ``seed``).

    Raises:
        TrajwpError: the dataset has no alignment file (generated before it was written: generate it
            again, the same seed gives the same episodes), or the paraphrases are not the seed's.
    """
    path = alignment_path(data, "train")
    if not path.is_file():
        raise TrajwpError(
            f"{path}: train.progress_loss needs the dataset's sentence alignment, which this dataset was generated "
            "without; run `trajwp dataset generate` again with its seed (the same episodes, and the alignment)"
        )
    own = read_alignment(path)
    out = {(e.episode_id, e.instruction_text): own[e.episode_id] for e in episodes if e.episode_id in own}
    return out | (paraphrase_alignments(data, "train", paraphrases, seed) if paraphrases else {})


def episode_routes(episodes: list[Episode]) -> dict[int, tuple[np.ndarray, float]]:
    """Episode id -> (reference path (K, 3), geodesic start distance m): what
    :func:`with_progress_targets` places a decision on (episodes without a geodesic distance or a path
    of two points are left out)."""
    return {
        e.episode_id: (np.asarray(e.reference_path), e.geodesic_distance)
        for e in episodes
        if e.geodesic_distance and len(e.reference_path) >= 2
    }


def with_progress_targets(
    items: list[CachedDecision],
    alignments: Alignments,
    routes: dict[int, tuple[np.ndarray, float]],
    sentence_end: int,
    focus: bool = False,
) -> list[CachedDecision]:
    """``items`` with ``progress_target`` (S,) in each state whose (episode, instruction) has an
    alignment of as many sentences as its tokens have ``sentence_end`` ids: the sentence its decision
    carries out, from where its own goal distance (``goal_distance[STOP_SLOT]``) puts it on the
    episode's reference path (``routes``: episode id -> (reference path (K, 3), geodesic start
    distance m)). With ``focus``, also as ``progress_focus`` (the navigator reads it instead of its own
    prediction: teacher forcing). New tuples; the states of ``items`` are not changed."""
    out = []
    for state, text, tokens in items:
        episode = int(state.get("episode_id", -1))
        segments = alignments.get((episode, text))
        if segments is not None and int((np.asarray(tokens) == sentence_end).sum()) != len(segments):
            segments = None  # the tokens' sentences are not the alignment's (a truncated instruction)
        if segments is None or episode not in routes or "goal_distance" not in state:
            out.append((state, text, tokens))
            continue
        path, geodesic = routes[episode]
        target = progress_target(segments, path_segment(path, geodesic, float(state["goal_distance"][STOP_SLOT])))
        labels = {"progress_target": target} | ({"progress_focus": target} if focus else {})
        out.append((state | labels, text, tokens))
    return out
