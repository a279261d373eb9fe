"""The connectivity graph: spacing, clearance, edges by rule (walkable in the polar grid's range for the
clean style, line of sight for the cluttered one), one piece, every room."""

import itertools

import networkx as nx
import numpy as np
import pytest
from scipy import ndimage

from trajwp.data.connectivity import ConnectivityGraph, GraphConfig, build_connectivity_graph
from trajwp.sim.pathfinder import PathFinder
from trajwp.world.procedural import ApartmentConfig, generate_apartment

CLEAN = GraphConfig.for_style("clean")


@pytest.fixture(scope="module", params=[("clean", 0), ("clean", 1), ("cluttered", 2), ("cluttered", 3)])
def graph_case(request):
    style, seed = request.param
    scene = generate_apartment(seed, ApartmentConfig.preset(style))
    pf = PathFinder(scene)
    return scene, pf, build_connectivity_graph(scene, pf, np.random.default_rng(seed), GraphConfig.for_style(style))


def test_edges_follow_their_rule_and_range(graph_case):
    scene, pf, graph = graph_case
    cfg = GraphConfig.for_style(scene.metadata.get("style", "clean"))
    assert graph.edges
    if cfg.rule == "sight":  # lines of sight, not all walkable (tests/test_cluttered.py checks the sight)
        assert all(cfg.min_edge <= length < cfg.max_edge for _, _, length in graph.edges)
        assert not all(pf.segment_is_navigable(graph.positions[a], graph.positions[b]) for a, b, _ in graph.edges)
        return
    for a, b, length in graph.edges:
        assert cfg.min_edge <= length < cfg.max_edge
        assert length == pytest.approx(np.linalg.norm(graph.positions[a] - graph.positions[b]), abs=1e-6)
        assert pf.segment_is_navigable(graph.positions[a], graph.positions[b])


def test_graph_is_one_piece_on_the_main_island(graph_case):
    _, pf, graph = graph_case
    assert nx.is_connected(graph.to_networkx())
    assert all(pf.island_of(p) == pf.largest_island for p in graph.positions)


def test_nodes_are_spread_out_and_off_the_walls(graph_case):
    scene, pf, graph = graph_case
    cfg = GraphConfig.for_style(scene.metadata.get("style", "clean"))
    xz = graph.positions[:, [0, 2]]
    gaps = [np.linalg.norm(a - b) for a, b in itertools.combinations(xz, 2)]
    assert min(gaps) >= cfg.min_edge
    nearest = [sorted(np.linalg.norm(xz - p, axis=1))[1] for p in xz]
    # clean: about 2 m apart; cluttered: MP3D's 1.3 m median nearest neighbour
    low, high = (1.4, 2.6) if cfg.rule == "walk" else (1.1, 1.7)
    assert low <= np.median(nearest) <= high
    clearance = ndimage.distance_transform_edt(pf.navigable) * pf.cell_size
    node_clearance = [clearance[pf.cell_of(p)] for p in graph.positions]
    assert np.median(node_clearance) >= cfg.wall_clearance


def test_every_room_has_a_node(graph_case):
    scene, _, graph = graph_case
    for room in scene.rooms:
        x0, z0, x1, z1 = room.rect
        inside = [(x0 < p[0] < x1 and z0 < p[2] < z1) for p in graph.positions]
        assert any(inside), f"no node in the {room.type}"


def test_json_round_trip(graph_case, tmp_path):
    _, _, graph = graph_case
    graph.save(tmp_path / "g.json")
    loaded = ConnectivityGraph.load(tmp_path / "g.json")
    np.testing.assert_allclose(loaded.positions, graph.positions)
    assert [(a, b) for a, b, _ in loaded.edges] == [(a, b) for a, b, _ in graph.edges]
    assert loaded.rooms == graph.rooms
