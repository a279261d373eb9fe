"""The cluttered benchmark: the clean style kept byte-identical, yawed footprints, line-of-sight edges over
low walls that Algorithm 1 discards, graph statistics, the reference decoding, grounded instructions."""

import hashlib
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import SMALL_COLLECT, build_scene
from trajwp.data.benchmark_stats import describe, graph_statistics, mattersim_words
from trajwp.data.clearance_refinement import SegmentOutcome
from trajwp.data.connectivity import ConnectivityGraph, GraphConfig, build_connectivity_graph, connectivity_edges
from trajwp.data.instructions.generator import InstructionGenerator
from trajwp.data.instructions.landmarks import LANDMARK_DISTANCE, STOP_DISTANCE, segment_distance
from trajwp.data.instructions.phrases import CATEGORY_WORDS
from trajwp.data.rollouts import forward_rollout
from trajwp.data.twp_samples import collect_scene_samples
from trajwp.errors import TrajwpError
from trajwp.eval.predictor_metrics import PredictorMetrics, chamfer_and_hausdorff, reference_decoded
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.raycast import RayCaster
from trajwp.sim.scene_io import save_scene
from trajwp.sim.semantics import CATEGORY_ID
from trajwp.world.clutter import Footprint
from trajwp.world.furniture import Placement, furniture_parts, place_parts
from trajwp.world.procedural import ApartmentConfig, generate_apartment

# sha256 of the clean apartments as the generator wrote them before the cluttered style existed.
CLEAN_HASHES = {
    0: "740191493cd93fa6d3c8d938225487a3895de4971b3e84f58af4fbc09796d888",
    7: "933be20480d11ae91521e4128333388aee24ee60c90d7d3adea40a9b4d13f207",
}


def _scene_hash(scene) -> str:
    h = hashlib.sha256()
    for array in (scene.vertices, scene.faces, scene.face_object, scene.face_colors, scene.face_texture):
        h.update(array.tobytes())
    objects = [[o.id, o.category, o.room, o.name, list(o.rgb), o.texture] for o in scene.objects.values()]
    h.update(json.dumps(objects).encode())
    h.update(json.dumps(scene.doors).encode())
    h.update(json.dumps(scene.metadata).encode())
    return h.hexdigest()


@pytest.mark.parametrize("seed", sorted(CLEAN_HASHES))
def test_clean_style_regenerates_byte_identical_scenes(seed):
    assert _scene_hash(generate_apartment(seed, ApartmentConfig.preset("clean"))) == CLEAN_HASHES[seed]


def test_cluttered_scenes_have_yawed_round_and_low_geometry():
    scene = generate_apartment(5)
    assert scene.metadata["style"] == "cluttered"
    tri = scene.vertices[scene.faces]
    edges = np.concatenate([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1]])[:, [0, 2]]
    horizontal = edges[np.linalg.norm(edges, axis=1) > 0.05]
    off_axis = np.minimum(np.abs(horizontal[:, 0]), np.abs(horizontal[:, 1])) > 0.02
    assert off_axis.mean() > 0.05  # obstacle edges not aligned with the axes
    categories = {o.category for o in scene.objects.values()}
    assert categories & {"round table", "pillar", "stool", "ottoman", "bin", "lamp", "vase"}
    low = [
        o.id
        for o in scene.objects.values()
        if o.category not in ("floor", "ceiling", "wall", "rug", "threshold")
        and 0.2 < scene.object_bounds(o.id)[1, 1] < 1.25
    ]
    assert low, "no geometry between the agent's climb and the cameras"


def test_door_thresholds_are_below_the_climb_and_walkable():
    scene = generate_apartment(5)
    pf = PathFinder(scene)
    thresholds = [o.id for o in scene.objects.values() if o.category == "threshold"]
    assert thresholds
    for object_id in thresholds:
        lo, hi = scene.object_bounds(object_id)
        assert 0.0 < hi[1] < 0.2
        centre = 0.5 * (lo + hi)
        assert pf.is_navigable(centre), f"the threshold at {centre} blocks its door"


