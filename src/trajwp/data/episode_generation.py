"""R2R-style episodes on a scene: paths on the connectivity graph, oracle ground truth, instructions.

A path joins a start and a goal node by a shortest path of 4-8 nodes over the graph's walkable edges
(those whose straight segment the agent walks: a line-of-sight edge over a low wall is not a step of a
reference path), with a geodesic distance of 5-20 m (R2R's least is 5 m) drawn after R2R-CE's
val_unseen quantiles (5.75 / 8.43 / 12.8 m at 10 / 50 / 90 %: the goal nearest a drawn distance, a
straighter route breaking near-ties); it gets a random start heading, the node positions as its
``reference_path``, one goal of radius 3.0 and up to three instructions (one episode each, sharing the trajectory id,
as R2R-CE has). Its ground truth is the shortest-path follower's run from the start to the goal:
the start and the position after every forward step, and every action ending in STOP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trajwp.data.connectivity import ConnectivityGraph
from trajwp.data.instructions.generator import InstructionGenerator
from trajwp.errors import require, require_finite_fields
from trajwp.geometry import quaternion_from_heading
from trajwp.sim.agent import Action, Agent
from trajwp.sim.episodes import Episode, Goal, GroundTruth
from trajwp.sim.oracle import ShortestPathFollower
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.scene import Scene


@dataclass(frozen=True)
class EpisodeConfig:
    """Settings of R2R-style episodes (metres).

    Attributes:
        min_nodes, max_nodes: nodes on the reference path (R2R: 4-7; 8 here, as the walkable edges are
            shorter than R2R's).
        min_distance, max_distance: geodesic start-goal distance.
        geodesic_quantiles: (probability, metres) points of the distribution a path's geodesic distance
            is drawn from (piecewise linear; R2R-CE v1-3 val_unseen's).
        goal_radius: the success radius written in the goals (3.0).
        instruction_weights: chances of 1, 2 or 3 instructions per path.
    """

    min_nodes: int = 4
    max_nodes: int = 8
    min_distance: float = 5.0
    max_distance: float = 20.0
    geodesic_quantiles: tuple[tuple[float, float], ...] = (
        (0.0, 5.0),
        (0.1, 5.75),
        (0.5, 8.43),
        (0.9, 12.8),
        (1.0, 20.0),
    )
    goal_radius: float = 3.0
    instruction_weights: tuple[float, float, float] = (0.05, 0.15, 0.8)

    def __post_init__(self) -> None:
        require_finite_fields(self)
        name = type(self).__name__
        require(
            2 <= self.min_nodes <= self.max_nodes,
            name,
            "max_nodes",
            self.max_nodes,
            f">= min_nodes ({self.min_nodes}) >= 2",
        )
        require(
            0 <= self.min_distance < self.max_distance,
            name,
            "max_distance",
            self.max_distance,
            f"> min_distance ({self.min_distance}) >= 0",
        )
        require(self.goal_radius > 0, name, "goal_radius", self.goal_radius, "> 0 metres")


def oracle_ground_truth(agent: Agent, start: np.ndarray, heading: float, goal: np.ndarray) -> GroundTruth | None:
    """The follower's run from ``start`` to ``goal``; None if it does not get there."""
    agent.reset(start, heading)
    follower = ShortestPathFollower(agent.pathfinder, goal, agent.config)
    locations = [tuple(float(v) for v in agent.state.position)]
    actions = []
    while not agent.done:
        action = follower.next_action(agent.get_state())
        agent.step(action)
        actions.append(int(action))
        if action == Action.MOVE_FORWARD:
            locations.append(tuple(float(v) for v in agent.state.position))
    if (
        not agent.called_stop
        or agent.pathfinder.geodesic_distance(agent.state.position, goal) >= follower.stop_distance
    ):
        return None
    return GroundTruth(tuple(locations), tuple(actions), sum(a == Action.MOVE_FORWARD for a in actions))  # type: ignore[arg-type]


@dataclass(frozen=True)
class GeneratedPath:
    """A path with its episodes (ids local to the scene, from 0) and their shared ground truth."""

    episodes: list[Episode]
    ground_truth: GroundTruth
    alignments: tuple[tuple[int, ...] | None, ...] = ()  # per episode, its sentences' path segments


def generate_paths(
    scene: Scene,
    pathfinder: PathFinder,
    graph: ConnectivityGraph,
    scene_id: str,
    count: int,
    rng: np.random.Generator,
    config: EpisodeConfig | None = None,
    exclude: set[tuple[int, int]] | None = None,
) -> list[GeneratedPath]:
    """Paths on ``scene`` until ``count`` episodes exist (or the graph has no more to give).

    Args:
        exclude: (start node, goal node) pairs not to use (another split's), updated with the new ones.
    """
    import networkx as nx

    cfg = config or EpisodeConfig()
    used = exclude if exclude is not None else set()
    g = graph.walkable_subgraph(pathfinder)
    agent = Agent(pathfinder)
    writer = InstructionGenerator(scene)
    paths: list[GeneratedPath] = []
    episodes = 0
    nodes = list(g.nodes)
    for _ in range(20 * count + 50):
        if episodes >= count or not nodes:
            break
        start = int(nodes[int(rng.integers(len(nodes)))])
        routes = nx.single_source_dijkstra_path(g, start, weight="weight")
        start_pos = graph.positions[start]
        candidates = []
        for goal, route in routes.items():
            if not cfg.min_nodes <= len(route) <= cfg.max_nodes or (start, goal) in used:
                continue
            distance = pathfinder.geodesic_distance(graph.positions[goal], start_pos)  # one field, from the start
            if cfg.min_distance <= distance <= cfg.max_distance:
                candidates.append((int(goal), route, distance))
        if not candidates:
            continue
        probability, metres = np.asarray(cfg.geodesic_quantiles).T
        wanted = float(np.interp(rng.random(), probability, metres))
        # the goal nearest the drawn distance; of near ties, the route with the least detour
        score = [
            abs(d - wanted) + 0.1 * (float(np.linalg.norm(np.diff(graph.positions[r], axis=0), axis=1).sum()) - d)
            for _, r, d in candidates
        ]
        goal, route, distance = candidates[int(np.argmin(score))]
        heading = float(rng.uniform(-math.pi, math.pi))
        goal_pos = graph.positions[goal]
        truth = oracle_ground_truth(agent, start_pos, heading, goal_pos)
        if truth is None:
            continue
        used.add((start, goal))
        reference = tuple(tuple(float(v) for v in graph.positions[n]) for n in route)
        n_instructions = 1 + int(rng.choice(3, p=np.asarray(cfg.instruction_weights) / sum(cfg.instruction_weights)))
        # info.geodesic_distance is measured towards the goal, as the metrics measure it.
        geodesic = float(pathfinder.geodesic_distance(start_pos, goal_pos))
        described = [
            writer.describe_aligned(graph.positions[route], heading, rng)
            for _ in range(min(n_instructions, count - episodes))
        ]
        path_episodes = [
            Episode(
                episode_id=episodes + k,
                trajectory_id=len(paths),
                scene_id=scene_id,
                start_position=tuple(float(v) for v in start_pos),  # type: ignore[arg-type]
                start_rotation=tuple(quaternion_from_heading(heading)),  # type: ignore[arg-type]
                instruction_text=text,
                goals=(Goal(tuple(float(v) for v in goal_pos), cfg.goal_radius),),  # type: ignore[arg-type]
                reference_path=reference,  # type: ignore[arg-type]
                geodesic_distance=geodesic,
            )
            for k, (text, _, _) in enumerate(described)
        ]
        episodes += len(path_episodes)
        paths.append(GeneratedPath(path_episodes, truth, tuple(segments for _, _, segments in described)))
    return paths
