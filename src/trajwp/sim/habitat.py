"""The Habitat backend: the :class:`~trajwp.sim.protocol.Simulator` interface over habitat-sim.

Imported lazily (``import trajwp.sim.habitat`` needs ``habitat_sim`` >= 0.2.3: ``CameraSensorSpec`` from
0.2.0, ``island_index`` in random navigable points and ``num_islands`` / ``island_area`` from 0.2.3;
VLN-CE's own pin, 0.1.7, is too old). habitat-sim is not on PyPI at these versions: install it with conda
(``conda install habitat-sim -c conda-forge -c aihabitat``). The sensor rig matches the embedded one: 12
RGB, depth and semantic cameras at 30°, view 0 forward then clockwise (a sensor orientation of -30°·i
about y), HFOV 90°, 1.25 m high, depth in metres clipped to [min_depth, max_depth]; VLN-CE's actions
(0.25 m, 15°) with sliding as configured. ``move_along`` filters each step through the navmesh's
``try_step`` from the agent's own 3-D position, as habitat-sim's own body actions do.

Where the protocol says both backends agree, they do: islands are numbered by area, largest first (1 is
the largest, the default), as the embedded navigable spaces number theirs; a ``.navmesh`` beside a scan
is used only where it was baked for this agent's radius, height and max climb (else the navmesh is
recomputed for the agent, with a warning); stage configs go to trajwp's cache folder, never beside the
scan (:func:`~trajwp.sim.habitat_stage.ensure_y_up_stage`).

Written against habitat-sim's source (``src_python/habitat_sim``, ``src/esp``); it cannot be run where
habitat-sim does not install, so ``tests/test_habitat.py`` checks it wherever habitat-sim imports, and
``tests/test_habitat_stage.py`` / ``tests/test_camera_conventions.py`` check what it hands habitat-sim
against a stand-in module everywhere.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path

import numpy as np

from trajwp.errors import NavigationError, SceneError, TrajwpError
from trajwp.geometry import heading_from_quaternion, panorama_view_headings, wrap_angle
from trajwp.sim.agent import Action, AgentState, MoveResult, follow_points, parse_action, trajectory_floor_points
from trajwp.sim.config import AgentConfig, CameraConfig
from trajwp.sim.habitat_stage import ensure_y_up_stage, habitat_collided
from trajwp.sim.render import Panorama
from trajwp.sim.scene_io import scene_up_axis

try:
    import habitat_sim
except ImportError as exc:  # pragma: no cover - exercised only where habitat-sim is missing
    raise ImportError(
        "trajwp.sim.habitat needs habitat-sim >= 0.2.3, which is not on PyPI: "
        "conda install habitat-sim -c conda-forge -c aihabitat"
    ) from exc

logger = logging.getLogger(__name__)

# The NavMeshSettings fields an AgentConfig decides, compared to a loaded navmesh's (float32 there).
NAVMESH_AGENT_FIELDS = (("agent_radius", "radius"), ("agent_height", "height"), ("agent_max_climb", "max_climb"))
NAVMESH_TOLERANCE = 1e-4


def navmesh_mismatch(settings, agent: AgentConfig) -> dict[str, tuple[float, float]]:
    """{field: (baked, wanted)} of the navmesh settings that differ from the agent's body."""
    out = {}
    for field, name in NAVMESH_AGENT_FIELDS:
        baked, wanted = float(getattr(settings, field)), float(getattr(agent, name))
        if not abs(baked - wanted) <= NAVMESH_TOLERANCE:
            out[field] = (baked, wanted)
    return out


