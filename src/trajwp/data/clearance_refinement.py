"""TSDF-based clearance refinement of a raw trajectory: the inner loop of the appendix's Algorithm 1.

With the end points fixed, every intermediate point moves along the normalised ascent direction of the
TSDF, p_i <- p_i + η·∇C(p_i)/‖∇C(p_i)‖ (where ‖∇C‖ > 1e-6), for K iterations (and, as an option of ours,
``smoothing``, a Laplacian smoothing step after each update keeps the trajectory drivable). An update that makes the
trajectory longer than (1 + λ)·L0 (L0 the raw length) is rejected and halves η; an accepted one decays η
by 0.7. An intermediate point off the TSDF map makes that iteration's update the raw trajectory itself.
Trajectories of fewer than 3 points are kept raw.

One check is ours, not the appendix's: the panorama cannot see low obstacles close to the source (the
cameras at 1.25 m look 45° down, so a 0.4 m stool within 0.85 m is invisible), and the TSDF calls that
space free; a refined trajectory the simulator finds off its navigable space is kept raw instead
(``SegmentOutcome.OFF_NAVIGABLE``, counted in ``stats.json``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from trajwp.errors import require, require_finite_fields
from trajwp.geometry.polyline import polyline_length
from trajwp.geometry.tsdf import LocalTSDF


@dataclass(frozen=True)
class RefinementConfig:
    """Algorithm 1's parameters (K, η0, λ); the appendix gives no values, these are ours.

    Attributes:
        iterations: K, refinement iterations per trajectory.
        initial_step: η0, the first step in metres (accepted steps then decay by 0.7, so the total
            motion of a point is at most η0 / 0.3).
        length_slack: λ, the refined trajectory may be at most (1 + λ) times the raw one's length.
        min_gradient: points where the TSDF gradient is weaker than this (per metre) stay put (the TSDF
            is flat beyond its truncation distance).
        smoothing: α of a Laplacian smoothing step after each clearance update, end points fixed:
            p_i += α·((p_{i-1} + p_{i+1}) / 2 − p_i), applied ``smoothing_passes`` times. Algorithm 1
            moves each point on its own, which turns the nearly straight rollouts (about 1° between
            steps) into jagged ones (about 26°, steps of 0.276 m against 0.25); 0 is the appendix's
            Algorithm 1 as written. The default 0.25 (one pass) brings them to 5.7° and 0.254 m while
            keeping 70 % of the clearance gain (154 cluttered source poses: min clearance 0.357 m raw ->
            0.392 m, against 0.407 m unsmoothed; 0.5 keeps 42 %, two passes of 0.5 18 %).
        smoothing_passes: smoothing steps per iteration.
    """

    iterations: int = 20
    initial_step: float = 0.1
    length_slack: float = 0.15
    min_gradient: float = 1e-6
    smoothing: float = 0.25
    smoothing_passes: int = 1

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require(self.iterations >= 0, owner, "iterations", self.iterations, ">= 0")
        require(self.initial_step > 0, owner, "initial_step", self.initial_step, "> 0 metres")
        require(self.length_slack >= 0, owner, "length_slack", self.length_slack, ">= 0")
        require(self.min_gradient >= 0, owner, "min_gradient", self.min_gradient, ">= 0")
        require(0.0 <= self.smoothing <= 1.0, owner, "smoothing", self.smoothing, "in [0, 1]")
        require(self.smoothing_passes >= 1, owner, "smoothing_passes", self.smoothing_passes, ">= 1")


class SegmentOutcome(IntEnum):
    """What became of one source -> neighbour trajectory (stored per trajectory in the shards)."""

    REFINED = 0  # refined (it may still equal the raw one where the TSDF is flat)
    SHORT = 1  # fewer than 3 points: kept raw
    OUT_OF_BOUNDS = 2  # the last iteration's points left the map: kept raw
    COLLISION = 3  # the forward rollout collided: discarded, no trajectory
    OFF_NAVIGABLE = 4  # refinement moved a point off the navigable space: kept raw (our check, see below)


@dataclass(frozen=True)
class RefinedTrajectory:
    """A refined trajectory.

    Attributes:
        points: (N, 2) egocentric points of the TSDF's frame after refinement, metres.
        outcome: REFINED, SHORT or OUT_OF_BOUNDS.
        accepted, rejected: iterations whose update was accepted / rejected by the length bound.
    """

    points: np.ndarray
    outcome: SegmentOutcome
    accepted: int
    rejected: int


def laplacian_smoothed(points: np.ndarray, alpha: float, passes: int = 1) -> np.ndarray:
    """``points`` (N, 2) with each interior point moved ``alpha`` of the way to its neighbours' midpoint,
    ``passes`` times; the end points stay. Never lengthens the polyline."""
    out = np.array(points, dtype=np.float64)
    for _ in range(passes):
        out[1:-1] += alpha * (0.5 * (out[:-2] + out[2:]) - out[1:-1])
    return out


def refine_trajectory(raw: np.ndarray, tsdf: LocalTSDF, config: RefinementConfig | None = None) -> RefinedTrajectory:
    """Algorithm 1's clearance refinement of one raw trajectory.

    Args:
        raw: (N, 2) egocentric points [right, forward] in the frame of ``tsdf``, metres.
        tsdf: the source pose's local TSDF (the cost map C).
        config: K, η0, λ.
    """
    cfg = config or RefinementConfig()
    raw = np.asarray(raw, dtype=np.float64)
    if len(raw) < 3:
        return RefinedTrajectory(raw.copy(), SegmentOutcome.SHORT, 0, 0)
    bound = (1.0 + cfg.length_slack) * polyline_length(raw)
    trajectory, eta = raw.copy(), cfg.initial_step
    accepted = rejected = 0
    out_of_bounds = False
    for _ in range(cfg.iterations):
        inner = trajectory[1:-1]
        out_of_bounds = not bool(tsdf.in_bounds(inner).all())
        if out_of_bounds:
            update = raw.copy()
        else:
            _, gradient = tsdf.value_and_gradient(inner)
            norm = np.linalg.norm(gradient, axis=1)
            moving = norm > cfg.min_gradient
            update = trajectory.copy()
            update[1:-1][moving] += eta * gradient[moving] / norm[moving, None]
            if cfg.smoothing > 0:
                update = laplacian_smoothed(update, cfg.smoothing, cfg.smoothing_passes)
        if polyline_length(update) > bound:
            eta *= 0.5
            rejected += 1
        else:
            trajectory = update
            eta *= 0.7
            accepted += 1
    outcome = SegmentOutcome.OUT_OF_BOUNDS if out_of_bounds else SegmentOutcome.REFINED
    return RefinedTrajectory(trajectory, outcome, accepted, rejected)
