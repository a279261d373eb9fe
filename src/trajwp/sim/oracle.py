"""The shortest-path follower ("oracle"): turns and steps along :meth:`PathFinder.shortest_path`.

Like habitat-lab's ShortestPathFollower: face the next corner of the shortest path (within half a turn
angle), else turn towards it; STOP once the geodesic distance to the goal is below ``stop_distance``.
"""

from __future__ import annotations

import numpy as np

from trajwp.geometry import heading_towards
from trajwp.sim.agent import Action, AgentState, heading_error
from trajwp.sim.config import AgentConfig
from trajwp.sim.pathfinder import PathFinder


class ShortestPathFollower:
    """Next low-level action towards a goal.

    Args:
        pathfinder: the navigable space.
        goal: [x, y, z] goal position (navigable).
        agent: the agent's actions (turn angle, step).
        stop_distance: STOP when the geodesic distance to the goal is below this, metres.
    """

    def __init__(
        self,
        pathfinder: PathFinder,
        goal: np.ndarray | list[float],
        agent: AgentConfig | None = None,
        stop_distance: float = 0.25,
    ) -> None:
        self.pathfinder = pathfinder
        self.goal = np.asarray(goal, dtype=np.float64)
        self.agent = agent or AgentConfig()
        self.stop_distance = stop_distance

    def next_action(self, state: AgentState) -> Action:
        """The action to take from ``state``; STOP at the goal or when it cannot be reached."""
        if self.pathfinder.geodesic_distance(state.position, self.goal) < self.stop_distance:
            return Action.STOP
        path = self.pathfinder.shortest_path(state.position, self.goal)
        if len(path) < 2:
            return Action.STOP
        here = state.position[[0, 2]]
        target = next((p for p in path[1:] if np.linalg.norm(p[[0, 2]] - here) > 0.05), path[-1])
        delta = target[[0, 2]] - here
        error = heading_error(state.heading, heading_towards(delta[0], delta[1]))
        if abs(error) <= 0.5 * self.agent.turn_angle + 1e-6:
            return Action.MOVE_FORWARD
        return Action.TURN_LEFT if error > 0 else Action.TURN_RIGHT
