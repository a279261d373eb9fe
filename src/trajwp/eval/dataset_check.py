"""How well the embedded navigable space stands in for Habitat's on a dataset: ``trajwp dataset check``.

R2R-CE's episodes carry Habitat's own answers: ``info.geodesic_distance`` (the navmesh geodesic from
the start to the goal) and, in ``{split}_gt.json.gz``, the dense path of Habitat's shortest-path
follower. For every episode this computes the embedded geodesic between the same start and goal on
the scene (a layered space for a multi-storey scan) and reports the share within 2 % of Habitat's, the
same for the follower path's length, and the episodes that disagree most. On our own benchmark the
files were written by the embedded backend, so the agreement is exact there; on MP3D it measures the
stand-in.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.errors import NavigationError
from trajwp.geometry.polyline import polyline_length
from trajwp.sim.episodes import Episode, EpisodeError, read_split, resolve_scenes

logger = logging.getLogger(__name__)

TOLERANCE = 0.02  # relative


@dataclass
class EpisodeCheck:
    """One episode's embedded geodesic beside the file's figures (metres; None where unavailable)."""

    episode_id: int
    scene_id: str
    recorded: float | None
    embedded: float
    follower: float | None
    problem: str | None = None

    @property
    def error(self) -> float:
        """Relative difference of the embedded geodesic from the recorded one (inf where unreachable)."""
        if self.recorded is None or not self.recorded > 0:
            return math.nan
        return abs(self.embedded - self.recorded) / self.recorded

    def to_json(self) -> dict[str, Any]:
        return {
            "episode_id": self.episode_id,
            "scene_id": self.scene_id,
            "recorded": self.recorded,
            "embedded": None if not math.isfinite(self.embedded) else round(self.embedded, 4),
            "follower": self.follower,
            "relative_error": None if not math.isfinite(self.error) else round(self.error, 5),
            "problem": self.problem,
        }


def check_episodes(
    data_dir: str | Path,
    split: str,
    scenes_dir: str | Path | None = None,
    episodes: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Compare a split's recorded geodesics with the embedded ones (see the module docstring).

    Returns:
        ``episodes``, ``within`` (share within 2 % of ``info.geodesic_distance``), ``follower_within``
        (share of ``_gt`` path lengths within 2 % of the embedded geodesic), ``off_navigable``
        (episodes whose start or goal is on no surface), ``worst`` (the 10 largest errors) and ``rows``.

    Raises:
        EpisodeError: no such split, one of no episodes, or scenes the episodes name are missing.
    """
    from trajwp.sim.config import AgentConfig
    from trajwp.sim.navigable_space import build_pathfinder
    from trajwp.sim.scene_io import load_episode_scene

    data = Path(data_dir)
    split_file = data / split / f"{split}.json.gz"
    if not split_file.is_file():
        raise EpisodeError(f"unknown split {split!r}: no {split_file}")
    loaded = read_split(split_file)
    if not loaded.episodes:  # every share would be of nothing
        raise EpisodeError(f"{split_file}: split {split!r} has no episodes to check")
    chosen = loaded.episodes[:episodes] if episodes else loaded.episodes
    paths = resolve_scenes(chosen, Path(scenes_dir) if scenes_dir else data)
    by_scene: dict[str, list[Episode]] = {}
    for episode in chosen:
        by_scene.setdefault(episode.scene_id, []).append(episode)
    rows: list[EpisodeCheck] = []
    for scene_id, group in sorted(by_scene.items()):
        pathfinder = build_pathfinder(load_episode_scene(paths[group[0].episode_id]), AgentConfig())
        for episode in group:
            truth = loaded.ground_truth.get(episode.episode_id)
            follower = polyline_length(np.asarray(truth.locations)) if truth and len(truth.locations) > 1 else None
            try:
                embedded = float(pathfinder.geodesic_distance(episode.start_position, episode.goal_position))
                problem = None if math.isfinite(embedded) else "goal unreachable from the start"
            except NavigationError as exc:
                embedded, problem = math.inf, str(exc)
            rows.append(
                EpisodeCheck(episode.episode_id, scene_id, episode.geodesic_distance, embedded, follower, problem)
            )
            if progress:
                progress(len(rows), len(chosen))
    return summarise(rows)


def summarise(rows: list[EpisodeCheck]) -> dict[str, Any]:
    """The agreement figures of checked episodes (see :func:`check_episodes`)."""
    errors = np.array([r.error for r in rows], dtype=np.float64)
    scored = np.isfinite(errors) | np.array([r.problem is not None for r in rows], dtype=bool)
    within = float(np.mean((errors <= TOLERANCE)[scored])) if scored.any() else math.nan
    follower = [
        abs(r.follower - r.embedded) / r.embedded <= TOLERANCE
        for r in rows
        if r.follower is not None and math.isfinite(r.embedded) and r.embedded > 0
    ]
    ranked = sorted(rows, key=lambda r: -(r.error if math.isfinite(r.error) else math.inf))
    return {
        "episodes": len(rows),
        "within": within,
        "follower_within": float(np.mean(follower)) if follower else None,
        "off_navigable": sum(r.problem is not None for r in rows),
        "worst": [r.to_json() for r in ranked[:10]],
        "rows": [r.to_json() for r in rows],
    }
