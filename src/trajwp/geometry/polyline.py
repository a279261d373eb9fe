"""Polylines: lengths and resampling (any dimension)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np


def polyline_length(points: Sequence[np.ndarray] | np.ndarray) -> float:
    """Summed length of the segments of a polyline."""
    return float(sum(np.linalg.norm(np.asarray(b) - np.asarray(a)) for a, b in itertools.pairwise(points)))


def densify_polyline(points: Sequence[np.ndarray] | np.ndarray, spacing: float) -> list[np.ndarray]:
    """The polyline's vertices plus points splitting every segment evenly, at most ``spacing`` apart."""
    pts = [np.asarray(p, dtype=np.float64) for p in points]
    out = pts[:1]
    for a, b in itertools.pairwise(pts):
        count = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        out.extend(a + (b - a) * (k / count) for k in range(1, count + 1))
    return out


def resample_polyline(points: Sequence[np.ndarray] | np.ndarray, spacing: float) -> np.ndarray:
    """(M, D) points at arc lengths 0, spacing, 2·spacing, ... along a polyline (N, D), up to its length
    (a remainder shorter than ``spacing`` is dropped); one point for a polyline of zero length."""
    pts = np.asarray(points, dtype=np.float64)
    lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(lengths)])
    targets = np.arange(int(np.floor(arc[-1] / spacing + 1e-9)) + 1) * spacing
    return np.stack([np.interp(targets, arc, pts[:, d]) for d in range(pts.shape[1])], axis=1)


def straight_line_path(waypoint: np.ndarray, step: float = 0.25) -> np.ndarray:
    """The points (k, 2) a rotate-then-forward controller passes on its way from the origin to a
    node-centric waypoint (2,): one per ``step`` metres (a VLN-CE forward step), the waypoint last."""
    distance = float(np.linalg.norm(waypoint))
    steps = max(1, round(distance / step))
    return waypoint[None, :] * (np.arange(1, steps + 1) / steps)[:, None]


def distance_to_polyline(point: np.ndarray, points: np.ndarray) -> float:
    """The least distance from ``point`` (D,) to the polyline through ``points`` (K, D), K >= 2: to the
    nearest point of its nearest segment."""
    a, b = points[:-1], points[1:]
    along = b - a
    t = np.clip(((point - a) * along).sum(1) / np.maximum((along * along).sum(1), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(a + t[:, None] * along - point, axis=1).min())
