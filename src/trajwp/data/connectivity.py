"""A connectivity graph over a scene, like Matterport's viewpoints.

Nodes lie on the navigable space's main island, at least ``min_spacing`` apart and at least
``wall_clearance`` from walls where the room allows, sampled until no room for another is left
(so no point is much farther than ``min_spacing`` from a node), plus one in any room left without.

Edges follow one of two rules:

- ``sight`` (the default, as Matterport3D's graph was built): two nodes within ``max_edge`` whose
  cameras (``camera_height`` above the floor) see each other, kept unless a third node that both see
  lies within ``witness_radius`` of the pair's half-length from its middle (a relaxed Gabriel graph of
  the visible pairs: mean degree about 4 and edges about 2 m, as MP3D's). An edge may pass over a low
  wall or a sofa that the agent cannot walk through.
- ``walk`` (the first benchmark's): two nodes whose straight segment the agent walks without a
  collision, with a length in [0.25, 3.25) m, the range the 12 polar distance bins cover.

On a layered (multi-storey) space the nodes follow the same rules over every storey's surfaces, at
least ``min_spacing`` apart in 3-D, and the edges climb the stairs where they are walked.

Where the rule leaves the graph in pieces, nodes are added along the shortest path between them. The
same graph gives the ground-truth waypoints of the predictors (its edges in the polar grid's range).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import TrajwpError, require, require_finite_fields
from trajwp.geometry.polar import DISTANCE_BIN_SIZE, NUM_DISTANCE_BINS
from trajwp.geometry.polyline import densify_polyline
from trajwp.sim.layered_pathfinder import LayeredPathFinder
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.raycast import RayCaster
from trajwp.sim.scene import Scene

GRAPH_RULES = ("sight", "walk")
MIN_WAYPOINT_DISTANCE = DISTANCE_BIN_SIZE  # 0.25 m
MAX_WAYPOINT_DISTANCE = DISTANCE_BIN_SIZE * (NUM_DISTANCE_BINS + 1)  # 3.25 m


@dataclass(frozen=True)
class GraphConfig:
    """Settings of the connectivity graph (metres).

    Attributes:
        rule: ``sight`` (line of sight at camera height, Gabriel-pruned: MP3D's way) or ``walk``.
        min_spacing: nodes are at least this far apart (MP3D viewpoints: nearest neighbour 1.3 m median).
        wall_clearance: nodes keep this far from walls where the room allows (then half of it).
        min_edge: no edge is shorter.
        max_edge: ``walk``: edges are shorter than this (the polar grid's 3.25 m); ``sight``: the most a
            camera sees another (MP3D: 92 % of the edges are under 4 m).
        camera_height: height of the line of sight above the floor (the panorama cameras', 1.25).
        witness_radius: ``sight``: a visible pair is dropped where a node both see lies within this
            fraction of the half-length from its middle (1: the Gabriel graph; 0.5 matches MP3D's mean
            degree and edge length).
        bridge_spacing: spacing of nodes added to join pieces of the graph.
    """

    rule: str = "sight"
    min_spacing: float = 1.3
    wall_clearance: float = 0.35
    min_edge: float = 0.25
    max_edge: float = 5.0
    camera_height: float = 1.25
    witness_radius: float = 0.5
    bridge_spacing: float = 2.0

    def __post_init__(self) -> None:
        require_finite_fields(self)
        name = type(self).__name__
        require(self.rule in GRAPH_RULES, name, "rule", self.rule, f"one of {', '.join(GRAPH_RULES)}")
        require(0 < self.min_edge < self.max_edge, name, "max_edge", self.max_edge, f"> min_edge ({self.min_edge}) > 0")
        require(0 < self.min_spacing < self.max_edge, name, "min_spacing", self.min_spacing, "in (0, max_edge)")
        require(self.camera_height > 0, name, "camera_height", self.camera_height, "> 0 metres")
        require(0 <= self.witness_radius <= 1, name, "witness_radius", self.witness_radius, "in [0, 1]")

    @classmethod
    def for_style(cls, style: str) -> GraphConfig:
        """The graph of a scene style: ``clean`` keeps the first benchmark's walk rule and spacing."""
        if style == "clean":
            return cls(rule="walk", min_spacing=1.5, max_edge=3.25)
        return cls()


@dataclass
class ConnectivityGraph:
    """Nodes (id -> [x, y, z]) and undirected edges (a, b, length in metres)."""

    positions: np.ndarray  # (N, 3)
    edges: list[tuple[int, int, float]]
    rooms: list[str | None]

    def to_networkx(self):
        import networkx as nx

        graph = nx.Graph()
        for i, p in enumerate(self.positions):
            graph.add_node(i, position=p, room=self.rooms[i])
        graph.add_weighted_edges_from(self.edges)
        return graph

    def walkable_subgraph(self, pathfinder: PathFinder):
        """The networkx graph of the edges whose straight segment the agent walks (every node kept)."""
        graph = self.to_networkx()
        graph.remove_edges_from(
            [
                (a, b)
                for a, b, _ in self.edges
                if not pathfinder.segment_is_navigable(self.positions[a], self.positions[b])
            ]
        )
        return graph

    def on_floor(self, height: float, tolerance: float = 0.5) -> ConnectivityGraph:
        """The graph of the nodes within ``tolerance`` metres of a floor height (renumbered in order)."""
        keep = np.flatnonzero(np.abs(self.positions[:, 1] - height) <= tolerance)
        index = {int(old): new for new, old in enumerate(keep)}
        edges = [(index[a], index[b], length) for a, b, length in self.edges if a in index and b in index]
        return ConnectivityGraph(self.positions[keep], edges, [self.rooms[k] for k in keep])

    def neighbours(self, node: int) -> list[int]:
        return sorted({b for a, b, _ in self.edges if a == node} | {a for a, b, _ in self.edges if b == node})

    def waypoint_neighbours(self, node: int) -> list[int]:
        """The neighbours the polar grid covers (horizontal distance in [0.25, 3.25) m): a node's
        ground-truth waypoints (REFERENCE.md; a ``sight`` graph's longer edges are not waypoints)."""
        xz = self.positions[:, [0, 2]]
        return [
            n
            for n in self.neighbours(node)
            if MIN_WAYPOINT_DISTANCE <= np.linalg.norm(xz[n] - xz[node]) < MAX_WAYPOINT_DISTANCE
        ]

    def to_json(self) -> dict[str, Any]:
        return {
            "nodes": [
                {"id": i, "position": [float(v) for v in p], "room": self.rooms[i]}
                for i, p in enumerate(self.positions)
            ],
            "edges": [[a, b, round(length, 4)] for a, b, length in self.edges],
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        return write_bytes_atomic(path, json.dumps(self.to_json()).encode())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ConnectivityGraph:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
            nodes = sorted(data["nodes"], key=lambda n: n["id"])
            positions = np.array([n["position"] for n in nodes], dtype=np.float64).reshape(-1, 3)
            edges = [(int(a), int(b), float(length)) for a, b, length in data["edges"]]
            rooms = [n.get("room") for n in nodes]
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise TrajwpError(f"{path}: not a connectivity graph ({exc})") from exc
        return cls(positions, edges, rooms)


def _room_name(scene: Scene, point: np.ndarray) -> str | None:
    room = scene.room_at(point[0], point[2], point[1])
    return room.type if room else None


def build_connectivity_graph(
    scene: Scene,
    pathfinder: PathFinder,
    rng: np.random.Generator,
    config: GraphConfig | None = None,
    raycaster: RayCaster | None = None,
) -> ConnectivityGraph:
    """The connectivity graph of a scene's main island (see the module docstring).

    Args:
        raycaster: the scene's :class:`RayCaster` for the ``sight`` rule (built when not given).
    """
    cfg = config or GraphConfig()
    pf = pathfinder
    edges = _EdgeRule(pf, cfg, raycaster or (RayCaster(scene) if cfg.rule == "sight" else None))
    if isinstance(pf, LayeredPathFinder):
        positions = _thin(edges, _bridge(pf, edges, _layered_nodes(scene, pf, rng, cfg), cfg), cfg)
        points = np.array(positions)
        return ConnectivityGraph(points, edges(points), [_room_name(scene, p) for p in points])
    cs = pf.cell_size
    main = pf.islands == pf.largest_island
    clearance = ndimage.distance_transform_edt(main) * cs
    x, z = pf.frame.centres()
    taken = np.zeros(pf.shape, bool)
    radius_cells = int(np.ceil(cfg.min_spacing / cs))
    yy, xx = np.mgrid[-radius_cells : radius_cells + 1, -radius_cells : radius_cells + 1]
    disk = np.hypot(yy, xx) * cs < cfg.min_spacing
    nodes: list[tuple[int, int]] = []

    def stamp(r: int, c: int) -> None:
        r0, c0 = r - radius_cells, c - radius_cells
        rs, cs_ = (
            slice(max(r0, 0), min(r0 + disk.shape[0], pf.shape[0])),
            slice(max(c0, 0), min(c0 + disk.shape[1], pf.shape[1])),
        )
        taken[rs, cs_] |= disk[rs.start - r0 : rs.stop - r0, cs_.start - c0 : cs_.stop - c0]

    for door in scene.doors:  # doorways first: they are where rooms join
        centre = 0.5 * (door["span"][0] + door["span"][1])
        xz = (door["line"], centre) if door["axis"] == "x" else (centre, door["line"])
        r, c = pf.cell_of([xz[0], pf.floor_height, xz[1]])
        if 0 <= r < pf.shape[0] and 0 <= c < pf.shape[1] and main[r, c] and not taken[r, c]:
            nodes.append((r, c))
            stamp(r, c)
    for threshold in (cfg.wall_clearance, 0.5 * cfg.wall_clearance):
        candidates = np.flatnonzero((clearance >= threshold).ravel())
        for flat in rng.permutation(candidates):
            r, c = divmod(int(flat), pf.shape[1])
            if not taken[r, c]:
                nodes.append((r, c))
                stamp(r, c)
    for room in scene.rooms:  # every room gets a node
        x0, z0, x1, z1 = room.rect
        inside = main & (x > x0) & (x < x1) & (z > z0) & (z < z1)
        if inside.any() and not any(inside[r, c] for r, c in nodes):
            r, c = np.unravel_index(int(np.argmax(np.where(inside, clearance, -1.0))), pf.shape)
            nodes.append((int(r), int(c)))
    positions = [pf.cell_centre(r, c) for r, c in nodes]
    if not positions:
        raise TrajwpError("the scene has no navigable space to put graph nodes on")
    positions = _thin(edges, _bridge(pf, edges, positions, cfg), cfg)
    points = np.array(positions)
    return ConnectivityGraph(points, edges(points), [_room_name(scene, p) for p in points])


def _layered_nodes(scene: Scene, pf: LayeredPathFinder, rng: np.random.Generator, cfg: GraphConfig) -> list[np.ndarray]:
    """Graph nodes on the main island of a layered space, by the single-storey rules: doorways first,
    then nodes ``wall_clearance`` (then half of it) from walls, at least ``min_spacing`` apart in 3-D."""
    layers = pf.layers
    main = pf.node_islands == pf.largest_island
    bucket: dict[tuple[int, int, int], list[np.ndarray]] = {}
    nodes: list[np.ndarray] = []

    def key(p: np.ndarray) -> tuple[int, int, int]:
        return tuple(int(v) for v in np.floor(p / cfg.min_spacing))  # type: ignore[return-value]

    def take(p: np.ndarray) -> None:
        k = key(p)
        for dk in np.ndindex(3, 3, 3):
            for q in bucket.get((k[0] + dk[0] - 1, k[1] + dk[1] - 1, k[2] + dk[2] - 1), ()):
                if np.linalg.norm(q - p) < cfg.min_spacing:
                    return
        bucket.setdefault(k, []).append(p)
        nodes.append(p)

    for door in scene.doors:
        centre = 0.5 * (door["span"][0] + door["span"][1])
        xz = (door["line"], centre) if door["axis"] == "x" else (centre, door["line"])
        node = pf.node_at([xz[0], float(door.get("floor", 0.0)), xz[1]])
        if node >= 0 and main[node]:
            take(layers.centres(node))
    for threshold in (cfg.wall_clearance, 0.5 * cfg.wall_clearance):
        for node in rng.permutation(np.flatnonzero(main & (layers.clearance >= threshold))):
            take(layers.centres(int(node)))
    if not nodes:
        raise TrajwpError("the scene has no navigable space to put graph nodes on")
    return nodes


def connectivity_edges(
    pathfinder: PathFinder, points: np.ndarray, config: GraphConfig, raycaster: RayCaster | None = None
) -> list[tuple[int, int, float]]:
    """The edges (a, b, length) of nodes ``points`` (N, 3) under ``config.rule`` (``sight`` needs the
    scene's ``raycaster``)."""
    return _EdgeRule(pathfinder, config, raycaster)(np.asarray(points, dtype=np.float64))


class _EdgeRule:
    """The edges of a set of nodes under ``cfg.rule`` (see the module docstring)."""

    def __init__(self, pf: PathFinder, cfg: GraphConfig, raycaster: RayCaster | None) -> None:
        self.pf, self.cfg, self.raycaster = pf, cfg, raycaster

    def __call__(self, points: np.ndarray) -> list[tuple[int, int, float]]:
        if self.cfg.rule == "walk":
            return self._walkable(points)
        return self._gabriel(points, self._visible(points), self.cfg.witness_radius)

    def _pairs(self, points: np.ndarray) -> list[tuple[int, int, float]]:
        tree = cKDTree(points[:, [0, 2]])
        pairs = []
        for a, b in sorted(tree.query_pairs(self.cfg.max_edge - 1e-9)):
            length = float(np.linalg.norm(points[a] - points[b]))
            if self.cfg.min_edge <= length < self.cfg.max_edge:
                pairs.append((int(a), int(b), length))
        return pairs

    def _walkable(self, points: np.ndarray) -> list[tuple[int, int, float]]:
        return [(a, b, d) for a, b, d in self._pairs(points) if self.pf.segment_is_navigable(points[a], points[b])]

    def _visible(self, points: np.ndarray) -> list[tuple[int, int, float]]:
        """Pairs within range whose cameras see each other (nothing hit short of the other camera)."""
        pairs = self._pairs(points)
        if not pairs or self.raycaster is None:
            return []
        index = np.array([(a, b) for a, b, _ in pairs])
        eyes = points + np.array([0.0, self.cfg.camera_height, 0.0])
        delta = eyes[index[:, 1]] - eyes[index[:, 0]]
        distance = np.linalg.norm(delta, axis=1)
        t, triangle = self.raycaster.cast(eyes[index[:, 0]], delta / distance[:, None])
        seen = (triangle < 0) | (t >= distance - 0.05)
        return [pair for pair, ok in zip(pairs, seen, strict=True) if ok]

    @staticmethod
    def _gabriel(
        points: np.ndarray, visible: list[tuple[int, int, float]], witness_radius: float
    ) -> list[tuple[int, int, float]]:
        """Visible pairs with no node seen by both inside the circle on the pair as diameter (floor plane)."""
        seen: dict[int, set[int]] = {}
        for a, b, _ in visible:
            seen.setdefault(a, set()).add(b)
            seen.setdefault(b, set()).add(a)
        xz = points[:, [0, 2]]
        kept = []
        for a, b, length in visible:
            witnesses = list(seen[a] & seen[b])
            if witnesses:
                middle = 0.5 * (xz[a] + xz[b])
                radius = witness_radius * 0.5 * float(np.linalg.norm(xz[a] - xz[b]))
                if (np.linalg.norm(xz[witnesses] - middle, axis=1) < radius - 1e-9).any():
                    continue
            kept.append((a, b, length))
        return kept

    def graph(self, points: np.ndarray):
        """The networkx graph of ``points`` (every node, the rule's edges)."""
        import networkx as nx

        graph = nx.Graph()
        graph.add_nodes_from(range(len(points)))
        graph.add_weighted_edges_from(self(points))
        return graph


def _bridge(pf: PathFinder, edges: _EdgeRule, positions: list[np.ndarray], cfg: GraphConfig) -> list[np.ndarray]:
    """Add nodes along shortest paths until the graph is in one piece; pieces that cannot be joined
    (nothing walkable links them) are dropped."""
    import networkx as nx

    graph = edges.graph(np.array(positions))
    while True:
        pieces = sorted(nx.connected_components(graph), key=lambda p: (-len(p), min(p)))
        if len(pieces) == 1:
            return positions
        points = np.array(positions)
        main, other = sorted(pieces[0]), sorted(pieces[1])
        gaps = np.linalg.norm(points[main][:, None] - points[other][None, :], axis=2)
        i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
        chain = _chain(pf, points[main[i]], points[other[j]], cfg)
        trial = edges.graph(np.array(positions + chain))
        if chain and nx.has_path(trial, main[i], other[j]):
            positions, graph = positions + chain, trial
        else:  # cannot be joined: drop the smaller piece
            drop = set(other)
            positions = [p for k, p in enumerate(positions) if k not in drop]
            graph = edges.graph(np.array(positions))


def _thin(edges: _EdgeRule, positions: list[np.ndarray], cfg: GraphConfig) -> list[np.ndarray]:
    """Drop nodes crowding another (closer than a third of ``min_spacing``) where the graph stays in
    one piece without them."""
    import networkx as nx

    kept = list(positions)
    i = len(kept) - 1
    while i >= 0:
        others = np.array([p for k, p in enumerate(kept) if k != i])
        crowded = len(others) and np.min(np.linalg.norm(others - kept[i], axis=1)) < cfg.min_spacing / 3
        if crowded and nx.is_connected(edges.graph(others)):
            kept.pop(i)
        i -= 1
    return kept


def _chain(pf: PathFinder, a: np.ndarray, b: np.ndarray, cfg: GraphConfig) -> list[np.ndarray]:
    """Intermediate nodes along the shortest path from a to b, each visible from the one before, at most
    ``bridge_spacing`` and at least ``min_edge`` apart."""
    path = pf.shortest_path(a, b)
    if len(path) < 2:
        return []
    # Shortest paths hug the clearance boundary; nodes pushed off it see round the bends.
    dense = densify_polyline(path, 0.25 * cfg.bridge_spacing)
    dense = [a, *(_away_from_walls(pf, p, 0.5 * cfg.wall_clearance) for p in dense[1:-1]), b]
    chain: list[np.ndarray] = []
    last, i = a, 0
    while True:
        best = None
        for j in range(i + 1, len(dense)):
            d = float(np.linalg.norm(dense[j] - last))
            if d > cfg.bridge_spacing:
                break
            if d >= cfg.min_edge and pf.segment_is_navigable(last, dense[j]):
                best = j
        if best is None or best == len(dense) - 1:
            break
        chain.append(dense[best])
        last, i = dense[best], best
    if chain and np.linalg.norm(b - chain[-1]) < cfg.min_edge:
        chain.pop()
    return chain


def _away_from_walls(pf: PathFinder, point: np.ndarray, distance: float) -> np.ndarray:
    """``point`` moved up to ``distance`` metres along the inward normal of the nearest wall, staying
    navigable."""
    normal = pf.wall_normal(point)
    for fraction in (1.0, 0.5, 0.25):
        moved = point + fraction * distance * np.array([normal[0], 0.0, normal[1]])
        if pf.is_navigable(moved):
            return moved
    return point
