"""A stand-in ``habitat_sim`` module (:func:`fake_habitat_module`), for checking the Habitat backend
without habitat-sim; the ``fake_habitat`` fixture of ``tests/conftest.py`` imports
:mod:`trajwp.sim.habitat` over it.

It does what habitat-sim's source does where the backend relies on it: a ``.navmesh`` is found beside a
bare ``.glb`` (``Simulator._config_pathfinder``) or through a stage config's ``nav_asset``;
``island_index`` outside ``[-1, num_islands)`` is a ``CORRADE_ASSERT`` (``IslandSystem::assertValidIsland``),
which aborts the process and here raises :class:`CorradeAbort`; ``island_index=-1`` samples the whole
navmesh. Its cameras are pinholes ray-cast with the embedded ray caster, following habitat-sim's frames
(``Sensor.cpp`` ``rotateX/Y/Z`` of the sensor node under the agent's; ``tests/test_camera_conventions.py``).
"""

from __future__ import annotations

import copy
import json
import math
import sys
import types
from pathlib import Path

import numpy as np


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
