"""Navigation metrics on hand-computed cases, edge cases included."""

import math

import numpy as np
import pytest

from trajwp.sim.measures import (
    collision_rate,
    dtw_distance,
    episode_metrics,
    mean_metrics,
    ndtw,
    oracle_success,
    path_length,
    spl,
    success,
)


def test_success_uses_strict_less_than_by_default():
    assert success(True, 2.99) == 1.0
    assert success(True, 3.0) == 0.0  # VLN-CE: <
    assert success(True, 3.0, inclusive=True) == 1.0  # ETPNav: <=
    assert success(False, 0.0) == 0.0  # never stopped


def test_oracle_success_counts_any_step():
    assert oracle_success([7.0, 2.5, 6.0]) == 1.0
    assert oracle_success([7.0, 3.0, 6.0]) == 0.0
    assert oracle_success([7.0, 3.0], inclusive=True) == 1.0


def test_spl_by_hand():
    # d0 = 10 m, walked 12.5 m, succeeded: 10 / 12.5 = 0.8.
    assert spl(1.0, 10.0, 12.5) == pytest.approx(0.8)
    # Shorter than d0 (cut inside the success radius): capped at 1.
    assert spl(1.0, 10.0, 8.0) == pytest.approx(1.0)
    assert spl(0.0, 10.0, 10.0) == 0.0
    # Start on the goal, never move, stop: success without a path.
    assert spl(1.0, 0.0, 0.0) == 1.0


def test_path_length_by_hand():
    assert path_length([[0, 0, 0], [3, 0, 4], [3, 0, 4], [3, 0, 5]]) == pytest.approx(6.0)
    assert path_length([[1, 0, 1]]) == 0.0


def test_dtw_by_hand():
    ref = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    assert dtw_distance(ref, ref) == 0.0
    # A path one metre to the side all along: each of the 3 matched pairs costs 1.
    assert dtw_distance(ref + [0, 0, 1], ref) == pytest.approx(3.0)
    # Standing still at the start: matched to every reference point, 0 + 1 + 2.
    assert dtw_distance([[0, 0, 0]], ref) == pytest.approx(3.0)
    # Lingering (repeated points) costs nothing extra when it lingers on the reference.
    assert dtw_distance([[0, 0, 0], [0, 0, 0], [1, 0, 0], [2, 0, 0]], ref) == 0.0


def test_dtw_matches_a_plain_double_loop():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(7, 3)), rng.normal(size=(5, 3))
    acc = np.full((8, 6), np.inf)
    acc[0, 0] = 0
    for i in range(1, 8):
        for j in range(1, 6):
            acc[i, j] = np.linalg.norm(a[i - 1] - b[j - 1]) + min(acc[i - 1, j], acc[i, j - 1], acc[i - 1, j - 1])
    assert dtw_distance(a, b) == pytest.approx(acc[-1, -1])


def test_ndtw_by_hand():
    ref = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    assert ndtw(ref, ref) == 1.0
    assert ndtw(ref + [0, 0, 1], ref) == pytest.approx(math.exp(-3.0 / (3 * 3.0)))


def test_collision_rate():
    assert collision_rate([True, False, False, True]) == 0.5
    assert collision_rate([]) == 0.0


def test_episode_metrics_edge_cases():
    gt = [[0, 0, 0], [0.25, 0, 0]]
    # Never stopped (the step limit ended it) although it reached the goal: OSR 1, SR 0, SPL 0.
    m = episode_metrics([[0, 0, 0], [0.25, 0, 0]], [4.0, 2.0], False, [False], 500, 4.0, gt)
    assert (m.osr, m.sr, m.spl, m.sdtw) == (1.0, 0.0, 0.0, 0.0)
    # Started inside the success radius and stopped at once: a zero-length path.
    m = episode_metrics([[0, 0, 0], [0, 0, 0]], [1.0, 1.0], True, [False], 1, 1.0, gt)
    assert m.sr == 1.0 and m.path_length == 0.0 and m.spl == pytest.approx(1.0) and m.ne == 1.0
    assert m.steps == 1 and m.cr == 0.0
    # No ground-truth locations: nDTW is undefined, the means skip it.
    m = episode_metrics([[0, 0, 0]], [5.0], True, [], 0, 5.0, None)
    assert math.isnan(m.ndtw)


def test_means_are_plain_means_over_episodes():
    rows = [
        {"ne": 1, "osr": 1, "sr": 1, "spl": 0.5, "ndtw": 0.8, "sdtw": 0.8, "path_length": 10, "steps": 40, "cr": 0.0},
        {
            "ne": 3,
            "osr": 0,
            "sr": 0,
            "spl": 0.0,
            "ndtw": float("nan"),
            "sdtw": float("nan"),
            "path_length": 6,
            "steps": 20,
            "cr": 0.1,
        },
    ]
    means = mean_metrics(rows)
    assert means["ne"] == 2 and means["sr"] == 0.5 and means["spl"] == 0.25 and means["steps"] == 30
    assert means["ndtw"] == pytest.approx(0.8) and means["episodes"] == 2


class _Script:
    """A policy that plays a fixed list of actions."""

    def __init__(self, actions):
        self.actions = list(actions)

    def reset(self, episode, simulator):
        self.queue = list(self.actions)

    def act(self, observation):
        return self.queue.pop(0)


