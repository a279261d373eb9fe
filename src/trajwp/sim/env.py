"""A ``gymnasium.Env`` over VLN-CE episodes on any :class:`~trajwp.sim.protocol.Simulator`.

Observation (a ``Dict`` space):

- ``rgb`` (12, N, N, 3) uint8 and ``depth`` (12, N, N) float32 metres in [0, max_depth]: the panorama,
  view 0 along the heading, then clockwise;
- ``instruction``: the instruction's text, folded to printable ASCII (typographic quotes and dashes
  become ASCII ones, anything else outside ``string.printable`` is dropped), at most 2000 characters;
- ``instruction_tokens`` (200,) int64: the episode file's ``instruction_tokens``, zero-padded (ids in
  that file's ``instruction_vocab``, not any model's; exact, unlike the folded text);
- ``pose`` [x, y, z, heading] float32: metres in the world frame (y up), heading in radians.

Actions: ``Discrete(4)`` with R2R-CE's ids (0 STOP, 1 MOVE_FORWARD 0.25 m, 2 TURN_LEFT 15°,
3 TURN_RIGHT 15°). Reward: the decrease in geodesic distance to the goal (metres), plus
``success_reward`` on a STOP within the goal radius. ``terminated`` on STOP, ``truncated`` at the step
limit (500 actions, STOP included).

``info`` every step: ``episode_id``, ``distance_to_goal``, ``collided``, ``steps_taken``, ``collisions``;
at the end of an episode (terminated or truncated) also ``metrics``: the VLN-CE measures of the episode
(``ne``, ``osr``, ``sr``, ``spl``, ``ndtw``, ``sdtw``, ``path_length``, ``steps``, ``cr``, ``moves``,
``collisions_per_move``, ``collisions_per_metre``, as
:func:`trajwp.sim.measures.episode_metrics` computes them for ``trajwp eval nav``; nDTW against the
dense ground-truth path when ``ground_truth`` is given, else the episode's ``reference_path``; None
where a measure is undefined, as in ``episodes.jsonl``).

Seeding follows Gymnasium's contract: ``reset(seed=s)`` starts the episode sequence again, in an order
that ``s`` fixes (the list's own order, or a permutation drawn from ``s`` with ``shuffle=True``); a
``reset()`` without a seed goes on to the next episode. ``reset(options={"episode": e})`` runs ``e``.

An episode runs only in its own scene (its ``scene_id``): an env over one simulator refuses the episodes
of any other scene, naming both; :meth:`VLNCEEnv.from_split` loads each episode's scene as the
evaluation harness does. A reset that fails leaves no episode current.
"""

from __future__ import annotations

import math
import os
import string
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from trajwp.errors import NavigationError
from trajwp.sim.agent import Action
from trajwp.sim.config import AgentConfig, CameraConfig
from trajwp.sim.episodes import Episode, EpisodeError, GroundTruth, read_split, resolve_scene
from trajwp.sim.measures import run_metrics
from trajwp.sim.observation import observe
from trajwp.sim.protocol import Simulator

MAX_INSTRUCTION_CHARS = 2000
INSTRUCTION_TOKENS = 200  # R2R-CE's padded length
_TOKEN_HIGH = 2**31 - 1
_PRINTABLE = set(string.printable)
_ASCII_FOLDS = str.maketrans({"‘": "'", "’": "'", "“": '"', "”": '"', "–": "-", "—": "-", "…": "..."})


def printable_instruction(text: str) -> str:
    """``text`` folded to the observation space's printable ASCII (see the module docstring)."""
    folded = text.translate(_ASCII_FOLDS)
    return "".join(c for c in folded if c in _PRINTABLE)[:MAX_INSTRUCTION_CHARS]


def padded_tokens(tokens: tuple[int, ...] | list[int]) -> np.ndarray:
    """(200,) int64: the instruction's token ids, zero-padded or cut to R2R-CE's length."""
    out = np.zeros(INSTRUCTION_TOKENS, np.int64)
    ids = np.asarray(tokens, np.int64)[:INSTRUCTION_TOKENS]
    out[: len(ids)] = ids
    return out


