"""Navigable space: the scene rasterised into a grid, islands, geodesics and shortest paths.

The grid (rows along +z, columns along +x, ``cell_size`` metres) marks a cell navigable where there is
floor under its centre and no geometry in the agent's body band (``max_climb`` .. ``height`` above the
floor) within the agent's radius. Geodesic distances are one-to-all fast-marching solutions
(scikit-fmm, second order) on the goal's island, cached per goal; shortest paths descend that field
and are then pulled taut by line-of-sight, so they are smooth polylines rather than staircases of cells.
A narrow interface in the spirit of habitat-sim's PathFinder. Single-storey: the floor is one height.
"""

from __future__ import annotations

import logging
import math
from collections import OrderedDict
from collections.abc import Callable

import numpy as np
from scipy import ndimage

from trajwp.errors import NavigationError, SceneError
from trajwp.geometry.polyline import densify_polyline, polyline_length
from trajwp.sim.config import AgentConfig, NavGridConfig
from trajwp.sim.navgrid import GridFrame, rasterise_floor, rasterise_obstacles
from trajwp.sim.raycast import RayCaster
from trajwp.sim.scene import Scene

logger = logging.getLogger(__name__)

# How far above or below the floor a query point's y may be and still be "on" it (Habitat: 0.5 m).
MAX_Y_DELTA = 0.5


def substep_count(distance: float, cell_size: float) -> int:
    """Sub-steps of at most half a cell over ``distance`` metres; a whole number of half cells (0.25 m on
    5 cm cells: 10) is not rounded up to one more by floating-point error."""
    return max(1, math.ceil(distance / (0.5 * cell_size) - 1e-9))


