"""One decision's navigator input, built from the maps, and the collation of many into a batch.

:func:`build_state` turns the topological map, the metric map and the pose into numpy arrays (the
keys of :mod:`trajwp.models.ten`'s batch, unpadded, with features as float16 so that cached training
steps stay small); :func:`collate_states` pads a list of them into torch tensors. Slot 0 is STOP, then
the visited nodes, then the ghosts; ``slot_ids`` maps slots back to node ids (-1 for STOP).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from trajwp.geometry.polar import world_to_egocentric
from trajwp.models.instruction_encoder import MAX_SENTENCES
from trajwp.nav.metric_map import MetricMap, grid_crossings
from trajwp.nav.topo_map import TopologicalMap

STOP_SLOT = 0
KIND_STOP, KIND_VISITED, KIND_CURRENT, KIND_GHOST = 0, 1, 2, 3
LOSS_WEIGHT = "loss_weight"  # a cached state's weight in the training loss (1 where absent)


def ghost_trajectory(topo: TopologicalMap, ghost_id: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The trajectory (k, 2) world [x, z] of a ghost from its most recent front node, and its metric
    features (k, C) (None if not recorded)."""
    ghost = topo.ghosts[ghost_id]
    front = ghost.fronts[-1]
    return ghost.trajectories[front], ghost.trajectory_features.get(front)


def build_state(
    topo: TopologicalMap,
    metric: MetricMap,
    agent_xz: np.ndarray,
    heading: float,
    grid: int,
    cell: float,
    max_points: int,
) -> dict[str, Any]:
    """The navigator's input at the current node (see the module docstring); egocentric metres."""
    assert topo.current is not None
    visited = sorted(topo.visited)
    ghosts = sorted(topo.ghosts)
    order = visited + ghosts
    n = len(order) + 1
    features = np.zeros((n, len(next(iter(topo.visited.values())).embedding)), np.float32)
    kind = np.zeros(n, np.int64)
    positions = np.zeros((n, 3), np.float32)
    distances = np.zeros((n, n), np.float32)
    table = topo.distance_matrix(order)
    distances[1:, 1:] = table
    current_row = order.index(topo.current)
    channels = metric.sums.shape[1]
    traj_features = np.zeros((n, max_points, channels), np.float32)
    traj_points = np.zeros((n, max_points, 2), np.float32)
    traj_mask = np.zeros((n, max_points), bool)
    ego_trajectories: list[np.ndarray | None] = [None] * n
    for slot, node_id in enumerate(order, start=1):
        is_ghost = node_id in topo.ghosts
        node = topo.ghosts[node_id] if is_ghost else topo.visited[node_id]
        features[slot] = node.embedding
        kind[slot] = KIND_GHOST if is_ghost else KIND_CURRENT if node_id == topo.current else KIND_VISITED
        positions[slot, :2] = world_to_egocentric(node.position, agent_xz, heading)
        positions[slot, 2] = table[current_row, slot - 1]
        if is_ghost:
            trajectory, along = ghost_trajectory(topo, node_id)
            trajectory, along = trajectory[-max_points:], (along[-max_points:] if along is not None else None)
            k = len(trajectory)
            ego = world_to_egocentric(trajectory, agent_xz, heading)
            ego_trajectories[slot] = ego
            traj_points[slot, :k] = ego
            traj_mask[slot, :k] = True
            traj_features[slot, :k] = along if along is not None else metric.sample(trajectory)[0]
    bev, observed = metric.crop(agent_xz, heading, grid, cell)
    candidate = kind == KIND_GHOST
    candidate[STOP_SLOT] = True
    return {
        "node_features": features.astype(np.float16),
        "node_kind": kind,
        "node_position": positions,
        "graph_distance": distances,
        "traj_features": traj_features.astype(np.float16),
        "traj_points": traj_points,
        "traj_mask": traj_mask,
        "bev_features": bev.astype(np.float16),
        "bev_mask": observed,
        "bev_crossing": grid_crossings(ego_trajectories, grid, cell),
        "candidate_mask": candidate,
        "slot_ids": np.array([-1, *order], np.int64),
    }


def node_steps(slot_ids: np.ndarray, node_kind: np.ndarray) -> np.ndarray:
    """(N,) int64: the decision (0 = the episode's first) each slot's node was made at, read off the node
    ids, which the topological map hands out in order: a visited node's is the decision taken on it
    (visited ids sorted are the decisions' order); a ghost's, the decision that first proposed it (the
    last visited node made before it). STOP's slot is 0."""
    ids, kinds = np.asarray(slot_ids, np.int64), np.asarray(node_kind)
    visited = np.sort(ids[(kinds == KIND_VISITED) | (kinds == KIND_CURRENT)])
    steps = np.searchsorted(visited, ids, side="right") - 1
    return np.where(kinds == KIND_STOP, 0, steps).astype(np.int64)


