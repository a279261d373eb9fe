"""Navigable space: rasterisation rules, islands, geodesics against analytic answers, paths."""

import itertools
import math

import numpy as np
import pytest

from conftest import build_scene
from trajwp.errors import NavigationError, SceneError
from trajwp.sim.config import AgentConfig
from trajwp.sim.pathfinder import PathFinder

CLEARANCE = AgentConfig().radius + 0.05 / 2  # the grid keeps radius + half a cell from geometry


def around_corner(a: np.ndarray, b: np.ndarray, corner: np.ndarray, radius: float) -> float:
    """Shortest path from a to b that wraps around a disk of ``radius`` at a convex obstacle corner:
    two tangent segments and the arc between the tangent points."""
    da, db = a - corner, b - corner
    la, lb = np.linalg.norm(da), np.linalg.norm(db)
    # The path goes round the side of the corner away from the obstacle: the reflex angle.
    between = 2 * math.pi - math.acos(np.dot(da, db) / (la * lb))
    arc = between - math.acos(radius / la) - math.acos(radius / lb)
    return math.sqrt(la**2 - radius**2) + math.sqrt(lb**2 - radius**2) + radius * max(arc, 0.0)


def test_l_corridor_geodesic_is_within_two_percent_of_the_analytic_path(l_corridor):
    pf = PathFinder(l_corridor)
    a, b = np.array([1.0, 0.0, 1.0]), np.array([9.0, 0.0, 9.0])
    # The clearance the grid really keeps from the two walls meeting at the inner corner (8, 2).
    cs = pf.cell_size
    column = pf.navigable[:, pf.cell_of([5.0, 0.0, 1.0])[1]]
    from_z_wall = 2.0 - (pf.cell_centre(np.flatnonzero(column).max(), 0)[2] + cs / 2)
    row = pf.navigable[pf.cell_of([9.0, 0.0, 6.0])[0]]
    from_x_wall = pf.cell_centre(0, np.flatnonzero(row).min())[0] - cs / 2 - 8.0
    clearance = 0.5 * (from_z_wall + from_x_wall)
    assert CLEARANCE - 1e-6 <= clearance <= CLEARANCE + 1.5 * cs  # at least the radius, at most 1.5 cells more
    # The path turns around the inner corner, keeping that clearance from it.
    expected = around_corner(a[[0, 2]], b[[0, 2]], np.array([8.0, 2.0]), clearance)
    assert expected > np.linalg.norm(b - a) * 1.2  # the corner matters
    assert pf.geodesic_distance(a, b) == pytest.approx(expected, rel=0.02)
    path = pf.shortest_path(a, b)
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert length == pytest.approx(expected, rel=0.02)


def test_shortest_path_is_a_smooth_walkable_polyline(l_corridor):
    pf = PathFinder(l_corridor)
    a, b = np.array([1.0, 0.0, 1.0]), np.array([9.0, 0.0, 9.0])
    path = pf.shortest_path(a, b)
    np.testing.assert_allclose(path[0], a)
    np.testing.assert_allclose(path[-1], b)
    assert len(path) <= 12  # a few vertices round the corner, not a staircase of 300 cells
    assert all(pf.segment_is_navigable(p, q) for p, q in itertools.pairwise(path))


def test_geodesic_is_symmetric_and_euclidean_in_the_open(l_corridor):
    pf = PathFinder(l_corridor)
    a, b = np.array([1.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.3])
    assert pf.geodesic_distance(a, b) == pytest.approx(np.linalg.norm(b - a), rel=0.01)
    c = np.array([9.0, 0.0, 8.0])
    assert pf.geodesic_distance(a, c) == pytest.approx(pf.geodesic_distance(c, a), rel=0.02)


def test_distance_fields_are_cached_per_goal(l_corridor):
    pf = PathFinder(l_corridor)
    goal = [9.0, 0.0, 9.0]
    assert pf.distance_field(goal) is pf.distance_field(goal)