def test_yawed_box_navigable_footprint_matches_its_rotated_rectangle():
    yaw, w, d = math.radians(27.0), 1.2, 0.6
    placement = Placement(0.3, -0.2, 0, yaw)
    parts = place_parts(furniture_parts("box", w, d, 0.8), placement)
    room = [(-3.0, -3.0), (3.0, -3.0), (3.0, 3.0), (-3.0, 3.0)]
    pf = PathFinder(build_scene([(-3.0, -3.0, 3.0, 3.0)], room, extra=[("box", parts)]))
    shape = Footprint(placement.x, placement.z, w, d, placement.angle)
    x, z = pf.frame.centres()
    near = (np.abs(x) < 2.0) & (np.abs(z) < 2.0)
    radius, cell = pf.agent.radius, pf.cell_size
    inside = shape.contains(x, z, radius - cell) & near
    outside = ~shape.contains(x, z, radius + 2 * cell) & near
    assert inside.sum() > 100 and outside.sum() > 100
    assert not pf.navigable[inside].any()
    assert pf.navigable[outside].all()


@pytest.fixture(scope="module")
def low_wall_room(tmp_path_factory):
    """An 8 x 4 m room cut by a 0.8 m low wall at x = 4 over z in [0, 2.6] (a passage above it)."""
    scene = build_scene(
        [(0.0, 0.0, 8.0, 4.0)],
        [(0.0, 0.0), (8.0, 0.0), (8.0, 4.0), (0.0, 4.0)],
        extra=[("low wall", (3.94, 0.0, 0.0, 4.06, 0.8, 2.6))],
    )
    folder = tmp_path_factory.mktemp("low_wall")
    save_scene(scene, folder)
    return scene, folder


def test_low_wall_gives_a_sight_edge_whose_straight_rollout_collides_and_is_discarded(low_wall_room):
    scene, folder = low_wall_room
    pf = PathFinder(scene)
    points = np.array([[2.8, 0.0, 1.0], [5.2, 0.0, 1.0], [4.0, 0.0, 3.4]])
    sight = connectivity_edges(pf, points, GraphConfig(), RayCaster(scene))
    walk = connectivity_edges(pf, points, GraphConfig.for_style("clean"))
    assert (0, 1) in {(a, b) for a, b, _ in sight}  # they see each other over the low wall
    assert (0, 1) not in {(a, b) for a, b, _ in walk}
    assert forward_rollout(pf, points[0, [0, 2]], points[1, [0, 2]]).collided
    graph = ConnectivityGraph(points, sight, ["living room"] * 3)
    graph.save(folder / "connectivity.json")
    samples, stats = collect_scene_samples(folder / "scene.glb", "low_wall", SMALL_COLLECT)
    assert stats.outcomes["collision"] >= 2  # 0 -> 1 and 1 -> 0
    source = next(s for s in samples if s.node == 0)
    neighbours = graph.waypoint_neighbours(0)
    row = neighbours.index(1)
    assert source.trajectories["outcome"][row] == int(SegmentOutcome.COLLISION)


def test_sight_graph_of_a_cluttered_apartment_is_mp3d_like():
    scene = generate_apartment(11)
    pf = PathFinder(scene)
    caster = RayCaster(scene)
    graph = build_connectivity_graph(scene, pf, np.random.default_rng(0), raycaster=caster)
    stats = graph_statistics([graph])
    assert 2.5 <= stats["degree"]["mean"] <= 6.0
    assert 1.0 <= stats["nn_spacing_horizontal_samefloor_m"]["median"] <= 1.8
    eyes = graph.positions + np.array([0.0, 1.25, 0.0])
    walkable = [pf.segment_is_navigable(graph.positions[a], graph.positions[b]) for a, b, _ in graph.edges]
    assert not all(walkable)  # some edges pass over what the agent cannot walk through
    for a, b, _ in graph.edges:  # every edge is a line of sight at camera height
        delta = eyes[b] - eyes[a]
        t, tri = caster.cast(eyes[a][None], (delta / np.linalg.norm(delta))[None])
        assert tri[0] < 0 or t[0] >= np.linalg.norm(delta) - 0.05