def collate_states(states: list[dict[str, Any]], texts: list[str], tokens: list[np.ndarray]) -> dict[str, Any]:
    """Pad decisions to one batch of torch tensors (float32 features); ``target`` when the states have one,
    ``goal_distance`` (B, N) metres (+inf where padded) when they have theirs, and ``progress_target`` and
    ``progress_focus`` (B, MAX_SENTENCES) when any has its (:mod:`trajwp.data.instruction_alignment`;
    sentences past the last pooled into it, rows of zeros where a state has none), and ``loss_weight``
    (B,) when any has its (:mod:`trajwp.train.branch_points`; 1 where a state has none)."""
    b = len(states)
    n = max(len(s["node_kind"]) for s in states)
    p = states[0]["traj_mask"].shape[1]
    h = states[0]["node_features"].shape[1]
    c = states[0]["traj_features"].shape[2]
    cells = states[0]["bev_mask"].shape[0]
    out = {
        "node_features": torch.zeros((b, n, h)),
        "node_kind": torch.zeros((b, n), dtype=torch.long),
        "node_mask": torch.zeros((b, n), dtype=torch.bool),
        "node_position": torch.zeros((b, n, 3)),
        "graph_distance": torch.zeros((b, n, n)),
        "traj_features": torch.zeros((b, n, p, c)),
        "traj_points": torch.zeros((b, n, p, 2)),
        "traj_mask": torch.zeros((b, n, p), dtype=torch.bool),
        "bev_features": torch.zeros((b, cells, c)),
        "bev_mask": torch.zeros((b, cells), dtype=torch.bool),
        "bev_crossing": torch.zeros((b, cells, n)),
        "candidate_mask": torch.zeros((b, n), dtype=torch.bool),
        "node_step": torch.zeros((b, n), dtype=torch.long),
    }
    for i, s in enumerate(states):
        k = len(s["node_kind"])
        out["node_features"][i, :k] = torch.from_numpy(s["node_features"].astype(np.float32))
        out["node_kind"][i, :k] = torch.from_numpy(s["node_kind"])
        out["node_mask"][i, :k] = True
        out["node_position"][i, :k] = torch.from_numpy(s["node_position"])
        out["graph_distance"][i, :k, :k] = torch.from_numpy(s["graph_distance"])
        out["traj_features"][i, :k] = torch.from_numpy(s["traj_features"].astype(np.float32))
        out["traj_points"][i, :k] = torch.from_numpy(s["traj_points"])
        out["traj_mask"][i, :k] = torch.from_numpy(s["traj_mask"])
        out["bev_features"][i] = torch.from_numpy(s["bev_features"].astype(np.float32))
        out["bev_mask"][i] = torch.from_numpy(s["bev_mask"])
        out["bev_crossing"][i, :, :k] = torch.from_numpy(s["bev_crossing"])
        out["candidate_mask"][i, :k] = torch.from_numpy(s["candidate_mask"])
        out["node_step"][i, :k] = torch.from_numpy(node_steps(s["slot_ids"], s["node_kind"]))
    width = max(1, max(int((np.asarray(t) > 0).sum()) for t in tokens))
    out["tokens"] = torch.from_numpy(np.stack([np.asarray(t, np.int64)[:width] for t in tokens]))
    out["texts"] = list(texts)
    if all("target" in s for s in states):
        out["target"] = torch.tensor([int(s["target"]) for s in states], dtype=torch.long)
    for key in ("progress_target", "progress_focus"):
        if any(key in s for s in states):
            out[key] = torch.zeros((b, MAX_SENTENCES))
            for i, s in enumerate(states):
                if key in s:
                    target = torch.as_tensor(np.asarray(s[key], np.float32))
                    bins = torch.arange(len(target)).clamp(max=MAX_SENTENCES - 1)
                    out[key][i].index_add_(0, bins, target)
    if any(LOSS_WEIGHT in s for s in states):
        out[LOSS_WEIGHT] = torch.tensor([float(s.get(LOSS_WEIGHT, 1.0)) for s in states])
    if all("goal_distance" in s for s in states):
        out["goal_distance"] = torch.full((b, n), torch.inf)
        for i, s in enumerate(states):
            out["goal_distance"][i, : len(s["node_kind"])] = torch.from_numpy(s["goal_distance"])
    return out