def effective_max_climb(max_climb: float, cell_height: float) -> float:
    """The step height a navmesh of ``cell_height`` lets the agent climb: Recast truncates
    ``agent_max_climb`` to a whole number of cells (``walkableClimb = floor(max_climb / cell_height)``,
    ``PathFinder.cpp``)."""
    if not cell_height > 0:
        return max_climb
    return math.floor(max_climb / cell_height + NAVMESH_TOLERANCE) * cell_height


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

    Islands are numbered as the embedded backend's: 1.. by area, largest first (habitat-sim's own
    ``island_index`` is 0-based, in its own order, and -1 means the whole navmesh).
    """

    def __init__(self, pathfinder: habitat_sim.nav.PathFinder, floor_height: float) -> None:
        self._pf = pathfinder
        self.floor_height = floor_height
        self._islands: list[int] | None = None

    @property
    def island_indices(self) -> list[int]:
        """habitat-sim's ``island_index`` of islands 1, 2, ...: by ``island_area``, largest first (ties in
        habitat-sim's order)."""
        if self._islands is None:
            areas = [float(self._pf.island_area(i)) for i in range(int(self._pf.num_islands))]
            self._islands = sorted(range(len(areas)), key=lambda i: -areas[i])
        return self._islands

    def habitat_island_index(self, island: int | None) -> int:
        """habitat-sim's ``island_index`` of trajwp's ``island`` (None: the largest).

        Raises:
            NavigationError: the navmesh has no such island (habitat-sim would abort the process on a
                ``CORRADE_ASSERT``).
        """
        indices = self.island_indices
        number = 1 if island is None else island
        if isinstance(number, bool) or not isinstance(number, (int, np.integer)) or not 1 <= number <= len(indices):
            raise NavigationError(
                f"no island {island!r}: the navmesh's {len(indices)} islands are numbered 1 (the largest) "
                f"to {len(indices)}"
            )
        return indices[int(number) - 1]

    @property
    def largest_island(self) -> int:
        return 1

    def island_of(self, point: np.ndarray | list[float]) -> int:
        """Island number (1.., largest first) of a point, 0 where it is not navigable."""
        if not self.is_navigable(point):
            return 0
        index = int(self._pf.get_island(np.asarray(point, dtype=np.float32)))
        return self.island_indices.index(index) + 1 if index in self.island_indices else 0

    def island_area(self, island: int) -> float:
        """Area of an island in m² (habitat-sim's ``island_area``)."""
        return float(self._pf.island_area(self.habitat_island_index(island)))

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
        """A random navmesh point on ``island`` (1 = the largest, the default; see :attr:`island_indices`),
        as the embedded backend's.

        Raises:
            NavigationError: no such island, or habitat-sim found no point (it returns NaN after its
                tries, and raises where the island has no area).
        """
        index = self.habitat_island_index(island)
        self._pf.seed(int(rng.integers(2**31 - 1)))
        try:
            point = self._pf.get_random_navigable_point(max_tries=100, island_index=index)
        except RuntimeError as exc:  # "NavMesh has no navigable area" (PathFinder.cpp)
            raise NavigationError(f"no random navigable point on island {island} of the navmesh: {exc}") from exc
        point = np.asarray(point, np.float64)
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
        if up == "z":
            beside = scene_path.with_name(f"{scene_path.stem}.stage_config.json")
            if beside.is_file():  # habitat-sim reads it in place of its own frame for a .glb
                logger.warning(
                    "%s: habitat-sim loads %s through %s beside it (its frame, its assets); an earlier trajwp "
                    "wrote such files beside scans: delete it if you did not write it yourself",
                    scene_path,
                    scene_path.name,
                    beside.name,
                )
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
        self._ensure_navmesh(scene_path)
        floor = float(self._sim.pathfinder.get_bounds()[0][1])
        self._pathfinder = HabitatPathFinder(self._sim.pathfinder, floor)
        self._agent = self._sim.get_agent(0)
        self._steps_taken = 0
        self._collisions = 0
        self._collided = False
        self.called_stop = False
        self._path: list[np.ndarray] = []

    def _navmesh_settings(self, like=None) -> habitat_sim.NavMeshSettings:
        """habitat-sim's navmesh settings for this agent's body (radius, height, max climb), with the
        voxel sizes of ``like`` (a loaded navmesh's settings) where given, else habitat-sim's defaults."""
        settings = habitat_sim.NavMeshSettings()
        settings.set_defaults()
        if like is not None:
            settings.cell_size = float(like.cell_size)
            settings.cell_height = float(like.cell_height)
        settings.agent_radius = self.agent_config.radius
        settings.agent_height = self.agent_config.height
        settings.agent_max_climb = self.agent_config.max_climb
        return settings

    def _ensure_navmesh(self, scene_path: Path) -> None:
        """A navmesh for this agent: the one habitat-sim loaded (a ``.navmesh`` beside the scan) where it
        was baked for this body, else one recomputed for it; warns where the max climb is truncated.

        Raises:
            TrajwpError: habitat-sim could not build a navmesh.
        """
        pf = self._sim.pathfinder
        settings = None
        if not pf.is_loaded:
            # No .navmesh beside the scene (a generated apartment, say): build one for this agent, with
            # the body VLN-CE uses (NavMeshSettings: agent_radius, agent_height, agent_max_climb).
            settings = self._navmesh_settings()
        else:
            baked = pf.nav_mesh_settings
            differ = navmesh_mismatch(baked, self.agent_config)
            if differ:
                beside = scene_path.with_suffix(".navmesh")
                logger.warning(
                    "%s was baked for %s, not this agent's: recomputing the navmesh for the agent (in memory; "
                    "no file is changed)",
                    beside if beside.is_file() else f"{scene_path}: the navmesh habitat-sim loaded",
                    ", ".join(f"{field} {b:g} m (the agent's {w:g} m)" for field, (b, w) in differ.items()),
                )
                settings = self._navmesh_settings(like=baked)
        if settings is not None and not self._sim.recompute_navmesh(pf, settings):
            raise TrajwpError(f"{scene_path}: habitat-sim could not build a navmesh for this scene")
        cell_height = float(pf.nav_mesh_settings.cell_height if settings is None else settings.cell_height)
        climb = self.agent_config.max_climb
        effective = effective_max_climb(climb, cell_height)
        if effective < climb - NAVMESH_TOLERANCE:
            logger.warning(
                "%s: max_climb %g m is %s the navmesh's cell height %g m; habitat-sim truncates the climb to "
                "whole cells, so the agent climbs %s",
                scene_path,
                climb,
                "below" if effective == 0 else "not a multiple of",
                cell_height,
                "no step at all (0 m climb)" if effective == 0 else f"steps of at most {effective:g} m",
            )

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

        def advance(target: np.ndarray, heading: float) -> bool:
            position = self.get_state().position
            requested = np.array([target[0], position[1], target[1]])
            end, collided = self._pathfinder.filter_step(position, requested, self.agent_config.allow_sliding)
            self.set_state(AgentState(end, heading), snap=True)  # the navmesh's height at the end
            self._record(collided)
            return collided

        return follow_points(xz, self.get_state, lambda: self.done, advance)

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
