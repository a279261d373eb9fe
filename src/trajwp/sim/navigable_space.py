"""Which navigable space a scene gets, and the cache of layered spaces beside mesh files.

A scene whose ``metadata["navigable_space"]`` is ``"layered"`` (a multi-storey scan, a procedural
two-storey home) gets a :class:`~trajwp.sim.layered_pathfinder.LayeredPathFinder`; every other scene
the single-storey :class:`~trajwp.sim.pathfinder.PathFinder`, unchanged. :func:`~trajwp.sim.scene_io.
load_mesh` marks a scan layered when it has walkable surfaces 1.5 m or more above its floor.

Building a layered space over a scan of a million triangles takes seconds; it is stored beside the
mesh as ``<mesh>.navspace-<key>.npz``, the key hashing the mesh's triangles and the agent and grid
settings, so a changed mesh or agent builds a new one. A damaged cache file is rebuilt.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
from pathlib import Path

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.sim.config import AgentConfig, NavGridConfig
from trajwp.sim.layered_pathfinder import LayeredPathFinder
from trajwp.sim.navgrid import GridFrame
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.raycast import RayCaster
from trajwp.sim.scene import Scene
from trajwp.sim.surfaces import LayeredGrid, build_layered_grid

logger = logging.getLogger(__name__)

LAYERED = "layered"
CACHE_VERSION = 1


def is_layered(scene: Scene) -> bool:
    return scene.metadata.get("navigable_space") == LAYERED


def build_pathfinder(
    scene: Scene, agent: AgentConfig, grid: NavGridConfig | None = None, raycaster: RayCaster | None = None
) -> PathFinder | LayeredPathFinder:
    """The scene's navigable space (see the module docstring)."""
    grid = grid or NavGridConfig()
    if not is_layered(scene):
        return PathFinder(scene, agent, grid, raycaster=raycaster)
    source = scene.metadata.get("source")
    cache = cache_path(scene, Path(source), agent, grid) if source and Path(source).is_file() else None
    layers = read_cache(cache) if cache is not None else None
    if layers is None:
        layers = build_layered_grid(scene, agent, grid, raycaster)
        if cache is not None:
            write_cache(cache, layers)
    return LayeredPathFinder(scene, agent, grid, raycaster=raycaster, layers=layers)


def cache_key(scene: Scene, agent: AgentConfig, grid: NavGridConfig) -> str:
    """16 hex digits of the sha256 of the triangles and the settings the layered space depends on."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(scene.vertices).tobytes())
    h.update(np.ascontiguousarray(scene.faces).tobytes())
    settings = {"version": CACHE_VERSION, "agent": dataclasses.asdict(agent), "grid": dataclasses.asdict(grid)}
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()[:16]


def cache_path(scene: Scene, mesh: Path, agent: AgentConfig, grid: NavGridConfig) -> Path:
    return mesh.with_name(f"{mesh.name}.navspace-{cache_key(scene, agent, grid)}.npz")


def write_cache(path: Path, layers: LayeredGrid) -> None:
    """Store a layered space (atomically); a folder that cannot be written to only loses the cache."""
    buffer = io.BytesIO()
    frame = np.array([*layers.frame.origin, layers.frame.cell_size, *layers.frame.shape], np.float64)
    np.savez(buffer, frame=frame, **{name: getattr(layers, name) for name in LayeredGrid.ARRAYS})
    try:
        write_bytes_atomic(path, buffer.getvalue())
    except OSError as exc:
        logger.warning("could not cache the navigable space at %s (%s)", path, exc)


def read_cache(path: Path) -> LayeredGrid | None:
    """The cached layered space, or None where there is none or it cannot be read."""
    if not path.is_file():
        return None
    try:
        with np.load(path) as data:
            origin_x, origin_z, cell, rows, cols = data["frame"].tolist()
            frame = GridFrame((origin_x, origin_z), cell, (int(rows), int(cols)))
            arrays = {name: data[name] for name in LayeredGrid.ARRAYS}
        _check_layers(frame, arrays)
    except Exception as exc:  # numpy, zipfile and zlib raise many types for a damaged file
        logger.warning(
            "rebuilding the navigable space: the cache %s is unreadable (%s: %s)", path, type(exc).__name__, exc
        )
        return None
    logger.info("navigable space read from %s", path)
    return LayeredGrid(frame, **arrays)


_NODE_SHAPES = {"cell": (2,), "surface_y": (), "walk_y": (), "neighbours": (8,), "blocked": (), "clearance": ()}


def _check_layers(frame: GridFrame, arrays: dict[str, np.ndarray]) -> None:
    """A cached layered space's arrays fit together (a file damaged in a way the zip's CRCs let through).

    Raises:
        ValueError: a frame or an array of the wrong shape.
    """
    rows, cols = frame.shape
    if not (np.isfinite(frame.cell_size) and frame.cell_size > 0 and rows > 0 and cols > 0):
        raise ValueError(f"a grid frame of cell {frame.cell_size} and shape {frame.shape}")
    node_of = arrays["node_of"]
    if node_of.ndim != 3 or node_of.shape[1:] != (rows, cols):
        raise ValueError(f"node_of of shape {node_of.shape} on a grid of {rows} x {cols}")
    nodes = len(arrays["cell"])
    for name, shape in (*_NODE_SHAPES.items(), ("navigable", ())):
        if arrays[name].shape != (nodes, *shape):
            raise ValueError(f"{name} of shape {arrays[name].shape} for {nodes} nodes")
