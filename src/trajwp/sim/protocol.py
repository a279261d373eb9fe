"""The one simulator interface: what the embedded backend and the Habitat backend both provide.

Narrow on purpose (habitat-sim's PathFinder is the model): navigability and geodesics, the agent's
state and actions, trajectory execution and the panoramic observation. Everything above ``sim`` talks
to a :class:`Simulator` only.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from trajwp.sim.agent import Action, AgentState, MoveResult
from trajwp.sim.config import AgentConfig, CameraConfig
from trajwp.sim.render import Panorama


@runtime_checkable
class NavigableSpace(Protocol):
    """Navigability queries on world points [x, y, z] (metres)."""

    floor_height: float

    def is_navigable(self, point: np.ndarray | list[float]) -> bool: ...

    def snap_point(self, point: np.ndarray | list[float]) -> np.ndarray: ...

    def random_navigable_point(self, rng: np.random.Generator, island: int | None = None) -> np.ndarray: ...

    def geodesic_distance(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> float: ...

    def shortest_path(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> np.ndarray: ...


@runtime_checkable
class Simulator(Protocol):
    """A VLN-CE simulator: one agent in one scene.

    ``step`` and ``move_along`` follow the VLN-CE rules (0.25 m forward, 15° turns, collisions with
    sliding by default, a step limit); ``render`` returns the 12-view panorama at the agent's pose.
    ``camera`` and ``agent_config`` are the settings it runs with.
    """

    camera: CameraConfig
    agent_config: AgentConfig

    @property
    def pathfinder(self) -> NavigableSpace: ...

    @property
    def previous_step_collided(self) -> bool: ...

    @property
    def steps_taken(self) -> int: ...

    @property
    def collisions(self) -> int: ...

    @property
    def done(self) -> bool: ...

    @property
    def path(self) -> list[np.ndarray]: ...

    def reset(self, position: np.ndarray | list[float], heading: float, snap: bool = False) -> None: ...

    def get_state(self) -> AgentState: ...

    def set_state(self, state: AgentState, snap: bool = False) -> None: ...

    def step(self, action: int | str | Action) -> bool: ...

    def move_along(self, points: np.ndarray | list[list[float]]) -> MoveResult: ...

    def render(self) -> Panorama: ...

    def close(self) -> None: ...
