"""Issue 26's low-obstacle subset on a hand-built room: a node whose straight line to its waypoint
crosses a 0.8 m partition within 1 m is in it; a node in the open, one whose line meets the partition
only beyond 1 m, and one whose line runs into a 2 m wardrobe are not."""

import numpy as np
import pytest

from conftest import build_scene
from trajwp.data.low_obstacles import LowObstacleRule, crosses_low_geometry, surface_heights
from trajwp.errors import TrajwpError
from trajwp.sim.raycast import RayCaster

ROOM = (-3.0, -3.0, 3.0, 3.0)
PARTITION = (-1.0, 0.0, -0.6, 1.0, 0.8, -0.5)  # x0, y0, z0, x1, y1, z1: 0.8 m tall, across the room
WARDROBE = (1.8, 0.0, 1.0, 2.6, 2.0, 1.6)  # 2 m tall
AHEAD = np.array([[0.0, 2.0]])  # a waypoint 2 m straight ahead (egocentric [right, forward])


@pytest.fixture(scope="module")
def caster():
    x0, z0, x1, z1 = ROOM
    scene = build_scene(
        [ROOM],
        [(x0, z0), (x1, z0), (x1, z1), (x0, z1)],
        extra=[("partition", PARTITION), ("wardrobe", WARDROBE)],
    )
    return RayCaster(scene, threads=1)


def pose(x: float, z: float, heading: float = 0.0) -> np.ndarray:
    return np.array([x, 0.0, z, heading])  # heading 0 faces -z


def test_surface_heights_are_the_partitions_top_and_the_floor(caster):
    heights = surface_heights(caster, np.array([[0.0, -0.55], [0.0, 2.0], [2.2, 1.3]]), 0.0, LowObstacleRule())
    np.testing.assert_allclose(heights, [0.8, 0.0, 0.0], atol=1e-4)  # the wardrobe's inside meets its bottom


def test_a_node_behind_the_partition_is_in_the_subset_and_one_in_the_open_is_not(caster):
    assert crosses_low_geometry(caster, pose(0.0, 0.2), AHEAD)  # the partition 0.7 m ahead
    assert not crosses_low_geometry(caster, pose(0.0, 2.5), np.array([[0.0, 1.5]]))  # open floor
    assert not crosses_low_geometry(caster, pose(0.0, 2.0), AHEAD * 2)  # the partition 2.5 m ahead: beyond reach
    assert crosses_low_geometry(caster, pose(0.0, 2.0), AHEAD * 2, LowObstacleRule(reach=3.0))
    assert not crosses_low_geometry(caster, pose(2.2, 2.5), np.array([[0.0, 1.2]]))  # into the wardrobe
    assert not crosses_low_geometry(caster, pose(0.0, 0.2), AHEAD, LowObstacleRule(low=0.9))  # a taller rule
    # the waypoint behind the agent (heading pi faces +z): its line runs away from the partition
    assert not crosses_low_geometry(caster, pose(0.0, 0.2, np.pi), AHEAD)
    assert not crosses_low_geometry(caster, pose(0.0, 0.2), np.zeros((0, 2)))  # no waypoints


def test_the_rule_refuses_heights_out_of_order():
    with pytest.raises(TrajwpError, match=r"LowObstacleRule.low must be in \[0, high = 1.25\) metres, got 1.5"):
        LowObstacleRule(low=1.5, high=1.25)
