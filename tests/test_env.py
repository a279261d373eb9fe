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


def two_episode_env(box_room, shuffle=False):
    sim = EmbeddedSimulator(box_room, camera=CameraConfig(resolution=8))
    episodes = [
        make_episode((0.0, 0.0, 1.5), 0.0, (0.0, 0.0, -1.5), "walk forward and stop", radius=1.0),
        make_episode((0.0, 0.0, -1.5), math.pi, (0.0, 0.0, 1.5), "turn around, then walk", radius=1.0),
    ]
    episodes[1] = Episode(
        2,
        2,
        "box",
        episodes[1].start_position,
        episodes[1].start_rotation,
        episodes[1].instruction_text,
        (5, 9, 2),
        episodes[1].goals,
    )
    return VLNCEEnv(sim, episodes, shuffle=shuffle)


def test_gymnasium_check_env_passes(box_room):
    from gymnasium.utils.env_checker import check_env

    for shuffle in (False, True):
        check_env(two_episode_env(box_room, shuffle), skip_render_check=True)


def test_a_seed_fixes_the_episode_sequence(box_room):
    env = two_episode_env(box_room)
    first = [env.reset(seed=3)[1]["episode_id"], env.reset()[1]["episode_id"], env.reset()[1]["episode_id"]]
    assert first == [1, 2, 1]  # the list's order, cycling
    assert env.reset(seed=3)[1]["episode_id"] == 1  # a seed starts the sequence again
    shuffled = two_episode_env(box_room, shuffle=True)
    orders = {
        seed: [shuffled.reset(seed=seed)[1]["episode_id"], shuffled.reset()[1]["episode_id"]] for seed in range(8)
    }
    assert all(sorted(order) == [1, 2] for order in orders.values())
    assert len({tuple(order) for order in orders.values()}) == 2  # the seed picks the order
    assert [shuffled.reset(seed=5)[1]["episode_id"], shuffled.reset()[1]["episode_id"]] == orders[5]


def test_the_observation_holds_the_padded_instruction_tokens(box_room):
    env = two_episode_env(box_room)
    env.reset(seed=0)
    obs, _ = env.reset()
    assert obs["instruction_tokens"].shape == (200,) and obs["instruction_tokens"].dtype == np.int64
    assert obs["instruction_tokens"][:4].tolist() == [5, 9, 2, 0] and not obs["instruction_tokens"][3:].any()
    assert env.observation_space.contains(obs)


def test_instructions_are_folded_to_printable_ascii():
    from trajwp.sim.env import printable_instruction

    assert printable_instruction("Walk past the “café” — it’s on the left…") == (
        'Walk past the "caf" - it\'s on the left...'
    )


def test_the_end_of_an_episode_reports_the_vlnce_measures(env):
    env.reset(seed=0)
    for _ in range(9):  # 2.25 m of the 3 m: 0.75 m short of the goal, inside its 1 m radius
        *_, info = env.step(1)
        assert "metrics" not in info
    *_, terminated, _, info = env.step(0)
    metrics = info["metrics"]
    assert terminated and metrics["sr"] == 1.0 and metrics["osr"] == 1.0
    assert metrics["ne"] == pytest.approx(0.75, abs=0.05)
    assert metrics["path_length"] == pytest.approx(2.25, abs=1e-6)
    assert metrics["spl"] == pytest.approx(1.0)  # d0 3 m over max(d0, 2.25 m)
    assert metrics["steps"] == 10 and metrics["cr"] == 0.0
    with pytest.raises(NavigationError, match="over"):
        env.step(1)


def test_an_episode_runs_only_in_its_own_scene(small_dataset):
    """On a split of two scenes, every episode resets in the scene it names (its distance to the goal is
    its recorded geodesic), and an env over one simulator refuses the other scene's, naming both, and
    leaves no episode current."""
    from trajwp.sim.episodes import read_split

    data, _ = small_dataset
    episodes = read_split(data / "val_seen" / "val_seen.json.gz").episodes
    scenes = sorted({e.scene_id for e in episodes})
    assert len(scenes) == 2
    env = VLNCEEnv.from_split(data, "val_seen", camera=CameraConfig(resolution=8))
    for episode in episodes:
        _, info = env.reset(options={"episode": episode})
        assert env.scene_id == episode.scene_id
        assert info["distance_to_goal"] == pytest.approx(episode.geodesic_distance, abs=0.1), episode.episode_id
    held = env.scene_id  # the last episode's scene, which the env's simulator now holds
    same = next(e for e in episodes if e.scene_id == held)
    other = next(e for e in episodes if e.scene_id != held)
    single = VLNCEEnv(env.sim, episodes, scene_id=held)
    single.reset(options={"episode": same})
    with pytest.raises(
        NavigationError, match=f"episode {other.episode_id} is in scene '{other.scene_id}'.*holds '{held}'"
    ):
        single.reset(options={"episode": other})
    with pytest.raises(NavigationError, match="call reset before step"):
        single.step(1)
