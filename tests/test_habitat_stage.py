"""What trajwp hands habitat-sim, checked without it: the y-up stage config (in trajwp's cache folder),
the collision rule, and the Habitat backend itself over a stand-in ``habitat_sim`` module (islands, a
``.navmesh`` baked for another body, an episode whose start is off the navmesh).

The stand-in (:func:`fake_habitat_module`) does what habitat-sim's source does where the backend relies
on it: a ``.navmesh`` is found beside a bare ``.glb`` (``Simulator._config_pathfinder``) or through a
stage config's ``nav_asset``; ``island_index`` outside ``[-1, num_islands)`` is a ``CORRADE_ASSERT``
(``IslandSystem::assertValidIsland``), which aborts the process and here raises :class:`CorradeAbort`;
``island_index=-1`` samples the whole navmesh. Its cameras are pinholes ray-cast with the embedded
ray caster (``tests/test_camera_conventions.py``).
"""

from __future__ import annotations

import copy
import importlib
import json
import logging
import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from trajwp.sim.habitat_stage import cache_dir, ensure_y_up_stage, habitat_collided, stage_config_path
from trajwp.sim.scene_io import scene_up_axis


class CorradeAbort(BaseException):  # what habitat-sim does: abort, not an exception to catch
    """habitat-sim's ``CORRADE_ASSERT``: the process would abort here."""


class FakeQuat:
    def __init__(self, x: float, y: float, z: float, w: float) -> None:
        self.x, self.y, self.z, self.w = x, y, z, w