class VLNCEEnv(gym.Env):
    """One agent following instructions through R2R-CE episodes (see the module docstring).

    Args:
        simulator: the backend.
        episodes: the episodes ``reset`` goes through when no episode is passed.
        success_reward: added on a successful STOP.
        ground_truth: the episodes' dense ground-truth paths by id (a split's ``_gt`` file), for nDTW.
        shuffle: a seeded reset draws the episode order from the seed (else the list's order).
        scene_id: the scene the simulator holds, as episodes name it (default: the first reset
            episode's); episodes of another scene are refused unless ``scene_loader`` is given.
        scene_loader: ``(scene_id, episode_id) -> Simulator`` for the scene an episode names, called when
            an episode of another scene is reset (with the same camera, so the spaces hold).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        simulator: Simulator,
        episodes: list[Episode] | None = None,
        success_reward: float = 2.5,
        ground_truth: Mapping[int, GroundTruth] | None = None,
        shuffle: bool = False,
        scene_id: str | None = None,
        scene_loader: Callable[[str, int], Simulator] | None = None,
    ) -> None:
        self.sim = simulator
        self.scene_id = scene_id
        self._scene_loader = scene_loader
        self.episodes = list(episodes or [])
        self.success_reward = success_reward
        self.ground_truth = dict(ground_truth or {})
        self.shuffle = shuffle
        self._order = np.arange(len(self.episodes))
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
                "instruction_tokens": gym.spaces.Box(0, _TOKEN_HIGH, (INSTRUCTION_TOKENS,), np.int64),
                "pose": gym.spaces.Box(-np.inf, np.inf, (4,), np.float32),
            }
        )
        self._distance = math.inf
        self._collided: list[bool] = []
        self._moved: list[bool] = []  # per action, whether it was a MOVE_FORWARD

    @classmethod
    def from_split(
        cls,
        data_dir: str | os.PathLike[str],
        split: str,
        scenes_dir: str | os.PathLike[str] | None = None,
        camera: CameraConfig | None = None,
        agent: AgentConfig | None = None,
        **kwargs: Any,
    ) -> VLNCEEnv:
        """An env over every episode of ``data_dir/split/split.json.gz`` (its ``_gt`` file for nDTW) on the
        embedded backend, each run in the scene it names (resolved against ``scenes_dir``, default
        ``data_dir``; one scene loaded at a time). ``kwargs``: ``success_reward``, ``shuffle``.

        Raises:
            EpisodeError: a bad split file, an empty split, or a scene that does not resolve.
        """
        from trajwp.sim.embedded import EmbeddedSimulator
        from trajwp.sim.scene_io import load_episode_scene

        split_file = Path(data_dir) / split / f"{split}.json.gz"
        loaded = read_split(split_file)
        if not loaded.episodes:
            raise EpisodeError(f"{split_file}: the split has no episodes")
        scenes = Path(scenes_dir) if scenes_dir is not None else Path(data_dir)

        def load(scene_id: str, episode_id: int) -> Simulator:
            scene = load_episode_scene(resolve_scene(scene_id, scenes, episode_id))
            return EmbeddedSimulator(scene, agent=agent, camera=camera)

        first = loaded.episodes[0]
        simulator = load(first.scene_id, first.episode_id)
        return cls(
            simulator,
            loaded.episodes,
            ground_truth=loaded.ground_truth,
            scene_id=first.scene_id,
            scene_loader=load,
            **kwargs,
        )

    def _observe(self) -> dict[str, Any]:
        assert self.episode is not None
        observation = observe(self.sim, printable_instruction(self.episode.instruction_text))
        observation["instruction_tokens"] = padded_tokens(self.episode.instruction_tokens)
        return observation

    def _info(self, collided: bool = False) -> dict[str, Any]:
        return {
            "episode_id": self.episode.episode_id if self.episode else None,
            "distance_to_goal": self._distance,
            "collided": collided,
            "steps_taken": self.sim.steps_taken,
            "collisions": self.sim.collisions,
        }

    def _episode_metrics(self, called_stop: bool) -> dict[str, float | None]:
        assert self.episode is not None
        truth = self.ground_truth.get(self.episode.episode_id)
        reference = truth.locations if truth else self.episode.reference_path or None
        return run_metrics(self.sim, self.episode, called_stop, self._collided, reference, moved=self._moved).to_json()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        episode = (options or {}).get("episode")
        if seed is not None:  # a seed starts the sequence again, in the order it fixes
            self._order = self.np_random.permutation(len(self.episodes)) if self.shuffle else self._order
            self._next = 0
        if episode is None:
            if not self.episodes:
                raise NavigationError("reset needs options={'episode': Episode} or a list of episodes")
            episode = self.episodes[int(self._order[self._next % len(self.episodes)])]
            self._next += 1
        self.episode = None  # until this one is in place: a failed reset leaves no episode current
        if not episode.goals:
            raise NavigationError(f"episode {episode.episode_id} has no goal (a test split cannot be run)")
        self._enter_scene(episode)
        self.sim.reset(np.asarray(episode.start_position), episode.start_heading)
        self.episode = episode
        self._distance = self.sim.pathfinder.geodesic_distance(self.sim.get_state().position, episode.goal_position)
        self._collided, self._moved = [], []
        return self._observe(), self._info()

    def _enter_scene(self, episode: Episode) -> None:
        """Make the simulator hold the scene ``episode`` names (load it, or refuse another scene)."""
        if self.scene_id is None:
            self.scene_id = episode.scene_id
        if episode.scene_id == self.scene_id:
            return
        if self._scene_loader is None:
            raise NavigationError(
                f"episode {episode.episode_id} is in scene {episode.scene_id!r}, but this env's simulator holds "
                f"{self.scene_id!r}: make one env per scene, or use VLNCEEnv.from_split (it loads each episode's scene)"
            )
        self.sim = self._scene_loader(episode.scene_id, episode.episode_id)
        self.scene_id = episode.scene_id

    def step(self, action: int):
        if self.episode is None:
            raise NavigationError("call reset before step")
        if self.sim.done:
            raise NavigationError(f"episode {self.episode.episode_id} is over: call reset")
        collided = self.sim.step(action)
        previous = self._distance
        self._distance = self.sim.pathfinder.geodesic_distance(
            self.sim.get_state().position, self.episode.goal_position
        )
        self._collided.append(bool(collided))
        self._moved.append(int(action) == Action.MOVE_FORWARD)
        reward = previous - self._distance if math.isfinite(previous - self._distance) else 0.0
        terminated = int(action) == Action.STOP
        if terminated and self._distance < self.episode.goals[0].radius:
            reward += self.success_reward
        truncated = not terminated and self.sim.done
        info = self._info(collided)
        if terminated or truncated:
            info["metrics"] = self._episode_metrics(called_stop=terminated)
        return self._observe(), float(reward), terminated, truncated, info
