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
