"""The Habitat backend: the :class:`~trajwp.sim.protocol.Simulator` interface over habitat-sim.

Imported lazily (``import trajwp.sim.habitat`` needs ``habitat_sim`` >= 0.2.5: ``CameraSensorSpec``
from 0.2.0, ``island_index`` in random navigable points from 0.2.5; VLN-CE's own pin, 0.1.7, is too
old). Install habitat-sim from conda, then the ``habitat`` extra. The sensor rig matches the embedded
one: 12 RGB, depth and semantic cameras at 30°, view 0 forward then clockwise (a sensor orientation of
-30°·i about y), HFOV 90°, 1.25 m high, depth in metres clipped to [min_depth, max_depth]; VLN-CE's
actions (0.25 m, 15°) with sliding as configured. ``move_along`` filters each step through the navmesh's
``try_step`` from the agent's own 3-D position, as habitat-sim's own body actions do.

Written against habitat-sim's source (``src_python/habitat_sim``, ``src/esp``); it cannot be run where
habitat-sim does not install, so ``tests/test_habitat.py`` checks it wherever habitat-sim imports.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from trajwp.errors import NavigationError, SceneError, TrajwpError
from trajwp.geometry import heading_from_quaternion, heading_towards, panorama_view_headings, wrap_angle
from trajwp.sim.agent import Action, AgentState, MoveResult, parse_action, trajectory_floor_points
from trajwp.sim.config import AgentConfig, CameraConfig
from trajwp.sim.habitat_stage import ensure_y_up_stage, habitat_collided
from trajwp.sim.render import Panorama
from trajwp.sim.scene_io import scene_up_axis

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
    """habitat-sim's PathFinder behind the :class:`~trajwp.sim.protocol.NavigableSpace` interface, raising
    the embedded backend's errors for the same cases (an off-navmesh start or goal, nothing to snap to).

    ``floor_height`` is the navmesh's lowest height, used only for floor points (x, z) given without a
    height; every query with a 3-D point uses that point's own height.
    """

    def __init__(self, pathfinder: habitat_sim.nav.PathFinder, floor_height: float) -> None:
        self._pf = pathfinder
        self.floor_height = floor_height

    def is_navigable(self, point: np.ndarray | list[float]) -> bool:
        p = np.asarray(point, dtype=np.float64)
        return bool(np.all(np.isfinite(p))) and bool(self._pf.is_navigable(p.astype(np.float32)))

    def snap_point(self, point: np.ndarray | list[float]) -> np.ndarray:
        """The nearest navmesh point.

        Raises:
            NavigationError: ``point`` is not finite, or no navmesh polygon is near it (habitat-sim
                returns NaN there).
        """
        p = np.asarray(point, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise NavigationError(f"cannot snap {p.tolist()}: a position must be 3 finite numbers [x, y, z]")
        snapped = np.asarray(self._pf.snap_point(p.astype(np.float32)), dtype=np.float64)
        if not np.all(np.isfinite(snapped)):
            raise NavigationError(f"no navigable point near {np.round(p, 3).tolist()} on the navmesh")
        return snapped

    def random_navigable_point(self, rng: np.random.Generator, island: int | None = None) -> np.ndarray:
        """A random navmesh point, on ``island`` where given (1-based, as the embedded backend's islands;
        habitat-sim's ``island_index`` is 0-based).

        Raises:
            NavigationError: habitat-sim found none (it returns NaN after its tries).
        """
        self._pf.seed(int(rng.integers(2**31 - 1)))
        index = -1 if island is None else int(island) - 1
        point = np.asarray(self._pf.get_random_navigable_point(max_tries=100, island_index=index), np.float64)
        if not np.all(np.isfinite(point)):
            raise NavigationError(f"no random navigable point found on island {island} of the navmesh")
        return point

    def _path(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> habitat_sim.ShortestPath:
        for name, point in (("start", start), ("goal", goal)):
            if not self.is_navigable(point):  # habitat-sim would snap it; the embedded backend refuses
                raise NavigationError(
                    f"{name} {np.round(np.asarray(point, float), 3).tolist()} is not on the navigable space"
                )
        path = habitat_sim.ShortestPath()  # requested_start / requested_end, as ShortestPathBindings.cpp
        path.requested_start = np.asarray(start, dtype=np.float32)
        path.requested_end = np.asarray(goal, dtype=np.float32)
        self._pf.find_path(path)
        return path

    def geodesic_distance(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> float:
        """Metres along the navmesh; inf between islands.

        Raises:
            NavigationError: the start or the goal is not navigable (as the embedded backend).
        """
        return float(self._path(start, goal).geodesic_distance)

    def shortest_path(self, start: np.ndarray | list[float], goal: np.ndarray | list[float]) -> np.ndarray:
        points = self._path(start, goal).points
        return np.asarray(points, dtype=np.float64).reshape(-1, 3)

    def filter_step(self, start: np.ndarray, end: np.ndarray, allow_sliding: bool = True) -> tuple[np.ndarray, bool]:
        """One body step from the 3-D ``start`` towards ``end`` through the navmesh (habitat-sim's
        ``Simulator.step_filter``); the reached 3-D point, on the navmesh at its own height, and
        habitat-sim's collision flag."""
        a = np.asarray(start, np.float32)
        b = np.asarray(end, np.float32)
        reached = self._pf.try_step(a, b) if allow_sliding else self._pf.try_step_no_sliding(a, b)
        reached = np.asarray(reached, dtype=np.float64)
        return reached, habitat_collided(a.astype(np.float64), b.astype(np.float64), reached)

    def try_step(self, start: np.ndarray, end: np.ndarray, allow_sliding: bool = True) -> tuple[np.ndarray, bool]:
        """The embedded PathFinder's ``try_step``: floor points (x, z) in and out, or 3-D points in (the
        start's own height is used; a 2-D start is put at ``floor_height``)."""
        start = np.asarray(start, dtype=np.float64)
        end = np.asarray(end, dtype=np.float64)
        a = start if start.shape == (3,) else np.array([start[0], self.floor_height, start[1]])
        b = end if end.shape == (3,) else np.array([end[0], a[1], end[1]])
        reached, collided = self.filter_step(a, b, allow_sliding)
        return reached[[0, 2]], collided


class HabitatSimulator:
    """A VLN-CE simulator over a Habitat scene (an MP3D / HM3D ``.glb`` with its navmesh).

    Args:
        scene_path: the scene file habitat-sim loads.
        agent: the agent's body and actions.
        camera: the panoramic sensor rig.
        gpu_device_id: habitat-sim's renderer device.
        up: the file's up axis: "z" (MP3D / HM3D, habitat-sim's own handling of a ``.glb``) or "y"
            (loaded through a stage config, :func:`ensure_y_up_stage`); default: "y" for a trajwp scene,
            else "z".
    """

    def __init__(
        self,
        scene_path: str | os.PathLike[str],
        agent: AgentConfig | None = None,
        camera: CameraConfig | None = None,
        gpu_device_id: int = 0,
        up: str | None = None,
    ) -> None:
        scene_path = Path(scene_path)
        if not scene_path.is_file():
            raise SceneError(f"scene file not found: {scene_path}")
        self.agent_config = agent or AgentConfig()
        self.camera = camera or CameraConfig()
        up = up or scene_up_axis(scene_path)
        if up not in ("y", "z"):
            raise SceneError(f"up axis must be 'y' or 'z', got {up!r}")
        backend = habitat_sim.SimulatorConfiguration()
        backend.scene_id = str(ensure_y_up_stage(scene_path) if up == "y" else scene_path)
        backend.gpu_device_id = gpu_device_id
        backend.allow_sliding = self.agent_config.allow_sliding
        sensors = []
        # View i at yaw -30°·i about +y (clockwise from above), as the CWP / ETPNav rigs order them; the
        # orientation is Euler angles in radians (CameraSensorSpec, SensorBindings.cpp).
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
        # turn_left rotates +amount degrees about +y, turn_right -amount (default_controls.py LookLeft /
        # LookRight), as the embedded agent's positive-left headings.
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
            # No .navmesh beside the scene (a generated apartment, say): build one for this agent, with
            # the body VLN-CE uses (NavMeshSettings: agent_radius, agent_height, agent_max_climb).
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
        q = state.rotation  # numpy-quaternion (Agent.get_state's quat_from_magnum): .x .y .z .w
        xyzw = [q.x, q.y, q.z, q.w] if hasattr(q, "x") else [*q.imag, q.real]
        return AgentState(np.asarray(state.position, dtype=np.float64), heading_from_quaternion(xyzw))

    def set_state(self, state: AgentState, snap: bool = False) -> None:
        """Teleport; the height is put on the navmesh under the point, as the embedded agent's.

        Raises:
            NavigationError: a non-finite position or heading, or a position off the navmesh and
                ``snap`` is False.
        """
        position = np.asarray(state.position, dtype=np.float64)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise NavigationError(f"a position must be 3 finite numbers [x, y, z], got {position.tolist()}")
        if not math.isfinite(float(state.heading)):
            raise NavigationError(f"a heading must be a finite number of radians, got {state.heading!r}")
        if not self._pathfinder.is_navigable(position) and not snap:
            raise NavigationError(f"position {np.round(position, 3).tolist()} is off the navigable space")
        position = self._pathfinder.snap_point(position)
        new = habitat_sim.AgentState()
        new.position = position.astype(np.float32)
        half = float(wrap_angle(state.heading)) / 2.0
        # quat_from_coeffs takes [x, y, z, w] (quaternion_utils.py), R2R-CE's rotation order too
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
            # Agent.act applies the action through the simulator's navmesh step filter and returns the
            # collision flag; Simulator.step would also render every sensor.
            collided = bool(self._agent.act(_ACTION_NAMES[act]))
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
            requested = np.array([target[0], state.position[1], target[1]])
            end, collided = self._pathfinder.filter_step(state.position, requested, self.agent_config.allow_sliding)
            self.set_state(AgentState(end, heading), snap=True)  # the navmesh's height at the end
            steps += 1
            collisions += int(collided)
            self._record(collided)
        final = self.get_state()
        return MoveResult(final.position, final.heading, collisions > 0, collisions, steps, steps == len(xz))

    def render(self) -> Panorama:
        """The 12 views; habitat-sim's depth sensor gives z-depth (along the optical axis) in metres, 0
        where nothing is within the far plane, as the embedded renderer."""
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
