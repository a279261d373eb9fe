"""The gymnasium environment over an episode."""

import math

import numpy as np
import pytest

from trajwp.errors import NavigationError
from trajwp.geometry import quaternion_from_heading
from trajwp.sim.config import CameraConfig
from trajwp.sim.embedded import EmbeddedSimulator
from trajwp.sim.env import VLNCEEnv
from trajwp.sim.episodes import Episode, Goal
from trajwp.sim.protocol import Simulator


def make_episode(start, heading, goal, text="", radius=3.0):
    return Episode(1, 1, "box", start, tuple(quaternion_from_heading(heading)), text, goals=(Goal(goal, radius),))


@pytest.fixture
def env(box_room):
    sim = EmbeddedSimulator(box_room, camera=CameraConfig(resolution=16))
    episode = make_episode((0.0, 0.0, 1.5), 0.0, (0.0, 0.0, -1.5), "walk forward and stop", radius=1.0)
    return VLNCEEnv(sim, [episode])


def test_the_embedded_backend_fills_the_protocol(box_room):
    assert isinstance(EmbeddedSimulator(box_room, camera=CameraConfig(resolution=8)), Simulator)


def test_reset_and_step_follow_the_gym_api(env):
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["instruction"] == "walk forward and stop"
    np.testing.assert_allclose(obs["pose"], [0.0, 0.0, 1.5, 0.0])
    assert info["distance_to_goal"] == pytest.approx(3.0, abs=0.05)
    obs, reward, terminated, truncated, info = env.step(1)
    assert reward == pytest.approx(0.25, abs=0.02)  # a quarter metre closer
    assert not terminated and not truncated
    for _ in range(8):
        env.step(1)
    obs, reward, terminated, truncated, info = env.step(0)
    assert terminated and info["distance_to_goal"] < 1.0
    assert reward == pytest.approx(env.success_reward, abs=0.01)


def test_turning_is_free_and_truncation_at_the_limit(box_room):
    from trajwp.sim.config import AgentConfig

    sim = EmbeddedSimulator(box_room, agent=AgentConfig(max_steps=3), camera=CameraConfig(resolution=8))
    env = VLNCEEnv(sim, [make_episode((0.0, 0.0, 0.0), math.pi, (1.0, 0.0, 1.0))])
    env.reset()
    _, reward, *_ = env.step(2)
    assert reward == pytest.approx(0.0)
    env.step(2)
    *_, terminated, truncated, _ = env.step(3)
    assert truncated and not terminated


def test_step_before_reset_is_an_error(box_room):
    env = VLNCEEnv(EmbeddedSimulator(box_room, camera=CameraConfig(resolution=8)))
    with pytest.raises(NavigationError):
        env.step(1)
    with pytest.raises(NavigationError, match="episode"):
        env.reset()
