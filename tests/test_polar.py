"""The egocentric frame and the polar grid: round trips and the convention against the panorama's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajwp.geometry import heading_direction, panorama_view_headings
from trajwp.geometry.polar import (
    DIRECTION_BIN_SIZE,
    clockwise_angle,
    egocentric_to_world,
    polar_bin_centre,
    polar_bin_of,
    world_to_egocentric,
)


@pytest.mark.parametrize("heading", [0.0, 0.7, -2.1, math.pi])
def test_world_egocentric_round_trip(heading):
    rng = np.random.default_rng(0)
    agent = np.array([1.5, -2.0])
    points = rng.uniform(-5, 5, (50, 2))
    ego = world_to_egocentric(points, agent, heading)
    np.testing.assert_allclose(egocentric_to_world(ego, agent, heading), points, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ego, axis=1), np.linalg.norm(points - agent, axis=1), atol=1e-12)


def test_forward_is_plus_y_and_right_is_plus_x():
    # Habitat yaw 0 faces -z with +x on the right.
    np.testing.assert_allclose(world_to_egocentric(np.array([0.0, -2.0]), np.zeros(2), 0.0), [0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(world_to_egocentric(np.array([3.0, 0.0]), np.zeros(2), 0.0), [3.0, 0.0], atol=1e-12)


def test_direction_bins_go_clockwise_like_the_panorama_views():
    heading = 0.4
    for view, view_heading in enumerate(panorama_view_headings(heading)):
        world = heading_direction(view_heading)  # the view's optical axis on the floor
        ego = world_to_egocentric(world, np.zeros(2), heading)
        direction, _, _ = polar_bin_of(ego * 2.0)
        assert direction == (10 * view) % 120


def test_polar_bin_round_trip_and_ranges():
    a, d = np.meshgrid(np.arange(120), np.arange(12), indexing="ij")
    centres = polar_bin_centre(a, d)
    direction, distance, valid = polar_bin_of(centres)
    assert valid.all()
    np.testing.assert_array_equal(direction, a)
    np.testing.assert_array_equal(distance, d)
    np.testing.assert_allclose(np.linalg.norm(centres, axis=-1), (d + 1) * 0.25)
    _, _, valid = polar_bin_of(np.array([[0.0, 0.2], [0.0, 3.25], [0.0, 3.249]]))
    assert valid.tolist() == [False, False, True]


def test_direction_wraps_round_360():
    just_left_of_forward = np.array([-math.sin(DIRECTION_BIN_SIZE * 0.4), math.cos(DIRECTION_BIN_SIZE * 0.4)])
    assert polar_bin_of(just_left_of_forward)[0] == 0
    assert clockwise_angle(np.array([-1.0, 0.0])) == pytest.approx(1.5 * math.pi)
