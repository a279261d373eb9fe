"""The embedded backend: any :class:`Scene` (procedural or a mesh file), ray-cast on the CPU."""

from __future__ import annotations

import os

import numpy as np

from trajwp.sim.agent import Action, Agent, AgentState, MoveResult
from trajwp.sim.config import AgentConfig, CameraConfig, NavGridConfig
from trajwp.sim.layered_pathfinder import LayeredPathFinder
from trajwp.sim.navigable_space import build_pathfinder
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.raycast import RayCaster
from trajwp.sim.render import Panorama, PanoramaRenderer
from trajwp.sim.scene import Scene
from trajwp.sim.scene_io import load_scene


class EmbeddedSimulator:
    """A :class:`~trajwp.sim.protocol.Simulator` over a scene, needing no GPU and no download.

    Args:
        scene: the scene.
        agent: the agent's body and actions.
        camera: the panoramic sensor rig.
        grid: the navigability grid (single-storey, or layered where the scene's metadata says so:
            :mod:`trajwp.sim.navigable_space`).
    """

    def __init__(
        self,
        scene: Scene,
        agent: AgentConfig | None = None,
        camera: CameraConfig | None = None,
        grid: NavGridConfig | None = None,
    ) -> None:
        self.scene = scene
        self.agent_config = agent or AgentConfig()
        self.camera = camera or CameraConfig()
        self._raycaster = RayCaster(scene, threads=self.camera.threads)
        self._pathfinder = build_pathfinder(scene, self.agent_config, grid, raycaster=self._raycaster)
        self.renderer = PanoramaRenderer(scene, self.camera, raycaster=self._raycaster)
        self.agent = Agent(self._pathfinder, self.agent_config)

    @classmethod
    def from_path(
        cls,
        path: str | os.PathLike[str],
        up: str = "y",
        floor_height: float | None = None,
        **configs: AgentConfig | CameraConfig | NavGridConfig,
    ) -> EmbeddedSimulator:
        """A simulator over a scene folder or mesh file (see :func:`~trajwp.sim.scene.load_scene`)."""
        return cls(load_scene(path, up=up, floor_height=floor_height), **configs)  # type: ignore[arg-type]

    @property
    def pathfinder(self) -> PathFinder | LayeredPathFinder:
        return self._pathfinder

    @property
    def previous_step_collided(self) -> bool:
        return self.agent.previous_step_collided

    @property
    def steps_taken(self) -> int:
        return self.agent.steps_taken

    @property
    def collisions(self) -> int:
        return self.agent.collisions

    @property
    def done(self) -> bool:
        return self.agent.done

    @property
    def path(self) -> list[np.ndarray]:
        return self.agent.path

    def reset(self, position: np.ndarray | list[float], heading: float, snap: bool = False) -> None:
        self.agent.reset(position, heading, snap=snap)

    def get_state(self) -> AgentState:
        return self.agent.get_state()

    def set_state(self, state: AgentState, snap: bool = False) -> None:
        self.agent.set_state(state, snap=snap)

    def step(self, action: int | str | Action) -> bool:
        return self.agent.step(action)

    def move_along(self, points: np.ndarray | list[list[float]]) -> MoveResult:
        return self.agent.move_along(points)

    def render(self) -> Panorama:
        state = self.agent.state
        return self.renderer.render(state.position, state.heading)

    def close(self) -> None:
        """Nothing to release: the Embree scene goes with the object."""
