"""An episode on the top-down map: reference path, the agent's path, start, goal, success circle and
the instruction as the caption; for a navigator agent, every decision's candidates (end points on the
navigable space yellow, off it blue, their trajectories thin), the ghost nodes and the chosen
trajectory."""

from __future__ import annotations

import textwrap

import numpy as np

from trajwp.sim.episodes import Episode
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.scene import Scene
from trajwp.viz.topdown import draw_topdown


def draw_episode(
    scene: Scene,
    pathfinder: PathFinder,
    episode: Episode,
    agent_path: np.ndarray | None = None,
    label: str = "agent",
    decisions: list[dict] | None = None,
):
    """A matplotlib figure of ``episode``, with ``agent_path`` ((K, 3) world points) and a navigator's
    ``decisions`` (the ``decisions`` of an ``episodes.jsonl`` row: world [x, z] lists) when given."""
    paths = {"reference path": np.asarray(episode.reference_path)}
    if agent_path is not None:
        paths[label] = np.asarray(agent_path)
    caption = "\n".join(textwrap.wrap(f"episode {episode.episode_id}: {episode.instruction_text}", 90))
    figure = draw_topdown(
        scene,
        pathfinder,
        paths=paths,
        start=np.asarray(episode.start_position),
        goal=episode.goal_position,
        goal_radius=episode.goals[0].radius,
        title=caption,
    )
    if decisions:
        _draw_decisions(figure.axes[0], pathfinder, decisions)
    return figure


def _draw_decisions(ax, pathfinder: PathFinder, decisions: list[dict]) -> None:
    labelled: set[str] = set()

    def once(name: str) -> str | None:  # a legend entry for the first of each kind only
        if name in labelled:
            return None
        labelled.add(name)
        return name

    for decision in decisions:
        for candidate in decision["candidates"]:
            points = np.asarray(candidate).reshape(-1, 2)
            ax.plot(points[:, 0], points[:, 1], color="0.35", linewidth=0.6, alpha=0.7)
            reachable = bool(pathfinder.navigable_xz(points[-1:])[0])
            name = "candidate (reachable)" if reachable else "candidate (unreachable)"
            ax.scatter(*points[-1], s=14, color="gold" if reachable else "tab:blue", zorder=4, label=once(name))
        for ghost in decision["ghosts"]:
            ax.scatter(*ghost, s=30, facecolors="none", edgecolors="magenta", linewidths=0.8, label=once("ghost"))
        chosen = decision.get("trajectory")
        if chosen:
            points = np.asarray([decision["position"], *chosen])
            ax.plot(points[:, 0], points[:, 1], color="darkorange", linewidth=2.0, label=once("chosen trajectory"))
        ax.scatter(*decision["position"], s=18, marker="s", color="black", zorder=5, label=once("decision"))
    ax.legend(loc="upper right", fontsize=6)
