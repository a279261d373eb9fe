"""The Habitat backend: the :class:`~trajwp.sim.protocol.Simulator` interface over habitat-sim.

Imported lazily (``import trajwp.sim.habitat`` needs ``habitat_sim``; install the ``habitat`` extra or
habitat-sim from conda). The sensor rig matches the embedded one: 12 RGB, depth and semantic cameras at
30°, view 0 forward then clockwise (a sensor orientation of -30°·i about y), HFOV 90°, 1.25 m high,
depth in metres clipped to [min_depth, max_depth]; VLN-CE's actions (0.25 m, 15°) with sliding as
configured. ``move_along`` uses the navmesh's ``try_step`` the way the embedded agent uses its grid.
"""

from __future__ import annotations

import math
import os

import numpy as np

from trajwp.errors import NavigationError, TrajwpError
from trajwp.geometry import heading_from_quaternion, heading_towards, panorama_view_headings, wrap_angle
from trajwp.sim.agent import Action, AgentState, MoveResult, parse_action, trajectory_floor_points
from trajwp.sim.config import AgentConfig, CameraConfig
from trajwp.sim.render import Panorama

try:
    import habitat_sim
except ImportError as exc:  # pragma: no cover - exercised only where habitat-sim is missing
    raise ImportError(
        "trajwp.sim.habitat needs habitat-sim (pip install 'trajwp[habitat]' or conda install habitat-sim)"
    ) from exc

_ACTION_NAMES = {
    Action.MOVE_FORWARD: "move_forward",
    Action.TURN_LEFT: "turn_left",
    Action.TURN_RIGHT: "turn_right",
}


