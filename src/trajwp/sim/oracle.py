"""The shortest-path follower ("oracle"): turns and steps along :meth:`PathFinder.shortest_path`.

Like habitat-lab's ShortestPathFollower: face the next corner of the shortest path (within half a turn
angle), else turn towards it; STOP once the geodesic distance to the goal is below ``stop_distance``.
Where the heading quantisation points the next step into a corner that blocks it, the follower turns
to the neighbouring heading whose step is free and takes it.
"""

from __future__ import annotations

import math

import numpy as np

from trajwp.geometry import heading_direction, heading_towards
from trajwp.sim.agent import Action, AgentState, heading_error
from trajwp.sim.config import AgentConfig
from trajwp.sim.pathfinder import MAX_Y_DELTA, PathFinder


class ShortestPathFollower:
    """Next low-level action towards a goal.

    The shortest path is planned once and followed; it is planned again when the agent has strayed
    more than ``replan_distance`` from it (a collision slid it aside, say).

    Args:
        pathfinder: the navigable space.
        goal: [x, y, z] goal position (navigable).
        agent: the agent's actions (turn angle, step).
        stop_distance: STOP when the geodesic distance to the goal is below this, metres.
        replan_distance: plan again when the agent is this far from the planned path, metres.
    """

    def __init__(
        self,
        pathfinder: PathFinder,
        goal: np.ndarray | list[float],
        agent: AgentConfig | None = None,
        stop_distance: float = 0.25,
        replan_distance: float = 0.15,
    ) -> None:
        self.pathfinder = pathfinder
        self.goal = np.asarray(goal, dtype=np.float64)
        self.agent = agent or AgentConfig()
        self.stop_distance = stop_distance
        self.replan_distance = replan_distance
        self._path = np.zeros((0, 2))
        self._heights = np.zeros(0)
        self._escape_heading: float | None = None

    def _progress(self, here: np.ndarray, height: float) -> tuple[float, int]:
        """Floor-plane distance from ``here`` to the planned path and the index of the nearest segment,
        of the segments at the agent's height (a path that passes under a landing it comes back to)."""
        a, b = self._path[:-1], self._path[1:]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", here - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
        distances = np.linalg.norm(a + t[:, None] * ab - here, axis=1)
        heights = self._heights[:-1] + t * np.diff(self._heights)
        elsewhere = np.abs(heights - height) > MAX_Y_DELTA
        if elsewhere.any() and not elsewhere.all():
            distances = np.where(elsewhere, np.inf, distances)
        k = int(np.argmin(distances))
        return float(distances[k]), k

    def next_action(self, state: AgentState) -> Action:
        """The action to take from ``state``; STOP at the goal or when it cannot be reached."""
        if self.pathfinder.geodesic_distance(state.position, self.goal) < self.stop_distance:
            return Action.STOP
        here = state.position[[0, 2]]
        height = float(state.position[1])
        off_path, segment = self._progress(here, height) if len(self._path) >= 2 else (np.inf, 0)
        if off_path > self.replan_distance:
            path = self.pathfinder.shortest_path(state.position, self.goal)
            self._path, self._heights = path[:, [0, 2]], path[:, 1]
            if len(self._path) < 2:
                return Action.STOP
            _, segment = self._progress(here, height)
        ahead = self._path[segment + 1 :]
        far = np.linalg.norm(ahead - here, axis=1) > 0.5 * self.agent.forward_step
        target = ahead[int(np.argmax(far))] if far.any() else self._path[-1]
        delta = target - here
        desired = heading_towards(delta[0], delta[1])
        error = heading_error(state.heading, desired)
        if self._escape_heading is not None:
            escape_error = heading_error(state.heading, self._escape_heading)
            if abs(escape_error) > 1e-6:
                return Action.TURN_LEFT if escape_error > 0 else Action.TURN_RIGHT
            self._escape_heading = None
            if self._step_is_free(state, state.heading):
                return Action.MOVE_FORWARD
        if abs(error) <= 0.5 * self.agent.turn_angle + 1e-6:
            end, collided = self._try(state, state.heading)
            if not collided:
                return Action.MOVE_FORWARD
            # The step would scrape a wall: a neighbouring heading whose step is clean and still gets
            # closer to the goal is better (fewer collisions for the same progress).
            now = self.pathfinder.geodesic_distance(state.position, self.goal)
            clean = []
            for sign in (1.0, -1.0):
                heading = state.heading + sign * self.agent.turn_angle
                side_end, side_collided = self._try(state, heading)
                gain = now - self.pathfinder.geodesic_distance(side_end, self.goal)
                if not side_collided and gain > 0.4 * self.agent.forward_step:
                    clean.append((gain, heading))
            if clean:
                self._escape_heading = max(clean)[1]
                return Action.TURN_LEFT if heading_error(state.heading, self._escape_heading) > 0 else Action.TURN_RIGHT
            if np.linalg.norm(end[[0, 2]] - here) >= 0.5 * self.agent.forward_step:
                return Action.MOVE_FORWARD
            # Blocked: the free heading (in whole turns from this one) closest to the desired one.
            turns = round(2 * math.pi / self.agent.turn_angle)
            options = [state.heading + k * self.agent.turn_angle for k in range(1 - turns // 2, turns // 2 + 1) if k]
            free = [h for h in options if self._step_is_free(state, h)]
            if free:
                self._escape_heading = min(free, key=lambda h: abs(heading_error(h, desired)))
                return Action.TURN_LEFT if heading_error(state.heading, self._escape_heading) > 0 else Action.TURN_RIGHT
        return Action.TURN_LEFT if error >= 0 else Action.TURN_RIGHT

    def _try(self, state: AgentState, heading: float) -> tuple[np.ndarray, bool]:
        """Where a forward step at ``heading`` would end (a world point) and whether it would collide."""
        offset = self.agent.forward_step * heading_direction(heading)
        target = state.position + np.array([offset[0], 0.0, offset[1]])
        return self.pathfinder.filter_step(state.position, target)

    def _step_is_free(self, state: AgentState, heading: float) -> bool:
        """Whether a forward step at ``heading`` would cover at least half its length."""
        end, _ = self._try(state, heading)
        return float(np.linalg.norm(end[[0, 2]] - state.position[[0, 2]])) >= 0.5 * self.agent.forward_step
