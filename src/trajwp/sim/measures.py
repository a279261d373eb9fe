"""The VLN-CE navigation metrics, one function each, as habitat-lab / VLN-CE define them.

Positions are world points [x, y, z] in metres. The success comparison is VLN-CE's strict ``<`` by
default; ETPNav and Hong et al. use ``<=`` (``inclusive=True``). Everything is per episode; a split's
figure is the plain mean over episodes (:func:`mean_metrics`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from trajwp.geometry.polyline import polyline_length

if TYPE_CHECKING:
    from trajwp.sim.episodes import Episode
    from trajwp.sim.protocol import Simulator

SUCCESS_DISTANCE = 3.0  # metres, R2R-CE's goal radius


def _within(distance: float, radius: float, inclusive: bool) -> bool:
    return distance <= radius if inclusive else distance < radius


def path_length(positions: np.ndarray | Sequence[Sequence[float]]) -> float:
    """Summed Euclidean length of the executed path (habitat-lab's PathLength), metres."""
    return polyline_length(np.asarray(positions, dtype=np.float64).reshape(-1, 3))


def success(
    called_stop: bool, distance_to_goal: float, radius: float = SUCCESS_DISTANCE, inclusive: bool = False
) -> float:
    """SR: 1 if the agent called STOP with the geodesic distance to the goal below ``radius``."""
    return float(called_stop and _within(distance_to_goal, radius, inclusive))


def oracle_success(
    distances_to_goal: Iterable[float], radius: float = SUCCESS_DISTANCE, inclusive: bool = False
) -> float:
    """OSR: 1 if the geodesic distance to the goal was below ``radius`` at any step (start included)."""
    return float(any(_within(d, radius, inclusive) for d in distances_to_goal))


def spl(succeeded: float, shortest_distance: float, length: float) -> float:
    """SPL = S · d0 / max(d0, L) (Anderson et al. 2018); an agent that never moves from a goal it starts
    on (d0 = L = 0) scores S."""
    longest = max(shortest_distance, length)
    return float(succeeded) if longest <= 0 else float(succeeded) * shortest_distance / longest


def dtw_distance(
    path: np.ndarray | Sequence[Sequence[float]], reference: np.ndarray | Sequence[Sequence[float]]
) -> float:
    """Dynamic time warping distance between two point sequences with Euclidean point costs.

    Exact DTW; VLN-CE calls ``fastdtw`` (an approximation that never falls below the exact value).
    """
    a = np.asarray(path, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    if len(a) == 0 or len(b) == 0:
        raise ValueError("DTW needs two non-empty sequences")
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    acc = np.full((len(a) + 1, len(b) + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, len(a) + 1):
        row, prev = acc[i], acc[i - 1]
        # Vertical and diagonal moves come from the previous row; horizontal ones run along this row.
        best = np.minimum(prev[1:], prev[:-1]) + cost[i - 1]
        for j in range(1, len(b) + 1):
            row[j] = min(best[j - 1], row[j - 1] + cost[i - 1, j - 1])
    return float(acc[-1, -1])


def ndtw(
    path: np.ndarray | Sequence[Sequence[float]],
    reference: np.ndarray | Sequence[Sequence[float]],
    radius: float = SUCCESS_DISTANCE,
) -> float:
    """nDTW = exp(-DTW(path, reference) / (len(reference) · radius)) (Ilharco et al. 2019), against the
    dense ground-truth locations of the ``_gt`` file."""
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    return math.exp(-dtw_distance(path, reference) / (len(reference) * radius))


def collision_rate(collided: Sequence[bool]) -> float:
    """CR: collided low-level actions / all low-level actions (0 for an episode without actions), as
    VLN-CE counts it. Turns and STOP never collide but sit in the denominator, so an agent that turns in
    place before each move (rotate-then-forward) has a lower CR than one that moves along trajectories
    at the same collisions per move: compare agents with :func:`collisions_per_move`."""
    return float(np.mean(np.asarray(collided, dtype=float))) if len(collided) else 0.0


def collisions_per_move(collided: Sequence[bool], moved: Sequence[bool]) -> float:
    """Collided moves / moves: the low-level actions that move the body (MOVE_FORWARD, or a trajectory
    point executed), 0 for an episode without moves. The same count for every agent, whatever it turns."""
    hits = np.asarray(collided, dtype=bool)
    moves = np.asarray(moved, dtype=bool)
    if hits.shape != moves.shape:
        raise ValueError(f"{len(hits)} collision flags for {len(moves)} move flags")
    return float(hits[moves].mean()) if moves.any() else 0.0


def collisions_per_metre(collided: Sequence[bool], length: float) -> float:
    """Collisions per metre of the executed path (0 for an episode that never moved)."""
    return float(np.sum(np.asarray(collided, dtype=bool))) / length if length > 0 else 0.0


@dataclass(frozen=True)
class EpisodeMetrics:
    """The metrics of one episode (keys as in the ``--json`` output)."""

    ne: float
    osr: float
    sr: float
    spl: float
    ndtw: float
    sdtw: float
    path_length: float
    steps: int
    cr: float
    moves: int
    collisions_per_move: float
    collisions_per_metre: float

    def to_json(self) -> dict[str, float | int | None]:
        """The metrics with undefined ones (NaN, inf) as None, as ``episodes.jsonl`` stores them."""
        return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in asdict(self).items()}


def run_metrics(
    sim: Simulator,
    episode: Episode,
    called_stop: bool,
    collided: Sequence[bool],
    reference: np.ndarray | Sequence[Sequence[float]] | None,
    inclusive: bool = False,
    moved: Sequence[bool] | None = None,
) -> EpisodeMetrics:
    """:func:`episode_metrics` of the episode a simulator has just run: its path, the geodesic distance
    to the goal at every point of it, and ``reference`` (the dense ground truth, or None) for nDTW.

    Args:
        collided: per low-level action, whether it collided.
        moved: per low-level action, whether it moved the body (default: every action did).
    """
    positions = np.asarray(sim.path)
    goal = episode.goal_position
    distances = [sim.pathfinder.geodesic_distance(p, goal) for p in positions]
    shortest = episode.geodesic_distance if episode.geodesic_distance is not None else distances[0]
    return episode_metrics(
        positions,
        distances,
        called_stop,
        collided,
        sim.steps_taken,
        float(shortest),
        reference,
        radius=episode.goals[0].radius,
        inclusive=inclusive,
        moved=moved,
    )


def episode_metrics(
    positions: np.ndarray | Sequence[Sequence[float]],
    distances_to_goal: Sequence[float],
    called_stop: bool,
    collided: Sequence[bool],
    steps_taken: int,
    shortest_distance: float,
    gt_locations: np.ndarray | Sequence[Sequence[float]] | None,
    radius: float = SUCCESS_DISTANCE,
    inclusive: bool = False,
    moved: Sequence[bool] | None = None,
) -> EpisodeMetrics:
    """All metrics of one episode.

    Args:
        positions: (K, 3) the agent's position at the start and after every low-level action.
        distances_to_goal: geodesic distance to the goal at each of those positions, metres.
        called_stop: whether the episode ended by STOP (not by the step limit).
        collided: per low-level action, whether it collided.
        steps_taken: low-level actions taken, STOP included.
        shortest_distance: the episode's geodesic start-goal distance d0, metres.
        gt_locations: the dense ground-truth locations for nDTW (None: nDTW and SDTW are NaN).
        moved: per low-level action, whether it moved the body (MOVE_FORWARD or a trajectory point;
            default: every action did).
    """
    moved = [True] * len(collided) if moved is None else moved
    ne = float(distances_to_goal[-1])
    sr = success(called_stop, ne, radius, inclusive)
    n = ndtw(positions, gt_locations, radius) if gt_locations is not None and len(gt_locations) else math.nan
    length = path_length(positions)
    return EpisodeMetrics(
        ne=ne,
        osr=oracle_success(distances_to_goal, radius, inclusive),
        sr=sr,
        spl=spl(sr, shortest_distance, length),
        ndtw=n,
        sdtw=sr * n,
        path_length=length,
        steps=int(steps_taken),
        cr=collision_rate(collided),
        moves=int(sum(bool(m) for m in moved)),
        collisions_per_move=collisions_per_move(collided, moved),
        collisions_per_metre=collisions_per_metre(collided, length),
    )


METRIC_KEYS = (
    "ne",
    "osr",
    "sr",
    "spl",
    "ndtw",
    "sdtw",
    "path_length",
    "steps",
    "cr",
    "moves",
    "collisions_per_move",
    "collisions_per_metre",
)


POOLED = {"collisions_per_move": "moves", "collisions_per_metre": "path_length"}  # rate -> what it divides by


def mean_metrics(rows: Iterable[dict[str, float]]) -> dict[str, float]:
    """Plain means over episodes of every metric (NaN-aware for nDTW / SDTW), plus ``episodes``; the
    collisions per move and per metre pooled over the split (its collisions over all its moves, or
    metres), so that an episode that pushes against a wall for 0.1 m does not outweigh a long walk."""
    rows = list(rows)

    def column(key: str) -> np.ndarray:  # (rows written before a measure existed lack it: NaN, left out)
        return np.array([math.nan if r.get(key) is None else float(r[key]) for r in rows], dtype=float)

    means: dict[str, float] = {}
    for key in METRIC_KEYS:
        values = column(key)
        if key in POOLED:
            weights = column(POOLED[key])
            kept = np.isfinite(values) & np.isfinite(weights)
            total = float(weights[kept].sum())
            if not kept.any():
                means[key] = math.nan
            else:  # the pooled rate; 0 for a split that never moved
                means[key] = float((values[kept] * weights[kept]).sum()) / total if total > 0 else 0.0
            continue
        finite = values[np.isfinite(values)]
        means[key] = float(finite.mean()) if len(finite) else math.nan
    means["episodes"] = len(rows)
    return means


INTERVAL_KEYS = ("sr", "spl", "ne", "osr", "ndtw")


def bootstrap_intervals(
    rows: Iterable[dict[str, float]], keys: tuple[str, ...] = INTERVAL_KEYS, samples: int = 2000, seed: int = 0
) -> dict[str, list[float]]:
    """95 % percentile-bootstrap intervals [lo, hi] of the episode means of ``keys`` (episodes resampled
    with replacement ``samples`` times, from a fixed seed: the same rows give the same intervals)."""
    rows = list(rows)
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(rows), size=(samples, len(rows))) if rows else None
    out: dict[str, list[float]] = {}
    for key in keys:
        values = np.array([math.nan if r.get(key) is None else float(r[key]) for r in rows], dtype=float)
        if picks is None or not np.isfinite(values).any():
            out[key] = [math.nan, math.nan]
            continue
        means = np.nanmean(values[picks], axis=1)
        out[key] = [float(np.nanpercentile(means, 2.5)), float(np.nanpercentile(means, 97.5))]
    return out
