"""The episode runner: one navigation policy driving the agent through one episode in a simulator, the loop that evaluation
(:mod:`trajwp.eval.harness`) and the navigator's DAgger training (:mod:`trajwp.train.navigator_training`)
both call from above (as Diffusion Policy keeps its env runners apart from policy and workspace).

An episode's floats do not depend on where it runs: its torch work runs on :data:`EPISODE_THREADS` CPU
threads from its own random state (:func:`seeded_episode`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.errors import NavigationError
from trajwp.nav.actions import NavAction
from trajwp.nav.policies import NavPolicy
from trajwp.sim.config import CameraConfig
from trajwp.sim.episodes import Episode, EpisodeError, GroundTruth
from trajwp.sim.measures import run_metrics
from trajwp.sim.observation import observe_lazily
from trajwp.sim.protocol import Simulator

BACKENDS = ("embedded", "habitat")


def make_simulator(scene_path: Path, backend: str = "embedded", resolution: int = 128) -> Simulator:
    """The simulator of a scene: ``backend`` "embedded" or "habitat", panoramas of ``resolution`` pixels a
    side (what evaluation runs in, and the navigator's decision cache)."""
    camera = CameraConfig(resolution=resolution)
    if backend == "habitat":
        try:
            from trajwp.sim.habitat import HabitatSimulator
        except ImportError as exc:
            raise EpisodeError(f"--backend habitat: {exc}") from exc

        return HabitatSimulator(scene_path, camera=camera)
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.scene_io import load_episode_scene

    return EmbeddedSimulator(load_episode_scene(scene_path), camera=camera)


def policy_observation(sim: Simulator, episode: Episode) -> dict[str, Any]:
    """The observation dict a navigation policy acts on: the simulator's (:func:`trajwp.sim.observation.observe_lazily`,
    the panorama rendered when first read) plus the episode file's ``instruction_tokens`` (200,) int."""
    observation = observe_lazily(sim, episode.instruction_text)
    observation["instruction_tokens"] = np.asarray(episode.instruction_tokens, dtype=np.int64)
    return observation


class UnrunnableEpisode(EpisodeError):
    """One episode that cannot be run on this backend's navigable space (its start or goal is off it):
    that episode's error, which an evaluation skips (named in a warning and in ``summary.json``)."""


def run_episode(
    sim: Simulator, policy: NavPolicy, episode: Episode, truth: GroundTruth | None, inclusive: bool = False
) -> dict[str, Any]:
    """One episode: the policy acts until STOP or the step limit, each of its actions executed by its
    type (:meth:`~trajwp.nav.actions.DiscreteAction.execute`); returns the episode's result row, its
    ``actions`` each action's :meth:`~trajwp.nav.actions.DiscreteAction.to_json`.

    Raises:
        UnrunnableEpisode: the goal or the start is off the navigable space, or the simulator refuses
            the start (either backend's ``reset`` raises NavigationError).
    """
    pf = sim.pathfinder
    goal = episode.goal_position
    if not pf.is_navigable(goal):
        raise UnrunnableEpisode(
            f"episode {episode.episode_id}: goal {np.round(goal, 3).tolist()} is off the navigable space"
        )
    start = np.asarray(episode.start_position)
    if not pf.is_navigable(start):
        raise UnrunnableEpisode(
            f"episode {episode.episode_id}: start_position {np.round(start, 3).tolist()} is off the navigable space"
        )
    try:
        sim.reset(start, episode.start_heading)
    except NavigationError as exc:
        raise UnrunnableEpisode(f"episode {episode.episode_id}: {exc}") from exc
    policy.reset(episode, sim)
    actions: list[Any] = []
    collided: list[bool] = []
    moved: list[bool] = []
    last: NavAction | None = None
    while not sim.done:
        last = policy.act(policy_observation(sim, episode))
        flags = last.execute(sim)
        collided.extend(flags)
        moved.extend([last.is_move] * len(flags))
        record = last.to_json()
        if isinstance(record, dict) and any(flags):  # which points of a trajectory collided
            record["collided"] = [i for i, flag in enumerate(flags) if flag]
        actions.append(record)
    called_stop = last is not None and last.is_stop
    reference = truth.locations if truth else None
    metrics = run_metrics(sim, episode, called_stop, collided, reference, inclusive, moved)
    return {
        "episode_id": episode.episode_id,
        "scene_id": episode.scene_id,
        **metrics.to_json(),
        "called_stop": called_stop,
        "collisions": int(sum(collided)),
        "path": np.asarray(sim.path).round(4).tolist(),
        "actions": actions,
    } | ({"decisions": policy.decision_log} if hasattr(policy, "decision_log") else {})


EPISODE_THREADS = 1  # torch CPU threads of an episode's model work, wherever it runs


@contextmanager
def episode_threads(threads: int = EPISODE_THREADS) -> Iterator[None]:
    """Run the block's torch work on ``threads`` CPU threads, and restore the process's count after.

    Every episode of a torch agent runs under it, in the calling process as in a worker (evaluation, and
    the navigator's decision cache): the same count wherever an episode runs is what makes its floats the same.
    One thread, since a worker pool already spreads the episodes over the cores; it also makes the result
    independent of the machine's core count."""
    import torch

    before = torch.get_num_threads()
    if before != threads:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


@contextmanager
def seeded_episode(seed: int) -> Iterator[None]:
    """The block on :data:`EPISODE_THREADS` threads, drawing from torch's generator seeded with ``seed``;
    the process's own random state and thread count are as they were after it."""
    import torch

    with episode_threads(), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


__all__ = [
    "BACKENDS",
    "EPISODE_THREADS",
    "UnrunnableEpisode",
    "episode_threads",
    "make_simulator",
    "policy_observation",
    "run_episode",
    "seeded_episode",
]
