"""The TWP training samples of one scene: Algorithm 1, stitching and the demonstrations put together.

A sample is one source pose. It holds everything the predictors and their metrics need: the panorama,
the local TSDF, the egocentric navigable space, the free-travel distance along the 120 directions
("open"), the node-centric target heatmap, and every ground-truth waypoint with its trajectory (raw and
TSDF-adjusted T x 2 egocentric displacements, its direction bin and its step count to the waypoint).

Sources are the connectivity graph's nodes (``kind`` 0; Algorithm 1 + stitching) and, the HM3D way,
random navigable poses (``kind`` 1; shortest-path demonstrations). Each source faces a random heading.
"""

from __future__ import annotations

import logging
import math
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.config_fields import config_from_json
from trajwp.data.clearance_refinement import RefinementConfig, SegmentOutcome, refine_trajectory
from trajwp.data.collection_stats import SceneStats
from trajwp.data.connectivity import ConnectivityGraph, build_connectivity_graph
from trajwp.data.demonstrations import DemonstrationConfig, sample_demonstrations
from trajwp.data.rollouts import forward_rollout, free_travel_distances
from trajwp.data.stitching import Segment, fit_horizon, stitch
from trajwp.data.waypoint_targets import target_heatmap
from trajwp.errors import require, require_finite_fields, require_seed
from trajwp.geometry.polar import (
    direction_bin_angles,
    direction_vectors,
    egocentric_to_world,
    polar_bin_of,
    world_to_egocentric,
)
from trajwp.geometry.polyline import polyline_length
from trajwp.geometry.tsdf import LocalTSDF, TSDFConfig, build_tsdf
from trajwp.models.predictor_config import MAX_HORIZON
from trajwp.sim.config import CameraConfig
from trajwp.sim.navigable_space import is_layered
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.render import PanoramaRenderer
from trajwp.sim.scene_io import load_episode_scene

logger = logging.getLogger(__name__)

GRAPH_SOURCE, DEMONSTRATION_SOURCE = 0, 1


# Named collections (``trajwp collect --preset``): "large" draws 110 shortest-path demonstration sources per
# scene (the default 8), so that the 300 scenes of ``dataset generate --preset large`` give about 120,000
# waypoint-trajectory pairs (a scene has about 40 graph sources; a source gives about 2.7 pairs).
COLLECT_PRESETS: dict[str, dict[str, Any]] = {"default": {}, "large": {"demonstrations": {"sources_per_scene": 110}}}


@dataclass(frozen=True)
class CollectConfig:
    """Everything that decides the TWP training data (saved in the shards' index).

    Attributes:
        horizon: T, displacements per trajectory (12).
        step: metres per forward step (0.25, VLN-CE's).
        max_turn_deg: θmax of the stitching rule (60°).
        resolution: panorama image side in pixels (128, the embedded benchmark's).
        tsdf: the local TSDF's settings.
        refinement: Algorithm 1's K, η0, λ.
        demonstrations: the shortest-path demonstrations (the HM3D way).
        seed: every source heading and draw derives from it and the scene's name.
    """

    horizon: int = 12
    step: float = 0.25
    max_turn_deg: float = 60.0
    resolution: int = 128
    tsdf: TSDFConfig = field(default_factory=TSDFConfig)
    refinement: RefinementConfig = field(default_factory=RefinementConfig)
    demonstrations: DemonstrationConfig = field(default_factory=DemonstrationConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require_seed(owner, self.seed)
        require(0 < self.horizon <= MAX_HORIZON, owner, "horizon", self.horizon, f"in [1, {MAX_HORIZON}]")
        require(self.step > 0, owner, "step", self.step, "> 0 metres")
        require(0 < self.max_turn_deg <= 180, owner, "max_turn_deg", self.max_turn_deg, "in (0, 180]")
        require(self.resolution > 0, owner, "resolution", self.resolution, "> 0 pixels")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CollectConfig:
        """The config of a (possibly partial) dict: missing fields keep their defaults.

        Raises:
            TrajwpError: an unknown field (named with its section) or a value that fails validation.
        """
        return config_from_json(cls, data)


@dataclass
class SourceSample:
    """One source pose and its supervision (numpy; egocentric frame of :mod:`trajwp.geometry.polar`).

    Attributes:
        kind: GRAPH_SOURCE or DEMONSTRATION_SOURCE.
        node: connectivity node id of a graph source, -1 for a demonstration.
        pose: (4,) world [x, y, z, heading] (heading a Habitat yaw, radians).
        rgb: (V, N, N, 3) uint8; depth: (V, N, N) float32 metres.
        tsdf: (H, W) float32 metres; navigable: (H, W) bool, the true navigable space on the same grid.
        free_travel: (120,) metres walked along each direction bin before a collision (≤ 3 m).
        heatmap: (120, 12) float32 node-centric target.
        waypoints: (M, 2) ground-truth waypoints, metres.
        trajectories: per waypoint, see :data:`TRAJECTORY_FIELDS`.
    """

    kind: int
    node: int
    pose: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray
    tsdf: np.ndarray
    navigable: np.ndarray
    free_travel: np.ndarray
    heatmap: np.ndarray
    waypoints: np.ndarray
    trajectories: dict[str, np.ndarray]


# Per-waypoint arrays of a sample, with their dtype and the shape of one row.
TRAJECTORY_FIELDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "raw": ("float32", ("T", "2")),  # displacements of the forward rollout (stitched)
    "adjusted": ("float32", ("T", "2")),  # the same after clearance refinement
    "direction_bin": ("int16", ()),  # polar direction bin of the waypoint
    "steps": ("int16", ()),  # forward steps from the source to the waypoint (the truncation length)
    "filled": ("int16", ()),  # displacements that are real (zero padding after a dead end)
    "outcome": ("int8", ()),  # SegmentOutcome of the first segment; COLLISION: no trajectory
    "clearance_raw": ("float32", ()),  # min clearance of the filled raw points, metres (true geometry)
    "clearance_adjusted": ("float32", ()),  # the same for the adjusted points
    "length_ratio": ("float32", ()),  # adjusted / raw length of the first segment
}