def test_statistics_of_a_hand_made_graph():
    # a 2 m square (one diagonal) and a node 3 m above the first (another floor)
    positions = np.array([[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2], [0, 3, 0]], dtype=float)
    diagonal = 2 * math.sqrt(2)
    edges = [(0, 1, 2.0), (1, 2, 2.0), (2, 3, 2.0), (3, 0, 2.0), (0, 2, diagonal), (0, 4, 3.0)]
    stats = graph_statistics([ConnectivityGraph(positions, edges, [None] * 5)])
    assert stats["degree"]["mean"] == pytest.approx(12 / 5)
    assert stats["degree"]["max"] == 4
    # horizontal length: the vertical edge is 0 m long
    assert stats["edge_len_horizontal_m"]["median"] == pytest.approx(2.0)
    assert stats["edge_len_horizontal_m"]["mean"] == pytest.approx((8 + diagonal) / 6)
    assert stats["frac_edges_h_lt_1m"] == pytest.approx(1 / 6)
    # same-floor nearest neighbours: 2 m for the square; the upper node has none on its floor
    assert stats["nn_spacing_horizontal_samefloor_m"]["n"] == 4
    assert stats["nn_spacing_horizontal_samefloor_m"]["median"] == pytest.approx(2.0)
    assert describe([1.0, 2.0, 3.0])["median"] == 2.0


def test_mattersim_tokenizer_drops_punctuation():
    assert mattersim_words("Walk past the sofa, then stop.") == ["walk", "past", "the", "sofa", "then", "stop"]


def test_reference_decoding_mirrors_x_and_only_x():
    ego = np.array([[1.0, 2.0], [-0.5, 3.0]])
    mirrored = reference_decoded(ego)
    np.testing.assert_array_equal(mirrored, [[-1.0, 2.0], [0.5, 3.0]])
    np.testing.assert_array_equal(ego, [[1.0, 2.0], [-0.5, 3.0]])  # the input is untouched
    truth = np.array([[1.0, 2.0]])
    sample = {"waypoints": truth, "navigable": np.ones((64, 64), bool), "tsdf": np.ones((64, 64), np.float32)}
    plain, reference = PredictorMetrics(), PredictorMetrics(reference_decoding=True)
    for metrics in (plain, reference):
        metrics.add(sample, ego, [ego[:1], ego[1:]])
    assert plain.summary()["d_c"] == pytest.approx(chamfer_and_hausdorff(ego, truth)[0])
    assert reference.summary()["d_c"] == pytest.approx(chamfer_and_hausdorff(mirrored, truth)[0])
    for key in ("open_waypoints", "open_points", "near_obstacle", "mean_abs_delta"):
        assert plain.summary()[key] == reference.summary()[key]


def test_every_landmark_an_instruction_names_is_where_it_says():
    scene = generate_apartment(5)
    pf = PathFinder(scene)
    graph = build_connectivity_graph(scene, pf, np.random.default_rng(5))
    walk = graph.walkable_subgraph(pf)
    import networkx as nx

    writer = InstructionGenerator(scene)
    rng = np.random.default_rng(0)
    checked = 0
    routes = nx.all_pairs_shortest_path(walk)
    for start, paths in routes:
        for goal, route in paths.items():
            if len(route) < 4 or (start + goal) % 5:
                continue
            nodes = graph.positions[route]
            xz = nodes[:, [0, 2]]
            text, mentions = writer.describe_with_mentions(nodes, float(rng.uniform(-3, 3)), rng)
            for mention in mentions:
                obj = scene.objects[mention.object_id]
                lo, hi = scene.object_bounds(obj.id)
                rect = (lo[0], lo[2], hi[0], hi[2])
                assert mention.phrase in text
                assert mention.words["category"] in CATEGORY_WORDS[obj.category]
                if "colour" in mention.words:
                    assert mention.words["colour"] == obj.colour
                if "material" in mention.words:
                    assert mention.words["material"] == obj.material
                if mention.relation == "pass":
                    a, b = xz[mention.segment], xz[mention.segment + 1]
                    assert segment_distance(rect, a, b) <= LANDMARK_DISTANCE
                    left = np.array([(b - a)[1], -(b - a)[0]])
                    centre = np.array([(rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2])
                    assert mention.side == ("left" if (centre - a) @ left > 0 else "right")
                else:
                    dx = max(rect[0] - xz[-1, 0], 0.0, xz[-1, 0] - rect[2])
                    dz = max(rect[1] - xz[-1, 1], 0.0, xz[-1, 1] - rect[3])
                    assert math.hypot(dx, dz) <= STOP_DISTANCE
                checked += 1
    assert checked >= 20


def test_cluttered_categories_have_stable_ids():
    # the clean style's ids are unchanged: new categories only ever come after them
    assert CATEGORY_ID["low wall"] == 19 and CATEGORY_ID["round table"] == 20


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"style": "fancy"}, "style"),
        ({"clutter_density": 1.5}, "clutter_density"),
        ({"clutter_density": -0.1}, "clutter_density"),
        ({"passage_width": (0.15, 0.6)}, "passage_width"),
    ],
)
def test_bad_generator_settings_are_refused(kwargs, field):
    with pytest.raises(TrajwpError, match=f"ApartmentConfig.{field}"):
        ApartmentConfig(**kwargs)


