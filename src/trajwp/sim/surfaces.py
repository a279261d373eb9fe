"""The layered navigable space: every walkable surface of every floor-grid cell, and how they join.

A scan of a house is not one floor: storeys stack, stairs climb between them, a table top is a surface
of its own. Per cell of the floor grid (:class:`~trajwp.sim.navgrid.GridFrame`), a column of downward
rays finds every surface under the cell centre. A surface facing up (within 45°) is a *node* where the body
fits on it: the next surface above is higher than the agent (1.5 m) and no geometry lies in its body
band (``max_climb`` .. ``height`` above it) anywhere in the cell (the triangles are sampled, as for
the single-storey grid). A surface with another within ``max_climb`` above it (a rug, a threshold) is
replaced by that one.

Two nodes of neighbouring cells are joined where their heights differ by at most ``max_climb``: the
steps of a staircase join, a 0.3 m ledge does not. Two nodes of one cell are at least the body's
height apart, so a node has at most one neighbour per direction and the surfaces form a 2-D manifold
of cells, on which :mod:`trajwp.sim.marching` runs fast marching.

A node is navigable where its clearance, the chamfer distance over the manifold to the nearest
blocked node or missing neighbour (a wall, a ledge, a hole), is at least ``radius + cell/2``: the rule
of the single-storey grid, whose Euclidean distance transform agrees with the chamfer one at this
radius. Walking heights are the surface heights box-filtered along both axes over connected nodes
(two passes of 0.35 m), which turns a staircase into the ramp Habitat's navmesh lays over it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from trajwp.errors import SceneError
from trajwp.sim.config import AgentConfig, NavGridConfig
from trajwp.sim.marching import dijkstra
from trajwp.sim.navgrid import GridFrame, surface_points
from trajwp.sim.raycast import RayCaster
from trajwp.sim.scene import Scene

logger = logging.getLogger(__name__)

# (drow, dcol) of the 8 neighbour directions: +x, -x, +z, -z, then the diagonals.
DIRECTIONS = np.array([(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)], np.int64)
DIRECTION_LENGTH = np.hypot(DIRECTIONS[:, 0], DIRECTIONS[:, 1])
# Columns of the neighbour table fast marching takes: -x, +x, -z, +z.
AXIS_COLUMNS = [1, 0, 3, 2]
MAX_SURFACES_PER_CELL = 24  # downward hits followed per column
RAY_RESTART = 1e-3  # metres below a hit where the next ray of the column starts
WALK_FILTER_M = 0.35  # width of the box filter over walking heights
CLEARANCE_RANGE_M = 2.0  # clearance is computed up to this distance


@dataclass
class LayeredGrid:
    """The nodes of a layered navigable space and their connections.

    Attributes:
        frame: the floor grid.
        node_of: (L, rows, cols) int64 node id of the l-th node (by height) of each cell, -1 for none.
        cell: (N, 2) int64 (row, col) of every node.
        surface_y: (N,) float64 height of the surface, metres.
        walk_y: (N,) float64 walking height (the smoothed surface), metres.
        neighbours: (N, 8) int64 node in each of :data:`DIRECTIONS`, -1 where none joins.
        blocked: (N,) bool geometry in the body band above the node.
        clearance: (N,) float64 metres to the nearest blocked node or missing neighbour (capped at
            :data:`CLEARANCE_RANGE_M`).
        navigable: (N,) bool the agent can stand on the node.
    """

    frame: GridFrame
    node_of: np.ndarray
    cell: np.ndarray
    surface_y: np.ndarray
    walk_y: np.ndarray
    neighbours: np.ndarray
    blocked: np.ndarray
    clearance: np.ndarray
    navigable: np.ndarray

    ARRAYS = ("node_of", "cell", "surface_y", "walk_y", "neighbours", "blocked", "clearance", "navigable")

    @property
    def size(self) -> int:
        return len(self.cell)

    def centres(self, nodes: np.ndarray) -> np.ndarray:
        """(..., 3) world points [x, walk_y, z] of node centres."""
        rc = self.cell[nodes]
        x = self.frame.origin[0] + (rc[..., 1] + 0.5) * self.frame.cell_size
        z = self.frame.origin[1] + (rc[..., 0] + 0.5) * self.frame.cell_size
        return np.stack([x, self.walk_y[nodes], z], axis=-1)


def _column_hits(scene: Scene, frame: GridFrame, caster: RayCaster) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every surface under every cell centre, top down.

    Returns:
        cell: (H,) int64 flat cell index; y: (H,) float64 height; facing_up: (H,) bool (normal_y > 0.7:
        a floor seen from above, as Recast's walkable slope; the underside of a solid is not), in the
        order found (per cell, from the top).
    """
    x, z = frame.centres()
    facing_up = scene.outward_normal_y > 0.7
    top = float(scene.bounds[1, 1]) + 1.0
    alive = np.arange(x.size)
    y_start = np.full(x.size, top)
    cells, heights, flat = [], [], []
    down = np.array([0.0, -1.0, 0.0], np.float32)
    xr, zr = x.ravel(), z.ravel()
    for _ in range(MAX_SURFACES_PER_CELL):
        if len(alive) == 0:
            break
        origins = np.stack([xr[alive], y_start[alive], zr[alive]], axis=1)
        t, tri = caster.cast(origins, np.tile(down, (len(alive), 1)))
        hit = tri >= 0
        alive, t, tri = alive[hit], t[hit], tri[hit]
        y_hit = y_start[alive] - t
        cells.append(alive)
        heights.append(y_hit)
        flat.append(facing_up[tri])
        y_start[alive] = y_hit - RAY_RESTART
    if not cells:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool)
    return np.concatenate(cells), np.concatenate(heights), np.concatenate(flat)


