"""Low-level controllers that turn a chosen candidate into simulator actions.

The TWP's candidates are executed as they are (planning = control): each trajectory point is one
``move_along`` step. Node-centric waypoints (the CWP baseline) use ETPNav's rotate-then-forward
controller: turn in 15° steps to face the waypoint, then ⌊d / 0.25⌋ forward steps; when a forward step
is blocked it tries out a detour (ETPNav's tryout: turn 30° to one side, step, turn back; then the other
side) before going on, and gives up after ``max_tryouts`` blocked steps.

A decision's plan is a queue of typed steps, :class:`FollowPoints` (one trajectory, executed as it is)
and :class:`DriveTo` (a waypoint, reached with :class:`RotateThenForward`), that :class:`PlanExecutor`
turns into the next :data:`trajwp.nav.actions.NavAction`, one per call.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from trajwp.geometry import heading_towards, wrap_angle
from trajwp.nav.actions import DiscreteAction, NavAction, TrajectoryAction
from trajwp.sim.agent import Action


class RotateThenForward:
    """ETPNav's controller towards one world floor waypoint (2,) [x, z], one action per call.

    Args:
        waypoint: the target [x, z], metres.
        turn_angle: radians per turn action (15°).
        forward_step: metres per forward action (0.25).
        max_tryouts: blocked forward steps it tries to get round before it gives up.
    """

    def __init__(
        self,
        waypoint: np.ndarray,
        turn_angle: float = math.radians(15.0),
        forward_step: float = 0.25,
        max_tryouts: int = 2,
    ) -> None:
        self.waypoint = np.asarray(waypoint, np.float64)
        self.turn_angle = turn_angle
        self.forward_step = forward_step
        self.max_tryouts = max_tryouts
        self._forward_left: int | None = None
        self._queue: list[int] = []
        self._tryouts = 0
        self._last_forward = False
        self.finished = False

    def next_action(self, position_xz: np.ndarray, heading: float, collided: bool) -> int | None:
        """The next action from the agent's pose and whether its last action collided; None when done."""
        if self._last_forward and collided and not self._queue:
            self._tryouts += 1
            if self._tryouts > self.max_tryouts:
                self.finished = True
                return None
            side = int(Action.TURN_LEFT) if self._tryouts % 2 else int(Action.TURN_RIGHT)
            back = int(Action.TURN_RIGHT) if side == int(Action.TURN_LEFT) else int(Action.TURN_LEFT)
            self._queue = [side, side, int(Action.MOVE_FORWARD), back, back]
        if self._queue:
            action = self._queue.pop(0)
            self._last_forward = action == int(Action.MOVE_FORWARD) and not self._queue
            return action
        delta = self.waypoint - np.asarray(position_xz, np.float64)
        if self._forward_left is None:
            self._forward_left = int(np.floor(np.hypot(*delta) / self.forward_step + 1e-9))
        if self._forward_left <= 0 or np.hypot(*delta) < 1e-6:
            self.finished = True
            return None
        error = float(wrap_angle(heading_towards(delta[0], delta[1]) - heading))
        if abs(error) > self.turn_angle / 2:
            self._last_forward = False
            return int(Action.TURN_LEFT) if error > 0 else int(Action.TURN_RIGHT)
        self._forward_left -= 1
        self._last_forward = True
        return int(Action.MOVE_FORWARD)


@dataclass(frozen=True, eq=False)
class FollowPoints:
    """A plan step: execute ``points`` (K, 2) world floor points as one trajectory."""

    points: np.ndarray


@dataclass(frozen=True, eq=False)
class DriveTo:
    """A plan step: drive to the world floor ``waypoint`` (2,) [x, z] with :class:`RotateThenForward`."""

    waypoint: np.ndarray


PlanStep = FollowPoints | DriveTo


class PlanExecutor:
    """A queue of plan steps, executed in order: the next action of the plan from the agent's pose."""

    def __init__(self) -> None:
        self._steps: deque[PlanStep] = deque()
        self._controller: RotateThenForward | None = None

    def extend(self, steps: Iterable[PlanStep]) -> None:
        """Queue ``steps`` after those left."""
        self._steps.extend(steps)

    def next_action(self, position_xz: np.ndarray, heading: float, collided: bool) -> NavAction | None:
        """The plan's next action from the agent's pose and whether its last action collided; None when
        the plan is done (a waypoint already reached yields nothing)."""
        while True:
            if self._controller is not None:
                action = self._controller.next_action(position_xz, heading, collided)
                if action is not None:
                    return DiscreteAction(action)
                self._controller = None
            if not self._steps:
                return None
            match self._steps.popleft():
                case FollowPoints(points=points):
                    return TrajectoryAction(points)
                case DriveTo(waypoint=waypoint):
                    self._controller = RotateThenForward(waypoint)
