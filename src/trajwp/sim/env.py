"""A ``gymnasium.Env`` over VLN-CE episodes on any :class:`~trajwp.sim.protocol.Simulator`.

Observation: ``rgb`` (12, N, N, 3) uint8, ``depth`` (12, N, N) float32 metres, ``instruction`` (text)
and ``pose`` [x, y, z, heading] float32 (metres, radians). Actions: Discrete(4) with R2R-CE's ids
(0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT). Reward: the decrease in geodesic distance to the
goal, plus ``success_reward`` on a successful STOP. ``terminated`` on STOP, ``truncated`` at the step
limit.
"""

from __future__ import annotations

import math
import string
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from trajwp.errors import NavigationError
from trajwp.sim.agent import Action
from trajwp.sim.episodes import Episode
from trajwp.sim.observation import observe
from trajwp.sim.protocol import Simulator

MAX_INSTRUCTION_CHARS = 2000


class VLNCEEnv(gym.Env):
    """One agent following instructions; ``reset(options={"episode": Episode})`` starts an R2R-CE episode
    (see :mod:`trajwp.sim.episodes`); without one, ``reset`` cycles through ``episodes``.

    Args:
        simulator: the backend.
        episodes: the episodes ``reset`` cycles through when no episode is passed.
        success_reward: added on a successful STOP.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self, simulator: Simulator, episodes: list[Episode] | None = None, success_reward: float = 2.5
    ) -> None:
        self.sim = simulator
        self.episodes = list(episodes or [])
        self.success_reward = success_reward
        self._next = 0
        self.episode: Episode | None = None
        camera = simulator.camera
        n, views = camera.resolution, camera.num_views
        self.action_space = gym.spaces.Discrete(len(Action))
        self.observation_space = gym.spaces.Dict(
            {
                "rgb": gym.spaces.Box(0, 255, (views, n, n, 3), np.uint8),
                "depth": gym.spaces.Box(0.0, camera.max_depth, (views, n, n), np.float32),
                "instruction": gym.spaces.Text(MAX_INSTRUCTION_CHARS, min_length=0, charset=string.printable),
                "pose": gym.spaces.Box(-np.inf, np.inf, (4,), np.float32),
            }
        )
        self._distance = math.inf

    def _observe(self) -> dict[str, Any]:
        assert self.episode is not None
        return observe(self.sim, self.episode.instruction_text[:MAX_INSTRUCTION_CHARS])

    def _info(self, collided: bool = False) -> dict[str, Any]:
        return {
            "episode_id": self.episode.episode_id if self.episode else None,
            "distance_to_goal": self._distance,
            "collided": collided,
            "steps_taken": self.sim.steps_taken,
            "collisions": self.sim.collisions,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        episode = (options or {}).get("episode")
        if episode is None:
            if not self.episodes:
                raise NavigationError("reset needs options={'episode': Episode} or a list of episodes")
            episode = self.episodes[self._next % len(self.episodes)]
            self._next += 1
        self.episode = episode
        self.sim.reset(np.asarray(episode.start_position), episode.start_heading)
        self._distance = self.sim.pathfinder.geodesic_distance(self.sim.get_state().position, episode.goal_position)
        return self._observe(), self._info()

    def step(self, action: int):
        if self.episode is None:
            raise NavigationError("call reset before step")
        collided = self.sim.step(action)
        previous = self._distance
        self._distance = self.sim.pathfinder.geodesic_distance(
            self.sim.get_state().position, self.episode.goal_position
        )
        reward = previous - self._distance if math.isfinite(previous - self._distance) else 0.0
        terminated = int(action) == Action.STOP
        if terminated and self._distance < self.episode.goals[0].radius:
            reward += self.success_reward
        truncated = not terminated and self.sim.done
        return self._observe(), float(reward), terminated, truncated, self._info(collided)