class PathFinder:
    """The navigability grid of a scene and the queries on it.

    Args:
        scene: the scene.
        agent: the agent's body (radius, height, max climb).
        grid: grid settings (cell size, floor tolerance, sampling).
        raycaster: an existing :class:`RayCaster` for the scene, to share Embree's build.

    Raises:
        SceneError: no navigable cell at all at the scene's floor height.
    """

    def __init__(
        self,
        scene: Scene,
        agent: AgentConfig | None = None,
        grid: NavGridConfig | None = None,
        raycaster: RayCaster | None = None,
        cache_size: int = 64,
    ) -> None:
        self.agent = agent or AgentConfig()
        self.grid = grid or NavGridConfig()
        self.floor_height = float(scene.floor_height)
        self.frame = GridFrame.around(scene, self.grid.cell_size)
        self._origin = np.asarray(self.frame.origin)
        cs = self.cell_size
        caster = raycaster or RayCaster(scene)
        self.floor = rasterise_floor(scene, self.frame, self.floor_height, self.grid.floor_tolerance, caster)
        band = (self.floor_height + self.agent.max_climb, self.floor_height + self.agent.height)
        self.occupied = rasterise_obstacles(scene, self.frame, band, self.grid.sample_spacing)
        blocked = self.occupied | ~self.floor
        # Distance (metres) from each cell centre to the nearest cell without floor or with geometry.
        self.clearance = ndimage.distance_transform_edt(~blocked) * cs
        self.navigable = self.clearance >= self.agent.radius + cs / 2
        if not self.navigable.any():
            raise SceneError(
                f"no navigable space at floor height y={self.floor_height:.2f} m "
                f"(floor cells: {int(self.floor.sum())}, occupied: {int(self.occupied.sum())})"
            )
        labels, count = ndimage.label(self.navigable)
        # Islands numbered by size, largest first (1..), as the layered space's and the Habitat backend's.
        ranked = np.argsort(-np.bincount(labels.ravel(), minlength=count + 1)[1:], kind="stable")
        rank = np.zeros(count + 1, labels.dtype)
        rank[ranked + 1] = np.arange(1, count + 1)
        self.islands = rank[labels]
        self.island_sizes = np.bincount(self.islands.ravel(), minlength=count + 1)[1:]
        self._island_slices = ndimage.find_objects(self.islands)
        inside = ndimage.distance_transform_edt(self.navigable)
        outside = ndimage.distance_transform_edt(~self.navigable)
        # Signed distance to the navigable boundary (cells, + inside); its gradient is the wall normal.
        self._normal_z, self._normal_x = np.gradient(inside - outside)
        _, (self._nearest_r, self._nearest_c) = ndimage.distance_transform_edt(~self.navigable, return_indices=True)
        self._fields: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._gradients: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._cache_size = cache_size

    # -- frames ---------------------------------------------------------------------------------

    @property
    def cell_size(self) -> float:
        return self.frame.cell_size

    @property
    def origin(self) -> np.ndarray:
        """(x, z) of the grid's corner, metres."""
        return self._origin

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the grid."""
        return self.frame.shape

    def _cells(self, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.frame.cells(xz)

    def cell_of(self, point: np.ndarray | list[float]) -> tuple[int, int]:
        """(row, col) of a world point [x, y, z] (or a floor point [x, z])."""
        xz = _xz(point)
        r, c = self._cells(xz)
        return int(r), int(c)

    def cell_centre(self, row: int, col: int) -> np.ndarray:
        """World point [x, floor, z] at a cell's centre."""
        return np.array(
            [
                self.origin[0] + (col + 0.5) * self.cell_size,
                self.floor_height,
                self.origin[1] + (row + 0.5) * self.cell_size,
            ]
        )

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, z_min, z_max) of the grid, metres (for imshow)."""
        return self.frame.extent

    def _lookup(self, grid: np.ndarray, xz: np.ndarray, fill: float | bool) -> np.ndarray:
        """Values of a per-cell ``grid`` at floor points (..., 2) [x, z]; ``fill`` off the grid."""
        rows, cols = self._cells(xz)
        inside = (rows >= 0) & (rows < self.shape[0]) & (cols >= 0) & (cols < self.shape[1])
        result = np.full(rows.shape, fill, dtype=grid.dtype)
        result[inside] = grid[rows[inside], cols[inside]]
        return result

    def navigable_xz(self, xz: np.ndarray) -> np.ndarray:
        """(...) bool: the floor points (..., 2) [x, z] lie on navigable cells (False off the grid)."""
        return self._lookup(self.navigable, xz, False)

    def clearance_xz(self, xz: np.ndarray) -> np.ndarray:
        """(...) metres from the floor points (..., 2) [x, z] to the nearest geometry or floor edge (the
        distance between cell centres of the grid; 0 off the grid)."""
        return self._lookup(self.clearance, xz, 0.0)

    def wall_normal(self, point: np.ndarray | list[float]) -> np.ndarray:
        """Unit floor-plane direction (x, z) away from the nearest edge of the navigable space at a
        point (the gradient of the signed distance to it); zero far from any edge or off the grid."""
        r, c = self.cell_of(point)
        if not (0 <= r < self.shape[0] and 0 <= c < self.shape[1]):
            return np.zeros(2)
        normal = np.array([self._normal_x[r, c], self._normal_z[r, c]])
        norm = float(np.hypot(*normal))
        return normal / norm if norm > 1e-9 else np.zeros(2)

    def is_navigable(self, point: np.ndarray | list[float]) -> bool:
        """Whether the agent can stand at [x, y, z] (y within 0.5 m of the floor); never at a NaN or
        infinite point."""
        p = np.asarray(point, dtype=np.float64)
        if not np.all(np.isfinite(p)) or abs(p[1] - self.floor_height) > MAX_Y_DELTA:
            return False
        return bool(self.navigable_xz(p[[0, 2]]))

    def snap_point(self, point: np.ndarray | list[float]) -> np.ndarray:
        """The nearest navigable point to [x, y, z] (the point itself, at floor height, if navigable).

        Raises:
            NavigationError: ``point`` is not 3 finite numbers (a NaN has no nearest point).
        """
        p = np.asarray(point, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise NavigationError(f"cannot snap {p.tolist()}: a position must be 3 finite numbers [x, y, z]")
        r, c = self.cell_of(p)
        if 0 <= r < self.shape[0] and 0 <= c < self.shape[1] and self.navigable[r, c]:
            return np.array([p[0], self.floor_height, p[2]])
        r = min(max(r, 0), self.shape[0] - 1)
        c = min(max(c, 0), self.shape[1] - 1)
        return self.cell_centre(int(self._nearest_r[r, c]), int(self._nearest_c[r, c]))

    def island_of(self, point: np.ndarray | list[float]) -> int:
        """Island label (1.., largest first) of a point, 0 if it is not navigable."""
        r, c = self.cell_of(point)
        if not (0 <= r < self.shape[0] and 0 <= c < self.shape[1]):
            return 0
        return int(self.islands[r, c])

    @property
    def largest_island(self) -> int:
        return int(np.argmax(self.island_sizes)) + 1

    def island_area(self, island: int) -> float:
        """Area of an island in m²."""
        return float(self.island_sizes[island - 1]) * self.cell_size**2

    def random_navigable_point(self, rng: np.random.Generator, island: int | None = None) -> np.ndarray:
        """A uniformly random navigable point [x, floor, z] on ``island`` (1 = the largest, the default)."""
        island = self.largest_island if island is None else island
        if not 1 <= island <= len(self.island_sizes):
            count = len(self.island_sizes)
            raise NavigationError(f"no island {island}: the islands are numbered 1 (the largest) to {count}")
        cells = np.flatnonzero(self.islands.ravel() == island)
        if len(cells) == 0:
            raise NavigationError(f"island {island} has no navigable cells")
        r, c = np.unravel_index(cells[rng.integers(len(cells))], self.shape)
        jitter = rng.uniform(-0.5, 0.5, size=2) * self.cell_size
        return self.cell_centre(int(r), int(c)) + np.array([jitter[0], 0.0, jitter[1]])

    def distance_field(self, goal: np.ndarray | list[float]) -> np.ndarray:
        """(rows, cols) geodesic distance in metres from every cell centre to ``goal`` (inf off the
        goal's island), by fast marching; cached per goal.

        Raises:
            NavigationError: the goal is not navigable.
        """
        g = np.asarray(goal, dtype=np.float64)
        key = self._goal_key(g)
        field = self._fields.get(key)
        if field is not None:
            self._fields.move_to_end(key)
            return field
        import skfmm

        island = self.island_of(g)
        if island == 0:
            raise NavigationError(f"goal {np.round(g, 3).tolist()} is not on the navigable space")
        rows, cols = self._island_slices[island - 1]
        member = self.islands[rows, cols] == island
        # Cell centres of the island's window only: the full grid is not needed per goal.
        centre_x = self.origin[0] + (np.arange(cols.start, cols.stop) + 0.5) * self.cell_size
        centre_z = self.origin[1] + (np.arange(rows.start, rows.stop) + 0.5) * self.cell_size
        radius = self.cell_size
        phi = np.hypot(centre_x[None, :] - g[0], centre_z[:, None] - g[2]) - radius
        solved = skfmm.distance(np.ma.MaskedArray(phi, ~member), dx=self.cell_size, order=2)
        field = np.full(self.shape, np.inf)
        window = field[rows, cols]
        window[member] = np.ma.getdata(solved)[member] + radius
        self._fields[key] = field
        if len(self._fields) > self._cache_size:
            evicted, _ = self._fields.popitem(last=False)
            self._gradients.pop(evicted, None)
        return field

    def _goal_key(self, goal: np.ndarray) -> tuple[int, int]:
        """Goals within a quarter cell of each other share a cached field."""
        return (int(round(goal[0] / self.cell_size * 4)), int(round(goal[2] / self.cell_size * 4)))

    def _field_at(self, field: np.ndarray, xz: np.ndarray) -> float:
        """Bilinear interpolation of a cell-centred field at a floor point, over finite neighbours."""
        f = (xz - self.origin) / self.cell_size - 0.5
        c0, r0 = int(math.floor(f[0])), int(math.floor(f[1]))
        fx, fz = f[0] - c0, f[1] - r0
        total, weight = 0.0, 0.0
        for dr, dc, w in (
            (0, 0, (1 - fx) * (1 - fz)),
            (0, 1, fx * (1 - fz)),
            (1, 0, (1 - fx) * fz),
            (1, 1, fx * fz),
        ):
            r, c = r0 + dr, c0 + dc
            if 0 <= r < self.shape[0] and 0 <= c < self.shape[1] and math.isfinite(field[r, c]) and w > 0:
                total += w * field[r, c]
                weight += w
        if weight > 0:
            return total / weight
        r, c = self._cells(xz)
        inside = 0 <= r < self.shape[0] and 0 <= c < self.shape[1]
        return float(field[r, c]) if inside else math.inf

    def geodesic_distance(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> float:
        """Geodesic distance in metres from ``start`` to ``goal`` (inf if they are on different islands).

        Raises:
            NavigationError: the start or the goal is not navigable.
        """
        s = np.asarray(start, dtype=np.float64)
        start_island, goal_island = self.island_of(s), self.island_of(goal)
        if start_island == 0:
            raise NavigationError(f"start {np.round(s, 3).tolist()} is not on the navigable space")
        if start_island != goal_island:
            self.distance_field(goal)  # raises for a goal off the navigable space
            return math.inf
        return self._field_at(self.distance_field(goal), s[[0, 2]])

    def segment_is_navigable(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight floor segment a -> b ((x, z) or [x, y, z]) stays on navigable cells."""
        return bool(self.navigable_xz(self.frame.segment_pieces(_xz(a), _xz(b))).all())

    def shortest_path(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> np.ndarray:
        """(N, 3) polyline of world points from ``start`` to ``goal`` along the navigable space, pulled
        taut (its corners touch the clearance boundary); empty (0, 3) if the goal is unreachable.

        The path follows the distance field's gradient (the geodesic flow) a cell at a time, falls back
        to a descent over neighbouring cells where the flow stalls, and is then shortened by
        line-of-sight shortcuts.
        """
        s, g = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
        field = self.distance_field(g)
        r, c = self.cell_of(s)
        if not (0 <= r < self.shape[0] and 0 <= c < self.shape[1]) or not math.isfinite(field[r, c]):
            return np.zeros((0, 3))
        key = self._goal_key(g)
        if key not in self._gradients:
            self._gradients[key] = self._field_gradient(field)
        points = self._gradient_flow(field, self._gradients[key], s[[0, 2]])
        points += self._cell_descent(field, points[-1], self.cell_of(g))
        points.append(g[[0, 2]])
        xz = np.array(self._pull_taut(points))
        return np.c_[xz[:, 0], np.full(len(xz), self.floor_height), xz[:, 1]]

    def _field_gradient(self, field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(d/dx, d/dz) of a distance field (central differences, one-sided beside unreachable cells)."""
        finite = np.isfinite(field)
        gradients = []
        for axis in (1, 0):
            before, after = np.full_like(field, np.inf), np.full_like(field, np.inf)
            if axis == 1:
                before[:, 1:], after[:, :-1] = field[:, :-1], field[:, 1:]
            else:
                before[1:], after[:-1] = field[:-1], field[1:]
            has_before, has_after = np.isfinite(before) & finite, np.isfinite(after) & finite
            with np.errstate(invalid="ignore"):
                gradients.append(
                    np.select(
                        [has_before & has_after, has_after, has_before],
                        [(after - before) / 2, after - field, field - before],
                        0.0,
                    )
                )
        return gradients[0], gradients[1]

    def _gradient_flow(
        self, field: np.ndarray, gradient: tuple[np.ndarray, np.ndarray], start: np.ndarray
    ) -> list[np.ndarray]:
        """Floor points from ``start`` down the field's ``gradient`` (d/dx, d/dz), a cell apart, until
        near the goal or the flow stalls."""
        grad_x, grad_z = gradient
        pos, points = start.copy(), [start.copy()]
        r, c = self._cells(pos)
        for _ in range(int(4 * field[r, c] / self.cell_size) + 16):
            r, c = self._cells(pos)
            if field[r, c] <= 2 * self.cell_size:
                break
            direction = np.array([grad_x[r, c], grad_z[r, c]])
            norm = float(np.hypot(*direction))
            if norm < 1e-9:
                break
            step = -self.cell_size * direction / norm
            candidate = pos + step
            cr, cc = self._cells(candidate)
            if not self.navigable[cr, cc]:
                # Round a corner: keep the part of the step along the clearance boundary.
                normal = np.array([self._normal_x[r, c], self._normal_z[r, c]])
                normal /= max(float(np.hypot(*normal)), 1e-12)
                candidate = pos + (step - min(float(step @ normal), 0.0) * normal)
                cr, cc = self._cells(candidate)
            if not self.navigable[cr, cc] or field[cr, cc] > field[r, c]:
                break
            pos = candidate
            points.append(pos)
        return points

    def _cell_descent(self, field: np.ndarray, start: np.ndarray, goal_cell: tuple[int, int]) -> list[np.ndarray]:
        """Cell centres from ``start`` to the goal's cell by steepest descent over 8 neighbours (no
        corner cutting); empty when ``start`` is already next to the goal."""
        r, c = (int(v) for v in self._cells(start))
        centres: list[np.ndarray] = []
        padded = np.pad(field, 1, constant_values=np.inf)
        steps = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])
        for _ in range(int(self.navigable.sum())):
            if (r, c) == goal_cell or field[r, c] <= self.cell_size:
                break
            block = padded[r : r + 3, c : c + 3]
            window = block.ravel()[[0, 1, 2, 3, 5, 6, 7, 8]]
            sides = [
                block[0, 1] + block[1, 0],
                block[0, 1] + block[1, 2],
                block[2, 1] + block[1, 0],
                block[2, 1] + block[1, 2],
            ]
            window[[0, 2, 5, 7]] = np.where(np.isfinite(sides), window[[0, 2, 5, 7]], np.inf)
            k = int(np.argmin(window))
            if not window[k] < field[r, c]:
                break
            r, c = r + int(steps[k, 0]), c + int(steps[k, 1])
            centres.append(self.cell_centre(r, c)[[0, 2]])
        return centres

    def _farthest_visible_chain(self, points: list[np.ndarray]) -> list[np.ndarray]:
        """From each kept vertex, the farthest later point it sees (:func:`farthest_visible`)."""
        chain = farthest_visible(len(points), lambda i, j: self.segment_is_navigable(points[i], points[j]))
        return [points[k] for k in chain]

    def _pull_taut(self, points: list[np.ndarray], passes: int = 3) -> list[np.ndarray]:
        """Shorten a walkable polyline of floor points by repeated line-of-sight shortcuts: each pass
        keeps the farthest visible point from every vertex, then resamples the result every cell so the
        next pass can cut its corners closer."""
        taut = self._farthest_visible_chain(points)
        for _ in range(passes - 1):
            shorter = self._farthest_visible_chain(densify_polyline(taut, self.cell_size))
            if len(shorter) >= len(taut) and polyline_length(shorter) >= polyline_length(taut) - 1e-9:
                break
            taut = shorter
        return taut

    def try_step(self, start: np.ndarray, end: np.ndarray, allow_sliding: bool = True) -> tuple[np.ndarray, bool]:
        """Move a floor point (x, z) towards ``end`` under the collision rules.

        Sub-steps of half a cell; a sub-step into a non-navigable cell is a collision. With sliding the
        motion loses its component into the wall (the normal is the gradient of the signed distance to
        the navigable boundary) and continues along it, as habitat-sim's navmesh sliding does; without
        sliding the agent stops at the last free sub-step.

        Returns:
            The floor point (x, z) reached, and whether a collision happened.
        """
        pos = np.array(start, dtype=np.float64)
        delta = np.asarray(end, dtype=np.float64) - pos
        n = substep_count(float(np.linalg.norm(delta)), self.cell_size)
        step = delta / n
        collided = False
        for _ in range(n):
            candidate = pos + step
            if self.navigable_xz(candidate):
                pos = candidate
                continue
            collided = True
            if not allow_sliding:
                break
            r, c = self._cells(pos)
            normal = np.array([self._normal_x[r, c], self._normal_z[r, c]])
            norm = np.linalg.norm(normal)
            moved = False
            if norm > 0:
                normal /= norm
                into = float(step @ normal)
                tangent = step - min(into, 0.0) * normal
                if self.navigable_xz(pos + tangent):
                    pos = pos + tangent
                    moved = True
            if not moved:
                for axis_step in (np.array([step[0], 0.0]), np.array([0.0, step[1]])):
                    if np.any(axis_step) and self.navigable_xz(pos + axis_step):
                        pos = pos + axis_step
                        moved = True
                        break
            if not moved:
                break
        return pos, collided

    def filter_step(self, start: np.ndarray, end: np.ndarray, allow_sliding: bool = True) -> tuple[np.ndarray, bool]:
        """:meth:`try_step` on world points [x, y, z] (y ignored), as habitat-sim's ``try_step`` takes
        them; the point reached is at floor height."""
        end_xz, collided = self.try_step(
            np.asarray(start, float)[[0, 2]], np.asarray(end, float)[[0, 2]], allow_sliding
        )
        return np.array([end_xz[0], self.floor_height, end_xz[1]]), collided


def farthest_visible(n: int, sees: Callable[[int, int], bool]) -> list[int]:
    """Indices of a chain through points 0 .. n-1 that jumps from each kept point to the farthest
    later one it ``sees`` (galloping, then bisection), 0 and n - 1 included: line-of-sight
    shortcuts of a walkable polyline."""
    chain, i = [0], 0
    while i < n - 1:
        good, stride = i + 1, 1
        while good + stride < n and sees(i, good + stride):
            good += stride
            stride *= 2
        lo, hi = good, min(good + stride, n - 1)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if sees(i, mid):
                lo = mid
            else:
                hi = mid
        if hi > lo and sees(i, hi):
            lo = hi
        chain.append(lo)
        i = lo
    return chain


def _xz(point: np.ndarray | list[float]) -> np.ndarray:
    p = np.asarray(point, dtype=np.float64)
    return p[[0, 2]] if p.shape[-1] == 3 else p
