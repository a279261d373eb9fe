"""Forward rollouts with VLN-CE steps: the raw trajectories of Algorithm 1 and the "open" distances.

Both step the agent 0.25 m at a time along a fixed heading without sliding (the collision rule of
:meth:`trajwp.sim.pathfinder.PathFinder.try_step`), so what they call a collision is what the agent
would hit executing MOVE_FORWARD there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trajwp.geometry.polar import NUM_DISTANCE_BINS
from trajwp.sim.pathfinder import PathFinder, substep_count


@dataclass(frozen=True)
class Rollout:
    """A forward rollout.

    Attributes:
        points: (N, 2) world floor points [x, z] from the start, one per completed step, metres.
        collided: a step hit geometry (the rollout stops there).
    """

    points: np.ndarray
    collided: bool


def forward_rollout(pathfinder: PathFinder, start_xz: np.ndarray, target_xz: np.ndarray, step: float = 0.25) -> Rollout:
    """Face the target and step forward ⌊distance / step⌋ times (Algorithm 1's ``ForwardRollout``).

    The rollout ends up to one step short of the target; its step count is the target's polar distance
    bin + 1.
    """
    start = np.asarray(start_xz, dtype=np.float64)
    delta = np.asarray(target_xz, dtype=np.float64) - start
    distance = float(np.linalg.norm(delta))
    steps = int(math.floor(distance / step + 1e-9))
    direction = delta / distance if distance > 0 else np.zeros(2)
    points = [start]
    for k in range(1, steps + 1):
        reached, collided = pathfinder.try_step(points[-1], start + direction * (step * k), allow_sliding=False)
        if collided:
            return Rollout(np.array(points), True)
        points.append(reached)
    return Rollout(np.array(points), False)


def free_travel_distances(
    pathfinder: PathFinder,
    start_xz: np.ndarray,
    directions: np.ndarray,
    step: float = 0.25,
    max_steps: int = NUM_DISTANCE_BINS,
) -> np.ndarray:
    """How far the agent gets stepping forward along each direction before its first collision.

    The definition of "open" of REFERENCE.md: a polar bin at radius r along direction a is open when
    ``free_travel[a] >= r``. Vectorised over directions, with the sub-steps of ``try_step`` (half a
    cell), so it agrees with looping :func:`forward_rollout`.

    Args:
        start_xz: (2,) world floor point [x, z].
        directions: (A, 2) world unit vectors [x, z].

    Returns:
        (A,) metres: a multiple of ``step`` in [0, max_steps·step].
    """
    start = np.asarray(start_xz, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    substeps = substep_count(step, pathfinder.cell_size)
    offsets = step * (np.arange(max_steps)[:, None] + np.arange(1, substeps + 1)[None, :] / substeps).ravel()
    points = start + directions[:, None, :] * offsets[None, :, None]  # (A, S, 2)
    free = pathfinder.navigable_xz(points)
    first_blocked = np.where(free.all(axis=1), free.shape[1], np.argmin(free, axis=1))
    return (first_blocked // substeps) * step