def _standable_surfaces(
    cell: np.ndarray, y: np.ndarray, horizontal: np.ndarray, agent: AgentConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The (cell, y) of surfaces with room for the body above (see the module docstring)."""
    order = np.lexsort((-y, cell))  # per cell, from the top
    cell, y, horizontal = cell[order], y[order], horizontal[order]
    same_cell_above = np.r_[False, cell[1:] == cell[:-1]]
    gap = np.where(same_cell_above, np.r_[np.inf, y[:-1] - y[1:]], np.inf)
    keep = horizontal & (gap > agent.height)
    return cell[keep], y[keep]


def _node_tables(frame: GridFrame, cell: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``node_of`` (L, rows, cols) and (N, 2) node cells; nodes numbered by level (the l-th surface from
    the bottom of its cell) then cell, so that a storey's nodes lie together in memory."""
    order = np.lexsort((y, cell))
    cell, y = cell[order], y[order]
    first = np.r_[True, cell[1:] != cell[:-1]]
    start = np.maximum.accumulate(np.where(first, np.arange(len(cell)), 0))
    level = np.arange(len(cell)) - start
    by_level = np.lexsort((cell, level))
    cell, y, level = cell[by_level], y[by_level], level[by_level]
    levels = int(level.max()) + 1 if len(level) else 1
    node_of = np.full((levels, frame.shape[0] * frame.shape[1]), -1, np.int64)
    node_of[level, cell] = np.arange(len(cell))
    rows, cols = np.divmod(cell, frame.shape[1])
    return node_of.reshape(levels, *frame.shape), np.stack([rows, cols], axis=1), y


def _neighbour_table(node_of: np.ndarray, cell: np.ndarray, y: np.ndarray, max_climb: float) -> np.ndarray:
    """(N, 8) the node of each neighbouring cell within ``max_climb`` of a node's height."""
    levels, rows, cols = node_of.shape
    neighbours = np.full((len(cell), len(DIRECTIONS)), -1, np.int64)
    r, c = cell[:, 0], cell[:, 1]
    for k, (dr, dc) in enumerate(DIRECTIONS):
        rr, cc = r + dr, c + dc
        inside = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        best = np.full(len(cell), np.inf)
        for level in range(levels):
            other = np.full(len(cell), -1, np.int64)
            other[inside] = node_of[level, rr[inside], cc[inside]]
            step = np.where(other >= 0, np.abs(y[np.maximum(other, 0)] - y), np.inf)
            take = (step <= max_climb + 1e-9) & (step < best)
            neighbours[take, k] = other[take]
            best[take] = step[take]
    return neighbours


def edge_points(triangles: np.ndarray, spacing: float) -> np.ndarray:
    """(P, 3) points along the three edges of every triangle, at most ``spacing`` apart, vertices included."""
    starts = triangles.astype(np.float64)
    ends = np.roll(starts, -1, axis=1)
    a, b = starts.reshape(-1, 3), ends.reshape(-1, 3)
    counts = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / spacing)).astype(np.int64)
    edge = np.repeat(np.arange(len(a)), counts)
    t = (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)) / counts[edge]
    return (a[edge] + t[:, None] * (b[edge] - a[edge])).astype(np.float32)


