"""The simulator: scenes, navigable space, rendering, the agent, one interface for every backend.

``trajwp.sim.habitat`` (the Habitat backend) is not imported here: it needs habitat-sim.
"""

from trajwp.sim.agent import Action, Agent, AgentState, MoveResult
from trajwp.sim.config import AgentConfig, CameraConfig, NavGridConfig
from trajwp.sim.embedded import EmbeddedSimulator
from trajwp.sim.oracle import ShortestPathFollower
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.protocol import NavigableSpace, Simulator
from trajwp.sim.render import Panorama, PanoramaRenderer
from trajwp.sim.scene import Room, Scene, SceneObject
from trajwp.sim.scene_io import load_mesh, load_scene, save_scene

__all__ = [
    "Action",
    "Agent",
    "AgentConfig",
    "AgentState",
    "CameraConfig",
    "EmbeddedSimulator",
    "MoveResult",
    "NavGridConfig",
    "NavigableSpace",
    "Panorama",
    "PanoramaRenderer",
    "PathFinder",
    "Room",
    "Scene",
    "SceneObject",
    "ShortestPathFollower",
    "Simulator",
    "load_mesh",
    "load_scene",
    "save_scene",
]
