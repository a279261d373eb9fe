"""Rollouts, Algorithm 1's clearance refinement, stitching, demonstrations and the target heatmap."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajwp.data.clearance_refinement import RefinementConfig, SegmentOutcome, refine_trajectory
from trajwp.data.demonstrations import DemonstrationConfig, sample_demonstrations
from trajwp.data.rollouts import forward_rollout, free_travel_distances
from trajwp.data.stitching import Segment, choose_next, stitch, turning_angle
from trajwp.data.waypoint_targets import open_bins, target_heatmap
from trajwp.geometry.polar import polar_bin_centre
from trajwp.geometry.polyline import polyline_length
from trajwp.geometry.tsdf import LocalTSDF
from trajwp.sim.pathfinder import PathFinder


@pytest.fixture(scope="module")
def apartment_pathfinder(apartments):
    return PathFinder(apartments[1])


def test_free_travel_agrees_with_stepping_forward(apartment_pathfinder):
    pf = apartment_pathfinder
    rng = np.random.default_rng(0)
    angles = np.arange(120) * (2 * math.pi / 120)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    for _ in range(4):
        start = pf.random_navigable_point(rng)[[0, 2]]
        travel = free_travel_distances(pf, start, directions)
        for direction, distance in zip(directions, travel, strict=True):
            rollout = forward_rollout(pf, start, start + direction * 3.0)
            steps = len(rollout.points) - 1
            assert distance == pytest.approx(steps * 0.25)
            assert rollout.collided == (steps < 12)


def test_free_travel_in_the_box_room_known_answer(box_room):
    pf = PathFinder(box_room)
    start = np.array([0.0, 0.0])
    # The +x wall's inner face is at x = 2.0; the agent's centre stays 0.1 m (+ up to 1.5 cells) off it.
    travel = free_travel_distances(pf, start, np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]))
    assert travel[0] == pytest.approx(1.75)
    assert travel[1] == pytest.approx(2.25)
    assert travel[2] == pytest.approx(1.75)


def test_forward_rollout_steps_and_collision(l_corridor):
    pf = PathFinder(l_corridor)
    clear = forward_rollout(pf, np.array([1.0, 1.0]), np.array([3.1, 1.0]))
    assert not clear.collided and len(clear.points) == 9  # ⌊2.1 / 0.25⌋ = 8 steps
    np.testing.assert_allclose(np.linalg.norm(np.diff(clear.points, axis=0), axis=1), 0.25)
    blocked = forward_rollout(pf, np.array([1.0, 1.0]), np.array([1.0, 3.5]))  # through the wall at z = 2
    assert blocked.collided and len(blocked.points) < 10


def ramp_tsdf(slope: float = 0.2, n: int = 64, resolution: float = 0.1) -> LocalTSDF:
    """TSDF growing along +x (right): the ascent direction is +x everywhere."""
    coords = (np.arange(n) + 0.5) * resolution - n * resolution / 2
    values = np.tile(slope * coords, (n, 1)).astype(np.float32)
    return LocalTSDF(values, resolution, np.zeros(2), 0.0)


def straight(n: int = 9, step: float = 0.25) -> np.ndarray:
    return np.stack([np.zeros(n), np.arange(n) * step], axis=1)


def test_refinement_pushes_up_the_tsdf_keeping_ends_and_length_bound():
    tsdf, raw = ramp_tsdf(), straight()
    cfg = RefinementConfig(iterations=20, initial_step=0.1, length_slack=0.15)
    refined = refine_trajectory(raw, tsdf, cfg)
    assert refined.outcome == SegmentOutcome.REFINED
    np.testing.assert_allclose(refined.points[[0, -1]], raw[[0, -1]])
    assert polyline_length(refined.points) <= (1 + cfg.length_slack) * polyline_length(raw) + 1e-12
    assert (refined.points[1:-1, 0] > 0).all()  # every intermediate point moved to higher TSDF
    before = tsdf.value_and_gradient(raw)[0]
    after = tsdf.value_and_gradient(refined.points)[0]
    assert (after >= before - 1e-9).all() and after.sum() > before.sum()
    assert refined.accepted + refined.rejected == cfg.iterations


def test_refinement_step_schedule_halves_on_rejection_and_decays_on_acceptance():
    raw = straight(3, 1.0)  # one intermediate point at (0, 1)
    plain = {"smoothing": 0.0}  # the appendix's Algorithm 1 as written
    refined = refine_trajectory(
        raw, ramp_tsdf(), RefinementConfig(iterations=1, initial_step=0.1, length_slack=1.0, **plain)
    )
    assert refined.points[1, 0] == pytest.approx(0.1)  # accepted: moved by η0
    two = refine_trajectory(
        raw, ramp_tsdf(), RefinementConfig(iterations=2, initial_step=0.1, length_slack=1.0, **plain)
    )
    assert two.points[1, 0] == pytest.approx(0.1 + 0.07)  # then by 0.7·η0
    smoothed = refine_trajectory(raw, ramp_tsdf(), RefinementConfig(iterations=1, initial_step=0.1, length_slack=1.0))
    assert smoothed.points[1, 0] == pytest.approx(0.1 * 0.75)  # then a quarter of the way back to the midpoint
    # λ = 0: any move lengthens the straight line, so every update is rejected.
    rejected = refine_trajectory(raw, ramp_tsdf(), RefinementConfig(iterations=5, length_slack=0.0))
    assert rejected.rejected == 5 and rejected.accepted == 0
    np.testing.assert_array_equal(rejected.points, raw)


def test_refinement_flat_short_and_out_of_bounds():
    flat = LocalTSDF(np.ones((64, 64), np.float32), 0.1, np.zeros(2), 0.0)
    np.testing.assert_array_equal(refine_trajectory(straight(), flat).points, straight())
    short = refine_trajectory(straight(2), ramp_tsdf())
    assert short.outcome == SegmentOutcome.SHORT
    off_map = straight(9, 0.5)  # 4 m long on a 6.4 m map: the intermediate points pass y = 3.2
    refined = refine_trajectory(off_map, ramp_tsdf())
    assert refined.outcome == SegmentOutcome.OUT_OF_BOUNDS
    np.testing.assert_array_equal(refined.points, off_map)


def segment(source: int, target: int, start, end, steps: int = 4) -> Segment:
    points = np.linspace(start, end, steps + 1)
    return Segment(source, target, points, points + 0.01)


def test_stitching_prefers_smooth_turns_and_never_goes_back():
    first = segment(0, 1, (0, 0), (1, 0))
    options = {1: [segment(1, 0, (1, 0), (0, 0)), segment(1, 2, (1, 0), (1, 1)), segment(1, 3, (1, 0), (1.2, 1.0))]}
    rng = np.random.default_rng(0)
    for _ in range(20):
        stitched = stitch(first, options, 8, math.radians(60), rng)
        assert stitched.nodes == [0, 1, 3]  # 1 -> 3 turns ~79°, less than 1 -> 2's 90°; 1 -> 0 is going back
        assert stitched.filled == 8
        np.testing.assert_allclose(stitched.adjusted - stitched.raw, 0.0, atol=1e-12)


def test_stitching_draws_uniformly_among_smooth_candidates_and_pads_dead_ends():
    first = segment(0, 1, (0, 0), (1, 0))
    options = {1: [segment(1, 2, (1, 0), (2, 0.3)), segment(1, 3, (1, 0), (2, -0.3))]}
    rng = np.random.default_rng(0)
    picks = {tuple(stitch(first, options, 12, math.radians(60), rng).nodes) for _ in range(30)}
    assert picks == {(0, 1, 2), (0, 1, 3)}
    dead_end = stitch(first, options, 12, math.radians(60), rng)
    assert dead_end.filled == 8
    assert np.all(dead_end.raw[8:] == 0)
    np.testing.assert_allclose(dead_end.raw[:8].sum(axis=0), [2.0, dead_end.raw[:8].sum(axis=0)[1]])


def test_stitching_skips_a_continuation_laid_off_the_navigable_space():
    first = segment(0, 1, (0, 0), (0.9, 0))  # the rollout stops 0.1 m short of node 1 at (1, 0)
    options = {1: [segment(1, 2, (1, 0), (2, 0.3)), segment(1, 3, (1, 0), (2, -0.3))]}

    def navigable(points):  # a wall along z = 0.25 blocks the way to node 2
        return points[:, 1] < 0.25

    rng = np.random.default_rng(0)
    for _ in range(10):
        stitched = stitch(first, options, 12, math.radians(60), rng, navigable)
        assert stitched.nodes == [0, 1, 3]
    assert navigable(np.cumsum(stitched.adjusted[: stitched.filled], axis=0)).all()
    blocked = stitch(first, options, 12, math.radians(60), rng, lambda points: points[:, 0] < 1.5)
    assert blocked.nodes == [0, 1] and blocked.filled == 4  # nothing fits: the trajectory ends padded


def test_choose_next_and_turning_angle():
    assert turning_angle(np.array([1.0, 0.0]), np.array([0.0, 2.0])) == pytest.approx(math.pi / 2)
    rng = np.random.default_rng(0)
    assert choose_next(np.array([1.0, 0.0]), [np.array([-1.0, 0.1]), np.array([0.0, 1.0])], 0.5, rng) == 1


def test_target_heatmap_peak_wrap_farther_kept_and_obstacle_first():
    free = np.full(120, 3.0)
    heatmap = target_heatmap(polar_bin_centre(np.array([0]), np.array([5])), free)
    assert heatmap.shape == (120, 12) and heatmap.max() == pytest.approx(10.0)
    assert np.unravel_index(heatmap.argmax(), heatmap.shape) == (0, 5)
    assert heatmap[119, 5] == pytest.approx(heatmap[1, 5])  # wraps round 360°
    both = target_heatmap(polar_bin_centre(np.array([30, 30]), np.array([2, 7])), free)
    assert np.unravel_index(both.argmax(), both.shape) == (30, 7)
    blocked = free.copy()
    blocked[28:33] = 1.0  # an obstacle 1 m away along bins 28..32
    masked = target_heatmap(polar_bin_centre(np.array([30]), np.array([7])), blocked)
    assert np.all(masked[28:33, 4:] == 0) and masked[28:33, :4].max() > 0
    assert np.array_equal(open_bins(blocked)[30], np.arange(12) < 4)


def test_demonstrations_are_navigable_paths_in_forward_steps(apartment_pathfinder):
    pf = apartment_pathfinder
    rng = np.random.default_rng(3)
    cfg = DemonstrationConfig(waypoints_per_source=3)
    found = 0
    for _ in range(3):
        source = pf.random_navigable_point(rng)[[0, 2]]
        for demo in sample_demonstrations(pf, source, rng, cfg):
            found += 1
            gaps = np.linalg.norm(np.diff(demo.points, axis=0), axis=1)
            assert np.all(gaps <= 0.25 + 1e-9) and np.median(gaps) == pytest.approx(0.25)
            assert len(demo.points) <= 13 and 1 <= demo.steps <= 12
            np.testing.assert_allclose(demo.points[0], source)
            assert pf.navigable_xz(demo.points).all()
            on_floor = np.array([demo.waypoint[0], pf.floor_height, demo.waypoint[1]])
            start = np.array([source[0], pf.floor_height, source[1]])
            assert cfg.min_distance <= pf.geodesic_distance(on_floor, start) <= cfg.max_distance
            assert abs(demo.steps * 0.25 - pf.geodesic_distance(on_floor, start)) <= 0.25
    assert found >= 3


def test_smoothing_straightens_a_zigzag_without_lengthening_it_or_moving_its_ends():
    from trajwp.data.clearance_refinement import laplacian_smoothed

    zigzag = np.array([[0.0, 0.0], [0.1, 0.25], [-0.1, 0.5], [0.1, 0.75], [0.0, 1.0]])
    smooth = laplacian_smoothed(zigzag, 0.25, 2)
    np.testing.assert_array_equal(smooth[[0, -1]], zigzag[[0, -1]])
    assert polyline_length(smooth) < polyline_length(zigzag)
    assert np.abs(smooth[1:-1, 0]).max() < np.abs(zigzag[1:-1, 0]).max()
    np.testing.assert_array_equal(laplacian_smoothed(straight(), 0.5, 3), straight())  # a straight line stays


def test_refinement_with_smoothing_turns_less_and_still_gains_clearance():
    def mean_turn(points):
        steps = np.diff(points, axis=0)
        headings = np.arctan2(steps[:, 1], steps[:, 0])
        return float(np.abs(np.diff(headings)).mean())

    # A TSDF with a bump: clearance grows away from x = 0 differently along y, so points move unevenly.
    n, resolution = 64, 0.1
    coords = (np.arange(n) + 0.5) * resolution - n * resolution / 2
    xs, ys = np.meshgrid(coords, coords)
    values = (0.2 * xs * (1 + np.sin(4 * ys))).astype(np.float32)
    tsdf = LocalTSDF(values, resolution, np.zeros(2), 0.0)
    raw = straight()
    plain = refine_trajectory(raw, tsdf, RefinementConfig(smoothing=0.0)).points
    smoothed = refine_trajectory(raw, tsdf, RefinementConfig(smoothing=0.25)).points
    assert mean_turn(smoothed) < mean_turn(plain)
    before = tsdf.value_and_gradient(raw)[0].sum()
    assert tsdf.value_and_gradient(smoothed)[0].sum() > before