def test_bad_style_settings_on_the_command_line_exit_2(tmp_path):
    for args in (["--clutter-density", "1.5"], ["--style", "fancy"]):
        run = subprocess.run(
            [sys.executable, "-m", "trajwp.cli.main", "dataset", "generate", "--out", str(tmp_path / "d"), *args],
            capture_output=True,
            text=True,
        )
        assert run.returncode == 2
        assert "Traceback" not in run.stderr
        assert "clutter" in run.stderr or "style" in run.stderr


@pytest.mark.slow
def test_dataset_stats_command_reports_the_split_beside_the_anchors(small_dataset, capsys):
    from trajwp.cli.main import main
    from trajwp.sim.episodes import read_split

    out, manifest = small_dataset
    assert main(["dataset", "stats", "--data", str(out), "--split", "val_unseen", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    graphs = [
        ConnectivityGraph.load(out / s.replace("scene.glb", "connectivity.json"))
        for s in manifest["scenes"]["val_unseen"]
    ]
    assert result["graph"]["degree"]["mean"] == pytest.approx(graph_statistics(graphs)["degree"]["mean"])
    episodes = read_split(out / "val_unseen" / "val_unseen.json.gz").episodes
    assert result["episodes"]["n_episodes"] == len(episodes)
    rows = {row["statistic"]: row for row in result["graph_vs_mp3d"]}
    assert rows["mean degree"]["reference"] == pytest.approx(3.903, abs=1e-3)  # MP3D val_unseen
    assert rows["mean degree"]["ratio"] == pytest.approx(rows["mean degree"]["ours"] / rows["mean degree"]["reference"])
    assert main(["dataset", "stats", "--data", str(out)]) == 0
    assert "vs MP3D" in capsys.readouterr().out


def test_dataset_stats_of_a_folder_that_is_not_a_dataset_exits_2(tmp_path, capsys):
    from trajwp.cli.main import main

    assert main(["dataset", "stats", "--data", str(tmp_path)]) == 2
    assert "dataset.json" in capsys.readouterr().err


def test_cluttered_pieces_are_rendered_with_their_own_colour_and_semantics():
    from trajwp.sim.config import CameraConfig
    from trajwp.sim.render import PanoramaRenderer

    scene = generate_apartment(5)
    pf = PathFinder(scene)
    renderer = PanoramaRenderer(scene, CameraConfig(resolution=48))
    seen = set()
    for position in [pf.random_navigable_point(np.random.default_rng(k)) for k in range(6)]:
        panorama = renderer.render(position, 0.0)
        seen |= set(np.unique(panorama.semantic).tolist())
    new_kinds = {obj.id for obj in scene.objects.values() if CATEGORY_ID[obj.category] >= CATEGORY_ID["round table"]}
    assert seen & new_kinds, "no piece of the cluttered categories in six panoramas"
    for object_id in seen & new_kinds:
        obj = scene.objects[object_id]
        if obj.colour is not None:  # a piece drawn its own colour keeps it in the mesh
            assert tuple(scene.face_colors[scene.face_object == object_id][0]) == obj.rgb
