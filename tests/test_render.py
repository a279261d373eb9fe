"""Rendering: analytic depth in a box room, the view order, clipping, RGB and semantics."""

import math

import numpy as np
import pytest

from conftest import BOX_HEIGHT, BOX_ROOM, build_scene
from trajwp.geometry import heading_direction, panorama_view_headings, yaw_rotation_matrix
from trajwp.sim.config import CameraConfig
from trajwp.sim.render import PanoramaRenderer, camera_rays
from trajwp.sim.semantics import ROOM_STYLE


def analytic_box_depth(eye: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Depth along the optical axis to the first of the six planes of the box room (directions have a
    unit forward component, so the ray parameter is the depth)."""
    x0, z0, x1, z1 = BOX_ROOM
    planes = [(0, x0), (0, x1), (1, 0.0), (1, BOX_HEIGHT), (2, z0), (2, z1)]
    best = np.full(len(directions), np.inf)
    for axis, value in planes:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (value - eye[axis]) / directions[:, axis]
        best = np.where((t > 1e-9) & (t < best), t, best)
    return best


@pytest.mark.parametrize(
    ("position", "heading_deg"), [((0.0, 0.0, 0.0), 0.0), ((0.7, 0.0, -1.1), 37.0), ((-1.5, 0.0, 2.0), -120.0)]
)
def test_box_room_depth_matches_the_analytic_planes(box_room, position, heading_deg):
    camera = CameraConfig(resolution=48)
    pano = PanoramaRenderer(box_room, camera).render(position, math.radians(heading_deg))
    eye = np.array(position) + np.array([0.0, camera.height, 0.0])
    heading = math.radians(heading_deg)
    rays = camera_rays(camera.resolution, camera.hfov_deg).astype(np.float64)
    for view, view_heading in enumerate(panorama_view_headings(heading)):
        directions = rays @ yaw_rotation_matrix(view_heading).T
        expected = analytic_box_depth(eye, directions).reshape(camera.resolution, camera.resolution)
        np.testing.assert_allclose(pano.depth[view], expected, atol=0.01)


def test_depth_is_along_the_optical_axis_not_the_ray(box_room):
    # Facing a wall square on, every pixel of the wall shows the same depth (a range image would not).
    camera = CameraConfig(resolution=32, hfov_deg=60.0)
    pano = PanoramaRenderer(box_room, camera).render((0.0, 0.0, 0.0), 0.0)  # facing -z, wall at z = -2.5
    centre_rows = pano.depth[0, 12:20, :]
    np.testing.assert_allclose(centre_rows, 2.5, atol=1e-3)


def test_view_order_follows_the_convention(box_room):
    camera = CameraConfig(resolution=16)
    pano = PanoramaRenderer(box_room, camera).render((0.0, 0.0, 1.0), 0.0)
    centre = camera.resolution // 2
    # View 0 faces -z (wall at z = -2.5, 3.5 m away); view 3 looks right, to +x (wall at x = 2, 2 m);
    # view 6 looks back to +z (1.5 m); view 9 to -x (2 m).
    for view, depth in ((0, 3.5), (3, 2.0), (6, 1.5), (9, 2.0)):
        assert pano.depth[view, centre - 1 : centre + 1, centre - 1 : centre + 1].mean() == pytest.approx(
            depth, abs=0.01
        )
    np.testing.assert_allclose(pano.headings, panorama_view_headings(0.0))


def test_depth_is_clipped_and_misses_read_zero():
    big = build_scene(
        [(-30.0, -30.0, 30.0, 30.0)], [(-30.0, -30.0), (30.0, -30.0), (30.0, 30.0), (-30.0, 30.0)], height=3.0
    )
    pano = PanoramaRenderer(big, CameraConfig(resolution=16, max_depth=10.0)).render((0.0, 0.0, 0.0), 0.0)
    assert pano.depth.max() == pytest.approx(10.0)
    assert pano.depth.min() > 0.0


def test_rays_that_hit_nothing_read_zero_depth():
    from trajwp.world.builder import SceneBuilder
    from trajwp.world.furniture import quad_mesh

    builder = SceneBuilder()
    builder.add("floor", None, [quad_mesh(-3.0, -3.0, 3.0, 3.0, 0.0, up=True)])
    pano = PanoramaRenderer(builder.build([], [], {}), CameraConfig(resolution=16)).render((0.0, 0.0, 0.0), 0.0)
    top_half, bottom_centre = pano.depth[:, :8], pano.depth[0, -1, 8]
    assert np.all(top_half == 0.0) and np.all(pano.semantic[:, :8] == 0) and np.all(pano.rgb[:, :8] == 0)
    assert bottom_centre > 0.0


def test_rgb_and_semantic_carry_the_objects(box_room):
    camera = CameraConfig(resolution=24)
    pano = PanoramaRenderer(box_room, camera).render((0.0, 0.0, 0.0), 0.0)
    assert pano.rgb.shape == (12, 24, 24, 3) and pano.rgb.dtype == np.uint8
    assert pano.depth.dtype == np.float32 and pano.semantic.dtype == np.int32
    floor_id = next(o.id for o in box_room.objects.values() if o.category == "floor")
    bottom = pano.semantic[:, -1, :]
    assert np.all(bottom == floor_id)
    # The floor's pixels are the floor colour of its room type, shaded and textured (never brighter).
    floor_rgb = np.array(ROOM_STYLE["living room"]["floor"].rgb)
    pixels = pano.rgb[:, -1, :].reshape(-1, 3).astype(float)
    assert np.all(pixels <= floor_rgb + 1)
    ratios = pixels / floor_rgb
    assert np.allclose(ratios, ratios[:, :1], atol=0.02)  # same hue: one brightness factor per pixel


def test_view_zero_centre_looks_along_the_heading(box_room):
    heading = 0.4
    rays = camera_rays(9, 90.0)
    centre = rays[4 * 9 + 4] @ yaw_rotation_matrix(heading).T
    np.testing.assert_allclose(centre[[0, 2]] / np.linalg.norm(centre[[0, 2]]), heading_direction(heading), atol=1e-6)


def test_bad_resolution_is_rejected():
    from trajwp.errors import TrajwpError

    with pytest.raises(TrajwpError, match="resolution"):
        CameraConfig(resolution=0)
