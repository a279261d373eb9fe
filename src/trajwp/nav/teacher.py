"""ETPNav's teacher for the navigator (REFERENCE.md): STOP within ``stop_radius`` (1.5 m) of the goal
(geodesic), else the ghost geodesically closest to the goal. Privileged: it reads the navigable space.

With a ``path_weight`` w > 0 it keeps to the route the instruction describes: a ghost's cost is its
goal distance plus w times its distance from the episode's reference path (:meth:`Teacher.choice_costs`),
so that where a ghost off the described route is nearer the goal, the teacher still takes the one on
it (w = 0: ETPNav's)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from trajwp.errors import require
from trajwp.geometry.polyline import distance_to_polyline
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
        reference_path: (K, 3) world points of the described route (with ``path_weight``).
        path_weight: metres of goal distance per metre off the reference path, >= 0 (0: ETPNav's).

    Raises:
        TrajwpError: a ``stop_radius`` that is not a finite number > 0 (``teacher_radius`` of training),
            a negative ``path_weight``, or one without a reference path of two points or more.
    """

    def __init__(
        self,
        pathfinder: NavigableSpace,
        goal: np.ndarray,
        stop_radius: float = 1.5,
        reference_path: np.ndarray | None = None,
        path_weight: float = 0.0,
    ) -> None:
        require(
            math.isfinite(stop_radius) and stop_radius > 0,
            "Teacher",
            "stop_radius (train: teacher_radius)",
            stop_radius,
            "a finite number > 0 metres",
        )
        require(math.isfinite(path_weight) and path_weight >= 0, "Teacher", "path_weight", path_weight, ">= 0")
        route = None if reference_path is None else np.asarray(reference_path, np.float64).reshape(-1, 3)
        require(
            path_weight == 0 or (route is not None and len(route) >= 2),
            "Teacher",
            "reference_path",
            None if route is None else len(route),
            "a route of >= 2 points with a path_weight",
        )
        self.pathfinder = pathfinder
        self.goal = np.asarray(goal, np.float64)
        self.stop_radius = stop_radius
        self.route, self.path_weight = route, path_weight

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

    def off_route(self, point: np.ndarray) -> float:
        """Metres from a world point [x, y, z] to the reference path (its nearest segment)."""
        return distance_to_polyline(point, self.route)

    def choice_costs(self, state: dict[str, Any], topo: TopologicalMap, distances: np.ndarray) -> np.ndarray:
        """(N,) what :meth:`choose_from` minimises over the ghosts: their goal ``distances`` plus
        ``path_weight`` times their distance from the reference path (the distances themselves at w = 0;
        STOP's slot and the others unchanged)."""
        if self.path_weight == 0:
            return distances
        costs = np.array(distances, np.float64)
        for slot, (kind, node_id) in enumerate(zip(state["node_kind"], state["slot_ids"], strict=True)):
            if kind == KIND_GHOST:
                ghost = topo.ghosts[int(node_id)]
                point = np.array([ghost.position[0], ghost.height, ghost.position[1]])
                costs[slot] += self.path_weight * self.off_route(point)
        return costs

    def choose_from(self, state: dict[str, Any], distances: np.ndarray) -> int:
        """The teacher's slot given :meth:`goal_distances` (or their :meth:`choice_costs`): STOP within
        ``stop_radius`` of the goal (or with no ghost), else the ghost of the least (the first of equals)."""
        if distances[STOP_SLOT] <= self.stop_radius:
            return STOP_SLOT
        ghosts = np.where(np.asarray(state["node_kind"]) == KIND_GHOST, distances, np.inf)
        return int(np.argmin(ghosts)) if np.isfinite(ghosts).any() else STOP_SLOT

    def choose(self, state: dict[str, Any], topo: TopologicalMap, agent_position: np.ndarray) -> int:
        """The teacher's slot: STOP (0) or the ghost of least :meth:`choice_costs`."""
        distances = self.goal_distances(state, topo, agent_position)
        return self.choose_from(state, self.choice_costs(state, topo, distances))
