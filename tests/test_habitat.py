"""The Habitat backend's contract, checked on a generated scene against the embedded backend: the y-up
stage, the collision flag, heights that follow the navmesh, island sampling, the shared errors, and
agreeing geodesics and actions.

Runs only where habitat-sim imports (the ``habitat`` extra, habitat-sim >= 0.2.5); skipped with the
reason elsewhere. Every check compares something: a loop that could skip all its cases asserts that it
compared enough.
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


def _points(sim, count: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [sim.pathfinder.random_navigable_point(rng) for _ in range(count)]


def test_habitat_backend_fills_the_protocol(both):
    from trajwp.sim.protocol import Simulator

    assert isinstance(both[1], Simulator)


def test_the_scene_loads_y_up(both):
    """A stage loaded as an MP3D mesh (gravity -Z) would put almost none of the embedded navigable
    points on the navmesh."""
    embedded, habitat = both
    points = _points(embedded, 40)
    on_navmesh = sum(habitat.pathfinder.is_navigable(p) for p in points)
    assert on_navmesh >= 0.8 * len(points)


def test_geodesics_agree_with_the_embedded_backend(both):
    embedded, habitat = both
    points = [p for p in _points(embedded, 24, seed=1) if habitat.pathfinder.is_navigable(p)]
    pairs = list(zip(points[::2], points[1::2], strict=False))
    compared = 0
    for a, b in pairs:
        expected = embedded.pathfinder.geodesic_distance(a, b)
        if not math.isfinite(expected):
            continue
        assert habitat.pathfinder.geodesic_distance(a, b) == pytest.approx(expected, rel=0.05)
        compared += 1
    assert compared >= 5


def test_walking_into_a_wall_reports_collisions_as_the_embedded_backend(both):
    embedded, habitat = both
    start = _points(embedded, 1, seed=2)[0]
    flags = {}
    for name, sim in (("embedded", embedded), ("habitat", habitat)):
        sim.reset(start, 0.7, snap=True)
        flags[name] = [sim.step("MOVE_FORWARD") for _ in range(60) if not sim.done]
    assert any(flags["embedded"]) and any(flags["habitat"])  # 15 m in one direction meets a wall
    first = {name: f.index(True) for name, f in flags.items()}
    assert abs(first["habitat"] - first["embedded"]) <= 2


def test_heights_follow_the_navmesh(both):
    embedded, habitat = both
    start = _points(embedded, 1, seed=3)[0]
    habitat.reset(start + np.array([0.0, 0.3, 0.0]), 0.0, snap=True)  # given 0.3 m above the floor
    y = habitat.get_state().position[1]
    assert y == pytest.approx(habitat.pathfinder.snap_point(start)[1], abs=1e-3)
    habitat.move_along([[0.0, 0.25], [0.0, 0.5], [0.0, 0.75]])
    here = habitat.get_state().position
    assert here[1] == pytest.approx(habitat.pathfinder.snap_point(here)[1], abs=1e-3)


def test_islands_are_sampled_one_based(both):
    _, habitat = both
    rng = np.random.default_rng(4)
    for _ in range(10):
        point = habitat.pathfinder.random_navigable_point(rng, island=1)
        assert habitat.pathfinder._pf.get_island(point.astype(np.float32)) == 0


def test_both_backends_raise_the_same_errors(both):
    from trajwp.errors import NavigationError

    for sim in both:
        far = np.array([1000.0, 0.0, 1000.0])
        inside = _points(both[0], 1, seed=5)[0]
        with pytest.raises(NavigationError):
            sim.pathfinder.geodesic_distance(far, inside)
        with pytest.raises(NavigationError):
            sim.pathfinder.snap_point([math.nan, 0.0, 0.0])


def test_actions_and_panorama_match(both):
    embedded, habitat = both
    start = _points(embedded, 1, seed=1)[0]
    for sim in both:
        sim.reset(start, 0.3, snap=True)
    habitat.step("TURN_LEFT")
    assert habitat.get_state().heading == pytest.approx(0.3 + math.radians(15), abs=1e-4)
    pano = habitat.render()
    assert pano.rgb.shape == (12, 32, 32, 3) and pano.depth.shape == (12, 32, 32)
    assert pano.depth.max() <= 10.0
