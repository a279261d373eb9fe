"""Instructions swapped between the episodes of a scene: the ablation that asks whether a navigator
reads the words at all. Every episode keeps its start, goal, reference path and ground truth and gets
the instruction (text and tokens) of an episode of another path in its scene, so an agent that ignores
the words scores as it did, and one that follows them is led astray."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from trajwp.sim.episodes import Episode


def swap_instructions(episodes: list[Episode], seed: int = 0) -> tuple[list[Episode], int]:
    """The episodes, in their order, each with the instruction of an episode of another path
    (``trajectory_id``) of its scene: the scene's paths, in an order drawn from ``seed``, each take the
    next one's instructions (its k-th episode the next path's k-th, cycling), so no path keeps its own.

    Returns:
        The swapped episodes and how many kept their own instruction (those of scenes with one path).
    """
    rng = np.random.default_rng(seed)
    paths_of: dict[str, dict[int, list[int]]] = {}  # scene -> path -> indices of its episodes
    for index, episode in enumerate(episodes):
        paths_of.setdefault(episode.scene_id, {}).setdefault(episode.trajectory_id, []).append(index)
    swapped, kept = list(episodes), 0
    for scene in sorted(paths_of):
        paths = [paths_of[scene][path] for path in sorted(paths_of[scene])]
        if len(paths) < 2:
            kept += sum(len(p) for p in paths)
            continue
        order = rng.permutation(len(paths))
        for k, taker in enumerate(order):
            donor = paths[order[(k + 1) % len(order)]]
            for j, index in enumerate(paths[taker]):
                source = episodes[donor[j % len(donor)]]
                swapped[index] = replace(
                    episodes[index],
                    instruction_text=source.instruction_text,
                    instruction_tokens=source.instruction_tokens,
                )
    return swapped, kept