def test_navigability_respects_walls_radius_and_floor(box_room):
    pf = PathFinder(box_room)
    assert pf.is_navigable([0.0, 0.0, 0.0])
    assert not pf.is_navigable([1.95, 0.0, 0.0])  # within the radius of the wall at x = 2
    assert pf.is_navigable([2.0 - CLEARANCE - 0.05, 0.0, 0.0])
    assert not pf.is_navigable([5.0, 0.0, 0.0])  # outside: no floor
    assert not pf.is_navigable([0.0, 1.0, 0.0])  # a metre above the floor
    snapped = pf.snap_point([5.0, 0.7, 0.0])
    assert pf.is_navigable(snapped) and snapped[0] == pytest.approx(2.0 - CLEARANCE, abs=0.06)


def test_table_blocks_rug_does_not_and_a_low_wall_cuts_off_an_island():
    polygon = [(0.0, 0.0), (8.0, 0.0), (8.0, 4.0), (0.0, 4.0)]
    scene = build_scene(
        [(0.0, 0.0, 8.0, 4.0)],
        polygon,
        extra=[
            ("table", (1.0, 0.7, 1.0, 2.0, 0.75, 2.0)),  # a top only: its underside is open below 0.7
            ("rug", (3.0, 0.0, 1.0, 4.5, 0.01, 3.0)),
            ("low wall", (6.0, 0.0, 0.0, 6.1, 0.8, 4.0)),  # across the room at x = 6, 0.8 m high
        ],
    )
    pf = PathFinder(scene)
    assert not pf.is_navigable([1.5, 0.0, 1.5])  # under the table: its top is in the body band
    assert pf.is_navigable([3.7, 0.0, 2.0])  # on the rug
    left, right = pf.island_of([2.5, 0.0, 3.5]), pf.island_of([7.0, 0.0, 2.0])
    assert left > 0 and right > 0 and left != right
    assert pf.geodesic_distance([2.5, 0.0, 3.5], [7.0, 0.0, 2.0]) == math.inf
    assert len(pf.shortest_path([2.5, 0.0, 3.5], [7.0, 0.0, 2.0])) == 0
    # Visible but unreachable: at camera height the agent sees over the low wall to the far wall.
    from trajwp.sim.render import PanoramaRenderer

    pano = PanoramaRenderer(scene).render([4.0, 0.0, 2.0], -math.pi / 2)  # facing +x
    centre = pano.depth.shape[1] // 2
    assert pano.depth[0, centre - 2, centre] == pytest.approx(4.0, abs=0.02)


def test_random_points_are_navigable_and_deterministic(apartments):
    pf = PathFinder(apartments[0])
    points = [pf.random_navigable_point(np.random.default_rng(7)) for _ in range(2)]
    np.testing.assert_array_equal(points[0], points[1])
    rng = np.random.default_rng(0)
    for _ in range(50):
        p = pf.random_navigable_point(rng)
        assert pf.is_navigable(p) and pf.island_of(p) == pf.largest_island


def test_goal_off_the_navigable_space_is_an_error(box_room):
    pf = PathFinder(box_room)
    with pytest.raises(NavigationError, match="not on the navigable space"):
        pf.geodesic_distance([0.0, 0.0, 0.0], [9.0, 0.0, 9.0])


def test_a_scene_without_floor_at_its_height_has_no_navigable_space(box_room):
    from dataclasses import replace

    with pytest.raises(SceneError, match="no navigable space"):
        PathFinder(replace(box_room, floor_height=1.0))


def test_try_step_slides_along_a_wall(box_room):
    pf = PathFinder(box_room)
    edge = 2.0 - CLEARANCE - 0.1
    start = np.array([edge, 0.0])
    # 45° into the wall at x = 2: with sliding the agent keeps the z component.
    end, collided = pf.try_step(start, start + 0.25 * np.array([math.sqrt(0.5), math.sqrt(0.5)]))
    assert collided
    assert end[1] - start[1] > 0.15
    assert pf.is_navigable([end[0], 0.0, end[1]])
    stopped, collided = pf.try_step(start, start + np.array([0.25, 0.0]), allow_sliding=False)
    assert collided and stopped[0] < 2.0 - CLEARANCE + 0.01 and stopped[1] == pytest.approx(0.0)
