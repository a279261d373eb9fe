"""The local metric map (BEVBert): panorama features projected through the depth point cloud.

Each step, every view's spatial feature map (C, h, w) from the panorama encoder is spread over a grid
of depth samples of that view; each sample is back-projected (pinhole camera, depth along the optical
axis) to a world floor point and its patch's feature is added to the world cell holding it. Cells keep
the sum and the count, so a cell's feature is the mean of everything projected into it, across all the
steps of an episode. The world grid is square, ``extent`` metres a side, centred on the episode's start;
points beyond it are dropped. The navigator reads it two ways: bilinearly at trajectory points
(I_i of the trajectory encoding) and as a G x G egocentric crop around the agent (the metric branch).
"""

from __future__ import annotations

import math

import numpy as np

from trajwp.geometry.polar import egocentric_to_world


def egocentric_grid(cells: int, cell: float) -> np.ndarray:
    """(cells², 2) egocentric [right, forward] centres of a square grid around the agent, row-major with
    rows along forward y and columns along right x (the layout of ``sample_tsdf`` and the TSDF)."""
    coords = (np.arange(cells) + 0.5 - cells / 2.0) * cell
    y, x = np.meshgrid(coords, coords, indexing="ij")
    return np.stack([x.ravel(), y.ravel()], axis=1)


def grid_crossings(trajectories: list[np.ndarray | None], cells: int, cell: float) -> np.ndarray:
    """(cells², N) how many points of each egocentric trajectory (k, 2) fall in each cell of the grid
    (None: no trajectory)."""
    out = np.zeros((cells * cells, len(trajectories)), np.float32)
    half = cells * cell / 2.0
    for n, points in enumerate(trajectories):
        if points is None or len(points) == 0:
            continue
        col = np.floor((points[:, 0] + half) / cell).astype(np.int64)
        row = np.floor((points[:, 1] + half) / cell).astype(np.int64)
        inside = (row >= 0) & (row < cells) & (col >= 0) & (col < cells)
        np.add.at(out[:, n], row[inside] * cells + col[inside], 1.0)
    return out


class MetricMap:
    """Mean features per world floor cell over one episode.

    Args:
        origin: (2,) world [x, z] of the grid's centre (the episode's start), metres.
        channels: C, the feature size.
        extent: the grid's side, metres.
        cell: the cell side, metres.
        samples: depth samples per view side (samples² points per view and step).
    """

    def __init__(
        self, origin: np.ndarray, channels: int, extent: float = 40.0, cell: float = 0.25, samples: int = 16
    ) -> None:
        self.origin = np.asarray(origin, np.float64)
        self.cell = cell
        self.side = int(math.ceil(extent / cell))
        self.samples = samples
        self.sums = np.zeros((self.side * self.side, channels), np.float32)
        self.counts = np.zeros(self.side * self.side, np.float32)

    def _continuous(self, xz: np.ndarray) -> np.ndarray:
        """World floor points (..., 2) -> continuous grid coordinates (..., 2) [row (z), col (x)]."""
        rel = (np.asarray(xz, np.float64) - self.origin) / self.cell + self.side / 2.0
        return np.stack([rel[..., 1], rel[..., 0]], axis=-1)

    def add_panorama(
        self,
        spatial: np.ndarray,
        depth: np.ndarray,
        agent_xz: np.ndarray,
        heading: float,
        hfov_deg: float = 90.0,
    ) -> int:
        """Project one panorama's features; returns the number of points added.

        Args:
            spatial: (V, C, h, w) per-view feature maps (view 0 along the heading, then clockwise).
            depth: (V, S, S) metres along each optical axis, 0 where nothing was hit.
            agent_xz: (2,) the agent's world floor position; heading: its Habitat yaw, radians.
        """
        views, _, h, w = spatial.shape
        size = depth.shape[-1]
        k = min(self.samples, size)
        pixels = ((np.arange(k) + 0.5) * size / k).astype(np.int64)
        sampled = depth[:, pixels][:, :, pixels]  # (V, k, k)
        tangent = ((pixels + 0.5) / size * 2.0 - 1.0) * math.tan(math.radians(hfov_deg) / 2.0)
        radius = sampled * np.sqrt(1.0 + tangent**2)[None, None, :]
        azimuth = np.arange(views)[:, None, None] * (2.0 * math.pi / views) + np.arctan(tangent)[None, None, :]
        ego = np.stack([radius * np.sin(azimuth), radius * np.cos(azimuth)], axis=-1)  # (V, k, k, 2)
        patch_row = np.minimum(pixels * h // size, h - 1)
        patch_col = np.minimum(pixels * w // size, w - 1)
        features = spatial[:, :, patch_row][:, :, :, patch_col]  # (V, C, k, k)
        features = np.moveaxis(features, 1, -1)  # (V, k, k, C)
        hit = sampled > 0
        world = egocentric_to_world(ego[hit], agent_xz, heading)
        rc = np.floor(self._continuous(world)).astype(np.int64)
        inside = np.all((rc >= 0) & (rc < self.side), axis=1)
        flat = rc[inside, 0] * self.side + rc[inside, 1]
        np.add.at(self.sums, flat, features[hit][inside].astype(np.float32))
        np.add.at(self.counts, flat, 1.0)
        return int(inside.sum())

    def sample(self, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Features (P, C) at world floor points (P, 2), bilinear over the cell centres and weighted by the
        cells' counts, and the interpolated count (P,) (0: nothing was ever projected near the point)."""
        rc = self._continuous(np.asarray(xz, np.float64).reshape(-1, 2)) - 0.5
        base = np.floor(rc).astype(np.int64)
        frac = rc - base
        sums = np.zeros((len(rc), self.sums.shape[1]), np.float32)
        counts = np.zeros(len(rc), np.float32)
        for dr in (0, 1):
            for dc in (0, 1):
                r, c = base[:, 0] + dr, base[:, 1] + dc
                weight = (frac[:, 0] if dr else 1 - frac[:, 0]) * (frac[:, 1] if dc else 1 - frac[:, 1])
                ok = (r >= 0) & (r < self.side) & (c >= 0) & (c < self.side)
                flat = np.where(ok, r * self.side + c, 0)
                weight = np.where(ok, weight, 0.0).astype(np.float32)
                sums += weight[:, None] * self.sums[flat]
                counts += weight * self.counts[flat]
        return sums / np.maximum(counts, 1e-6)[:, None], counts

    def sample_egocentric(self, ego: np.ndarray, agent_xz: np.ndarray, heading: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`sample` at egocentric points (P, 2) of the pose (agent_xz, heading)."""
        return self.sample(egocentric_to_world(ego, agent_xz, heading))

    def crop(self, agent_xz: np.ndarray, heading: float, cells: int, cell: float) -> tuple[np.ndarray, np.ndarray]:
        """The egocentric G x G crop around the agent: features (G², C) and observed (G²) bool."""
        features, counts = self.sample_egocentric(egocentric_grid(cells, cell), agent_xz, heading)
        return features, counts > 1e-6