def _band_blocked(
    scene: Scene, frame: GridFrame, node_of: np.ndarray, y: np.ndarray, agent: AgentConfig, spacing: float
) -> np.ndarray:
    """(N,) bool: some geometry lies in the cell with y_node + max_climb < y <= y_node + height.

    Steep triangles (walls) are sampled all over; a flat one only along its edges, since where it
    covers a cell centre the column of rays has already found it above the node."""
    levels = node_of.shape[0]
    flat_nodes = node_of.reshape(levels, -1)
    node_y = np.where(flat_nodes >= 0, y[np.maximum(flat_nodes, 0)], np.nan)
    blocked = np.zeros(len(y), bool)
    triangles = scene.vertices[scene.faces]
    low = float(np.nanmin(node_y)) + agent.max_climb if np.isfinite(node_y).any() else 0.0
    high = float(np.nanmax(node_y)) + agent.height if np.isfinite(node_y).any() else 0.0
    ys = triangles[:, :, 1]
    inside_band = (ys.max(axis=1) > low) & (ys.min(axis=1) <= high)
    flat = np.abs(scene.face_normals[:, 1]) > 0.7
    steep, level = triangles[inside_band & ~flat], triangles[inside_band & flat]
    chunks = [(steep[k : k + 20000], surface_points) for k in range(0, len(steep), 20000)]
    chunks += [(level[k : k + 20000], edge_points) for k in range(0, len(level), 20000)]
    for chunk, sampler in chunks:
        points = sampler(chunk, spacing)
        rows, cols = frame.cells(points[:, [0, 2]])
        inside = (rows >= 0) & (rows < frame.shape[0]) & (cols >= 0) & (cols < frame.shape[1])
        flat = rows[inside] * frame.shape[1] + cols[inside]
        py = points[inside, 1].astype(np.float64)
        for level in range(levels):
            ny = node_y[level, flat]
            hit = (py > ny + agent.max_climb) & (py <= ny + agent.height)
            blocked[flat_nodes[level, flat[hit]]] = True
    return blocked


def _walking_heights(neighbours: np.ndarray, y: np.ndarray, cell_size: float) -> np.ndarray:
    """Surface heights box-filtered along x then z over connected nodes, twice (see the docstring)."""
    half = max(1, round(WALK_FILTER_M / cell_size / 2))
    out = y.copy()
    nodes = np.arange(len(y))
    for _pass in range(2):
        for plus, minus in ((0, 1), (2, 3)):
            total, count = out.copy(), np.ones(len(y))
            for column in (plus, minus):
                walker = nodes
                for _step in range(half):
                    walker = np.where(walker >= 0, neighbours[np.maximum(walker, 0), column], -1)
                    valid = walker >= 0
                    total[valid] += out[walker[valid]]
                    count[valid] += 1
            out = total / count
    return out