def test_collisions_are_counted_per_action_per_move_and_per_metre_against_a_wall(box_room):
    """From z = 1.5 facing the wall at z = -2.5 (the box room's), 20 moves of 0.25 m: the agent's 0.1 m
    radius, kept on the 0.05 m navigability grid, stops it 0.1-0.15 m short of the wall, so 3.75-3.9 m
    are free: 15 moves go through and the other 5 collide. Two turns and a STOP never collide: they
    lower CR (5 / 23) but not the collisions per move (5 / 20); the same walk as one trajectory of 20
    points has the same collisions per move and per metre, and CR 5 / 21 (its STOP only)."""
    import numpy as np

    from trajwp.geometry import quaternion_from_heading
    from trajwp.nav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, TrajectoryAction
    from trajwp.nav.episode_runner import run_episode
    from trajwp.sim.config import CameraConfig
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.episodes import Episode, Goal

    sim = EmbeddedSimulator(box_room, camera=CameraConfig(resolution=8))
    start = (0.0, 0.0, 1.5)
    episode = Episode(1, 1, "box", start, tuple(quaternion_from_heading(0.0)), "walk to the wall",
                      goals=(Goal((0.0, 0.0, -1.5), 3.0),), geodesic_distance=3.0)  # fmt: skip
    points = np.array([[0.0, 0.0, 1.5 - 0.25 * i] for i in range(1, 21)])
    for actions, steps in (
        ([TURN_LEFT, TURN_RIGHT, *[MOVE_FORWARD] * 20, STOP], 23),
        ([TrajectoryAction(points), STOP], 21),
    ):
        row = run_episode(sim, _Script(actions), episode, None)
        stopped = row["path"][-1][2]
        assert -2.4 <= stopped <= -2.35  # the wall's face at -2.5, less the radius and the grid's margin
        assert row["path_length"] == pytest.approx(start[2] - stopped)
        assert row["collisions"] == 5 and row["moves"] == 20 and row["steps"] == steps
        assert row["cr"] == pytest.approx(5 / steps)
        assert row["collisions_per_move"] == pytest.approx(5 / 20)
        assert row["collisions_per_metre"] == pytest.approx(5 / row["path_length"])
    assert row["actions"][0]["collided"] == [15, 16, 17, 18, 19]  # the trajectory's last five points


def test_collisions_per_move_and_metre_of_a_quiet_episode_are_zero():
    from trajwp.sim.measures import collisions_per_metre, collisions_per_move

    assert collisions_per_move([False, False], [False, False]) == 0.0  # two turns: no move to divide by
    assert collisions_per_move([True, False, False], [True, True, False]) == 0.5
    assert collisions_per_metre([], 0.0) == 0.0
    with pytest.raises(ValueError, match="2 collision flags for 1 move flags"):
        collisions_per_move([True, False], [True])


def test_a_splits_collisions_per_move_and_metre_are_pooled_over_its_moves_and_metres():
    """One collision in 2 moves (0.5 m) and none in 8 moves (2 m): 1 / 10 per move and 1 / 2.5 m, not
    the means of the episodes' ratios (0.25, 1.0); a row from before the measures existed is left out."""
    rows = [
        {"collisions_per_move": 0.5, "moves": 2, "collisions_per_metre": 2.0, "path_length": 0.5},
        {"collisions_per_move": 0.0, "moves": 8, "collisions_per_metre": 0.0, "path_length": 2.0},
    ]
    rows = [
        r | {"ne": 1.0, "osr": 1.0, "sr": 1.0, "spl": 1.0, "ndtw": 1.0, "sdtw": 1.0, "steps": 5, "cr": 0.1}
        for r in rows
    ]
    old = {k: v for k, v in rows[1].items() if k not in ("collisions_per_move", "moves", "collisions_per_metre")}
    means = mean_metrics([*rows, old])
    assert means["collisions_per_move"] == pytest.approx(0.1)
    assert means["collisions_per_metre"] == pytest.approx(0.4)
    assert means["moves"] == pytest.approx(5.0) and means["episodes"] == 3


def test_bootstrap_intervals_of_the_episode_means():
    from trajwp.sim.measures import bootstrap_intervals

    assert bootstrap_intervals([{"sr": 1.0, "spl": 0.5}] * 10, ("sr", "spl")) == {"sr": [1.0, 1.0], "spl": [0.5, 0.5]}
    rows = [{"sr": float(i % 2)} for i in range(400)]  # SR 0.5 over 400 episodes: ±1.96·sqrt(0.25 / 400) = ±0.049
    (lo, hi) = bootstrap_intervals(rows, ("sr",))["sr"]
    assert lo < 0.5 < hi
    assert 0.04 < 0.5 - lo < 0.06 and 0.04 < hi - 0.5 < 0.06
    assert bootstrap_intervals(rows, ("sr",)) == bootstrap_intervals(rows, ("sr",))  # a fixed seed
    assert all(math.isnan(v) for v in bootstrap_intervals([{"sr": None}], ("sr",))["sr"])  # no finite value


def test_collision_sites_split_a_trajectory_agents_collisions():
    from trajwp.eval.collision_sites import collision_sites

    traj = [[0.0, 0.0]] * 5
    paired = {  # decision 1: 2 points back then 3 fresh; its points 1 (back) and 4 (last) collided
        "collisions": 3,
        "actions": [{"trajectory": traj, "collided": [1, 4]}, {"trajectory": traj[:3], "collided": [1]}, 0],
        "decisions": [{"trajectory": traj, "walk_back": 2}, {"trajectory": traj[:3], "walk_back": 0}, {"chosen": 0}],
    }
    unpaired = {"collisions": 4, "actions": [{"trajectory": traj, "collided": [0]}, 1, 1], "decisions": []}
    assert collision_sites([paired, unpaired]) == {
        "walk_back": 1,
        "trajectory": 1,
        "last_point": 1,
        "unpaired": 1,
        "discrete": 3,
    }
