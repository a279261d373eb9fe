"""Demonstrations the HM3D way: shortest paths between sampled navigable waypoints, in 0.25 m steps.

Scans without a connectivity graph (HM3D) get their supervision from the PathFinder: from a source
pose, waypoints are drawn on the navigable space at a geodesic distance the polar grid covers, the
shortest path to each is the trajectory up to the waypoint, and the path is continued through further
waypoints, chosen by the stitching rule (turn at most θmax, else the smallest turn), until the horizon
is filled. The whole path is resampled to one point per 0.25 m of arc length, as forward steps would be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trajwp.data.stitching import choose_next
from trajwp.errors import require, require_finite_fields
from trajwp.geometry.polyline import polyline_length, resample_polyline
from trajwp.sim.pathfinder import PathFinder


@dataclass(frozen=True)
class DemonstrationConfig:
    """Sampling of shortest-path demonstrations.

    Attributes:
        sources_per_scene: source poses per scene drawn on the main island (0: none).
        waypoints_per_source: first waypoints drawn per source (at most; each starts one trajectory).
        min_distance, max_distance: geodesic distance of a waypoint from the previous one, metres (the
            first one's must be reached in at most 12 steps of 0.25 m).
        min_separation_deg: the first waypoints of a source differ in direction by at least this.
        candidates: random points tried per waypoint draw.
    """

    sources_per_scene: int = 8
    waypoints_per_source: int = 3
    min_distance: float = 0.75
    max_distance: float = 3.0
    min_separation_deg: float = 30.0
    candidates: int = 32

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require(self.sources_per_scene >= 0, owner, "sources_per_scene", self.sources_per_scene, ">= 0")
        require(self.waypoints_per_source > 0, owner, "waypoints_per_source", self.waypoints_per_source, "> 0")
        require(
            0.25 <= self.min_distance < self.max_distance <= 3.0,
            owner,
            "max_distance",
            self.max_distance,
            "in (min_distance, 3.0] with min_distance >= 0.25",
        )
        require(self.candidates > 0, owner, "candidates", self.candidates, "> 0")


@dataclass(frozen=True)
class Demonstration:
    """One demonstration trajectory from a source.

    Attributes:
        waypoint: (2,) world floor point [x, z] of the first waypoint (the ground-truth waypoint).
        steps: 0.25 m steps from the source to the waypoint along the path (1..12).
        points: (M, 2) world points [x, z] every 0.25 m of the path from the source, M - 1 <= horizon.
    """

    waypoint: np.ndarray
    steps: int
    points: np.ndarray


def _reachable_candidates(
    pathfinder: PathFinder, origin: np.ndarray, cfg: DemonstrationConfig, rng: np.random.Generator
) -> np.ndarray:
    """(K, 2) navigable floor points at a geodesic distance in [min, max] from ``origin`` (one distance
    field, the origin's, gives all their distances)."""
    angles = rng.uniform(0.0, 2.0 * math.pi, cfg.candidates)
    radii = rng.uniform(cfg.min_distance, cfg.max_distance, cfg.candidates)
    points = origin + np.stack([np.cos(angles), np.sin(angles)], axis=1) * radii[:, None]
    points = points[pathfinder.navigable_xz(points)]
    origin3 = _on_floor(pathfinder, origin)
    geodesic = np.array([pathfinder.geodesic_distance(_on_floor(pathfinder, p), origin3) for p in points])
    return points[(geodesic >= cfg.min_distance) & (geodesic <= cfg.max_distance)].reshape(-1, 2)


def _path(pathfinder: PathFinder, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """(K, 2) shortest floor path from ``start`` to ``goal``, descending ``start``'s (cached) field."""
    return pathfinder.shortest_path(_on_floor(pathfinder, goal), _on_floor(pathfinder, start))[::-1][:, [0, 2]]


def _on_floor(pathfinder: PathFinder, xz: np.ndarray) -> np.ndarray:
    return np.array([xz[0], pathfinder.floor_height, xz[1]])


def _bearing(v: np.ndarray) -> float:
    return math.atan2(v[1], v[0])


def sample_demonstrations(
    pathfinder: PathFinder,
    source_xz: np.ndarray,
    rng: np.random.Generator,
    config: DemonstrationConfig | None = None,
    horizon: int = 12,
    step: float = 0.25,
    max_turn: float = math.radians(60.0),
) -> list[Demonstration]:
    """Shortest-path demonstrations from a source point (see the module docstring)."""
    cfg = config or DemonstrationConfig()
    source = np.asarray(source_xz, dtype=np.float64)
    separation = math.radians(cfg.min_separation_deg)
    firsts: list[np.ndarray] = []
    for waypoint in _reachable_candidates(pathfinder, source, cfg, rng):
        bearing = _bearing(waypoint - source)
        if all(abs(math.remainder(bearing - _bearing(w - source), 2 * math.pi)) >= separation for w in firsts):
            firsts.append(waypoint)
        if len(firsts) == cfg.waypoints_per_source:
            break
    demonstrations = []
    for waypoint in firsts:
        chain = [_path(pathfinder, source, waypoint)]
        steps = min(horizon, max(1, round(polyline_length(chain[0]) / step)))
        total = polyline_length(chain[0])
        while total < horizon * step:
            end, direction = chain[-1][-1], chain[-1][-1] - chain[-1][0]
            options = _reachable_candidates(pathfinder, end, cfg, rng)
            if not len(options):
                break
            chosen = options[choose_next(direction, list(options - end), max_turn, rng)]
            chain.append(_path(pathfinder, end, chosen))
            total += polyline_length(chain[-1])
        points = resample_polyline(np.concatenate([chain[0], *[c[1:] for c in chain[1:]]]), step)[: horizon + 1]
        if not pathfinder.navigable_xz(points).all():  # a resampled point that rounds off the grid
            continue
        demonstrations.append(Demonstration(waypoint=waypoint, steps=steps, points=points))
    return demonstrations
