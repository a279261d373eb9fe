"""Random little navigator states for the tests (shared by the navigator's test modules)."""

from __future__ import annotations

import numpy as np

from trajwp.nav.metric_map import MetricMap
from trajwp.nav.nav_state import build_state, collate_states
from trajwp.nav.topo_map import TopologicalMap


def random_states(
    count: int, seed: int = 0, node_width: int = 8, map_width: int = 6, grid: int = 5
) -> list[tuple[dict, str, np.ndarray]]:
    """Navigator states of random little maps (``node_width``-d node features, ``map_width``-d map
    features, a ``grid`` x ``grid`` metric grid), with targets."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        topo = TopologicalMap()
        metric = MetricMap(np.zeros(2), channels=map_width, extent=12.0)
        metric.sums[:] = rng.normal(size=metric.sums.shape).astype(np.float32)
        metric.counts[:] = 1.0
        position = np.zeros(2)
        for _ in range(1 + i % 3):
            topo.add_visited(position, rng.normal(size=node_width), None)
            for _ in range(3):
                end = position + rng.uniform(-3, 3, size=2)
                points = position + (end - position) * (np.arange(1, 7) / 6)[:, None]
                topo.add_candidate(points, rng.normal(size=node_width), metric.sample(points)[0])
            position = position + rng.uniform(-1, 1, size=2)
        state = build_state(topo, metric, position, float(rng.uniform(-3, 3)), grid, 0.5, 12)
        choices = np.nonzero(state["candidate_mask"])[0]
        state["target"] = int(choices[i % len(choices)])
        tokens = np.zeros(20, np.int64)
        tokens[: 5 + i % 4] = rng.integers(2, 50, size=5 + i % 4)
        out.append((state, f"instruction {i}", tokens))
    return out


def batch_of(states) -> dict:
    return collate_states([s for s, _, _ in states], [t for _, t, _ in states], [k for _, _, k in states])