class HabitatPathFinder:
    """habitat-sim's PathFinder behind the :class:`~trajwp.sim.protocol.NavigableSpace` interface."""

    def __init__(self, pathfinder: habitat_sim.nav.PathFinder, floor_height: float) -> None:
        self._pf = pathfinder
        self.floor_height = floor_height

    def is_navigable(self, point: np.ndarray | list[float]) -> bool:
        return bool(self._pf.is_navigable(np.asarray(point, dtype=np.float32)))

    def snap_point(self, point: np.ndarray | list[float]) -> np.ndarray:
        return np.asarray(self._pf.snap_point(np.asarray(point, dtype=np.float32)), dtype=np.float64)

    def random_navigable_point(self, rng: np.random.Generator, island: int | None = None) -> np.ndarray:
        self._pf.seed(int(rng.integers(2**31 - 1)))
        return np.asarray(self._pf.get_random_navigable_point(), dtype=np.float64)

    def _path(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> habitat_sim.ShortestPath:
        path = habitat_sim.ShortestPath()
        path.requested_start = np.asarray(start, dtype=np.float32)
        path.requested_end = np.asarray(goal, dtype=np.float32)
        self._pf.find_path(path)
        return path

    def geodesic_distance(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> float:
        return float(self._path(start, goal).geodesic_distance)

    def shortest_path(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> np.ndarray:
        points = self._path(start, goal).points
        return np.asarray(points, dtype=np.float64).reshape(-1, 3)

    def try_step(self, start: np.ndarray, end: np.ndarray, allow_sliding: bool = True) -> tuple[np.ndarray, bool]:
        """Floor points (x, z) in and out, as the embedded PathFinder's ``try_step``."""
        a = np.array([start[0], self.floor_height, start[1]], np.float32)
        b = np.array([end[0], self.floor_height, end[1]], np.float32)
        reached = self._pf.try_step(a, b) if allow_sliding else self._pf.try_step_no_sliding(a, b)
        reached = np.asarray(reached, dtype=np.float64)
        collided = float(np.linalg.norm(b - a) - np.linalg.norm(reached - a)) > 1e-5
        return reached[[0, 2]], collided


class HabitatSimulator:
    """A VLN-CE simulator over a Habitat scene (an MP3D / HM3D ``.glb`` with its navmesh).

    Args:
        scene_path: the scene file habitat-sim loads.
        agent: the agent's body and actions.
        camera: the panoramic sensor rig.
        gpu_device_id: habitat-sim's renderer device.
    """

    def __init__(
        self,
        scene_path: str | os.PathLike[str],
        agent: AgentConfig | None = None,
        camera: CameraConfig | None = None,
        gpu_device_id: int = 0,
    ) -> None:
        if not os.path.exists(scene_path):
            raise TrajwpError(f"scene file not found: {scene_path}")
        self.agent_config = agent or AgentConfig()
        self.camera = camera or CameraConfig()
        backend = habitat_sim.SimulatorConfiguration()
        backend.scene_id = str(scene_path)
        backend.gpu_device_id = gpu_device_id
        backend.allow_sliding = self.agent_config.allow_sliding
        sensors = []
        for i, yaw in enumerate(panorama_view_headings(0.0, self.camera.num_views)):
            for kind, sensor_type in (
                ("rgb", habitat_sim.SensorType.COLOR),
                ("depth", habitat_sim.SensorType.DEPTH),
                ("semantic", habitat_sim.SensorType.SEMANTIC),
            ):
                spec = habitat_sim.CameraSensorSpec()
                spec.uuid = f"{kind}_{i}"
                spec.sensor_type = sensor_type
                spec.resolution = [self.camera.resolution, self.camera.resolution]
                spec.position = [0.0, self.camera.height, 0.0]
                spec.orientation = [0.0, float(yaw), 0.0]
                spec.hfov = self.camera.hfov_deg
                sensors.append(spec)
        agent_cfg = habitat_sim.agent.AgentConfiguration(
            height=self.agent_config.height,
            radius=self.agent_config.radius,
            sensor_specifications=sensors,
            action_space={
                "move_forward": habitat_sim.agent.ActionSpec(
                    "move_forward", habitat_sim.agent.ActuationSpec(amount=self.agent_config.forward_step)
                ),
                "turn_left": habitat_sim.agent.ActionSpec(
                    "turn_left", habitat_sim.agent.ActuationSpec(amount=self.agent_config.turn_angle_deg)
                ),
                "turn_right": habitat_sim.agent.ActionSpec(
                    "turn_right", habitat_sim.agent.ActuationSpec(amount=self.agent_config.turn_angle_deg)
                ),
            },
        )
        self._sim = habitat_sim.Simulator(habitat_sim.Configuration(backend, [agent_cfg]))
        if not self._sim.pathfinder.is_loaded:
            # No .navmesh beside the scene (a generated apartment, say): build one for this agent.
            settings = habitat_sim.NavMeshSettings()
            settings.set_defaults()
            settings.agent_radius = self.agent_config.radius
            settings.agent_height = self.agent_config.height
            settings.agent_max_climb = self.agent_config.max_climb
            if not self._sim.recompute_navmesh(self._sim.pathfinder, settings):
                raise TrajwpError(f"{scene_path}: habitat-sim could not build a navmesh for this scene")
        floor = float(self._sim.pathfinder.get_bounds()[0][1])
        self._pathfinder = HabitatPathFinder(self._sim.pathfinder, floor)
        self._agent = self._sim.get_agent(0)
        self._steps_taken = 0
        self._collisions = 0
        self._collided = False
        self.called_stop = False
        self._path: list[np.ndarray] = []

    @property
    def pathfinder(self) -> HabitatPathFinder:
        return self._pathfinder

    @property
    def previous_step_collided(self) -> bool:
        return self._collided

    @property
    def steps_taken(self) -> int:
        return self._steps_taken

    @property
    def collisions(self) -> int:
        return self._collisions

    @property
    def done(self) -> bool:
        return self.called_stop or self._steps_taken >= self.agent_config.max_steps

    @property
    def path(self) -> list[np.ndarray]:
        return self._path

    def get_state(self) -> AgentState:
        state = self._agent.get_state()
        q = state.rotation  # a magnum / numpy quaternion with .x .y .z .w or .imag / .real
        xyzw = [q.x, q.y, q.z, q.w] if hasattr(q, "x") else [*q.imag, q.real]
        return AgentState(np.asarray(state.position, dtype=np.float64), heading_from_quaternion(xyzw))

    def set_state(self, state: AgentState, snap: bool = False) -> None:
        position = np.asarray(state.position, dtype=np.float64)
        if not self._pathfinder.is_navigable(position):
            if not snap:
                raise NavigationError(f"position {np.round(position, 3).tolist()} is off the navigable space")
            position = self._pathfinder.snap_point(position)
        new = habitat_sim.AgentState()
        new.position = position.astype(np.float32)
        half = float(wrap_angle(state.heading)) / 2.0
        new.rotation = habitat_sim.utils.common.quat_from_coeffs([0.0, math.sin(half), 0.0, math.cos(half)])
        self._agent.set_state(new, reset_sensors=True)

    def reset(self, position: np.ndarray | list[float], heading: float, snap: bool = False) -> None:
        self.set_state(AgentState(np.asarray(position, dtype=np.float64), heading), snap=snap)
        self._steps_taken = self._collisions = 0
        self._collided = self.called_stop = False
        self._path = [self.get_state().position]

    def _check_not_done(self) -> None:
        if self.done:
            raise NavigationError("the episode is over; reset before stepping")

    def _record(self, collided: bool) -> None:
        self._steps_taken += 1
        self._collisions += int(collided)
        self._collided = collided
        self._path.append(self.get_state().position)

    def step(self, action: int | str | Action) -> bool:
        act = parse_action(action)
        self._check_not_done()
        collided = False
        if act == Action.STOP:
            self.called_stop = True
        else:
            self._sim.step(_ACTION_NAMES[act])
            collided = bool(self._sim.previous_step_collided)
        self._record(collided)
        return collided

    def move_along(self, points: np.ndarray | list[list[float]]) -> MoveResult:
        xz = trajectory_floor_points(points)
        self._check_not_done()
        collisions = steps = 0
        for target in xz:
            if self.done:
                break
            state = self.get_state()
            delta = target - state.position[[0, 2]]
            heading = heading_towards(delta[0], delta[1]) if np.hypot(*delta) > 1e-9 else state.heading
            end, collided = self._pathfinder.try_step(state.position[[0, 2]], target, self.agent_config.allow_sliding)
            self.set_state(AgentState(np.array([end[0], state.position[1], end[1]]), heading), snap=True)
            steps += 1
            collisions += int(collided)
            self._record(collided)
        final = self.get_state()
        return MoveResult(final.position, final.heading, collisions > 0, collisions, steps, steps == len(xz))

    def render(self) -> Panorama:
        obs = self._sim.get_sensor_observations()
        n = self.camera.num_views
        rgb = np.stack([np.asarray(obs[f"rgb_{i}"])[..., :3] for i in range(n)]).astype(np.uint8)
        depth = np.stack([np.asarray(obs[f"depth_{i}"]) for i in range(n)]).astype(np.float32)
        depth = np.where(depth > 0, np.clip(depth, self.camera.min_depth, self.camera.max_depth), 0.0)
        semantic = np.stack([np.asarray(obs[f"semantic_{i}"]) for i in range(n)]).astype(np.int32)
        heading = self.get_state().heading
        return Panorama(rgb, depth.astype(np.float32), semantic, panorama_view_headings(heading, n))

    def close(self) -> None:
        self._sim.close()
