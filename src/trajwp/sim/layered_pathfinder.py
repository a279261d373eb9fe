"""Navigability, geodesics and shortest paths on the layered navigable space of a multi-storey scene.

The same queries as :class:`~trajwp.sim.pathfinder.PathFinder` (and habitat-sim's PathFinder), on
:class:`~trajwp.sim.surfaces.LayeredGrid`: a point [x, y, z] stands on the navigable node of its cell
whose walking height is nearest its y, within 0.5 m (Habitat's ``max_y_delta``); heights follow the
floor the point stands on, up and down stairs. Geodesics are second-order fast marching over the
layered manifold (:func:`~trajwp.sim.marching.march`) in 3-D metres, so a staircase counts its ramp
length; shortest paths descend the field over the 8 neighbours and are pulled taut by line-of-sight
walks over the surface.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections import OrderedDict
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from trajwp.errors import NavigationError
from trajwp.geometry.polyline import densify_polyline, polyline_length
from trajwp.sim.config import AgentConfig, NavGridConfig
from trajwp.sim.marching import march
from trajwp.sim.pathfinder import MAX_Y_DELTA, farthest_visible, substep_count
from trajwp.sim.raycast import RayCaster
from trajwp.sim.scene import Scene
from trajwp.sim.surfaces import DIRECTIONS, LayeredGrid, build_layered_grid, navigable_components, ramp_spacing

_DIRECTION_INDEX = {(int(dr), int(dc)): k for k, (dr, dc) in enumerate(DIRECTIONS)}
_SEED_RADIUS_CELLS = 2  # nodes around a goal seeded with their exact 3-D distance
_HEIGHT_TOLERANCE = 1e-3  # metres: a height change smaller than this is not a path vertex


FAR_M = 1e9  # metres: farther query points are brought this close before a nearest-node search


class LayeredPathFinder:
    """The layered navigable space of a scene and the queries on it.

    Args:
        scene: the scene.
        agent: the agent's body (radius, height, max climb).
        grid: grid settings (cell size, sampling).
        raycaster: an existing :class:`RayCaster` for the scene.
        layers: a prebuilt space (from the cache); built from the scene when None.

    Raises:
        SceneError: the scene has no navigable surface.
    """

    def __init__(
        self,
        scene: Scene,
        agent: AgentConfig | None = None,
        grid: NavGridConfig | None = None,
        raycaster: RayCaster | None = None,
        layers: LayeredGrid | None = None,
        cache_size: int = 64,
    ) -> None:
        self.agent = agent or AgentConfig()
        self.grid = grid or NavGridConfig()
        self.floor_height = float(scene.floor_height)
        self.layers = layers or build_layered_grid(scene, self.agent, self.grid, raycaster)
        self.frame = self.layers.frame
        self.node_islands = navigable_components(self.layers)
        self.island_sizes = np.bincount(self.node_islands, minlength=2)[1:]
        self._axes, self._spacing = ramp_spacing(self.layers)
        self._navigable_nodes = np.flatnonzero(self.layers.navigable)
        self._normals = self._wall_normals()
        self._fields: OrderedDict[tuple[int, int, int], np.ndarray] = OrderedDict()
        self._cache_size = cache_size
        self._storey_cells = np.ones(self.layers.size, bool)  # the nodes a top-down view shows

    @cached_property
    def _tree(self) -> cKDTree:
        """The navigable cell centres in 3-D, for snapping points off the surface (built when first needed)."""
        return cKDTree(self.layers.centres(self._navigable_nodes))

    # -- frames ---------------------------------------------------------------------------------

    @property
    def cell_size(self) -> float:
        return self.frame.cell_size

    @property
    def shape(self) -> tuple[int, int]:
        return self.frame.shape

    @property
    def origin(self) -> np.ndarray:
        return np.asarray(self.frame.origin)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, z_min, z_max) of the grid, metres (for imshow)."""
        return self.frame.extent

    def _projection(self, per_node: np.ndarray) -> np.ndarray:
        """(rows, cols) bool: some node of the cell has ``per_node`` set (a top-down view)."""
        node_of = self.layers.node_of
        return (np.where(node_of >= 0, per_node[np.maximum(node_of, 0)], False)).any(axis=0)

    def navigable_xz(self, xz: np.ndarray) -> np.ndarray:
        """(...) bool: the floor points (..., 2) [x, z] are navigable on some storey (a top-down view,
        for drawings; the queries on world points say on which)."""
        rows, cols = self.frame.cells(xz)
        inside = (rows >= 0) & (rows < self.shape[0]) & (cols >= 0) & (cols < self.shape[1])
        result = np.zeros(rows.shape, bool)
        result[inside] = self.navigable[rows[inside], cols[inside]]
        return result

    @property
    def floor(self) -> np.ndarray:
        """(rows, cols) bool: the cell has a surface the agent's body fits on (any storey)."""
        return self._projection(self._storey_cells)

    @cached_property
    def navigable(self) -> np.ndarray:
        """(rows, cols) bool: the cell is navigable on some storey (of the view's)."""
        return self._projection(self.layers.navigable & self._storey_cells)

    def storey_floors(self) -> list[float]:
        """Floor heights of the storeys (metres, ascending): the walking heights holding the most
        navigable cells, each at least 1.5 m above the one below and holding a tenth of the largest's."""
        heights = self.layers.walk_y[self._navigable_nodes]
        bins = np.round(heights / 0.1).astype(np.int64)
        values, counts = np.unique(bins, return_counts=True)
        floors: list[float] = []
        for k in np.argsort(-counts, kind="stable"):
            if counts[k] < 0.1 * counts.max():
                break
            height = float(values[k]) * 0.1
            if all(abs(height - f) >= 1.5 for f in floors):
                floors.append(height)
        return sorted(floors)

    def storey_band(self, storey: int) -> tuple[float, float]:
        """(low, high) walking heights of storey ``storey`` (0 the lowest): from 0.5 m under its floor to
        0.5 m under the next one's.

        Raises:
            NavigationError: no such storey.
        """
        floors = self.storey_floors()
        if not 0 <= storey < len(floors):
            raise NavigationError(f"storey {storey} does not exist: the scene has {len(floors)} (0-{len(floors) - 1})")
        high = floors[storey + 1] - 0.5 if storey + 1 < len(floors) else math.inf
        return floors[storey] - 0.5, high

    def on_storey(self, band: tuple[float, float]) -> LayeredPathFinder:
        """A top-down view of one storey: ``floor``, ``navigable``, ``occupied`` and ``navigable_xz`` of
        the nodes with walking heights in ``band`` (the other queries are the whole space's)."""
        view = copy.copy(self)
        view.__dict__.pop("navigable", None)  # the cached projection of the whole space
        view._storey_cells = (self.layers.walk_y >= band[0]) & (self.layers.walk_y < band[1])
        return view

    @property
    def occupied(self) -> np.ndarray:
        """(rows, cols) bool: geometry in the body band over some surface of the cell."""
        return self._projection(self.layers.blocked & self._storey_cells)

    # -- nodes ----------------------------------------------------------------------------------

    def node_at(self, point: np.ndarray | list[float]) -> int:
        """The navigable node a world point [x, y, z] stands on (nearest walking height within 0.5 m
        in its cell), -1 for none."""
        p = np.asarray(point, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            return -1
        r, c = self.frame.cells(p[[0, 2]])
        if not (0 <= r < self.shape[0] and 0 <= c < self.shape[1]):
            return -1
        best, best_dy = -1, MAX_Y_DELTA
        for node in self.layers.node_of[:, r, c]:
            if node >= 0 and self.layers.navigable[node]:
                dy = abs(self.layers.walk_y[node] - p[1])
                if dy <= best_dy:
                    best, best_dy = int(node), dy
        return best

    def _point_on(self, node: int, xz: np.ndarray) -> np.ndarray:
        return np.array([xz[0], self.layers.walk_y[node], xz[1]])

    def _step_node(self, node: int, xz: np.ndarray) -> int:
        """The node at floor point ``xz`` reached from ``node`` across at most one cell per axis, -1
        where no navigable surface joins (a wall, a ledge, a hole)."""
        r, c = self.frame.cells(xz)
        dr, dc = int(r) - int(self.layers.cell[node, 0]), int(c) - int(self.layers.cell[node, 1])
        if dr == 0 and dc == 0:
            return node
        if abs(dr) > 1 or abs(dc) > 1:
            return -1
        nxt = int(self.layers.neighbours[node, _DIRECTION_INDEX[(dr, dc)]])
        if dr and dc:  # a diagonal move needs both sides free (no corner cutting)
            side_a = int(self.layers.neighbours[node, _DIRECTION_INDEX[(dr, 0)]])
            side_b = int(self.layers.neighbours[node, _DIRECTION_INDEX[(0, dc)]])
            if min(side_a, side_b) < 0 or not (self.layers.navigable[side_a] and self.layers.navigable[side_b]):
                return -1
        return nxt if nxt >= 0 and self.layers.navigable[nxt] else -1

    # -- the NavigableSpace queries -------------------------------------------------------------

    def is_navigable(self, point: np.ndarray | list[float]) -> bool:
        """Whether the agent can stand at [x, y, z] (y within 0.5 m of a navigable surface there)."""
        return self.node_at(point) >= 0

    def snap_point(self, point: np.ndarray | list[float]) -> np.ndarray:
        """The point at its walking height where it stands on the navigable space, else the nearest
        navigable cell centre in 3-D (between two storeys: the nearer one).

        Raises:
            NavigationError: ``point`` is not 3 finite numbers.
        """
        p = np.asarray(point, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise NavigationError(f"cannot snap {p.tolist()}: a position must be 3 finite numbers [x, y, z]")
        node = self.node_at(p)
        if node >= 0:
            return self._point_on(node, p[[0, 2]])
        # (a point 1e308 away would overflow the tree's distances and find no node: it is brought to
        # within 1e9 m, which keeps the side it is on)
        _, k = self._tree.query(np.clip(p, -FAR_M, FAR_M))
        return self.layers.centres(self._navigable_nodes[int(k)])

    def island_of(self, point: np.ndarray | list[float]) -> int:
        """Island label (1.., largest first) of a point, 0 where it is not navigable."""
        node = self.node_at(point)
        return int(self.node_islands[node]) if node >= 0 else 0

    @property
    def largest_island(self) -> int:
        return 1

    def island_area(self, island: int) -> float:
        """Floor-plan area of an island in m²."""
        return float(self.island_sizes[island - 1]) * self.cell_size**2

    def random_navigable_point(self, rng: np.random.Generator, island: int | None = None) -> np.ndarray:
        """A uniformly random navigable point on ``island`` (1 = the largest, the default), at its walking height."""
        island = self.largest_island if island is None else island
        if not 1 <= island <= len(self.island_sizes):
            count = len(self.island_sizes)
            raise NavigationError(f"no island {island}: the islands are numbered 1 (the largest) to {count}")
        nodes = np.flatnonzero(self.node_islands == island)
        if len(nodes) == 0:
            raise NavigationError(f"island {island} has no navigable cells")
        node = int(nodes[rng.integers(len(nodes))])
        jitter = rng.uniform(-0.5, 0.5, size=2) * self.cell_size
        return self.layers.centres(node) + np.array([jitter[0], 0.0, jitter[1]])

    def distance_field(self, goal: np.ndarray | list[float]) -> np.ndarray:
        """(N,) geodesic distance in metres from every node to ``goal`` (inf off its island), by fast
        marching over the layered surface; cached per goal.

        Raises:
            NavigationError: the goal is not navigable.
        """
        g = np.asarray(goal, dtype=np.float64)
        node = self.node_at(g)
        if node < 0:
            raise NavigationError(f"goal {np.round(g, 3).tolist()} is not on the navigable space")
        key = (round(g[0] / self.cell_size * 4), round(g[2] / self.cell_size * 4), node)
        field = self._fields.get(key)
        if field is not None:
            self._fields.move_to_end(key)
            return field
        seeds = self._nodes_around(node, _SEED_RADIUS_CELLS)
        values = np.linalg.norm(self.layers.centres(seeds) - np.array([g[0], self.layers.walk_y[node], g[2]]), axis=1)
        field = march(self._axes, self._spacing, seeds, values)
        self._fields[key] = field
        if len(self._fields) > self._cache_size:
            self._fields.popitem(last=False)
        return field

    def _nodes_around(self, node: int, steps: int) -> np.ndarray:
        """Navigable nodes within ``steps`` joins of ``node`` (itself included)."""
        found = {node}
        frontier = [node]
        for _ in range(steps):
            nxt = []
            for n in frontier:
                for m in self.layers.neighbours[n]:
                    if m >= 0 and self.layers.navigable[m] and int(m) not in found:
                        found.add(int(m))
                        nxt.append(int(m))
            frontier = nxt
        return np.array(sorted(found), np.int64)

    def _field_at(self, field: np.ndarray, node: int, xz: np.ndarray) -> float:
        """Bilinear interpolation of a node field at a floor point of ``node``'s cell, over the
        finite values of the 2 x 2 joined nodes around it."""
        f = (xz - self.origin) / self.cell_size - 0.5
        c0, r0 = math.floor(f[0]), math.floor(f[1])
        fx, fz = f[0] - c0, f[1] - r0
        r, c = (int(v) for v in self.layers.cell[node])
        total, weight = 0.0, 0.0
        for dr, dc, w in ((0, 0, (1 - fx) * (1 - fz)), (0, 1, fx * (1 - fz)), (1, 0, (1 - fx) * fz), (1, 1, fx * fz)):
            offset = (r0 + dr - r, c0 + dc - c)
            other = node if offset == (0, 0) else int(self.layers.neighbours[node, _DIRECTION_INDEX[offset]])
            if other >= 0 and math.isfinite(field[other]) and w > 0:
                total += w * field[other]
                weight += w
        return total / weight if weight > 0 else float(field[node])

    def geodesic_distance(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> float:
        """Geodesic distance in metres from ``start`` to ``goal`` over the surfaces, in 3-D (inf on
        different islands).

        Raises:
            NavigationError: the start or the goal is not navigable.
        """
        s = np.asarray(start, dtype=np.float64)
        node = self.node_at(s)
        if node < 0:
            raise NavigationError(f"start {np.round(s, 3).tolist()} is not on the navigable space")
        field = self.distance_field(goal)
        if not math.isfinite(field[node]):
            return math.inf
        return self._field_at(field, node, s[[0, 2]])

    def walk(self, start_node: int, a: np.ndarray, b: np.ndarray) -> int:
        """The node reached walking the straight floor segment a -> b (x, z) from ``start_node`` over
        joined navigable nodes, -1 where the walk leaves the navigable space."""
        node = start_node
        for point in self.frame.segment_pieces(a, b):
            node = self._step_node(node, point)
            if node < 0:
                return -1
        return node

    def segment_is_navigable(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight segment between world points a and b stays on the navigable surface
        (walked from the surface a stands on)."""
        node = self.node_at(a)
        return node >= 0 and self.walk(node, np.asarray(a, float)[[0, 2]], np.asarray(b, float)[[0, 2]]) >= 0

    def shortest_path(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> np.ndarray:
        """(N, 3) polyline from ``start`` to ``goal`` over the surfaces, pulled taut, with a vertex
        wherever the walking height bends (up and down stairs); empty (0, 3) if unreachable."""
        s, g = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
        field = self.distance_field(g)
        node, goal_node = self.node_at(s), self.node_at(g)
        if node < 0 or not math.isfinite(field[node]):
            return np.zeros((0, 3))
        nodes = [node]
        while nodes[-1] != goal_node and len(nodes) <= self.layers.size:
            here = nodes[-1]
            best, best_value = -1, field[here]
            for k in range(len(DIRECTIONS)):
                other = int(self.layers.neighbours[here, k])
                if other < 0 or field[other] >= best_value:
                    continue
                if k >= 4 and self._step_node(here, self.layers.centres(other)[[0, 2]]) < 0:
                    continue
                best, best_value = other, field[other]
            if best < 0:
                break
            nodes.append(best)
        points = [s[[0, 2]]] + [self.layers.centres(n)[[0, 2]] for n in nodes[1:-1]] + [g[[0, 2]]]
        owners = [node, *nodes[1:-1], goal_node]
        taut, taut_nodes = self._pull_taut(points, owners)
        return self._with_heights(taut, taut_nodes)

    def _farthest_visible(self, points: list[np.ndarray], owners: list[int]) -> tuple[list[np.ndarray], list[int]]:
        """From each kept vertex, the farthest later point its walk over the surface reaches
        (:func:`~trajwp.sim.pathfinder.farthest_visible`), with the nodes of the kept points."""
        chain = farthest_visible(len(points), lambda i, j: self.walk(owners[i], points[i], points[j]) == owners[j])
        return [points[k] for k in chain], [owners[k] for k in chain]

    def _pull_taut(self, points: list[np.ndarray], owners: list[int]) -> tuple[list[np.ndarray], list[int]]:
        """Line-of-sight shortcuts over the surface (twice: the second pass on the result resampled
        every cell), keeping each vertex's node."""
        taut, taut_nodes = self._farthest_visible(points, owners)
        dense, dense_nodes = self._resampled(taut, taut_nodes)
        shorter, shorter_nodes = self._farthest_visible(dense, dense_nodes)
        if polyline_length(shorter) < polyline_length(taut) - 1e-9:
            return shorter, shorter_nodes
        return taut, taut_nodes

    def _resampled(self, points: list[np.ndarray], owners: list[int]) -> tuple[list[np.ndarray], list[int]]:
        """Points every cell along a walkable polyline, each with the node it lies on."""
        out, out_nodes = [points[0]], [owners[0]]
        for a, b in itertools.pairwise(points):
            for q in densify_polyline(np.array([a, b]), self.cell_size)[1:]:
                reached = self.walk(out_nodes[-1], out[-1], q)
                if reached < 0:
                    return points, owners
                out.append(q)
                out_nodes.append(reached)
        return out, out_nodes

    def _with_heights(self, points: list[np.ndarray], owners: list[int]) -> np.ndarray:
        """3-D polyline: the taut floor points with a vertex every cell where the height bends."""
        dense, dense_nodes = self._resampled(points, owners)
        xyz = np.array([self._point_on(n, p) for p, n in zip(dense, dense_nodes, strict=True)])
        corners = {0, len(xyz) - 1}
        for p in points:
            corners.add(int(np.argmin(np.linalg.norm(np.asarray(dense) - p, axis=1))))
        bend = np.abs(xyz[:-2, 1] - 2 * xyz[1:-1, 1] + xyz[2:, 1]) > _HEIGHT_TOLERANCE
        keep = sorted(corners | set((np.flatnonzero(bend) + 1).tolist()))
        return xyz[keep]

    def _wall_normals(self) -> np.ndarray:
        """(N, 2) unit floor-plane direction (x, z) of increasing clearance at every node (zero where flat)."""
        clearance = np.where(self.layers.navigable, self.layers.clearance, 0.0)
        neighbours = self.layers.neighbours
        value = np.where(neighbours >= 0, clearance[np.maximum(neighbours, 0)], 0.0)
        normal = np.stack([value[:, 0] - value[:, 1], value[:, 2] - value[:, 3]], axis=1)
        norm = np.linalg.norm(normal, axis=1, keepdims=True)
        return np.divide(normal, norm, out=np.zeros_like(normal), where=norm > 1e-9)

    def wall_normal(self, point: np.ndarray | list[float]) -> np.ndarray:
        """Unit floor-plane direction (x, z) away from the nearest edge of the navigable surface at a
        point; zero where it is not navigable or far from any edge."""
        node = self.node_at(point)
        return self._normals[node].copy() if node >= 0 else np.zeros(2)

    def filter_step(self, start: np.ndarray, end: np.ndarray, allow_sliding: bool = True) -> tuple[np.ndarray, bool]:
        """Move from world point ``start`` towards ``end`` (its y is ignored) over the surfaces, under
        the collision rules of :meth:`PathFinder.try_step`, climbing and descending with the floor.

        Returns:
            The world point reached (at its walking height) and whether a collision happened.

        Raises:
            NavigationError: ``start`` is not on the navigable space.
        """
        s = np.asarray(start, dtype=np.float64)
        node = self.node_at(s)
        if node < 0:
            raise NavigationError(f"cannot step from {np.round(s, 3).tolist()}: it is off the navigable space")
        pos = s[[0, 2]].copy()
        delta = np.asarray(end, dtype=np.float64)[[0, 2]] - pos
        n = substep_count(float(np.linalg.norm(delta)), self.cell_size)
        step = delta / n
        collided = False
        for _ in range(n):
            nxt = self._step_node(node, pos + step)
            if nxt >= 0:
                pos, node = pos + step, nxt
                continue
            collided = True
            if not allow_sliding:
                break
            normal = self._normals[node]
            tangent = step - min(float(step @ normal), 0.0) * normal
            moved = False
            for option in (tangent, np.array([step[0], 0.0]), np.array([0.0, step[1]])):
                if np.any(option) and (nxt := self._step_node(node, pos + option)) >= 0:
                    pos, node, moved = pos + option, nxt, True
                    break
            if not moved:
                break
        return self._point_on(node, pos), collided
