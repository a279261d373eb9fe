"""The one place for headings, quaternions and the panorama's view order."""

import math

import numpy as np
import pytest

from trajwp.geometry import (
    heading_direction,
    heading_from_quaternion,
    heading_towards,
    panorama_view_headings,
    quaternion_from_heading,
    wrap_angle,
    yaw_rotation_matrix,
)


def test_heading_zero_faces_minus_z_and_positive_turns_left():
    np.testing.assert_allclose(heading_direction(0.0), [0.0, -1.0], atol=1e-12)
    # Facing -z, the agent's left is -x: a +90° yaw faces -x.
    np.testing.assert_allclose(heading_direction(math.pi / 2), [-1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("heading", np.linspace(-3.1, 3.1, 13))
def test_heading_quaternion_and_direction_round_trips(heading):
    assert heading_from_quaternion(quaternion_from_heading(heading)) == pytest.approx(heading, abs=1e-9)
    d = heading_direction(heading)
    assert heading_towards(d[0], d[1]) == pytest.approx(heading, abs=1e-9)


def test_r2r_example_rotation():
    # REFERENCE.md's real val-unseen start rotation [x, y, z, w] = [0, 0.6199, 0, -0.7847], by hand:
    # (q_w, q_y) = (-0.7847, 0.6199) lies in the second quadrant, atan(0.6199 / 0.7847) = 38.3082°, so
    # atan2(q_y, q_w) = 180° - 38.3082° = 141.6918°; doubled, 283.3837°; wrapped to [-180°, 180°), -76.6163°
    # = -1.337207 rad: a turn of 76.6° to the right (clockwise seen from above) of the identity's -z.
    assert heading_from_quaternion([0, 0.6199, 0, -0.7847]) == pytest.approx(-1.337207, abs=1e-6)
    # -q is the same rotation: 2·atan2(-0.6199, 0.7847) = 2 · (-38.3082°) = -76.6163° directly.
    assert heading_from_quaternion([0, -0.6199, 0, 0.7847]) == pytest.approx(-1.337207, abs=1e-6)
    # Facing (-sin φ, -cos φ) = (sin 76.6163°, -cos 76.6163°) = (0.97284, -0.23147): mostly +x, the right of -z.
    np.testing.assert_allclose(heading_direction(-1.337207), [0.97284, -0.23147], atol=1e-5)
    # And back: the quaternion of that yaw is (0, sin(φ/2), 0, cos(φ/2)) = (0, -0.6199, 0, 0.7847), i.e. -q.
    np.testing.assert_allclose(quaternion_from_heading(-1.337207), [0, -0.6199, 0, 0.7847], atol=1e-4)


def test_yaw_rotation_maps_camera_forward_to_the_heading_direction():
    for heading in (0.0, 0.7, -2.0):
        forward = yaw_rotation_matrix(heading) @ np.array([0.0, 0.0, -1.0])
        np.testing.assert_allclose(forward[[0, 2]], heading_direction(heading), atol=1e-12)
        right = yaw_rotation_matrix(heading) @ np.array([1.0, 0.0, 0.0])
        # The camera's right is the clockwise quarter turn of its forward.
        np.testing.assert_allclose(right[[0, 2]], heading_direction(heading - math.pi / 2), atol=1e-12)


def test_panorama_views_go_clockwise_from_the_heading():
    headings = panorama_view_headings(0.3)
    assert len(headings) == 12
    assert headings[0] == pytest.approx(0.3)
    # View 3 looks to the agent's right: for an agent facing -z that is +x.
    np.testing.assert_allclose(heading_direction(panorama_view_headings(0.0)[3]), [1.0, 0.0], atol=1e-12)
    steps = wrap_angle(np.diff(headings))
    np.testing.assert_allclose(steps, -math.pi / 6)


def test_bad_quaternion_is_rejected():
    with pytest.raises(ValueError, match="4 finite numbers"):
        heading_from_quaternion([0, float("nan"), 0, 1])
