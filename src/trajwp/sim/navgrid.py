"""Rasterising a scene into the navigability grid's layers: floor and obstacles.

The grid's rows run along +z and its columns along +x, ``cell_size`` metres apart, from ``origin``
(the (x, z) of its corner). Floor: a downward ray from ``tolerance`` above the floor height hits a
near-horizontal surface within ``tolerance`` of it. Obstacles: any geometry in the agent's body band,
found by sampling every triangle that crosses the band finely enough to leave a point in each cell it
touches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from trajwp.sim.raycast import RayCaster
from trajwp.sim.scene import Scene

# Vertical spacing of the points sampled on triangles: fine enough that any triangle crossing the
# agent's body band leaves a point inside it.
_VERTICAL_SAMPLE_SPACING = 0.25


def surface_points(triangles: np.ndarray, spacing: float) -> np.ndarray:
    """Points on triangles, at most ``spacing`` apart horizontally and 0.25 m vertically.

    Args:
        triangles: (F, 3, 3) vertex positions, metres.

    Returns:
        (P, 3) float32 points: a lattice over each triangle, its vertices included.
    """
    a = triangles[:, 0].astype(np.float64)
    e1 = triangles[:, 1] - a
    e2 = triangles[:, 2] - a
    scale = np.array([1.0 / spacing, 1.0 / _VERTICAL_SAMPLE_SPACING, 1.0 / spacing])
    n1 = np.maximum(1, np.ceil(np.linalg.norm(e1 * scale, axis=1))).astype(np.int64)
    n2 = np.maximum(1, np.ceil(np.linalg.norm(e2 * scale, axis=1))).astype(np.int64)
    counts = (n1 + 1) * (n2 + 1)
    tri = np.repeat(np.arange(len(triangles)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    u = (local // (n2[tri] + 1)) / n1[tri]
    v = (local % (n2[tri] + 1)) / n2[tri]
    keep = u + v <= 1.0 + 1e-9
    tri, u, v = tri[keep], u[keep, None], v[keep, None]
    return (a[tri] + u * e1[tri] + v * e2[tri]).astype(np.float32)


BOUNDARY_TIE = 1e-9  # cells


@dataclass(frozen=True)
class GridFrame:
    """Where the grid lies: ``origin`` (x, z) of its corner in metres, ``cell_size``, ``shape`` (rows, cols)."""

    origin: tuple[float, float]
    cell_size: float
    shape: tuple[int, int]

    @classmethod
    def around(cls, scene: Scene, cell_size: float, margin_cells: int = 2) -> GridFrame:
        """A frame covering the scene's floor-plane bounds with a margin."""
        lo, hi = scene.bounds
        pad = margin_cells * cell_size
        shape = (
            math.ceil((hi[2] - lo[2]) / cell_size) + 2 * margin_cells,
            math.ceil((hi[0] - lo[0]) / cell_size) + 2 * margin_cells,
        )
        return cls((float(lo[0] - pad), float(lo[2] - pad)), cell_size, shape)

    def cells(self, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) integer cells of (..., 2) floor points (x, z); may be out of the grid.

        A point on a cell boundary belongs to the upper cell however it was computed: the offset of
        ``BOUNDARY_TIE`` cells outweighs rounding, so stepping half a cell from a cell centre (as the
        rollouts and ``try_step`` do, by different sums) lands in the same cell.
        """
        offset = np.asarray(xz, dtype=np.float64) - self.origin
        # a point far off the grid (1e308) keeps its side, two cells beyond the edge, rather than
        # overflowing the division and the cast; a point on or near the grid is not touched
        low, high = self._reach
        offset = np.minimum(np.maximum(offset, low), high)
        cells = np.floor(offset / self.cell_size + BOUNDARY_TIE).astype(np.int64)
        return cells[..., 1], cells[..., 0]

    @cached_property
    def _reach(self) -> tuple[np.ndarray, np.ndarray]:
        """The (x, z) offsets from the origin that :meth:`cells` brings farther points to."""
        cells = np.array([self.shape[1], self.shape[0]], dtype=np.float64)
        return np.full(2, -2.0 * self.cell_size), (cells + 2.0) * self.cell_size

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, z_min, z_max) of the grid, metres (for imshow)."""
        x0, z0 = self.origin
        return (x0, x0 + self.shape[1] * self.cell_size, z0, z0 + self.shape[0] * self.cell_size)

    def segment_pieces(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(P + 1, 2) the midpoints of the pieces the floor segment a -> b (x, z) splits into where it
        crosses grid lines, then b: one point in every cell the segment passes through, in order
        (exact, unlike sampling at a fixed spacing)."""
        ga = (a - np.asarray(self.origin)) / self.cell_size
        gb = (b - np.asarray(self.origin)) / self.cell_size
        crossings = [np.zeros(1), np.ones(1)]
        for axis in (0, 1):
            lo, hi = sorted((ga[axis], gb[axis]))
            lines = np.arange(math.floor(lo) + 1, math.ceil(hi))
            if len(lines) and gb[axis] != ga[axis]:
                crossings.append((lines - ga[axis]) / (gb[axis] - ga[axis]))
        t = np.unique(np.concatenate(crossings))
        return np.vstack([a + (0.5 * (t[:-1] + t[1:]))[:, None] * (b - a), b[None]])

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) x and z of every cell centre, metres."""
        rows, cols = np.indices(self.shape)
        return self.origin[0] + (cols + 0.5) * self.cell_size, self.origin[1] + (rows + 0.5) * self.cell_size


def rasterise_floor(
    scene: Scene, frame: GridFrame, floor_height: float, tolerance: float, caster: RayCaster
) -> np.ndarray:
    """(rows, cols) bool: floor under the cell centre, within ``tolerance`` metres of ``floor_height``."""
    x, z = frame.centres()
    origins = np.stack([x.ravel(), np.full(x.size, floor_height + tolerance), z.ravel()], axis=1)
    directions = np.tile(np.array([0.0, -1.0, 0.0], np.float32), (x.size, 1))
    t, tri = caster.cast(origins, directions)
    hit = (tri >= 0) & (t <= 2 * tolerance)
    hit[hit] &= np.abs(scene.face_normals[tri[hit], 1]) > 0.7
    return hit.reshape(frame.shape)


def rasterise_obstacles(scene: Scene, frame: GridFrame, band: tuple[float, float], spacing: float) -> np.ndarray:
    """(rows, cols) bool: the cell holds geometry with lo < y <= hi, ``band`` = (lo, hi) in metres."""
    band_lo, band_hi = band
    triangles = scene.vertices[scene.faces]
    y = triangles[:, :, 1]
    candidates = triangles[(y.max(axis=1) > band_lo) & (y.min(axis=1) <= band_hi)]
    occupied = np.zeros(frame.shape, bool)
    chunk = 20000
    for start in range(0, len(candidates), chunk):
        points = surface_points(candidates[start : start + chunk], spacing)
        points = points[(points[:, 1] > band_lo) & (points[:, 1] <= band_hi)]
        rows, cols = frame.cells(points[:, [0, 2]])
        inside = (rows >= 0) & (rows < frame.shape[0]) & (cols >= 0) & (cols < frame.shape[1])
        occupied[rows[inside], cols[inside]] = True
    return occupied
