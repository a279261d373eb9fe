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
