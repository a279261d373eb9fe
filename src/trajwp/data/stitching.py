"""Horizon-aware trajectory stitching (appendix): extend a segment with following ones up to T steps.

Starting from a refined segment v_a -> v_b, segments leaving v_b are appended one after another until
the trajectory has T displacements. The next segment is drawn uniformly among those whose turning angle
from the current one is at most θmax (60°); if none qualifies, the one with the smallest turn is taken.
Going straight back to the node just left is never a candidate. A trajectory that reaches a dead end
before the horizon is padded with zero displacements (the agent stays), and records how many steps of
the horizon are real.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Segment:
    """One source -> neighbour trajectory of Algorithm 1 (world floor points, metres).

    Attributes:
        source, target: node ids.
        raw: (N, 2) world points [x, z] of the forward rollout.
        adjusted: (N, 2) the same after clearance refinement.
    """

    source: int
    target: int
    raw: np.ndarray
    adjusted: np.ndarray

    @property
    def direction(self) -> np.ndarray:
        """(2,) the rollout's straight-line direction (not normalised)."""
        return self.raw[-1] - self.raw[0]


@dataclass(frozen=True)
class StitchedTrajectory:
    """T displacements in the world frame, raw and adjusted, and the nodes they pass.

    Attributes:
        raw, adjusted: (T, 2) world displacements [dx, dz], metres; zeros after ``filled`` steps.
        filled: how many displacements are real (the rest is padding at a dead end).
        nodes: the node ids visited, from the source on.
    """

    raw: np.ndarray
    adjusted: np.ndarray
    filled: int
    nodes: list[int]


def turning_angle(u: np.ndarray, v: np.ndarray) -> float:
    """Unsigned angle between two floor directions, radians in [0, π]."""
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu == 0 or nv == 0:
        return 0.0
    return math.acos(float(np.clip(np.dot(u, v) / (nu * nv), -1.0, 1.0)))


def choose_next(
    current: np.ndarray, candidates: Sequence[np.ndarray], max_turn: float, rng: np.random.Generator
) -> int:
    """Index of the next direction: uniform among ``candidates`` turning at most ``max_turn`` (radians)
    from ``current``, else the one turning least."""
    angles = np.array([turning_angle(current, v) for v in candidates])
    smooth = np.flatnonzero(angles <= max_turn + 1e-9)
    if len(smooth):
        return int(rng.choice(smooth))
    return int(np.argmin(angles))


def stitch(
    first: Segment,
    segments_from: Mapping[int, Sequence[Segment]],
    horizon: int,
    max_turn: float,
    rng: np.random.Generator,
    navigable: Callable[[np.ndarray], np.ndarray] | None = None,
) -> StitchedTrajectory:
    """Extend ``first`` with segments from ``segments_from[node]`` until ``horizon`` displacements.

    A continuation's displacements are laid from where the trajectory has got to, which is short of its
    node (a rollout stops within a step of it), so its points are not where its segment was checked.

    Args:
        first: the initial segment v_a -> v_b (world points).
        segments_from: node -> the refined segments leaving it (collided rollouts left out).
        horizon: T.
        max_turn: θmax, radians.
        rng: the draw among the smooth continuations.
        navigable: world points (N, 2) -> (N,) bool; where given, a continuation whose laid points
            (raw or adjusted, up to the horizon) leave the navigable space is not taken.
    """
    raw, adjusted = [np.diff(first.raw, axis=0)], [np.diff(first.adjusted, axis=0)]
    filled, nodes, current = len(raw[0]), [first.source, first.target], first
    ends = (np.asarray(first.raw[-1], np.float64), np.asarray(first.adjusted[-1], np.float64))

    def fits(segment: Segment) -> bool:
        laid = [
            end + np.cumsum(np.diff(points, axis=0)[: horizon - filled], axis=0)
            for end, points in zip(ends, (segment.raw, segment.adjusted), strict=True)
        ]
        return navigable is None or all(bool(navigable(points).all()) for points in laid)

    while filled < horizon:
        options = [s for s in segments_from.get(current.target, ()) if s.target != current.source and len(s.raw) > 1]
        options = [s for s in options if fits(s)]
        if not options:
            break
        current = options[choose_next(current.direction, [s.direction for s in options], max_turn, rng)]
        raw.append(np.diff(current.raw, axis=0))
        adjusted.append(np.diff(current.adjusted, axis=0))
        ends = (ends[0] + raw[-1].sum(axis=0), ends[1] + adjusted[-1].sum(axis=0))
        filled += len(raw[-1])
        nodes.append(current.target)
    return StitchedTrajectory(
        raw=fit_horizon(np.concatenate(raw), horizon),
        adjusted=fit_horizon(np.concatenate(adjusted), horizon),
        filled=min(filled, horizon),
        nodes=nodes,
    )


def fit_horizon(deltas: np.ndarray, horizon: int) -> np.ndarray:
    """(horizon, 2): the first ``horizon`` displacements (N, 2), zero-padded after the N-th."""
    out = np.zeros((horizon, 2))
    out[: min(len(deltas), horizon)] = deltas[:horizon]
    return out
