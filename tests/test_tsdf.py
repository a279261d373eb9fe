"""The local TSDF: the analytic box room, gradients away from walls, gradcheck, bad depth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import BOX_ROOM
from trajwp.errors import ObservationError, TrajwpError
from trajwp.geometry.polar import egocentric_to_world
from trajwp.geometry.tsdf import LocalTSDF, TSDFConfig, build_tsdf, sample_tsdf, signed_distance
from trajwp.sim.render import PanoramaRenderer

POSE = (np.array([0.3, 0.0, -0.4]), 0.7)


@pytest.fixture(scope="module")
def box_tsdf(box_room):
    position, heading = POSE
    panorama = PanoramaRenderer(box_room).render(position, heading)
    return build_tsdf(panorama.depth, 90.0, 1.25, TSDFConfig(), position[[0, 2]], heading)


def analytic_box_sdf(tsdf: LocalTSDF) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance to the box room's walls at every cell centre (positive inside), and the cells."""
    n = tsdf.values.shape[0]
    coords = (np.arange(n) + 0.5) * tsdf.resolution - tsdf.size / 2
    ego = np.stack(np.meshgrid(coords, coords), axis=-1)
    world = egocentric_to_world(ego, tsdf.agent_xz, tsdf.heading)
    x, z = world[..., 0], world[..., 1]
    x0, z0, x1, z1 = BOX_ROOM
    inside = (x > x0) & (x < x1) & (z > z0) & (z < z1)
    depth_in = np.minimum.reduce([x - x0, x1 - x, z - z0, z1 - z])
    out = np.hypot(np.maximum(np.maximum(x0 - x, x - x1), 0), np.maximum(np.maximum(z0 - z, z - z1), 0))
    return np.where(inside, depth_in, -out), ego


def test_box_room_signed_distance_within_one_cell(box_tsdf):
    expected, ego = analytic_box_sdf(box_tsdf)
    expected = np.clip(expected, -1.0, 1.0)
    # Cells whose nearest wall could lie off the map see no obstacle there: compare the inner part.
    inner = np.all(np.abs(ego) < box_tsdf.size / 2 - 1.0, axis=-1)
    error = np.abs(box_tsdf.values - expected)[inner]
    res = box_tsdf.resolution
    assert error.max() <= 1.2 * res
    assert error.mean() < 0.3 * res
    clear = inner & (np.abs(expected) > res)
    assert np.all(np.sign(box_tsdf.values[clear]) == np.sign(expected[clear]))


def test_truncation_and_map_metadata(box_tsdf):
    assert box_tsdf.values.shape == (128, 128)
    assert box_tsdf.values.max() <= 1.0 and box_tsdf.values.min() >= -1.0
    agent_cell = box_tsdf.world_to_map(POSE[0][[0, 2]])
    np.testing.assert_allclose(agent_cell, [64.0, 64.0])
    wall_point = np.array([BOX_ROOM[2] - 0.3, -0.4])  # 0.3 m from the +x wall
    assert box_tsdf.value_and_gradient(box_tsdf.world_to_ego(wall_point))[0][0] == pytest.approx(0.3, abs=0.05)


def test_gradient_near_a_wall_points_away_from_it(box_tsdf):
    x0, z0, x1, z1 = BOX_ROOM
    near = {
        (x1 - 0.25, -0.4): (-1.0, 0.0),
        (x0 + 0.25, -0.4): (1.0, 0.0),
        (0.3, z0 + 0.25): (0.0, 1.0),
        (0.3, z1 - 0.25): (0.0, -1.0),
    }
    for point, away in near.items():
        _, gradient = box_tsdf.value_and_gradient(box_tsdf.world_to_ego(np.array(point)))
        world_gradient = egocentric_to_world(gradient[0], np.zeros(2), box_tsdf.heading)
        cosine = world_gradient @ np.array(away) / np.linalg.norm(world_gradient)
        assert cosine > 0.95, (point, world_gradient)


def test_numpy_gradient_matches_torch_autograd(box_tsdf):
    rng = np.random.default_rng(1)
    points = rng.uniform(-3.5, 3.5, (400, 2))  # some off the map: border padding
    values, gradients = box_tsdf.value_and_gradient(points)
    p = torch.tensor(points[None], requires_grad=True)
    sampled = sample_tsdf(torch.tensor(box_tsdf.values[None], dtype=torch.float64), p, box_tsdf.size)
    (autograd,) = torch.autograd.grad(sampled.sum(), p)
    np.testing.assert_allclose(values, sampled.detach().numpy()[0], atol=1e-9)
    np.testing.assert_allclose(gradients, autograd.numpy()[0], atol=1e-9)


def test_sample_tsdf_gradcheck_batched():
    rng = np.random.default_rng(2)
    tsdf = torch.tensor(rng.normal(size=(2, 16, 16)), dtype=torch.float64)
    # Points away from cell-centre lines, where the bilinear field is smooth.
    points = torch.tensor(rng.uniform(-0.7, 0.7, (2, 5, 2)), dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: sample_tsdf(tsdf, p, 1.6), (points,))
    assert torch.autograd.gradcheck(lambda t: sample_tsdf(t, points.detach(), 1.6), (tsdf.clone().requires_grad_(),))


def test_sample_tsdf_reads_cell_centres_and_pads_with_the_border():
    values = torch.arange(16, dtype=torch.float64).reshape(1, 4, 4)
    size = 4.0  # 1 m cells; cell (i, j) centred at x = j - 1.5, y = i - 1.5
    points = torch.tensor([[[-1.5, -1.5], [0.5, 1.5], [10.0, -1.5]]], dtype=torch.float64)
    np.testing.assert_allclose(sample_tsdf(values, points, size)[0].numpy(), [0.0, 14.0, 3.0])


def test_unknown_space_rule(box_room):
    position, heading = POSE
    depth = PanoramaRenderer(box_room).render(position, heading).depth
    as_free = build_tsdf(depth, 90.0, 1.25, TSDFConfig(unknown_as_occupied=False), position[[0, 2]], heading)
    as_occupied = build_tsdf(depth, 90.0, 1.25, TSDFConfig(), position[[0, 2]], heading)
    outside = ~as_occupied.observed_free & ~as_occupied.occupied
    assert outside.any()
    assert (as_occupied.values[outside] < 0).all()
    assert (as_free.values[outside] > 0).mean() > 0.9


def test_signed_distance_of_a_single_obstacle_cell():
    free = np.ones((21, 21), bool)
    free[10, 10] = False
    values = signed_distance(free, 0.1, 5.0)
    assert values[10, 10] == pytest.approx(-0.05)
    assert values[10, 15] == pytest.approx(0.5)
    assert values[13, 14] == pytest.approx(0.5)


def test_bad_depth_is_named():
    depth = np.ones((12, 8, 8), np.float32)
    depth[3, 2, 5] = np.nan
    with pytest.raises(ObservationError, match=r"view 3, pixel \(row 2, col 5\)"):
        build_tsdf(depth, 90.0, 1.25)
    depth[3, 2, 5] = -1.0
    with pytest.raises(ObservationError, match="negative"):
        build_tsdf(depth, 90.0, 1.25)
    with pytest.raises(ObservationError, match="shape"):
        build_tsdf(np.ones((12, 8, 6)), 90.0, 1.25)


def test_config_validation():
    with pytest.raises(TrajwpError, match=r"TSDFConfig\.size"):
        TSDFConfig(size=6.42)
    with pytest.raises(TrajwpError, match=r"TSDFConfig\.truncation"):
        TSDFConfig(truncation=0)