def quat_matrix(q: FakeQuat) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def axis_rotation(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def sensor_rotation(agent_rotation: FakeQuat, orientation) -> np.ndarray:
    """World rotation of a sensor: the agent's, then the sensor node's ``rotateX``, ``rotateY``,
    ``rotateZ`` (``Sensor.cpp``; Magnum composes each after the last)."""
    rx, ry, rz = (axis_rotation(a, float(orientation[a])) for a in range(3))
    return quat_matrix(agent_rotation) @ (rz @ ry @ rx)


class FakeNavMeshSettings:
    def __init__(self) -> None:
        self.set_defaults()

    def set_defaults(self) -> None:  # NavMeshSettings::setDefaults (PathFinder.h)
        self.cell_size, self.cell_height = 0.05, 0.2
        self.agent_height, self.agent_radius, self.agent_max_climb, self.agent_max_slope = 1.5, 0.1, 0.2, 45.0


class FakePathFinder:
    """A navmesh of rectangles (x0, z0, x1, z1) at y = 0, one island each, in habitat-sim's
    ``island_index`` order."""

    def __init__(self) -> None:
        self.rects: list[tuple[float, float, float, float]] = []
        self.is_loaded = False
        self.nav_mesh_settings = FakeNavMeshSettings()
        self.asked: list[int] = []
        self._rng = np.random.default_rng(0)

    def load(self, rects, settings) -> None:
        self.rects, self.nav_mesh_settings, self.is_loaded = list(rects), settings, True

    def _check(self, island_index: int, optional: bool = True) -> None:
        self.asked.append(island_index)
        if not ((optional and island_index == -1) or 0 <= island_index < len(self.rects)):
            raise CorradeAbort(f"{island_index} not a valid index for this island system.")

    @property
    def num_islands(self) -> int:
        return len(self.rects)

    def island_area(self, island_index: int = -1) -> float:
        self._check(island_index)
        rects = self.rects if island_index == -1 else [self.rects[island_index]]
        return float(sum((x1 - x0) * (z1 - z0) for x0, z0, x1, z1 in rects))

    def seed(self, value: int) -> None:
        self._rng = np.random.default_rng(value)

    def get_random_navigable_point(self, max_tries: int = 10, island_index: int = -1) -> np.ndarray:
        self._check(island_index)
        if island_index == -1:
            areas = np.array([self.island_area(i) for i in range(len(self.rects))])
            island_index = int(self._rng.choice(len(self.rects), p=areas / areas.sum()))
        x0, z0, x1, z1 = self.rects[island_index]
        return np.array([self._rng.uniform(x0, x1), 0.0, self._rng.uniform(z0, z1)], np.float32)

    def get_island(self, point) -> int:
        x, _, z = np.asarray(point, np.float64)
        return next((i for i, (x0, z0, x1, z1) in enumerate(self.rects) if x0 <= x <= x1 and z0 <= z <= z1), -1)

    def is_navigable(self, point, max_y_delta: float = 0.5) -> bool:
        return self.get_island(point) >= 0 and abs(float(point[1])) <= max_y_delta

    def snap_point(self, point) -> np.ndarray:
        if not self.is_navigable(point):
            return np.full(3, np.nan, np.float32)
        return np.array([point[0], 0.0, point[2]], np.float32)

    def get_bounds(self):
        r = np.array(self.rects)
        return np.array([r[:, 0].min(), 0.0, r[:, 1].min()]), np.array([r[:, 2].max(), 0.0, r[:, 3].max()])

    def try_step(self, start, end):
        return np.asarray(end if self.is_navigable(end) else start, np.float32)

    try_step_no_sliding = try_step


class FakeAgent:
    def __init__(self, config) -> None:
        self.config = config
        self.state = types.SimpleNamespace(position=np.zeros(3, np.float32), rotation=FakeQuat(0, 0, 0, 1))

    def set_state(self, state, reset_sensors: bool = True) -> None:
        self.state = copy.deepcopy(state)

    def get_state(self):
        return copy.deepcopy(self.state)


class FakeSimulator:
    def __init__(self, configuration) -> None:
        module = sys.modules["habitat_sim"]
        module.instances.append(self)
        self.config = configuration
        self.recomputed: list[FakeNavMeshSettings] = []
        self.pathfinder = FakePathFinder()
        self.agent = FakeAgent(configuration.agents[0])
        scene_id = Path(configuration.sim_cfg.scene_id)
        if scene_id.name.endswith(".stage_config.json"):
            stage = json.loads(scene_id.read_text())
            stem = scene_id.name[: -len(".stage_config.json")]
            navmesh = Path(stage.get("nav_asset", scene_id.with_name(f"{stem}.navmesh")))
        else:
            navmesh = scene_id.with_suffix(".navmesh")
        if navmesh.is_file():
            self.pathfinder.load(module.world["islands"], copy.deepcopy(module.world["baked"]))

    def recompute_navmesh(self, pathfinder, settings) -> bool:
        self.recomputed.append(copy.deepcopy(settings))
        pathfinder.load(sys.modules["habitat_sim"].world["islands"], copy.deepcopy(settings))
        return True

    def get_agent(self, index: int) -> FakeAgent:
        return self.agent

    def get_sensor_observations(self) -> dict[str, np.ndarray]:
        """Pinhole images of every sensor (x right, y up, looking down -z; row 0 at the top), ray-cast
        into ``world["scene"]`` from the agent's state and each sensor's spec."""
        from trajwp.sim.raycast import RayCaster

        world = sys.modules["habitat_sim"].world
        caster = RayCaster(world["scene"], threads=1)
        state = self.agent.get_state()
        obs = {}
        for spec in self.agent.config.sensor_specifications:
            rows, cols = spec.resolution
            half = math.tan(math.radians(float(spec.hfov)) / 2)
            u = ((np.arange(cols) + 0.5) / cols * 2 - 1) * half
            v = -((np.arange(rows) + 0.5) / rows * 2 - 1) * half * rows / cols
            rays = np.stack([np.tile(u, rows), np.repeat(v, cols), -np.ones(rows * cols)], axis=1)
            rotation = sensor_rotation(state.rotation, spec.orientation)
            eye = np.asarray(state.position, np.float64) + quat_matrix(state.rotation) @ np.asarray(spec.position)
            t, tri = caster.cast(np.broadcast_to(eye, rays.shape), rays @ rotation.T)
            depth = np.where(tri >= 0, t, 0.0).astype(np.float32).reshape(rows, cols)
            kind = spec.uuid.split("_")[0]
            obs[spec.uuid] = {
                "rgb": np.zeros((rows, cols, 4), np.uint8),
                "depth": depth,
                "semantic": np.zeros((rows, cols), np.uint32),
            }[kind]
        return obs

    def close(self) -> None:
        pass


def fake_habitat_module() -> types.ModuleType:
    """A stand-in ``habitat_sim`` with what :mod:`trajwp.sim.habitat` calls; ``world`` holds the
    navmesh the next simulator loads (``islands``, ``baked`` settings) and the ``scene`` it renders."""

    def record(**defaults):
        class Record:
            def __init__(self, *args, **kwargs) -> None:
                self.__dict__.update(defaults | dict(zip(list(defaults), args, strict=False)) | kwargs)

        return Record

    hs = types.ModuleType("habitat_sim")
    hs.instances = []
    hs.world = {"islands": [(-1.0, -1.0, 1.0, 1.0)], "baked": FakeNavMeshSettings(), "scene": None}
    hs.SimulatorConfiguration = record(scene_id="", gpu_device_id=0, allow_sliding=True)
    hs.SensorType = types.SimpleNamespace(COLOR="COLOR", DEPTH="DEPTH", SEMANTIC="SEMANTIC")
    hs.CameraSensorSpec = record(uuid="", sensor_type=None, resolution=None, position=None, orientation=None, hfov=90)
    hs.Configuration = record(sim_cfg=None, agents=None)
    hs.Simulator = FakeSimulator
    hs.NavMeshSettings = FakeNavMeshSettings
    hs.ShortestPath = record(requested_start=None, requested_end=None, geodesic_distance=math.inf, points=[])
    hs.AgentState = record(position=None, rotation=None)
    hs.agent = types.SimpleNamespace(
        AgentConfiguration=record(height=1.5, radius=0.1, sensor_specifications=(), action_space=None),
        ActionSpec=record(name="", actuation=None),
        ActuationSpec=record(amount=0.0),
    )
    hs.nav = types.SimpleNamespace(PathFinder=FakePathFinder)
    hs.utils = types.SimpleNamespace(common=types.SimpleNamespace(quat_from_coeffs=lambda c: FakeQuat(*c)))
    return hs


@pytest.fixture
def fake_habitat(monkeypatch, tmp_path):
    """(the stand-in habitat_sim module, trajwp.sim.habitat imported over it); trajwp's cache folder in
    ``tmp_path/cache``."""
    import trajwp.sim

    stub = fake_habitat_module()
    monkeypatch.setenv("TRAJWP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setitem(sys.modules, "habitat_sim", stub)
    monkeypatch.delitem(sys.modules, "trajwp.sim.habitat", raising=False)
    monkeypatch.delattr(trajwp.sim, "habitat", raising=False)
    module = importlib.import_module("trajwp.sim.habitat")
    yield stub, module
    sys.modules.pop("trajwp.sim.habitat", None)
    trajwp.sim.__dict__.pop("habitat", None)


def _folder_state(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


# --- the collision rule and the stage config ---------------------------------------------------------


def test_the_collision_rule_is_habitat_sims():
    start, requested = np.zeros(3), np.array([0.25, 0.0, 0.0])
    assert not habitat_collided(start, requested, requested)  # the full step
    assert habitat_collided(start, requested, start)  # blocked
    assert habitat_collided(start, requested, np.array([0.2, 0.0, 0.05]))  # slid: shorter
    assert not habitat_collided(start, requested, np.array([0.25, 0.1, 0.0]))  # up a step: longer, no collision


def test_the_cache_folder_follows_trajwp_cache_dir_then_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("TRAJWP_CACHE_DIR", str(tmp_path / "own"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "own"
    monkeypatch.setenv("TRAJWP_CACHE_DIR", "")
    assert cache_dir() == tmp_path / "xdg" / "trajwp"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # the XDG rules: only an absolute path counts
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "trajwp"


def test_a_stage_config_goes_to_the_cache_folder_never_beside_the_scene(tmp_path, monkeypatch, apartments):
    from trajwp.sim.scene_io import HABITAT_STAGE_CONFIG, save_scene

    monkeypatch.setenv("TRAJWP_CACHE_DIR", str(tmp_path / "cache"))
    folder = save_scene(apartments[0], tmp_path / "scene")
    glb = folder / "scene.glb"
    assert scene_up_axis(glb) == "y"
    scans = tmp_path / "scans"
    scans.mkdir()
    scan = scans / "17DRP5sb8fy.glb"
    scan.write_bytes(glb.read_bytes())
    (scans / "17DRP5sb8fy.navmesh").write_bytes(b"navmesh")
    assert scene_up_axis(scan) == "z"  # no trajwp sidecar: an MP3D scan, habitat-sim's own frame
    before = {f: _folder_state(f) for f in (folder, scans)}
    for path in (glb, scan):
        config = ensure_y_up_stage(path)
        assert config == stage_config_path(path) and config.is_relative_to(tmp_path / "cache")
        data = json.loads(config.read_text())
        assert data["render_asset"] == str(path.absolute())  # habitat-sim joins a relative one to the config's folder
        assert data["up"] == [0, 1, 0] and data["front"] == [0, 0, -1]
        assert {k: data[k] for k in HABITAT_STAGE_CONFIG if k != "render_asset"} == {
            k: v for k, v in HABITAT_STAGE_CONFIG.items() if k != "render_asset"
        }
        assert data.get("nav_asset") == (str(scans / "17DRP5sb8fy.navmesh") if path == scan else None)
        mtime = config.stat().st_mtime_ns
        assert ensure_y_up_stage(path) == config and config.stat().st_mtime_ns == mtime  # already right: kept
    assert stage_config_path(glb) != stage_config_path(scan)
    assert {f: _folder_state(f) for f in (folder, scans)} == before  # nothing written beside either


def test_an_unwritable_cache_folder_is_a_scene_error(tmp_path, monkeypatch):
    from trajwp.errors import SceneError

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("TRAJWP_CACHE_DIR", str(blocker))
    scan = tmp_path / "scan.glb"
    scan.write_bytes(b"glb")
    with pytest.raises(SceneError, match="TRAJWP_CACHE_DIR"):
        ensure_y_up_stage(scan)


# --- the backend over the stand-in ------------------------------------------------------------------


def _scan(tmp_path: Path, apartments, navmesh: bool = False) -> Path:
    from trajwp.sim.scene_io import save_scene

    folder = save_scene(apartments[0], tmp_path / "trajwp_scene")
    scans = tmp_path / "scans"
    scans.mkdir(exist_ok=True)
    scan = scans / "scan.glb"
    scan.write_bytes((folder / "scene.glb").read_bytes())
    if navmesh:
        scan.with_suffix(".navmesh").write_bytes(b"baked")
    return scan


def test_loading_a_scan_y_up_writes_nothing_beside_it(fake_habitat, tmp_path, apartments):
    stub, habitat = fake_habitat
    scan = _scan(tmp_path, apartments, navmesh=True)
    before = _folder_state(scan.parent)
    habitat.HabitatSimulator(scan, up="y")
    assert _folder_state(scan.parent) == before
    scene_id = Path(stub.instances[-1].config.sim_cfg.scene_id)
    assert scene_id.is_relative_to(tmp_path / "cache") and scene_id.name == "scan.stage_config.json"
    assert stub.instances[-1].pathfinder.is_loaded and not stub.instances[-1].recomputed  # found via nav_asset
    habitat.HabitatSimulator(scan)  # z up: habitat-sim's own frame, the bare scan
    assert stub.instances[-1].config.sim_cfg.scene_id == str(scan)
    assert _folder_state(scan.parent) == before


def test_a_stale_stage_config_beside_a_z_up_scan_is_named(fake_habitat, tmp_path, apartments, caplog):
    _, habitat = fake_habitat
    scan = _scan(tmp_path, apartments)
    scan.with_name("scan.stage_config.json").write_text(json.dumps({"render_asset": "scan.glb", "up": [0, 1, 0]}))
    with caplog.at_level(logging.WARNING, logger="trajwp.sim.habitat"):
        habitat.HabitatSimulator(scan)
    assert "scan.stage_config.json" in caplog.text


@pytest.mark.parametrize(
    ("baked", "agent", "recomputed"),
    [
        ({}, {}, False),  # VLN-CE's body is habitat-sim's default: MP3D's navmeshes are used as they are
        ({"agent_radius": 0.18}, {}, True),
        ({"agent_height": 0.88}, {}, True),
        ({"agent_max_climb": 0.4}, {}, True),
        ({}, {"radius": 0.25}, True),
        ({"agent_radius": 0.25, "cell_size": 0.03}, {"radius": 0.25}, False),
    ],
)
def test_a_navmesh_baked_for_another_body_is_recomputed_for_the_agent(
    fake_habitat, tmp_path, apartments, caplog, baked, agent, recomputed
):
    from trajwp.sim.config import AgentConfig

    stub, habitat = fake_habitat
    settings = FakeNavMeshSettings()
    settings.__dict__.update(baked)
    stub.world["baked"] = settings
    scan = _scan(tmp_path, apartments, navmesh=True)
    config = AgentConfig(**agent)
    with caplog.at_level(logging.WARNING, logger="trajwp.sim.habitat"):
        habitat.HabitatSimulator(scan, agent=config)
    sim = stub.instances[-1]
    assert len(sim.recomputed) == int(recomputed)
    assert ("recomputing the navmesh" in caplog.text) == recomputed
    final = sim.pathfinder.nav_mesh_settings
    assert (final.agent_radius, final.agent_height, final.agent_max_climb) == pytest.approx(
        (config.radius, config.height, config.max_climb)
    )
    if recomputed:  # the baked voxel size is kept: only the body changes
        assert sim.recomputed[0].cell_size == pytest.approx(settings.cell_size)
        for field in ("agent_radius", "agent_height", "agent_max_climb"):
            if field in baked:
                assert field in caplog.text


@pytest.mark.parametrize(("max_climb", "says"), [(0.2, None), (0.1, "no step at all"), (0.3, "at most 0.2 m")])
def test_a_max_climb_the_cell_height_truncates_is_named(fake_habitat, tmp_path, apartments, caplog, max_climb, says):
    from trajwp.sim.config import AgentConfig

    _, habitat = fake_habitat
    scan = _scan(tmp_path, apartments)  # no .navmesh: built for the agent, cell height 0.2 m
    with caplog.at_level(logging.WARNING, logger="trajwp.sim.habitat"):
        habitat.HabitatSimulator(scan, agent=AgentConfig(max_climb=max_climb))
    if says is None:
        assert "max_climb" not in caplog.text
    else:
        assert f"max_climb {max_climb:g} m" in caplog.text and "cell height 0.2 m" in caplog.text
        assert says in caplog.text


# --- islands: the same meaning in both backends -------------------------------------------------------


def test_islands_are_numbered_by_size_largest_first_in_both_backends(fake_habitat):
    """Island 1 (and None) is the largest on both; habitat-sim's own order (here the small island first)
    and its -1 (the whole navmesh) never leak through; a bad number is a NavigationError, not an abort."""
    from conftest import build_scene
    from trajwp.errors import NavigationError
    from trajwp.sim.pathfinder import PathFinder

    _, habitat = fake_habitat
    rng = np.random.default_rng(0)
    # Embedded: a low wall across an 8 x 4 m room at z = 1 leaves a 1 m strip, first in raster order.
    polygon = [(0.0, 0.0), (8.0, 0.0), (8.0, 4.0), (0.0, 4.0)]
    scene = build_scene([(0.0, 0.0, 8.0, 4.0)], polygon, extra=[("low wall", (0.0, 0.0, 1.0, 8.0, 0.8, 1.1))])
    embedded = PathFinder(scene)
    assert len(embedded.island_sizes) == 2
    assert (embedded.island_of([4.0, 0.0, 0.5]), embedded.island_of([4.0, 0.0, 3.0])) == (2, 1)
    # Habitat: habitat-sim's island 0 is the small strip, 1 the large part, 2 a tiny one.
    fake = FakePathFinder()
    fake.load([(0.0, 0.0, 8.0, 0.9), (0.0, 1.2, 8.0, 4.0), (9.0, 0.0, 9.5, 0.5)], FakeNavMeshSettings())
    hpf = habitat.HabitatPathFinder(fake, 0.0)
    for island, large in ((None, True), (1, True), (2, False)):
        for _ in range(20):
            e_point = embedded.random_navigable_point(rng, island=island)
            h_point = hpf.random_navigable_point(rng, island=island)
            assert (e_point[2] > 1.0) == large and (h_point[2] > 1.0) == large and h_point[0] < 8.0
    for pf, count in ((embedded, 2), (hpf, 3)):
        for bad in (0, -1, count + 1, 99):
            with pytest.raises(NavigationError, match=f"no island {bad}"):
                pf.random_navigable_point(rng, island=bad)
    assert -1 not in fake.asked and all(0 <= i < 3 for i in fake.asked)  # never the whole navmesh, never an abort
    # The numbering as such, and the island queries that follow it.
    assert hpf.island_indices == [1, 0, 2]
    assert (hpf.island_of([4.0, 0.0, 0.5]), hpf.island_of([4.0, 0.0, 3.0]), hpf.island_of([9.2, 0.0, 0.2])) == (2, 1, 3)
    assert embedded.largest_island == hpf.largest_island == 1
    assert embedded.island_area(1) > embedded.island_area(2) and hpf.island_area(1) > hpf.island_area(2)


def test_an_island_with_no_area_is_a_navigation_error(fake_habitat):
    from trajwp.errors import NavigationError

    _, habitat = fake_habitat

    class NoArea(FakePathFinder):
        def get_random_navigable_point(self, max_tries=10, island_index=-1):
            self._check(island_index)
            raise RuntimeError("NavMesh has no navigable area, this indicates an issue with the NavMesh")

    fake = NoArea()
    fake.load([(0.0, 0.0, 1.0, 1.0)], FakeNavMeshSettings())
    with pytest.raises(NavigationError, match="no navigable area"):
        habitat.HabitatPathFinder(fake, 0.0).random_navigable_point(np.random.default_rng(0))


# --- an episode whose start is off the navmesh --------------------------------------------------------


def _episode(episode_id: int, start, goal):
    from trajwp.sim.episodes import Episode, Goal

    return Episode(
        episode_id=episode_id,
        trajectory_id=episode_id,
        scene_id="scans/scan.glb",
        start_position=tuple(start),
        start_rotation=(0.0, 0.0, 0.0, 1.0),
        instruction_text="walk ahead",
        goals=(Goal(tuple(goal)),),
        reference_path=(tuple(start), tuple(goal)),
        geodesic_distance=1.0,
    )


def test_an_episode_off_the_habitat_navmesh_is_that_episodes_error(fake_habitat, tmp_path, apartments):
    """The harness runs it as its own error (skipped, named) and the backend's reset refuses an
    off-navmesh start with the NavigationError the embedded backend raises."""
    from trajwp.errors import NavigationError
    from trajwp.eval import harness
    from trajwp.nav.agents import make_agent
    from trajwp.sim.episodes import EpisodeError

    _, habitat = fake_habitat
    sim = habitat.HabitatSimulator(_scan(tmp_path, apartments))
    with pytest.raises(NavigationError, match="off the navigable space"):
        sim.reset([5.0, 0.0, 5.0], 0.0)
    with pytest.raises(NavigationError):
        sim.reset([math.nan, 0.0, 0.0], 0.0)
    off = _episode(7, (5.0, 0.0, 5.0), (0.5, 0.0, 0.5))
    with pytest.raises(EpisodeError, match=r"episode 7: start_position .* off the navigable space"):
        harness.run_episode(sim, make_agent("oracle", seed=0), off, None)

    class Refusing:  # a backend whose reset refuses what its is_navigable let through
        pathfinder = sim.pathfinder

        def reset(self, position, heading, snap=False):
            raise NavigationError(f"position {list(position)} is off the navigable space")

    inside = _episode(8, (0.2, 0.0, 0.2), (0.5, 0.0, 0.5))
    with pytest.raises(EpisodeError, match="episode 8: position"):  # named as that episode's
        harness.run_episode(Refusing(), make_agent("oracle", seed=0), inside, None)
    # Both are the error an evaluation skips (the next test), not one that ends the run.
    for episode, backend in ((off, sim), (inside, Refusing())):
        with pytest.raises(harness.UnrunnableEpisode):
            harness.run_episode(backend, make_agent("oracle", seed=0), episode, None)


def test_an_evaluation_skips_an_unrunnable_episode_and_goes_on(small_dataset, tmp_path, caplog):
    import gzip

    from trajwp.eval.harness import EvalConfig, evaluate
    from trajwp.sim.episodes import EpisodeError

    out, _ = small_dataset
    data = tmp_path / "data"
    (data / "val_unseen").mkdir(parents=True)
    with gzip.open(out / "val_unseen" / "val_unseen.json.gz", "rt") as handle:
        split = json.load(handle)
    bad = split["episodes"][1]
    bad["start_position"] = [50.0, 0.0, 50.0]
    with gzip.open(data / "val_unseen" / "val_unseen.json.gz", "wt") as handle:
        json.dump(split, handle)
    (data / "scenes").symlink_to(out / "scenes")
    config = EvalConfig(agent="oracle", resolution=8)
    with caplog.at_level(logging.WARNING, logger="trajwp.eval.harness"):
        summary = evaluate(data, "val_unseen", tmp_path / "run", config, episodes=3)
    assert summary["episodes"] == 2
    assert f"episode {bad['episode_id']}: start_position" in caplog.text
    recorded = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert list(recorded["skipped"]) == [str(bad["episode_id"])]
    rows = [json.loads(line) for line in (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()]
    assert sorted(r["episode_id"] for r in rows) == sorted(e["episode_id"] for e in split["episodes"][:3] if e != bad)
    # A run of nothing but unrunnable episodes is still an error, naming the episode.
    split["episodes"] = [bad]
    with gzip.open(data / "val_unseen" / "val_unseen.json.gz", "wt") as handle:
        json.dump(split, handle)
    with pytest.raises(EpisodeError, match=rf"episode {bad['episode_id']}: start_position .* none run"):
        evaluate(data, "val_unseen", tmp_path / "run2", config)
