"""Fast marching and Dijkstra over a graph of floor-grid cells (numba kernels).

The layered navigable space (:mod:`trajwp.sim.surfaces`) is a 2-D manifold of cells that scikit-fmm's
regular grids cannot hold: a cell may carry several surfaces, and a staircase joins a cell of one
storey to a cell of another. Every node still has at most one neighbour per axis direction, which is
all fast marching needs, so the eikonal solver here runs on neighbour tables instead of arrays:

- :func:`march`: second-order fast marching (Sethian's upwind update, with the spacing to each
  neighbour given per node, so a sloped ramp is measured in 3-D), from seed nodes with given values,
  ordered by an untidy bucket queue;
- :func:`dijkstra`: shortest distances over weighted edges from seeds with given values (the
  chamfer clearance of the layered space uses it).

Dijkstra uses an indexed binary heap with decrease-key.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _sift_up(heap: np.ndarray, key: np.ndarray, pos: np.ndarray, k: int) -> None:
    item = heap[k]
    while k > 0:
        parent = (k - 1) >> 1
        if key[heap[parent]] <= key[item]:
            break
        heap[k] = heap[parent]
        pos[heap[k]] = k
        k = parent
    heap[k] = item
    pos[item] = k


@njit(cache=True)
def _sift_down(heap: np.ndarray, key: np.ndarray, pos: np.ndarray, k: int, size: int) -> None:
    item = heap[k]
    while True:
        child = 2 * k + 1
        if child >= size:
            break
        if child + 1 < size and key[heap[child + 1]] < key[heap[child]]:
            child += 1
        if key[heap[child]] >= key[item]:
            break
        heap[k] = heap[child]
        pos[heap[k]] = k
        k = child
    heap[k] = item
    pos[item] = k


@njit(cache=True)
def _push_or_decrease(heap: np.ndarray, key: np.ndarray, pos: np.ndarray, size: int, node: int) -> int:
    if pos[node] < 0:
        heap[size] = node
        pos[node] = size
        size += 1
    _sift_up(heap, key, pos, pos[node])
    return size


@njit(cache=True)
def _pop(heap: np.ndarray, key: np.ndarray, pos: np.ndarray, size: int) -> tuple[int, int]:
    node = heap[0]
    size -= 1
    if size > 0:
        heap[0] = heap[size]
        pos[heap[0]] = 0
        _sift_down(heap, key, pos, 0, size)
    pos[node] = -1
    return node, size


@njit(cache=True)
def _eikonal_update(j: int, times: np.ndarray, known: np.ndarray, axes: np.ndarray, spacing: np.ndarray) -> float:
    """The upwind arrival time at node ``j`` from its known neighbours (second order where the
    neighbour's neighbour along the same axis is known and earlier)."""
    a_sum, b_sum, c_sum = 0.0, 0.0, -1.0
    latest, first_order = 0.0, np.inf
    used = 0
    for axis in range(2):
        value, step, side = np.inf, 1.0, -1
        for k in (2 * axis, 2 * axis + 1):
            nb = axes[j, k]
            if nb >= 0 and known[nb] and times[nb] < value:
                value, step, side = times[nb], spacing[j, k], k
        if side < 0:
            continue
        first_order = min(first_order, value + step)
        latest = max(latest, value)
        weight, target = 1.0 / step, value
        beyond = axes[axes[j, side], side]
        if beyond >= 0 and known[beyond] and times[beyond] <= value:
            weight, target = 1.5 / step, (4.0 * value - times[beyond]) / 3.0
        w2 = weight * weight
        a_sum += w2
        b_sum -= 2.0 * w2 * target
        c_sum += w2 * target * target
        used += 1
    if used == 0:
        return np.inf
    disc = b_sum * b_sum - 4.0 * a_sum * c_sum
    if disc >= 0.0:
        t = (-b_sum + np.sqrt(disc)) / (2.0 * a_sum)
        if t >= latest:
            return min(t, first_order)
    return first_order


@njit(cache=True)
def _enqueue(
    head: np.ndarray, tail: np.ndarray, entry_node: np.ndarray, entry_next: np.ndarray, entry: int, node: int, slot: int
) -> None:
    entry_node[entry] = node
    entry_next[entry] = -1
    if tail[slot] >= 0:
        entry_next[tail[slot]] = entry
    else:
        head[slot] = entry
    tail[slot] = entry


@njit(cache=True)
def march(
    axes: np.ndarray, spacing: np.ndarray, seeds: np.ndarray, seed_values: np.ndarray, bucket: float = 0.01
) -> np.ndarray:
    """Arrival times (metres at unit speed) of a front started at ``seeds``.

    The front is ordered by an untidy priority queue (Yatziv, Bartesaghi and Sapiro, 2006): nodes wait
    in FIFO buckets ``bucket`` metres wide instead of a heap, which halves the time of a heap on large
    surfaces; the misordering inside a bucket moves a time by less than the bucket's width.

    Args:
        axes: (N, 4) int64 neighbour of every node towards -x, +x, -z, +z (-1 for none).
        spacing: (N, 4) float64 distance in metres to each of those neighbours.
        seeds: (S,) int64 nodes whose values are given.
        seed_values: (S,) float64 their values (>= 0).
        bucket: width of a bucket in metres (well under the spacing).

    Returns:
        (N,) float64 times; inf where the front never arrives.
    """
    n = axes.shape[0]
    times = np.full(n, np.inf)
    known = np.zeros(n, np.bool_)
    longest = 0.0
    for i in range(n):
        for k in range(4):
            if axes[i, k] >= 0 and spacing[i, k] > longest:
                longest = spacing[i, k]
    count = int(np.ceil(2.0 * longest / bucket)) + 3  # a ring of buckets spans any one update
    head = np.full(count, -1, np.int64)
    tail = np.full(count, -1, np.int64)
    capacity = max(1024, n // 4)
    entry_node = np.empty(capacity, np.int64)
    entry_next = np.empty(capacity, np.int64)
    free, used, pending = -1, 0, 0
    current = 1 << 62
    for s in range(len(seeds)):
        if seed_values[s] < times[seeds[s]]:
            times[seeds[s]] = seed_values[s]
    for s in range(len(seeds)):
        current = min(current, int(times[seeds[s]] / bucket))
    for s in range(len(seeds)):
        if used == capacity:
            break
        _enqueue(head, tail, entry_node, entry_next, used, seeds[s], int(times[seeds[s]] / bucket) % count)
        used += 1
        pending += 1
    while pending > 0:
        slot = current % count
        entry = head[slot]
        if entry < 0:
            current += 1
            continue
        head[slot] = entry_next[entry]
        if head[slot] < 0:
            tail[slot] = -1
        i = entry_node[entry]
        entry_next[entry] = free
        free = entry
        pending -= 1
        if known[i]:
            continue
        known[i] = True
        for k in range(4):
            j = axes[i, k]
            if j < 0 or known[j]:
                continue
            arrival = _eikonal_update(j, times, known, axes, spacing)
            if arrival < times[j]:
                times[j] = arrival
                if free >= 0:
                    entry = free
                    free = entry_next[entry]
                else:
                    if used == capacity:
                        capacity *= 2
                        grown = np.empty(capacity, np.int64)
                        grown[:used] = entry_node[:used]
                        entry_node = grown
                        grown = np.empty(capacity, np.int64)
                        grown[:used] = entry_next[:used]
                        entry_next = grown
                    entry = used
                    used += 1
                _enqueue(head, tail, entry_node, entry_next, entry, j, max(int(arrival / bucket), current) % count)
                pending += 1
    return times


@njit(cache=True)
def dijkstra(
    neighbours: np.ndarray, weights: np.ndarray, seeds: np.ndarray, seed_values: np.ndarray, limit: float
) -> np.ndarray:
    """Shortest distances from seeds with given values over weighted edges, up to ``limit``.

    Args:
        neighbours: (N, K) int64 neighbours of every node (-1 for none).
        weights: (K,) float64 length of an edge in each of the K directions.
        seeds: (S,) int64 nodes; seed_values: (S,) float64 their starting distances.
        limit: distances above it are not expanded (they stay inf unless reached below it).

    Returns:
        (N,) float64 distances; inf beyond ``limit`` or unreachable.
    """
    n, k_count = neighbours.shape
    dist = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    heap = np.empty(n, np.int64)
    pos = np.full(n, -1, np.int64)
    size = 0
    for s in range(len(seeds)):
        if seed_values[s] < dist[seeds[s]]:
            dist[seeds[s]] = seed_values[s]
            size = _push_or_decrease(heap, dist, pos, size, seeds[s])
    while size > 0:
        i, size = _pop(heap, dist, pos, size)
        done[i] = True
        if dist[i] > limit:
            dist[i] = np.inf
            continue
        for k in range(k_count):
            j = neighbours[i, k]
            if j < 0 or done[j]:
                continue
            candidate = dist[i] + weights[k]
            if candidate < dist[j]:
                dist[j] = candidate
                size = _push_or_decrease(heap, dist, pos, size, j)
    return dist
