"""The node-centric target heatmap of the waypoint predictors (CWP / ETPNav, REFERENCE.md).

The ground-truth waypoints of a source (its neighbours in the connectivity graph) on the 120 x 12 polar
grid, at most one per direction bin (the farther kept); the one-hot map is blurred by a Gaussian of
σ = (1 direction bin, 2 distance bins), wrapping round in direction and zero-padded in distance,
max-normalised and scaled by 10; cells that are not open (an obstacle comes first) are zeroed.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from trajwp.geometry.polar import DISTANCE_BIN_SIZE, NUM_DIRECTION_BINS, NUM_DISTANCE_BINS, polar_bin_of


def open_bins(free_travel: np.ndarray) -> np.ndarray:
    """(120, 12) bool: the bin at radius (d + 1)·0.25 m along direction a is reached before a collision.

    Args:
        free_travel: (120,) metres the agent walks along each direction bin (see ``free_travel_distances``).
    """
    radii = (np.arange(NUM_DISTANCE_BINS) + 1) * DISTANCE_BIN_SIZE
    return radii[None, :] <= np.asarray(free_travel)[:, None] + 1e-9


def target_heatmap(
    waypoints: np.ndarray,
    free_travel: np.ndarray,
    sigma: tuple[float, float] = (1.0, 2.0),
    scale: float = 10.0,
) -> np.ndarray:
    """(120, 12) float32 target heatmap of egocentric ground-truth waypoints (M, 2) (metres)."""
    onehot = np.zeros((NUM_DIRECTION_BINS, NUM_DISTANCE_BINS), np.float64)
    direction, distance, valid = polar_bin_of(np.asarray(waypoints, dtype=np.float64).reshape(-1, 2))
    farthest = np.full(NUM_DIRECTION_BINS, -1)
    for a, d in zip(direction[valid], distance[valid], strict=True):
        farthest[a] = max(farthest[a], d)
    rows = np.flatnonzero(farthest >= 0)
    onehot[rows, farthest[rows]] = 1.0
    heatmap = ndimage.gaussian_filter(onehot, sigma=sigma, mode=("wrap", "constant"))
    if heatmap.max() > 0:
        heatmap *= scale / heatmap.max()
    heatmap[~open_bins(free_travel)] = 0.0
    return heatmap.astype(np.float32)