def build_layered_grid(
    scene: Scene, agent: AgentConfig, grid: NavGridConfig, caster: RayCaster | None = None
) -> LayeredGrid:
    """The layered navigable space of a scene (see the module docstring).

    Raises:
        SceneError: the scene has no surface the agent can stand on.
    """
    caster = caster or RayCaster(scene)
    frame = GridFrame.around(scene, grid.cell_size)
    hits = _column_hits(scene, frame, caster)
    cell, y = _standable_surfaces(*hits, agent)
    if len(cell) == 0:
        flat = int(hits[2].sum())
        raise SceneError(
            f"no walkable surface: of {len(hits[0])} surfaces under the grid, {flat} are horizontal and none "
            f"has {agent.height} m of room above it (is the up axis right?)"
        )
    node_of, cells, y = _node_tables(frame, cell, y)
    neighbours = _neighbour_table(node_of, cells, y, agent.max_climb)
    blocked = _band_blocked(scene, frame, node_of, y, agent, grid.sample_spacing)
    cs = grid.cell_size
    missing = neighbours < 0
    seed_values = np.where(blocked, 0.0, np.where(missing, DIRECTION_LENGTH, np.inf).min(axis=1))
    seeds = np.flatnonzero(np.isfinite(seed_values))
    clearance_cells = dijkstra(
        neighbours, DIRECTION_LENGTH.astype(np.float64), seeds, seed_values[seeds], CLEARANCE_RANGE_M / cs
    )
    clearance = np.minimum(clearance_cells * cs, CLEARANCE_RANGE_M)
    navigable = ~blocked & (clearance >= agent.radius + cs / 2)
    if not navigable.any():
        raise SceneError(
            f"no navigable space: {len(y)} surfaces have room above them but none is {agent.radius} m "
            f"clear of geometry ({int(blocked.sum())} have geometry in the body band; is the up axis right?)"
        )
    walk_y = _walking_heights(neighbours, y, cs)
    logger.info(
        "layered navigable space: %d nodes on up to %d levels, %d navigable", len(y), len(node_of), navigable.sum()
    )
    return LayeredGrid(frame, node_of, cells, y, walk_y, neighbours, blocked, clearance, navigable)


def navigable_components(layers: LayeredGrid) -> np.ndarray:
    """(N,) int64 island label (1..) of every navigable node over 4-connected joins, 0 elsewhere;
    labels numbered by size, largest first."""
    n = layers.size
    source, target = [], []
    for column in range(4):
        other = layers.neighbours[:, column]
        keep = (other >= 0) & layers.navigable & layers.navigable[np.maximum(other, 0)]
        source.append(np.flatnonzero(keep))
        target.append(other[keep])
    src, dst = np.concatenate(source), np.concatenate(target)
    graph = sparse.coo_matrix((np.ones(len(src), np.int8), (src, dst)), shape=(n, n)).tocsr()
    _, labels = csgraph.connected_components(graph, directed=False)
    labels = labels.astype(np.int64)
    labels[~layers.navigable] = -1
    kept = labels[labels >= 0]
    counts = np.bincount(kept)
    ranked = np.argsort(-counts, kind="stable")
    rank = np.zeros(len(counts), np.int64)
    rank[ranked] = np.arange(1, len(counts) + 1)
    rank[counts == 0] = 0
    out = np.zeros(n, np.int64)
    out[labels >= 0] = rank[labels[labels >= 0]]
    return out


def ramp_spacing(layers: LayeredGrid) -> tuple[np.ndarray, np.ndarray]:
    """The neighbour table fast marching takes ((N, 4): -x, +x, -z, +z over navigable nodes) and the
    3-D distance in metres to each neighbour at walking heights."""
    axes = layers.neighbours[:, AXIS_COLUMNS].copy()
    axes[~layers.navigable] = -1
    axes[(axes >= 0) & ~layers.navigable[np.maximum(axes, 0)]] = -1
    rise = layers.walk_y[np.maximum(axes, 0)] - layers.walk_y[:, None]
    spacing = np.sqrt(layers.frame.cell_size**2 + rise**2)
    return axes, spacing
