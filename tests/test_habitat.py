"""The Habitat backend's contract, checked on a generated scene against the embedded backend: the y-up
stage, the collision flag, heights that follow the navmesh, islands numbered as the embedded backend's,
the shared errors, agreeing geodesics and actions, and the same panorama of a known room.

Runs only where habitat-sim imports (habitat-sim >= 0.2.3, from conda: it is not on PyPI at these
versions); skipped with the reason elsewhere. What needs no habitat-sim is checked everywhere against a
stand-in (``tests/test_habitat_stage.py``, ``tests/test_camera_conventions.py``). Every check compares
something: a loop that could skip all its cases asserts that it compared enough.
"""

import math

import numpy as np
import pytest

habitat_sim = pytest.importorskip("habitat_sim", reason="habitat-sim is not installed (conda: see the README)")


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    from trajwp.sim.config import CameraConfig
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.habitat import HabitatSimulator
    from trajwp.sim.scene_io import save_scene
    from trajwp.world.procedural import generate_apartment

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


def test_islands_are_numbered_by_size_as_the_embedded_backends(both):
    from trajwp.errors import NavigationError

    embedded, habitat = both
    pf = habitat.pathfinder
    areas = [pf.island_area(i) for i in range(1, pf._pf.num_islands + 1)]
    assert areas == sorted(areas, reverse=True)
    rng = np.random.default_rng(4)
    points = [pf.random_navigable_point(rng, island=island) for island in (None, 1) for _ in range(10)]
    assert all(pf.island_of(p) == 1 for p in points)
    main = embedded.pathfinder.largest_island  # the same island: the embedded space's largest (but near walls)
    assert sum(embedded.pathfinder.island_of(p) == main for p in points) >= 0.8 * len(points)
    for bad in (0, -1, pf._pf.num_islands + 1):  # habitat-sim would abort on a CORRADE_ASSERT
        with pytest.raises(NavigationError):
            pf.random_navigable_point(rng, island=bad)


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


def test_both_backends_render_the_same_panorama_of_a_known_room(box_room, tmp_path):
    """The box room from (0.5, 0, -1.5): every view's centre depth names its wall (the table in
    ``tests/conftest.py``, checked in ``tests/test_camera_conventions.py``), and the two renderers agree pixel by pixel but for edges."""
    from conftest import CAMERA, POSITION, expected_depths
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.habitat import HabitatSimulator
    from trajwp.sim.scene_io import save_scene

    folder = save_scene(box_room, tmp_path / "room")
    habitat = HabitatSimulator(folder / "scene.glb", camera=CAMERA)
    embedded = EmbeddedSimulator(box_room, camera=CAMERA)
    try:
        for heading_deg in (0.0, 90.0):
            for sim in (habitat, embedded):
                sim.reset(POSITION, math.radians(heading_deg), snap=True)
            h_pano, e_pano = habitat.render(), embedded.render()
            c = CAMERA.resolution // 2
            np.testing.assert_allclose(h_pano.depth[:, c, c], expected_depths(heading_deg), atol=0.03)
            np.testing.assert_allclose(h_pano.headings, e_pano.headings)
            close = np.abs(h_pano.depth - e_pano.depth) < 0.05
            assert close.mean() > 0.9, f"heading {heading_deg}: {close.mean(axis=(1, 2))}"
    finally:
        habitat.close()
