"""An episode on the top-down map: reference path, the agent's path, start, goal, success circle and
the instruction as the caption."""

from __future__ import annotations

import textwrap

import numpy as np

from trajwp.sim.episodes import Episode
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.scene import Scene
from trajwp.viz.topdown import draw_topdown


def draw_episode(
    scene: Scene, pathfinder: PathFinder, episode: Episode, agent_path: np.ndarray | None = None, label: str = "agent"
):
    """A matplotlib figure of ``episode``, with ``agent_path`` ((K, 3) world points) when given."""
    paths = {"reference path": np.asarray(episode.reference_path)}
    if agent_path is not None:
        paths[label] = np.asarray(agent_path)
    caption = "\n".join(textwrap.wrap(f"episode {episode.episode_id}: {episode.instruction_text}", 90))
    return draw_topdown(
        scene,
        pathfinder,
        paths=paths,
        start=np.asarray(episode.start_position),
        goal=episode.goal_position,
        goal_radius=episode.goals[0].radius,
        title=caption,
    )
