"""The Habitat backend fills the same protocol and agrees with the embedded one on a generated scene.

Runs only where habitat-sim imports (the ``habitat`` extra); skipped with the reason elsewhere.
"""

import math

import numpy as np
import pytest

habitat_sim = pytest.importorskip("habitat_sim", reason="habitat-sim is not installed (the 'habitat' extra)")


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    from trajwp.sim.config import CameraConfig
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.habitat import HabitatSimulator
    from trajwp.sim.procedural import generate_apartment
    from trajwp.sim.scene_io import save_scene

    folder = save_scene(generate_apartment(0), tmp_path_factory.mktemp("scene"))
    camera = CameraConfig(resolution=32)
    habitat = HabitatSimulator(folder / "scene.glb", camera=camera)
    yield EmbeddedSimulator.from_path(folder, camera=camera), habitat
    habitat.close()


def test_habitat_backend_fills_the_protocol(both):
    from trajwp.sim.protocol import Simulator

    assert isinstance(both[1], Simulator)


def test_geodesics_agree_with_the_embedded_backend(both):
    embedded, habitat = both
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = embedded.pathfinder.random_navigable_point(rng)
        b = embedded.pathfinder.random_navigable_point(rng)
        if not (habitat.pathfinder.is_navigable(a) and habitat.pathfinder.is_navigable(b)):
            continue
        assert habitat.pathfinder.geodesic_distance(a, b) == pytest.approx(
            embedded.pathfinder.geodesic_distance(a, b), rel=0.05
        )


def test_actions_and_panorama_match(both):
    embedded, habitat = both
    start = embedded.pathfinder.random_navigable_point(np.random.default_rng(1))
    for sim in both:
        sim.reset(start, 0.3, snap=True)
    habitat.step("TURN_LEFT")
    assert habitat.get_state().heading == pytest.approx(0.3 + math.radians(15), abs=1e-4)
    pano = habitat.render()
    assert pano.rgb.shape == (12, 32, 32, 3) and pano.depth.shape == (12, 32, 32)
    assert pano.depth.max() <= 10.0