def scene_rng(seed: int, scene_name: str) -> np.random.Generator:
    """The generator of a scene's draws: the same seed and scene give the same samples."""
    return np.random.default_rng([seed, zlib.crc32(scene_name.encode())])


class _SceneCollector:
    """Collection over one scene: its simulator parts, its graph, its samples and its stats."""

    def __init__(self, scene_path: Path, cfg: CollectConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        scene = load_episode_scene(scene_path)
        self.pathfinder = PathFinder(scene)
        self.camera = CameraConfig(resolution=cfg.resolution, threads=1)
        self.renderer = PanoramaRenderer(scene, self.camera)
        graph_file = scene_path.parent / "connectivity.json"
        if graph_file.is_file():
            self.graph = ConnectivityGraph.load(graph_file)
        else:
            logger.info("%s: no connectivity.json beside the scene; building the graph", scene_path)
            self.graph = build_connectivity_graph(scene, self.pathfinder, rng)
        if is_layered(scene):
            # The predictors' samples are single-storey: a multi-storey scene gives its ground floor's.
            self.graph = self.graph.on_floor(self.pathfinder.floor_height)
            logger.info(
                "%s: multi-storey; sampling its ground floor (%d graph nodes)", scene_path, len(self.graph.positions)
            )
        self.stats = SceneStats()
        self.max_turn = math.radians(cfg.max_turn_deg)
        cells = cfg.tsdf.cells
        coords = (np.arange(cells) + 0.5) * cfg.tsdf.resolution - cfg.tsdf.size / 2.0
        self._cell_ego = np.stack(np.meshgrid(coords, coords), axis=-1)  # (H, W, 2) [right, forward]
        self._bin_vectors = direction_vectors(direction_bin_angles())  # (120, 2) egocentric

    def observe(self, position: np.ndarray, heading: float) -> tuple[Any, LocalTSDF, dict[str, np.ndarray]]:
        """Render the panorama, build the TSDF, and the pose's ground-truth maps."""
        panorama = self.renderer.render(position, heading)
        xz = position[[0, 2]]
        tsdf = build_tsdf(panorama.depth, self.camera.hfov_deg, self.camera.height, self.cfg.tsdf, xz, heading)
        world_dirs = egocentric_to_world(self._bin_vectors, np.zeros(2), heading)
        free_travel = free_travel_distances(self.pathfinder, xz, world_dirs, self.cfg.step)
        navigable = self.pathfinder.navigable_xz(tsdf.ego_to_world(self._cell_ego))
        return panorama, tsdf, {"free_travel": free_travel.astype(np.float32), "navigable": navigable}

    def segment(self, tsdf: LocalTSDF, source: int, target: int) -> tuple[Segment | None, SegmentOutcome]:
        """Algorithm 1 for one source -> neighbour pair (no segment where the rollout collides)."""
        start, goal = self.graph.positions[source][[0, 2]], self.graph.positions[target][[0, 2]]
        rollout = forward_rollout(self.pathfinder, start, goal, self.cfg.step)
        if rollout.collided:
            self.stats.add_segment(SegmentOutcome.COLLISION)
            return None, SegmentOutcome.COLLISION
        adjusted, outcome = self.refine(tsdf, rollout.points)
        self.count_segment(outcome, rollout.points, adjusted)
        return Segment(source, target, rollout.points, adjusted), outcome

    def refine(self, tsdf: LocalTSDF, raw: np.ndarray) -> tuple[np.ndarray, SegmentOutcome]:
        """Clearance refinement of world points (N, 2) in the source's TSDF, kept raw where it would
        leave the navigable space."""
        refined = refine_trajectory(tsdf.world_to_ego(raw), tsdf, self.cfg.refinement)
        adjusted = tsdf.ego_to_world(refined.points)
        if not self.pathfinder.navigable_xz(adjusted).all():
            return raw.copy(), SegmentOutcome.OFF_NAVIGABLE
        return adjusted, refined.outcome

    def count_segment(self, outcome: SegmentOutcome, raw: np.ndarray, adjusted: np.ndarray) -> None:
        """Add a refined segment (world points (N, 2), raw and adjusted) to the stats."""
        s = self.stats
        s.add_segment(outcome)
        s.segments += 1
        s.sum_min_clearance_raw += float(self.pathfinder.clearance_xz(raw).min())
        s.sum_min_clearance_adjusted += float(self.pathfinder.clearance_xz(adjusted).min())
        raw_length = polyline_length(raw)
        ratio = polyline_length(adjusted) / raw_length if raw_length > 0 else 1.0
        s.sum_length_ratio += ratio
        s.max_length_ratio = max(s.max_length_ratio, ratio)
        s.adjusted_points += len(adjusted)
        s.adjusted_points_off_navigable += int((~self.pathfinder.navigable_xz(adjusted)).sum())

    def trajectory_row(
        self, origin: np.ndarray, heading: float, raw: np.ndarray, adjusted: np.ndarray, filled: int
    ) -> dict[str, Any]:
        """The displacement fields of one trajectory given as world displacements (T, 2) from ``origin``:
        egocentric displacements and the minimum true clearance of the filled points."""
        row: dict[str, Any] = {}
        for name, deltas in (("raw", raw), ("adjusted", adjusted)):
            points = np.vstack([origin, origin + np.cumsum(deltas[:filled], axis=0)])
            row[name] = world_to_egocentric(deltas, np.zeros(2), heading)
            row[f"clearance_{name}"] = float(self.pathfinder.clearance_xz(points).min())
        return row | {"filled": filled}


def _stack(rows: list[dict[str, Any]], horizon: int) -> dict[str, np.ndarray]:
    """The per-waypoint rows as arrays of :data:`TRAJECTORY_FIELDS` (the direction bin comes from the
    waypoints)."""
    out = {}
    for name, (dtype, shape) in TRAJECTORY_FIELDS.items():
        if name == "direction_bin":
            continue
        row_shape = tuple(horizon if d == "T" else int(d) for d in shape)
        out[name] = np.array([r[name] for r in rows], dtype=dtype).reshape((len(rows), *row_shape))
    return out


def _collision_row(horizon: int, steps: int) -> dict[str, Any]:
    zeros = np.zeros((horizon, 2))
    nan = float("nan")
    return {
        "raw": zeros,
        "adjusted": zeros,
        "steps": steps,
        "filled": 0,
        "outcome": int(SegmentOutcome.COLLISION),
        "clearance_raw": nan,
        "clearance_adjusted": nan,
        "length_ratio": nan,
    }


def collect_scene_samples(
    scene_path: Path, scene_name: str, cfg: CollectConfig
) -> tuple[list[SourceSample], SceneStats]:
    """Every training sample of one scene (graph sources, then demonstration sources) and its stats.

    Args:
        scene_path: the scene file (a generated ``scene.glb`` with its sidecar, or any mesh);
            ``connectivity.json`` beside it is the graph (built when missing).
        scene_name: the scene's name in the shards (seeds its draws).
        cfg: the collection settings.
    """
    rng = scene_rng(cfg.seed, scene_name)
    collector = _SceneCollector(scene_path, cfg, rng)
    graph, horizon = collector.graph, cfg.horizon
    headings = rng.uniform(-math.pi, math.pi, len(graph.positions))
    observed: dict[int, tuple[Any, LocalTSDF, dict[str, np.ndarray]]] = {}
    segments: dict[tuple[int, int], tuple[Segment | None, SegmentOutcome]] = {}
    segments_from: dict[int, list[Segment]] = {}
    targets = [graph.waypoint_neighbours(node) for node in range(len(graph.positions))]  # the GT waypoints
    for node, position in enumerate(graph.positions):
        observed[node] = collector.observe(position, float(headings[node]))
        for neighbour in targets[node]:
            segment, outcome = collector.segment(observed[node][1], node, neighbour)
            segments[(node, neighbour)] = (segment, outcome)
            if segment is not None:
                segments_from.setdefault(node, []).append(segment)

    samples = []
    for node, position in enumerate(graph.positions):
        panorama, tsdf, maps = observed.pop(node)
        origin, heading = position[[0, 2]], float(headings[node])
        rows, waypoints = [], []
        for neighbour in targets[node]:
            waypoints.append(tsdf.world_to_ego(graph.positions[neighbour][[0, 2]]))
            segment, outcome = segments[(node, neighbour)]
            steps = int(math.floor(np.linalg.norm(waypoints[-1]) / cfg.step + 1e-9))
            if segment is None:
                rows.append(_collision_row(horizon, steps))
                continue
            stitched = stitch(
                segment, segments_from, horizon, collector.max_turn, rng, collector.pathfinder.navigable_xz
            )
            row = collector.trajectory_row(origin, heading, stitched.raw, stitched.adjusted, stitched.filled)
            ratio = polyline_length(segment.adjusted) / max(polyline_length(segment.raw), 1e-12)
            rows.append(row | {"steps": steps, "outcome": int(outcome), "length_ratio": ratio})
        samples.append(_sample(GRAPH_SOURCE, node, position, heading, panorama, tsdf, maps, waypoints, rows, horizon))
        collector.stats.graph_sources += 1

    for _ in range(cfg.demonstrations.sources_per_scene):
        position = collector.pathfinder.random_navigable_point(rng)
        heading = float(rng.uniform(-math.pi, math.pi))
        panorama, tsdf, maps = collector.observe(position, heading)
        origin = position[[0, 2]]
        demos = sample_demonstrations(
            collector.pathfinder, origin, rng, cfg.demonstrations, horizon, cfg.step, collector.max_turn
        )
        rows, waypoints = [], []
        for demo in demos:
            steps = min(demo.steps, len(demo.points) - 1)
            # Refined in two parts, so that the waypoint (the truncation point) stays where it is.
            first, outcome = collector.refine(tsdf, demo.points[: steps + 1])
            rest, _ = collector.refine(tsdf, demo.points[steps:])
            adjusted = np.vstack([first, rest[1:]])
            collector.count_segment(outcome, demo.points[: steps + 1], first)
            filled = len(demo.points) - 1
            raw_deltas = fit_horizon(np.diff(demo.points, axis=0), horizon)
            adjusted_deltas = fit_horizon(np.diff(adjusted, axis=0), horizon)
            row = collector.trajectory_row(origin, heading, raw_deltas, adjusted_deltas, filled)
            ratio = polyline_length(adjusted[: steps + 1]) / max(polyline_length(demo.points[: steps + 1]), 1e-12)
            rows.append(row | {"steps": steps, "outcome": int(outcome), "length_ratio": ratio})
            waypoints.append(tsdf.world_to_ego(demo.waypoint))
        samples.append(
            _sample(DEMONSTRATION_SOURCE, -1, position, heading, panorama, tsdf, maps, waypoints, rows, horizon)
        )
        collector.stats.demonstration_sources += 1
    kept = {kind: 0 for kind in (GRAPH_SOURCE, DEMONSTRATION_SOURCE)}
    for s in samples:
        kept[s.kind] += int((s.trajectories["outcome"] != SegmentOutcome.COLLISION).sum())
    collector.stats.graph_trajectories = kept[GRAPH_SOURCE]
    collector.stats.demonstration_trajectories = kept[DEMONSTRATION_SOURCE]
    collector.stats.trajectories = sum(kept.values())
    return samples, collector.stats


def _sample(
    kind: int,
    node: int,
    position: np.ndarray,
    heading: float,
    panorama: Any,
    tsdf: LocalTSDF,
    maps: dict[str, np.ndarray],
    waypoints: list[np.ndarray],
    rows: list[dict[str, Any]],
    horizon: int,
) -> SourceSample:
    points = np.array(waypoints, dtype=np.float64).reshape(-1, 2)
    trajectories = _stack(rows, horizon)
    trajectories["direction_bin"] = polar_bin_of(points)[0].astype(np.int16)
    return SourceSample(
        kind=kind,
        node=node,
        pose=np.array([*position, heading], dtype=np.float64),
        rgb=panorama.rgb,
        depth=panorama.depth,
        tsdf=tsdf.values,
        navigable=maps["navigable"],
        free_travel=maps["free_travel"],
        heatmap=target_heatmap(points, maps["free_travel"]),
        waypoints=points.astype(np.float32),
        trajectories=trajectories,
    )
