"""What a navigation policy decides at one call of ``act``: a typed action.

- :class:`DiscreteAction`: one VLN-CE low-level action (0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT,
  3 TURN_RIGHT; :class:`trajwp.sim.agent.Action`);
- :class:`TrajectoryAction`: a trajectory to execute, (K, 3) world points or (K, 2) floor points (x, z),
  each point one low-level step (``Simulator.move_along``).

The episode runner executes either with :meth:`execute` and records it with :meth:`to_json` (an id, or
``{"trajectory": [...]}``, the rows of ``episodes.jsonl``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from trajwp.sim.agent import Action
from trajwp.sim.protocol import Simulator

# Where a navigator stops once it chooses STOP or reaches its decision cap: where it stands, or at the
# visited node of its largest STOP probability (:class:`trajwp.nav.navigator.NavigatorActingConfig`).
STOP_RULES = ("here", "best_visited")


@dataclass(frozen=True)
class DiscreteAction:
    """One low-level action by its id (see :class:`trajwp.sim.agent.Action`)."""

    action: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "action", int(self.action))

    @property
    def is_stop(self) -> bool:
        return self.action == int(Action.STOP)

    @property
    def is_move(self) -> bool:
        """Whether it moves the body (MOVE_FORWARD; a turn or STOP never collides)."""
        return self.action == int(Action.MOVE_FORWARD)

    def execute(self, sim: Simulator) -> list[bool]:
        """Step the simulator; the collision flag of the one low-level step."""
        return [sim.step(self.action)]

    def to_json(self) -> int:
        return self.action


@dataclass(frozen=True, eq=False)
class TrajectoryAction:
    """A trajectory to execute: ``points`` (K, 3) world or (K, 2) floor points, float64."""

    points: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", np.asarray(self.points, dtype=np.float64))

    @property
    def is_stop(self) -> bool:
        return False

    @property
    def is_move(self) -> bool:
        """Every point of a trajectory is a move."""
        return True

    def execute(self, sim: Simulator) -> list[bool]:
        """Follow the points; one collision flag per low-level step, in order."""
        return list(sim.move_along(self.points).flags)

    def to_json(self) -> dict[str, Any]:
        return {"trajectory": self.points.round(4).tolist()}


NavAction = DiscreteAction | TrajectoryAction  # what a navigation policy returns

STOP = DiscreteAction(Action.STOP)
MOVE_FORWARD = DiscreteAction(Action.MOVE_FORWARD)
TURN_LEFT = DiscreteAction(Action.TURN_LEFT)
TURN_RIGHT = DiscreteAction(Action.TURN_RIGHT)

__all__ = [
    "MOVE_FORWARD",
    "STOP",
    "TURN_LEFT",
    "TURN_RIGHT",
    "DiscreteAction",
    "NavAction",
    "TrajectoryAction",
]
