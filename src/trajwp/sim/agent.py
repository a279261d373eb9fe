"""The VLN-CE agent: discrete actions, collisions with sliding, trajectory execution, bookkeeping.

Actions use R2R-CE's ids: 0 STOP, 1 MOVE_FORWARD (0.25 m), 2 TURN_LEFT (15°), 3 TURN_RIGHT (15°).
A forward step is collision-checked against the navigable space at the agent's radius (see
:meth:`PathFinder.try_step`); ``previous_step_collided`` is set when the step was blocked or shortened by
sliding, as habitat-lab's ``collided`` flag is. Every low-level action, STOP included, counts towards the
500-step limit and ``steps_taken``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from trajwp.errors import NavigationError
from trajwp.geometry import heading_direction, heading_towards, wrap_angle
from trajwp.geometry.polyline import polyline_length
from trajwp.sim.config import AgentConfig
from trajwp.sim.pathfinder import PathFinder


class Action(IntEnum):
    """The VLN-CE low-level actions, with the ids of R2R-CE's ``_gt`` files."""

    STOP = 0
    MOVE_FORWARD = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3


def parse_action(action: int | str | Action) -> Action:
    """An :class:`Action` from its id or name (case-insensitive); a clear error otherwise."""
    try:
        if isinstance(action, str):
            return Action[action.strip().upper()]
        return Action(int(action))
    except (KeyError, ValueError, TypeError):
        names = ", ".join(f"{a.value} {a.name}" for a in Action)
        raise NavigationError(f"unknown action {action!r} (expected one of: {names})") from None


