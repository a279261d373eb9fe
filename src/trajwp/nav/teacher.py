"""ETPNav's teacher for the navigator (REFERENCE.md): STOP within ``stop_radius`` (1.5 m) of the goal
(geodesic), else the ghost geodesically closest to the goal. Privileged: it reads the navigable space."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from trajwp.errors import require
from trajwp.nav.nav_state import KIND_GHOST, STOP_SLOT
from trajwp.nav.topo_map import TopologicalMap
from trajwp.sim.protocol import NavigableSpace


def teacher_forcing_probability(iteration: int, decay_every: int = 3000, base: float = 0.75) -> float:
    """DAgger's probability of executing the teacher's choice: base^(⌊iteration / decay_every⌋ + 1)."""
    return base ** (iteration // decay_every + 1)


class Teacher:
    """Chooses the slot of a navigator state.

    Args:
        pathfinder: the scene's navigable space.
        goal: [x, y, z] the episode's goal.
        stop_radius: metres, finite and > 0.

    Raises:
        TrajwpError: a ``stop_radius`` that is not a finite number > 0 (``teacher_radius`` of training).
    """

    def __init__(self, pathfinder: NavigableSpace, goal: np.ndarray, stop_radius: float = 1.5) -> None:
        require(
            math.isfinite(stop_radius) and stop_radius > 0,
            "Teacher",
            "stop_radius (train: teacher_radius)",
            stop_radius,
            "a finite number > 0 metres",
        )
        self.pathfinder = pathfinder
        self.goal = np.asarray(goal, np.float64)
        self.stop_radius = stop_radius

    def distance_to_goal(self, xz: np.ndarray, floor_y: float) -> float:
        """Geodesic distance (metres) from a floor point (snapped onto the navigable space) to the goal."""
        point = self.pathfinder.snap_point([float(xz[0]), floor_y, float(xz[1])])
        return float(self.pathfinder.geodesic_distance(point, self.goal))

    def goal_distances(self, state: dict[str, Any], topo: TopologicalMap, agent_position: np.ndarray) -> np.ndarray:
        """(N,) float64 metres: each slot's geodesic distance to the goal, STOP's the agent's own; +inf for
        the visited nodes, which are not candidates."""
        out = np.full(len(state["node_kind"]), np.inf, np.float64)
        out[STOP_SLOT] = self.distance_to_goal(np.asarray(agent_position)[[0, 2]], float(agent_position[1]))
        for slot, (kind, node_id) in enumerate(zip(state["node_kind"], state["slot_ids"], strict=True)):
            if kind == KIND_GHOST:
                ghost = topo.ghosts[int(node_id)]
                out[slot] = self.distance_to_goal(ghost.position, ghost.height)
        return out

    def choose_from(self, state: dict[str, Any], distances: np.ndarray) -> int:
        """The teacher's slot given :meth:`goal_distances`: STOP within ``stop_radius`` of the goal (or with
        no ghost), else the ghost closest to it (the first of equals)."""
        if distances[STOP_SLOT] <= self.stop_radius:
            return STOP_SLOT
        ghosts = np.where(np.asarray(state["node_kind"]) == KIND_GHOST, distances, np.inf)
        return int(np.argmin(ghosts)) if np.isfinite(ghosts).any() else STOP_SLOT

    def choose(self, state: dict[str, Any], topo: TopologicalMap, agent_position: np.ndarray) -> int:
        """The teacher's slot: STOP (0) or the ghost closest to the goal."""
        return self.choose_from(state, self.goal_distances(state, topo, agent_position))
