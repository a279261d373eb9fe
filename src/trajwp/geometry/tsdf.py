"""The local 2-D truncated signed distance field (TSDF) built from one panoramic depth observation.

Used twice: by Algorithm 1 of the appendix (clearance refinement of the training trajectories) and by
the TWP's inference-time guidance (§4.1, the cost J_safe of NaviDiffusor). The map is egocentric (see
:mod:`trajwp.geometry.polar`): ``size`` x ``size`` metres with the agent at the centre, row ``i`` at
forward y = (i + 0.5)·res − size/2 and column ``j`` at right x = (j + 0.5)·res − size/2.

Construction, for every pixel of the 12 views (pinhole cameras, depth along the optical axis):

1. back-project to the horizontal distance r and the height above the floor h = camera_height + y;
2. a pixel with h in [min_height, max_height] (the agent's body band: low obstacles count, the floor
   does not) is an obstacle point and marks its cell **occupied**;
3. **observed free space** is carved along every image column (a vertical plane through the camera,
   one azimuth): up to the nearest obstacle point of that column, or, with none, up to the farthest
   floor point (h < min_height) it sees; a column that sees neither observes nothing;
4. the remaining cells are **unknown** (behind obstacles, beyond the observed range). With
   ``unknown_as_occupied`` (the default) they count as obstacles: what cannot be seen cannot be
   reached in a straight line from here, so a low wall one sees over is as solid as a high one;
   otherwise they count as free;
5. the signed distance, from Euclidean distance transforms between cell centres (see
   :func:`signed_distance`), is positive in free cells and negative in the others, and clipped to
   [−truncation, +truncation].

Sampling (:func:`sample_tsdf`) is torch ``grid_sample``: bilinear, batched, differentiable in the points,
padded by the border value outside the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage

from trajwp.errors import ObservationError, require, require_finite_fields
from trajwp.geometry.polar import egocentric_to_world, world_to_egocentric


@dataclass(frozen=True)
class TSDFConfig:
    """Settings of the local TSDF (metres).

    Attributes:
        size: side of the square egocentric map (6.4: the 3.25 m polar grid with a margin).
        resolution: cell side (0.05, the navigability grid's).
        truncation: |signed distance| is clipped to this; farther from any obstacle the field is flat.
        min_height, max_height: the body band above the floor in which depth points are obstacles
            (the agent's max climb 0.2 and height 1.5, as the navigability grid).
        unknown_as_occupied: unobserved cells count as obstacles (True) or as free space (False).
    """

    size: float = 6.4
    resolution: float = 0.05
    truncation: float = 1.0
    min_height: float = 0.2
    max_height: float = 1.5
    unknown_as_occupied: bool = True

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require(self.resolution > 0, owner, "resolution", self.resolution, "> 0 metres")
        cells = self.size / self.resolution
        require(
            self.size > 0 and abs(cells - round(cells)) < 1e-6,
            owner,
            "size",
            self.size,
            f"a positive multiple of resolution ({self.resolution})",
        )
        require(self.truncation > 0, owner, "truncation", self.truncation, "> 0 metres")
        require(0 <= self.min_height < self.max_height, owner, "max_height", self.max_height, "> min_height >= 0")

    @property
    def cells(self) -> int:
        """Cells along each side of the map."""
        return round(self.size / self.resolution)


@dataclass(frozen=True)
class LocalTSDF:
    """A local TSDF and its metadata.

    Attributes:
        values: (H, W) float32 signed distance, metres (rows forward, columns right, agent at the centre).
        resolution: cell side, metres.
        agent_xz: (2,) world floor position [x, z] of the map's centre (the agent), metres.
        heading: the agent's Habitat yaw, radians; with ``agent_xz`` it fixes the egocentric frame.
        occupied: (H, W) bool cells holding an obstacle point (None when loaded from values only).
        observed_free: (H, W) bool cells observed free (None when loaded from values only).
    """

    values: np.ndarray
    resolution: float
    agent_xz: np.ndarray
    heading: float
    occupied: np.ndarray | None = None
    observed_free: np.ndarray | None = None

    @property
    def size(self) -> float:
        """Side of the map, metres."""
        return self.values.shape[0] * self.resolution

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) egocentric metres, for ``imshow(origin="lower")``."""
        half = self.size / 2.0
        return (-half, half, -half, half)

    def ego_to_map(self, ego: np.ndarray) -> np.ndarray:
        """Egocentric points (..., 2) [right, forward] -> continuous map coordinates (..., 2) [row, col]
        (cell (i, j) spans [i, i + 1) x [j, j + 1))."""
        ego = np.asarray(ego, dtype=np.float64)
        half = self.size / 2.0
        return np.stack([(ego[..., 1] + half) / self.resolution, (ego[..., 0] + half) / self.resolution], axis=-1)

    def world_to_map(self, xz: np.ndarray) -> np.ndarray:
        """World floor points (..., 2) [x, z] -> continuous map coordinates (..., 2) [row, col]."""
        return self.ego_to_map(world_to_egocentric(xz, self.agent_xz, self.heading))

    def world_to_ego(self, xz: np.ndarray) -> np.ndarray:
        """World floor points (..., 2) [x, z] -> egocentric points (..., 2) of this map's frame."""
        return world_to_egocentric(xz, self.agent_xz, self.heading)

    def ego_to_world(self, ego: np.ndarray) -> np.ndarray:
        """Egocentric points (..., 2) of this map's frame -> world floor points (..., 2) [x, z]."""
        return egocentric_to_world(ego, self.agent_xz, self.heading)

    def in_bounds(self, ego: np.ndarray) -> np.ndarray:
        """(...) bool: the egocentric points lie on the map."""
        rc = self.ego_to_map(ego)
        n = self.values.shape[0]
        return np.all((rc >= 0) & (rc < n), axis=-1)

    def value_and_gradient(self, ego: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TSDF values (P,) and their gradients (P, 2) (per metre, egocentric [d/dright, d/dforward]) at
        points (P, 2): the bilinear field of :func:`sample_tsdf`, evaluated in numpy (the same numbers as
        torch's autograd through it, without its per-call cost)."""
        ego = np.asarray(ego, dtype=np.float64).reshape(-1, 2)
        n, res, half = self.values.shape[0], self.resolution, self.size / 2.0
        v = self.values.astype(np.float64, copy=False)
        # Continuous pixel-centre coordinates, clamped to the border as grid_sample's "border" padding.
        u_raw = (ego[:, 0] + half) / res - 0.5
        w_raw = (ego[:, 1] + half) / res - 0.5
        u, w = np.clip(u_raw, 0, n - 1), np.clip(w_raw, 0, n - 1)
        j0 = np.minimum(np.floor(u).astype(np.int64), n - 2)
        i0 = np.minimum(np.floor(w).astype(np.int64), n - 2)
        fx, fy = u - j0, w - i0
        v00, v01, v10, v11 = v[i0, j0], v[i0, j0 + 1], v[i0 + 1, j0], v[i0 + 1, j0 + 1]
        value = (1 - fy) * ((1 - fx) * v00 + fx * v01) + fy * ((1 - fx) * v10 + fx * v11)
        d_dx = ((1 - fy) * (v01 - v00) + fy * (v11 - v10)) / res
        d_dy = ((1 - fx) * (v10 - v00) + fx * (v11 - v01)) / res
        d_dx[(u_raw < 0) | (u_raw > n - 1)] = 0.0
        d_dy[(w_raw < 0) | (w_raw > n - 1)] = 0.0
        return value, np.stack([d_dx, d_dy], axis=1)


def sample_tsdf(tsdf: torch.Tensor, points: torch.Tensor, size: float) -> torch.Tensor:
    """Bilinear TSDF values at egocentric points, differentiable in ``points``.

    Args:
        tsdf: (B, H, W) signed distances, metres (rows forward, columns right, agent at the centre).
        points: (B, P, 2) egocentric [right, forward] metres.
        size: side of the map in metres.

    Returns:
        (B, P) values; points off the map take the value of the nearest border cell.
    """
    grid = (points / (size / 2.0)).unsqueeze(1)  # (B, 1, P, 2): x -> columns, y -> rows, in [-1, 1]
    sampled = F.grid_sample(tsdf.unsqueeze(1), grid, mode="bilinear", padding_mode="border", align_corners=False)
    return sampled[:, 0, 0, :]


@dataclass(frozen=True)
class _PanoramaGeometry:
    """Per-pixel constants of a panorama rig: tangents, and the cell -> image column lookup."""

    y_tangent: np.ndarray  # (N,) per image row: camera-frame y / depth (up positive)
    range_factor: np.ndarray  # (N,) per image column: horizontal distance / depth
    sin_azimuth: np.ndarray  # (V, N) per column: sine of its clockwise angle from the agent's facing
    cos_azimuth: np.ndarray  # (V, N)
    cell_column: np.ndarray  # (H, W) flat index (view * N + column) of the column nearest each cell
    cell_radius: np.ndarray  # (H, W) horizontal distance of each cell centre from the agent, metres


@lru_cache(maxsize=8)
def _panorama_geometry(views: int, resolution: int, hfov_deg: float, cells: int, cell_size: float) -> _PanoramaGeometry:
    half = math.tan(math.radians(hfov_deg) / 2.0)
    centres = (np.arange(resolution) + 0.5) / resolution * 2.0 - 1.0
    x_tangent = centres * half
    azimuth = np.arange(views)[:, None] * (2.0 * math.pi / views) + np.arctan(x_tangent)[None, :]
    azimuth = np.mod(azimuth, 2.0 * math.pi)
    coords = (np.arange(cells) + 0.5) * cell_size - cells * cell_size / 2.0
    cell_x, cell_y = np.meshgrid(coords, coords)  # rows: forward y, columns: right x
    cell_azimuth = np.mod(np.arctan2(cell_x, cell_y), 2.0 * math.pi)
    order = np.argsort(azimuth.ravel())
    sorted_azimuth = azimuth.ravel()[order]
    # Nearest column on the circle: compare the neighbours either side, wrapping at 2π.
    upper = np.searchsorted(sorted_azimuth, cell_azimuth) % len(order)
    lower = (upper - 1) % len(order)
    gap_upper = np.abs(np.mod(sorted_azimuth[upper] - cell_azimuth + math.pi, 2 * math.pi) - math.pi)
    gap_lower = np.abs(np.mod(sorted_azimuth[lower] - cell_azimuth + math.pi, 2 * math.pi) - math.pi)
    nearest = np.where(gap_upper <= gap_lower, upper, lower)
    return _PanoramaGeometry(
        y_tangent=(-centres * half).astype(np.float32),
        range_factor=np.sqrt(1.0 + x_tangent**2).astype(np.float32),
        sin_azimuth=np.sin(azimuth).astype(np.float32),
        cos_azimuth=np.cos(azimuth).astype(np.float32),
        cell_column=order[nearest],
        cell_radius=np.hypot(cell_x, cell_y).astype(np.float32),
    )


def validate_depth(depth: np.ndarray, name: str = "depth") -> np.ndarray:
    """Check a panoramic depth array (V, N, N): finite and non-negative metres; returns it as float32.

    Raises:
        ObservationError: naming the shape, or the first bad view and pixel and its value.
    """
    depth = np.asarray(depth)
    if depth.ndim != 3 or depth.shape[1] != depth.shape[2] or depth.shape[0] == 0:
        raise ObservationError(f"{name}: expected (views, N, N) metres, got shape {depth.shape}")
    depth = depth.astype(np.float32, copy=False)
    bad = ~np.isfinite(depth) | (depth < 0)
    if bad.any():
        view, row, col = (int(i) for i in np.argwhere(bad)[0])
        raise ObservationError(
            f"{name}: {int(bad.sum())} pixels are NaN, infinite or negative; first at view {view}, "
            f"pixel (row {row}, col {col}) = {float(depth[view, row, col])}"
        )
    return depth


def build_tsdf(
    depth: np.ndarray,
    hfov_deg: float,
    camera_height: float,
    config: TSDFConfig | None = None,
    agent_xz: np.ndarray | None = None,
    heading: float = 0.0,
) -> LocalTSDF:
    """The local TSDF of a panoramic depth observation (see the module docstring for the rules).

    Args:
        depth: (V, N, N) metres along each view's optical axis, view 0 facing the agent's heading and
            the others clockwise at 360°/V; 0 where nothing was hit.
        hfov_deg: the views' horizontal (= vertical) field of view, degrees.
        camera_height: height of the cameras above the floor, metres.
        config: map settings.
        agent_xz, heading: the agent's world pose, kept as the map's metadata (frame of ``world_to_map``).

    Raises:
        ObservationError: NaN, infinite or negative depth, or a wrongly shaped array.
    """
    cfg = config or TSDFConfig()
    depth = validate_depth(depth)
    views, n = depth.shape[0], depth.shape[1]
    geo = _panorama_geometry(views, n, float(hfov_deg), cfg.cells, cfg.resolution)
    hit = depth > 0
    height = camera_height + depth * geo.y_tangent[None, :, None]
    radius = depth * geo.range_factor[None, None, :]
    obstacle = hit & (height >= cfg.min_height) & (height <= cfg.max_height)
    floor = hit & (height < cfg.min_height)

    nearest_obstacle = np.where(obstacle, radius, np.inf).min(axis=1)  # (V, N) per image column
    farthest_floor = np.where(floor, radius, 0.0).max(axis=1)
    free_range = np.where(np.isfinite(nearest_obstacle), nearest_obstacle, farthest_floor)
    observed_free = geo.cell_radius < free_range.ravel()[geo.cell_column]

    cells, half = cfg.cells, cfg.size / 2.0
    r_obs = radius[obstacle]
    view_idx, _, col_idx = np.nonzero(obstacle)
    x = r_obs * geo.sin_azimuth[view_idx, col_idx]
    y = r_obs * geo.cos_azimuth[view_idx, col_idx]
    cols = np.floor((x + half) / cfg.resolution).astype(np.int64)
    rows = np.floor((y + half) / cfg.resolution).astype(np.int64)
    inside = (rows >= 0) & (rows < cells) & (cols >= 0) & (cols < cells)
    occupied = np.zeros((cells, cells), bool)
    occupied[rows[inside], cols[inside]] = True

    free = ~occupied & (observed_free if cfg.unknown_as_occupied else True)
    return LocalTSDF(
        values=signed_distance(free, cfg.resolution, cfg.truncation),
        resolution=cfg.resolution,
        agent_xz=np.zeros(2) if agent_xz is None else np.asarray(agent_xz, dtype=np.float64),
        heading=float(heading),
        occupied=occupied,
        observed_free=observed_free,
    )


def signed_distance(free: np.ndarray, resolution: float, truncation: float) -> np.ndarray:
    """(H, W) float32 truncated signed distance (metres) to the boundary of the ``free`` cells.

    A free cell holds the distance from its centre to the nearest non-free cell's centre (an obstacle
    surface lies anywhere in its cell, on average at the centre); a non-free cell holds minus the
    distance to the nearest free cell's centre less half a cell, so that every non-free cell is negative.
    """
    if free.all():
        return np.full(free.shape, truncation, np.float32)
    if not free.any():
        return np.full(free.shape, -truncation, np.float32)
    outside = ndimage.distance_transform_edt(free)
    inside = ndimage.distance_transform_edt(~free)
    signed = np.where(free, outside, -(inside - 0.5)) * resolution
    return np.clip(signed, -truncation, truncation).astype(np.float32)
