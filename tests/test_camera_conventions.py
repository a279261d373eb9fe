"""Both backends' camera conventions on a known scene: the order and orientation of the 12 panorama views.

View 0 faces the agent's heading (-z at identity rotation), then 30° steps clockwise seen from above. In
the 4 x 5 m box room, from (0.5, 0, -1.5), every wall is at another distance, so the depth at the centre
of each view (along the optical axis, which a centre pixel's ray is) says which wall that view sees. The
embedded renderer is checked against those hand-computed numbers; the Habitat backend's sensor rig (the
orientations, positions and HFOV it hands habitat-sim, the agent rotation it sets, the order it stacks
the views in) is checked against them too, rendered by the stand-in habitat-sim of
``tests/fake_habitat_sim.py``, whose pinhole cameras follow habitat-sim's frames (``Sensor.cpp``
``rotateX/Y/Z`` of the sensor node under the agent's). Where habitat-sim is installed,
``tests/test_habitat.py`` compares the two backends' panoramas of the same room rendered for real.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import AT_HEADING_0, CAMERA, POSITION, expected_depths
from fake_habitat_sim import FakeQuat, sensor_rotation


def test_the_hand_numbers_are_the_rooms_walls():
    """The table itself: view i's centre ray, yaw -30°·i from (0.5, -1.5), meets the wall named."""
    from conftest import BOX_ROOM

    x0, z0, x1, z1 = BOX_ROOM
    for i, (wall, depth) in enumerate(AT_HEADING_0):
        yaw = -math.radians(30 * i)
        dx, dz = -math.sin(yaw), -math.cos(yaw)
        hits = {}
        for name, t in (
            ("-x", (x0 - POSITION[0]) / dx if dx < -1e-9 else math.inf),
            ("+x", (x1 - POSITION[0]) / dx if dx > 1e-9 else math.inf),
            ("-z", (z0 - POSITION[2]) / dz if dz < -1e-9 else math.inf),
            ("+z", (z1 - POSITION[2]) / dz if dz > 1e-9 else math.inf),
        ):
            hits[name] = t
        assert min(hits, key=hits.get) == wall
        assert hits[wall] == pytest.approx(depth)


def _centre(depth: np.ndarray) -> np.ndarray:
    c = depth.shape[-1] // 2
    return depth[:, c, c]


@pytest.mark.parametrize("heading_deg", [0.0, 90.0, -60.0])
def test_the_embedded_views_face_clockwise_from_the_heading(box_room, heading_deg):
    from trajwp.sim.render import PanoramaRenderer

    pano = PanoramaRenderer(box_room, CAMERA).render(POSITION, math.radians(heading_deg))
    np.testing.assert_allclose(_centre(pano.depth), expected_depths(heading_deg), atol=2e-3)
    np.testing.assert_allclose(pano.headings, math.radians(heading_deg) - np.radians(30.0) * np.arange(12))


def test_the_habitat_rig_orders_and_orients_the_views_as_the_embedded_one(fake_habitat, box_room, tmp_path):
    """What the Habitat backend hands habitat-sim, rendered through habitat-sim's frames: view i of its
    panorama is the embedded view i, pixel for pixel."""
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.scene_io import save_scene

    stub, habitat = fake_habitat
    x0, z0, x1, z1 = (-1.9, -2.4, 1.9, 2.4)  # the room less the agent's radius
    stub.world.update(islands=[(x0, z0, x1, z1)], scene=box_room)
    folder = save_scene(box_room, tmp_path / "room")
    sim = habitat.HabitatSimulator(folder / "scene.glb", camera=CAMERA)
    specs = stub.instances[-1].agent.config.sensor_specifications
    assert [s.uuid for s in specs[:6]] == ["rgb_0", "depth_0", "semantic_0", "rgb_1", "depth_1", "semantic_1"]
    for spec in specs:
        view = int(spec.uuid.split("_")[1])
        assert spec.orientation[0] == spec.orientation[2] == 0.0  # a pure yaw: no pitch, no roll
        assert spec.orientation[1] == pytest.approx(-math.radians(30.0) * view)  # radians, clockwise
        assert list(spec.position) == [0.0, CAMERA.height, 0.0] and spec.hfov == CAMERA.hfov_deg
        assert list(spec.resolution) == [CAMERA.resolution, CAMERA.resolution]
    embedded = EmbeddedSimulator(box_room, camera=CAMERA)
    for heading_deg in (0.0, 90.0, -60.0):
        heading = math.radians(heading_deg)
        sim.reset(POSITION, heading)
        embedded.reset(POSITION, heading)
        assert sim.get_state().heading == pytest.approx(heading)
        # At identity rotation the agent faces -z; its heading turns it left (counter-clockwise from above).
        forward = sensor_rotation(stub.instances[-1].agent.get_state().rotation, specs[1].orientation) @ [0, 0, -1]
        assert forward[[0, 2]] == pytest.approx([-math.sin(heading), -math.cos(heading)], abs=1e-9)
        h_pano, e_pano = sim.render(), embedded.render()
        np.testing.assert_allclose(_centre(h_pano.depth), expected_depths(heading_deg), atol=2e-3)
        np.testing.assert_allclose(h_pano.depth, e_pano.depth, atol=1e-3)
        np.testing.assert_allclose(h_pano.headings, e_pano.headings)


def test_the_stand_in_cameras_follow_habitat_sims_frames():
    """The stand-in's rotation: a sensor yaw of -90° under an agent at identity looks down +x (right,
    seen from above, with -z ahead), and the agent's +90° yaw turns every view to the left."""
    identity = FakeQuat(0.0, 0.0, 0.0, 1.0)
    assert sensor_rotation(identity, [0.0, -math.pi / 2, 0.0]) @ [0, 0, -1] == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    left = FakeQuat(0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))
    assert sensor_rotation(left, [0.0, 0.0, 0.0]) @ [0, 0, -1] == pytest.approx([-1.0, 0.0, 0.0], abs=1e-12)