def trajectory_floor_points(points: np.ndarray | list[list[float]]) -> np.ndarray:
    """(K, 2) floor points (x, z) of a trajectory given as (K, 3) world or (K, 2) floor points.

    Raises:
        NavigationError: not (K, 2) or (K, 3) finite numbers.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or not np.all(np.isfinite(pts)):
        raise NavigationError(f"move_along needs (K, 2) or (K, 3) finite points, got shape {pts.shape}")
    return pts if pts.shape[1] == 2 else pts[:, [0, 2]]


@dataclass
class AgentState:
    """Where the agent is: ``position`` [x, y, z] metres (y on the floor), ``heading`` Habitat yaw radians."""

    position: np.ndarray
    heading: float

    def copy(self) -> AgentState:
        return AgentState(np.array(self.position, dtype=np.float64), float(self.heading))


@dataclass
class MoveResult:
    """The outcome of :meth:`Agent.move_along`.

    Attributes:
        position: where the agent really ended, [x, y, z].
        heading: its final heading, radians.
        collided: whether any segment collided.
        collisions: how many segments collided.
        steps: segments executed (each counts as one low-level step).
        reached: whether every point was executed (False if the step limit cut it short).
        flags: whether each executed segment collided, in order (``steps`` of them).
    """

    position: np.ndarray
    heading: float
    collided: bool
    collisions: int
    steps: int
    reached: bool
    flags: tuple[bool, ...] = ()


def follow_points(
    points: np.ndarray | list[list[float]],
    get_state: Callable[[], AgentState],
    done: Callable[[], bool],
    advance: Callable[[np.ndarray, float], bool],
) -> MoveResult:
    """The point follower of both backends' ``move_along``: each point one segment and one low-level step.

    For every point, until ``done()``: the body turns to face the point from where it really is (its
    heading kept when it already stands there) and ``advance(target_xz, heading)`` moves it (the
    backend's collision rules and bookkeeping: one step counted) and says whether it collided. Later
    points are aimed at from wherever a collision left the body.

    Args:
        points: (K, 3) world points [x, y, z] or (K, 2) floor points (x, z), already checked by
            :func:`trajectory_floor_points`.
    """
    xz = trajectory_floor_points(points)
    flags: list[bool] = []
    for target in xz:
        if done():
            break
        state = get_state()
        delta = target - state.position[[0, 2]]
        heading = heading_towards(delta[0], delta[1]) if np.hypot(*delta) > 1e-9 else state.heading
        flags.append(bool(advance(target, heading)))
    final = get_state()
    collisions, steps = sum(flags), len(flags)
    return MoveResult(final.position, final.heading, collisions > 0, collisions, steps, steps == len(xz), tuple(flags))


@dataclass
class Agent:
    """An agent in a scene's navigable space.

    Args:
        pathfinder: the navigable space it moves in.
        config: its body and actions.
    """

    pathfinder: PathFinder
    config: AgentConfig = field(default_factory=AgentConfig)
    state: AgentState = field(init=False)
    steps_taken: int = field(init=False, default=0)
    collisions: int = field(init=False, default=0)
    previous_step_collided: bool = field(init=False, default=False)
    called_stop: bool = field(init=False, default=False)
    path: list[np.ndarray] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        self.state = AgentState(self.pathfinder.snap_point([0.0, self.pathfinder.floor_height, 0.0]), 0.0)

    def reset(self, position: np.ndarray | list[float], heading: float, snap: bool = False) -> None:
        """Start an episode at ``position`` facing ``heading``; counters and the path are cleared.

        Raises:
            NavigationError: ``position`` is off the navigable space and ``snap`` is False.
        """
        self.set_state(AgentState(np.asarray(position, dtype=np.float64), heading), snap=snap)
        self.steps_taken = 0
        self.collisions = 0
        self.previous_step_collided = False
        self.called_stop = False
        self.path = [self.state.position.copy()]

    def get_state(self) -> AgentState:
        return self.state.copy()

    def set_state(self, state: AgentState, snap: bool = False) -> None:
        """Teleport (for data collection); counters are kept.

        Raises:
            NavigationError: the position is off the navigable space and ``snap`` is False.
        """
        position = np.asarray(state.position, dtype=np.float64)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise NavigationError(f"a position must be 3 finite numbers [x, y, z], got {position.tolist()}")
        if not math.isfinite(float(state.heading)):
            raise NavigationError(f"a heading must be a finite number of radians, got {state.heading!r}")
        if not self.pathfinder.is_navigable(position):
            if not snap:
                raise NavigationError(
                    f"position {np.round(position, 3).tolist()} is off the navigable space (use snap to move it)"
                )
        position = self.pathfinder.snap_point(position)  # the nearest point, on the floor it stands on
        self.state = AgentState(position, float(wrap_angle(state.heading)))

    @property
    def done(self) -> bool:
        """The episode is over: STOP was called or the step limit reached."""
        return self.called_stop or self.steps_taken >= self.config.max_steps

    def _check_not_done(self) -> None:
        if self.done:
            why = "STOP was called" if self.called_stop else f"the {self.config.max_steps}-step limit was reached"
            raise NavigationError(f"the episode is over ({why}); reset before stepping")

    def _advance(self, target_xz: np.ndarray) -> bool:
        target = np.array([target_xz[0], self.state.position[1], target_xz[1]])
        self.state.position, collided = self.pathfinder.filter_step(
            self.state.position, target, self.config.allow_sliding
        )
        return collided

    def step(self, action: int | str | Action) -> bool:
        """Execute one low-level action; returns whether it collided.

        Raises:
            NavigationError: an unknown action, or the episode is over.
        """
        act = parse_action(action)
        self._check_not_done()
        collided = False
        if act == Action.STOP:
            self.called_stop = True
        elif act == Action.MOVE_FORWARD:
            target = self.state.position[[0, 2]] + self.config.forward_step * heading_direction(self.state.heading)
            collided = self._advance(target)
        else:
            sign = 1.0 if act == Action.TURN_LEFT else -1.0
            self.state.heading = float(wrap_angle(self.state.heading + sign * self.config.turn_angle))
        self.steps_taken += 1
        self.collisions += int(collided)
        self.previous_step_collided = collided
        self.path.append(self.state.position.copy())
        return collided

    def move_along(self, points: np.ndarray | list[list[float]]) -> MoveResult:
        """Execute a continuous polyline (a trajectory) under the same collision rules.

        Each point is one segment and one low-level step: the agent turns to face the point from where
        it really is and moves there (sliding or stopping at walls as configured). Later points are
        aimed at from wherever a collision left the agent. The step limit stops it early.

        Args:
            points: (K, 3) world points [x, y, z] or (K, 2) floor points (x, z).

        Raises:
            NavigationError: the points are not (K, 2) or (K, 3) finite numbers, or the episode is over.
        """
        xz = trajectory_floor_points(points)
        self._check_not_done()

        def advance(target: np.ndarray, heading: float) -> bool:
            self.state.heading = heading
            collided = self._advance(target)
            self.steps_taken += 1
            self.collisions += int(collided)
            self.previous_step_collided = collided
            self.path.append(self.state.position.copy())
            return collided

        return follow_points(xz, self.get_state, lambda: self.done, advance)

    @property
    def path_length(self) -> float:
        """Summed Euclidean length of the executed path, metres."""
        return polyline_length(self.path)


def heading_error(current: float, desired: float) -> float:
    """Signed smallest rotation (radians, + = turn left) from ``current`` to ``desired``."""
    return float(wrap_angle(desired - current))


__all__ = [
    "Action",
    "Agent",
    "AgentState",
    "MoveResult",
    "follow_points",
    "heading_error",
    "parse_action",
    "trajectory_floor_points",
]
