"""The topological map of ETPNav (REFERENCE.md), with ghosts that keep their trajectories.

Visited nodes are where the agent made a decision; ghost nodes are candidate end points not yet
visited. A new candidate within ``merge_radius`` (0.5 m) of a visited node becomes an edge to it;
otherwise it merges into the nearest ghost within ``merge_radius`` (mean position, averaged embedding,
one more front node it was seen from) or starts a new ghost. Every ghost keeps, per front node, the
trajectory (world floor points, metres) that reaches it from there. Edges carry their length in metres
(the Euclidean length of the executed path or the candidate's trajectory); graph distances and shortest
paths come from networkx.

Positions are floor points; every node also keeps the height of the floor it was seen on, and nodes
merge only on the same storey (heights within :data:`trajwp.sim.config.NODE_SAME_STOREY`), so that a
two-storey house's rooms one above the other stay apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from trajwp.geometry.polyline import densify_polyline, polyline_length
from trajwp.sim.config import NODE_SAME_STOREY


@dataclass
class VisitedNode:
    """A node the agent stood on: ``position`` (2,) world [x, z], ``embedding`` (H,) its panorama's,
    ``height`` the y of the floor there (metres)."""

    node_id: int
    position: np.ndarray
    embedding: np.ndarray
    height: float = 0.0


@dataclass
class GhostNode:
    """An unvisited candidate end point.

    Attributes:
        position: (2,) world [x, z], the mean of the merged candidates' end points.
        embedding: (H,) the mean of their view features.
        fronts: visited node ids it was seen from, in order.
        trajectories: per front node, the trajectory (k, 2) world [x, z] that reaches it (the latest).
        trajectory_features: per front node, the metric-map features (k, C) at those points.
        count: candidates merged into it.
        height: y of the floor of the node it was first proposed from (metres).
    """

    node_id: int
    position: np.ndarray
    embedding: np.ndarray
    fronts: list[int] = field(default_factory=list)
    trajectories: dict[int, np.ndarray] = field(default_factory=dict)
    trajectory_features: dict[int, np.ndarray] = field(default_factory=dict)
    count: int = 1
    height: float = 0.0


REPEATED_POINT = 1e-6  # metres: an executed path's point this near the one before it repeats it
WALK_STEP = 0.25  # metres: the longest move of a walk along an edge (VLN-CE's forward step)
WALK_STEP_SLACK = 1e-3  # metres: a move that long, within the simulator's rounding, is one move


class TopologicalMap:
    """Visited and ghost nodes over one episode; node ids are unique across both kinds.

    Args:
        merge_radius: metres (ETPNav's 0.5).
    """

    def __init__(self, merge_radius: float = 0.5) -> None:
        self.merge_radius = merge_radius
        self.graph = nx.Graph()
        self.visited: dict[int, VisitedNode] = {}
        self.ghosts: dict[int, GhostNode] = {}
        self.current: int | None = None
        self._next_id = 0
        self._distances: dict[int, dict[int, float]] | None = None

    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def add_visited(
        self, position: np.ndarray, embedding: np.ndarray, path: np.ndarray | None = None, height: float = 0.0
    ) -> int:
        """The agent decided at ``position`` (2,) on a floor at ``height``: a new visited node, made
        current, with an edge to the previous current node along the executed ``path`` (k, 2) world
        [x, z], the positions the agent passed since it (when given; else the straight segment)."""
        node_id = self._new_id()
        self.visited[node_id] = VisitedNode(
            node_id, np.asarray(position, np.float64), np.asarray(embedding), float(height)
        )
        self.graph.add_node(node_id)
        if self.current is not None:
            # The executed path from the previous node's position to this one (both ends included).
            ends = [self.visited[self.current].position[None], np.asarray(position, np.float64)[None]]
            middle = [np.asarray(path, np.float64).reshape(-1, 2)] if path is not None else []
            executed = np.vstack([ends[0], *middle, ends[1]])
            self.graph.add_edge(
                self.current, node_id, weight=max(polyline_length(executed), 1e-3), path=executed, start=self.current
            )
        self.current = node_id
        self._distances = None
        return node_id

    def edge_path(self, a: int, b: int) -> np.ndarray:
        """World points (k, 2) from visited node ``a`` to visited node ``b`` along their edge (``a`` left
        out): the edge's path (the positions the agent passed, or the trajectory of a candidate that
        landed on ``b``), reversed when walked backwards, densified to :data:`WALK_STEP` steps (a segment
        that long within :data:`WALK_STEP_SLACK`, as the agent's own moves are, is one). A point that repeats
        the one before it is left out: every point is a move."""
        data = self.graph.edges[a, b]
        path = data["path"] if data["start"] == a else data["path"][::-1]
        points = np.asarray(densify_polyline(path, WALK_STEP + WALK_STEP_SLACK))
        return points[1:][np.linalg.norm(np.diff(points, axis=0), axis=1) > REPEATED_POINT]

    def remove_ghost(self, ghost_id: int) -> GhostNode:
        """Take a ghost off the map (it was reached, or given up)."""
        ghost = self.ghosts.pop(ghost_id)
        self.graph.remove_node(ghost_id)
        self._distances = None
        return ghost

    def add_candidate(
        self, trajectory: np.ndarray, embedding: np.ndarray, features: np.ndarray | None = None
    ) -> tuple[str, int]:
        """A candidate proposed at the current node: its trajectory (k, 2) world [x, z] ending at its
        end point, its view feature (H,) and the metric features along it (k, C).

        Returns:
            ("edge", visited id) when it lands within the merge radius of a visited node,
            ("merged", ghost id) when it merged into a ghost, or ("ghost", new ghost id).
        """
        assert self.current is not None, "add the current visited node first"
        trajectory = np.asarray(trajectory, np.float64)
        end = trajectory[-1]
        height = self.visited[self.current].height
        length = polyline_length(np.vstack([self.visited[self.current].position, trajectory]))
        self._distances = None
        visited = self._nearest(self.visited, end, height)
        if visited is not None and visited[1] <= self.merge_radius:
            if visited[0] != self.current and not self.graph.has_edge(self.current, visited[0]):
                # walked back along the candidate's own trajectory; an executed edge stays as it was walked
                path = np.vstack([self.visited[self.current].position[None], trajectory])
                self.graph.add_edge(self.current, visited[0], weight=max(length, 1e-3), path=path, start=self.current)
            return "edge", visited[0]
        ghost = self._nearest(self.ghosts, end, height)
        if ghost is not None and ghost[1] <= self.merge_radius:
            node = self.ghosts[ghost[0]]
            node.position = (node.position * node.count + end) / (node.count + 1)
            node.embedding = (node.embedding * node.count + embedding) / (node.count + 1)
            node.count += 1
            if self.current not in node.fronts:
                node.fronts.append(self.current)
            node.trajectories[self.current] = trajectory
            if features is not None:
                node.trajectory_features[self.current] = features
            self.graph.add_edge(self.current, node.node_id, weight=max(length, 1e-3))
            return "merged", node.node_id
        node_id = self._new_id()
        ghost_node = GhostNode(node_id, end.copy(), np.asarray(embedding, np.float64), [self.current], height=height)
        ghost_node.trajectories[self.current] = trajectory
        if features is not None:
            ghost_node.trajectory_features[self.current] = features
        self.ghosts[node_id] = ghost_node
        self.graph.add_edge(self.current, node_id, weight=max(length, 1e-3))
        return "ghost", node_id

    @staticmethod
    def _nearest(nodes: dict, point: np.ndarray, height: float) -> tuple[int, float] | None:
        """The node nearest a floor point among those on the storey at ``height``, and its distance."""
        ids = [i for i in nodes if abs(nodes[i].height - height) <= NODE_SAME_STOREY]
        if not ids:
            return None
        distances = np.linalg.norm(np.stack([nodes[i].position for i in ids]) - point, axis=1)
        best = int(np.argmin(distances))
        return ids[best], float(distances[best])

    def position(self, node_id: int) -> np.ndarray:
        node = self.visited.get(node_id) or self.ghosts[node_id]
        return node.position

    def distances(self) -> dict[int, dict[int, float]]:
        """All-pairs graph distances (metres, along the edges), cached until the map changes."""
        if self._distances is None:
            self._distances = {s: dict(d) for s, d in nx.all_pairs_dijkstra_path_length(self.graph, weight="weight")}
        return self._distances

    def distance_matrix(self, order: list[int]) -> np.ndarray:
        """(n, n) graph distances between the nodes of ``order`` (unreachable pairs: the largest finite
        distance + 1)."""
        table = self.distances()
        out = np.full((len(order), len(order)), np.inf)
        for i, a in enumerate(order):
            row = table.get(a, {})
            for j, b in enumerate(order):
                out[i, j] = row.get(b, np.inf)
        finite = out[np.isfinite(out)]
        out[~np.isfinite(out)] = (finite.max() if finite.size else 0.0) + 1.0
        return out

    def route_between_visited(self, start: int, end: int) -> list[int]:
        """The visited nodes from ``start`` to ``end`` (both included) along the shortest walk over the
        executed edges between visited nodes."""
        return nx.dijkstra_path(self.graph.subgraph(self.visited), start, end, weight="weight")

    def route_to_ghost(self, ghost_id: int) -> tuple[list[int], int]:
        """The visited nodes to walk from the current node to the front of ``ghost_id`` that is nearest
        along the graph of visited nodes, and that front's id (the route starts at the current node)."""
        assert self.current is not None
        visited_graph = self.graph.subgraph(self.visited)
        lengths, paths = nx.single_source_dijkstra(visited_graph, self.current, weight="weight")
        fronts = [f for f in self.ghosts[ghost_id].fronts if f in lengths]
        front = min(fronts, key=lambda f: lengths[f])
        return paths[front], front
