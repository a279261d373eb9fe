"""The layered navigable space of multi-storey scenes: stairs, ledges, table tops, storeys, the cache."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
import trimesh

from conftest import build_scene
from trajwp.errors import NavigationError, SceneError
from trajwp.geometry.polyline import polyline_length
from trajwp.sim.agent import Action
from trajwp.sim.config import AgentConfig
from trajwp.sim.embedded import EmbeddedSimulator
from trajwp.sim.layered_pathfinder import LayeredPathFinder
from trajwp.sim.marching import march
from trajwp.sim.navigable_space import build_pathfinder, cache_path
from trajwp.sim.oracle import ShortestPathFollower
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.scene import Scene
from trajwp.sim.scene_io import load_mesh
from trajwp.world.two_storey import generate_two_storey

RISE, TREAD, STEPS, WIDTH = 0.17, 0.28, 16, 1.2


def staircase(rise: float = RISE, tread: float = TREAD, steps: int = STEPS) -> tuple:
    """A 3 m corridor at y = 0, a straight flight of solid steps along +x, a 3 m landing at the top,
    walls around; returns the scene, the landing's height and the flight's run (metres)."""
    top = rise * steps
    run = (steps - 1) * tread
    x_end = run + 3.0
    half = WIDTH / 2
    flight = [("floor", (k * tread, 0.0, -half, (k + 1) * tread, (k + 1) * rise, half)) for k in range(steps - 1)]
    flight.append(("floor", (run, 0.0, -half, x_end, top, half)))
    polygon = [(-3.0, -half), (x_end, -half), (x_end, half), (-3.0, half)]
    scene = build_scene([(-3.0, -half, 0.0, half)], polygon, height=top + 2.5, extra=flight)
    scene.metadata["navigable_space"] = "layered"
    return scene, top, run


def test_marching_on_a_flat_grid_matches_euclidean_distance():
    rows = cols = 120
    cs = 0.05
    index = np.arange(rows * cols).reshape(rows, cols)
    axes = np.full((rows, cols, 4), -1, np.int64)
    axes[:, 1:, 0], axes[:, :-1, 1] = index[:, :-1], index[:, 1:]
    axes[1:, :, 2], axes[:-1, :, 3] = index[:-1], index[1:]
    axes = axes.reshape(-1, 4)
    z, x = (np.indices((rows, cols)) + 0.5) * cs
    exact = np.hypot(x - 1.0, z - 2.0).ravel()
    seeds = np.flatnonzero(exact < 2 * cs)
    times = march(axes, np.full(axes.shape, cs), seeds, exact[seeds])
    far = exact > 1.0
    assert np.all(np.abs(times[far] / exact[far] - 1) < 0.03)
    assert np.mean(np.abs(times[far] / exact[far] - 1)) < 0.01


def test_staircase_geodesic_is_within_two_percent_of_the_ramp_length():
    scene, top, run = staircase()
    pf = LayeredPathFinder(scene)
    start, goal = np.array([-2.0, 0.0, 0.0]), np.array([run + 2.0, top, 0.0])
    analytic = 2.0 + math.hypot(run, top) + 2.0  # Habitat's navmesh lays a ramp over the steps
    assert pf.geodesic_distance(start, goal) == pytest.approx(analytic, rel=0.02)
    assert pf.geodesic_distance(goal, start) == pytest.approx(analytic, rel=0.02)
    path = pf.shortest_path(start, goal)
    assert polyline_length(path) == pytest.approx(analytic, rel=0.02)
    assert path[0][1] == pytest.approx(0.0, abs=0.02) and path[-1][1] == pytest.approx(top, abs=0.02)
    assert np.all(np.diff(path[:, 1]) >= -1e-6)  # climbs and never dips


def test_agent_walks_up_and_down_the_stairs_with_its_height_following_the_floor():
    scene, top, run = staircase()
    sim = EmbeddedSimulator(scene)
    bottom, landing = np.array([-2.0, 0.0, 0.0]), np.array([run + 2.0, top, 0.0])
    steps = collisions = 0
    for start, goal in ((bottom, landing), (landing, bottom)):
        sim.reset(start, 0.0 if goal is landing else math.pi, snap=True)
        follower = ShortestPathFollower(sim.pathfinder, goal, sim.agent_config)
        while not sim.done:
            action = follower.next_action(sim.get_state())
            sim.step(action)
            if action == Action.STOP:
                break
        assert sim.pathfinder.geodesic_distance(sim.get_state().position, goal) < 0.25
        assert sim.get_state().position[1] == pytest.approx(goal[1], abs=0.05)
        heights = np.array([p[1] for p in sim.path])
        assert np.abs(np.diff(heights)).max() < 0.2  # no jump bigger than a step's climb
        steps += sim.steps_taken
        collisions += sim.collisions
    assert collisions <= 0.01 * steps


def test_a_table_top_is_not_reachable_from_the_floor():
    table = ("table", (0.0, 0.0, -0.8, 1.6, 0.75, 0.8))
    scene = build_scene([(-3, -3, 3, 3)], [(-3, -3), (3, -3), (3, 3), (-3, 3)], height=4.0, extra=[table])
    pf = LayeredPathFinder(scene)
    on_table, on_floor = np.array([0.8, 0.75, 0.0]), np.array([-2.0, 0.0, 0.0])
    assert pf.is_navigable(on_table) and pf.is_navigable(on_floor)
    assert pf.island_of(on_table) != pf.island_of(on_floor)
    assert pf.geodesic_distance(on_floor, on_table) == math.inf
    assert not pf.is_navigable([0.8, 0.0, 0.0])  # under the table: its top is in the body band


@pytest.mark.parametrize(("height", "climbable"), [(0.15, True), (0.3, False)])
def test_a_ledge_is_climbed_only_within_the_agents_climb(height, climbable):
    platform = ("floor", (0.0, 0.0, -3.0, 3.0, height, 3.0))
    scene = build_scene([(-3, -3, 3, 3)], [(-3, -3), (3, -3), (3, 3), (-3, 3)], height=3.0, extra=[platform])
    pf = LayeredPathFinder(scene)
    low, high = np.array([-2.0, 0.0, 0.0]), np.array([2.0, height, 0.0])
    distance = pf.geodesic_distance(low, high)
    assert math.isfinite(distance) is climbable
    if climbable:
        assert distance == pytest.approx(4.0, rel=0.02)
        assert AgentConfig().max_climb >= height


def two_floor_scene():
    """A floor at y = 0 and, over its east half, a 0.2 m mezzanine slab standing at 2.5 m."""
    slab = ("floor", (0.0, 2.3, -3.0, 3.0, 2.5, 3.0))
    return build_scene([(-3, -3, 3, 3)], [(-3, -3), (3, -3), (3, 3), (-3, 3)], height=5.0, extra=[slab])


def test_a_point_between_two_floors_snaps_to_the_nearer_one():
    pf = LayeredPathFinder(two_floor_scene())
    assert pf.snap_point([1.5, 0.9, 0.0])[1] == pytest.approx(0.0, abs=0.01)
    assert pf.snap_point([1.5, 1.9, 0.0])[1] == pytest.approx(2.5, abs=0.01)
    assert pf.is_navigable([1.5, 0.1, 0.0]) and pf.is_navigable([1.5, 2.6, 0.0])
    assert not pf.is_navigable([1.5, 1.3, 0.0])  # 0.8 m from both
    assert pf.island_of([1.5, 0.0, 0.0]) != pf.island_of([1.5, 2.5, 0.0])


def test_a_single_storey_scene_gets_the_same_navigable_space_both_ways(l_corridor):
    flat, layered = PathFinder(l_corridor), LayeredPathFinder(l_corridor)
    assert flat.frame == layered.frame
    np.testing.assert_array_equal(flat.navigable, layered.navigable)
    a, b = np.array([1.0, 0.0, 1.0]), np.array([9.0, 0.0, 9.0])
    assert layered.geodesic_distance(a, b) == pytest.approx(flat.geodesic_distance(a, b), rel=0.01)


def test_the_layered_space_is_built_only_where_the_metadata_says(l_corridor):
    assert isinstance(build_pathfinder(l_corridor, AgentConfig()), PathFinder)
    scene, _, _ = staircase()
    assert isinstance(build_pathfinder(scene, AgentConfig()), LayeredPathFinder)


def _export(scene, path):
    trimesh.Trimesh(scene.vertices, scene.faces, process=False).export(path)
    return path


def test_a_scan_with_an_upper_floor_is_layered_and_its_space_is_cached(tmp_path, caplog):
    mesh = _export(two_floor_scene(), tmp_path / "scan.glb")
    scene = load_mesh(mesh)
    assert scene.metadata["navigable_space"] == "layered"
    agent = AgentConfig()
    first = build_pathfinder(scene, agent)
    cached = cache_path(scene, mesh, agent, first.grid)
    assert cached.is_file()
    with caplog.at_level(logging.INFO, logger="trajwp.sim.navigable_space"):
        second = build_pathfinder(load_mesh(mesh), agent)
    assert "read from" in caplog.text
    np.testing.assert_array_equal(first.layers.navigable, second.layers.navigable)
    # Other agent settings, or another mesh, key another cache file.
    wider = AgentConfig(radius=0.2)
    assert cache_path(scene, mesh, wider, first.grid) != cached
    build_pathfinder(scene, wider)
    assert cache_path(scene, mesh, wider, first.grid).is_file()
    moved = load_mesh(_export(build_scene([(-3, -3, 3, 3)], [(-3, -3), (3, -3), (3, 3), (-3, 3)]), mesh))
    assert cache_path(moved, mesh, agent, first.grid) != cached
    # A damaged cache is rebuilt, not trusted.
    cached.write_bytes(b"not an npz")
    rebuilt = build_pathfinder(load_mesh(_export(two_floor_scene(), mesh)), agent)
    np.testing.assert_array_equal(rebuilt.layers.navigable, first.layers.navigable)


def test_a_single_floor_scan_stays_single_storey(tmp_path, l_corridor):
    scene = load_mesh(_export(l_corridor, tmp_path / "flat.glb"))
    assert "navigable_space" not in scene.metadata


def test_a_mesh_with_no_walkable_surface_is_refused():
    walls_only = build_scene([], [(-3, -3), (3, -3), (3, 3), (-3, 3)], height=3.0)
    with pytest.raises(SceneError, match=r"no navigable space.*up axis"):  # only the walls' 0.1 m tops
        LayeredPathFinder(walls_only)


def test_a_scan_on_its_side_is_refused_with_the_up_axis_named():
    scene = build_scene([(-3, -3, 3, 3)], [(-3, -3), (3, -3), (3, 3), (-3, 3)], height=4.0)
    scene = Scene(  # its floor and ceiling only
        scene.vertices,
        scene.faces[:4],
        scene.face_object[:4],
        scene.face_colors[:4],
        scene.face_texture[:4],
        scene.objects,
    )
    scene.vertices = scene.vertices[:, [1, 0, 2]].copy()  # read with the wrong up axis: both stand on edge
    with pytest.raises(SceneError, match=r"no walkable surface.*up axis"):
        LayeredPathFinder(scene)


def test_a_start_on_no_surface_is_refused():
    pf = LayeredPathFinder(two_floor_scene())
    with pytest.raises(NavigationError, match="not on the navigable space"):
        pf.geodesic_distance([1.5, 1.3, 0.0], [-2.0, 0.0, 0.0])
    with pytest.raises(NavigationError, match="off the navigable space"):
        pf.filter_step(np.array([9.0, 0.0, 9.0]), np.array([9.5, 0.0, 9.0]))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["straight", "landing"])
def test_the_oracle_reaches_every_goal_on_the_other_floor_of_a_two_storey_home(kind):
    scene = generate_two_storey(1, kind=kind)
    upper = scene.metadata["storey_heights"][1]
    sim = EmbeddedSimulator(scene)
    pf = sim.pathfinder
    rng = np.random.default_rng(0)
    steps = collisions = successes = 0
    for _ in range(4):
        a = pf.random_navigable_point(rng)
        b = pf.random_navigable_point(rng)
        while (a[1] > upper / 2) == (b[1] > upper / 2):
            b = pf.random_navigable_point(rng)
        sim.reset(a, float(rng.uniform(-math.pi, math.pi)))
        follower = ShortestPathFollower(pf, b, sim.agent_config)
        while not sim.done:
            action = follower.next_action(sim.get_state())
            sim.step(action)
            if action == Action.STOP:
                break
        successes += pf.geodesic_distance(sim.get_state().position, b) < 3.0
        steps += sim.steps_taken
        collisions += sim.collisions
    assert successes == 4
    assert collisions <= 0.03 * steps


@pytest.fixture(scope="module")
def two_storey_dataset(tmp_path_factory):
    """A benchmark of two-storey homes only: 1 train scene, 1 val_unseen scene."""
    from trajwp.data.dataset import DatasetConfig, generate_dataset

    out = tmp_path_factory.mktemp("two_storey")
    config = DatasetConfig(
        train_scenes=1,
        val_unseen_scenes=1,
        episodes_per_scene=24,
        val_seen_per_scene=2,
        two_storey_share=1.0,
        seed=3,  # 4 of its val_unseen episodes change floor
    )
    generate_dataset(out, config, workers=2)
    return out


def _episodes(folder, split):
    from trajwp.sim.episodes import read_split

    return read_split(folder / split / f"{split}.json.gz").episodes


@pytest.mark.slow
def test_two_storey_episodes_change_floor_and_the_oracle_scores_them(two_storey_dataset, tmp_path):
    from trajwp.eval.harness import EvalConfig, evaluate

    episodes = _episodes(two_storey_dataset, "val_unseen")
    crossing = [e for e in episodes if abs(e.start_position[1] - e.goal_position[1]) > 1.0]
    assert len(crossing) >= 3, "a two-storey home gives episodes between its floors"
    metrics = evaluate(two_storey_dataset, "val_unseen", tmp_path / "run", EvalConfig(agent="oracle"), workers=1)
    assert metrics["sr"] == pytest.approx(1.0)
    assert metrics["cr"] <= 0.02


@pytest.mark.slow
def test_dataset_check_agrees_with_its_own_files_and_flags_a_wrong_geodesic(two_storey_dataset, tmp_path):
    import gzip
    import json
    import shutil

    from trajwp.eval.dataset_check import check_episodes

    result = check_episodes(two_storey_dataset, "val_unseen")
    assert result["episodes"] == len(_episodes(two_storey_dataset, "val_unseen"))
    assert result["within"] == 1.0 and result["off_navigable"] == 0
    copy = tmp_path / "copy"
    shutil.copytree(two_storey_dataset, copy)
    split_file = copy / "val_unseen" / "val_unseen.json.gz"
    data = json.loads(gzip.decompress(split_file.read_bytes()))
    data["episodes"][0]["info"]["geodesic_distance"] *= 1.1
    start = data["episodes"][1]["start_position"]
    start[1] += 1.3  # between two floors, or in the air: on no surface
    split_file.write_bytes(gzip.compress(json.dumps(data).encode()))
    result = check_episodes(copy, "val_unseen")
    assert result["off_navigable"] == 1
    off = next(r for r in result["rows"] if r["episode_id"] == data["episodes"][1]["episode_id"])
    assert "not on the navigable space" in off["problem"]
    worst = [r["episode_id"] for r in result["worst"][:2]]
    assert worst == [data["episodes"][1]["episode_id"], data["episodes"][0]["episode_id"]]  # off first
    assert result["worst"][1]["relative_error"] == pytest.approx(0.1 / 1.1, rel=0.01)  # |e - 1.1 e| / 1.1 e
    assert result["within"] == pytest.approx(1 - 2 / result["episodes"])


def test_missing_matterport_scenes_are_named_with_how_to_get_them(tmp_path, capsys):
    import gzip
    import json

    from trajwp.cli.main import main

    episode = {
        "episode_id": 1,
        "trajectory_id": 1,
        "scene_id": "mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb",
        "start_position": [0.0, 0.0, 0.0],
        "start_rotation": [0.0, 0.0, 0.0, 1.0],
        "instruction": {"instruction_text": "walk ahead", "instruction_tokens": [2]},
        "goals": [{"position": [1.0, 0.0, 0.0], "radius": 3.0}],
        "reference_path": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
        "info": {"geodesic_distance": 1.0},
    }
    (tmp_path / "val_unseen").mkdir()
    (tmp_path / "val_unseen" / "val_unseen.json.gz").write_bytes(
        gzip.compress(json.dumps({"episodes": [episode]}).encode())
    )
    assert main(["dataset", "check", "--data", str(tmp_path), "--scenes", str(tmp_path / "scans")]) == 2
    error = capsys.readouterr().err
    assert "1 of 1 scenes are missing" in error and "zsNo4HB9uLZ.glb" in error and "download_mp.py" in error


def test_the_cluttered_benchmark_has_two_storey_homes_and_the_clean_one_none():
    from trajwp.data.dataset import DatasetConfig, is_two_storey

    cluttered = [is_two_storey(DatasetConfig(), i) for i in range(70)]
    assert 0.45 <= np.mean(cluttered) <= 0.75  # MP3D: 63 of 90 scans span floors
    assert not any(is_two_storey(DatasetConfig(style="clean"), i) for i in range(70))
    pinned = DatasetConfig(two_storey_share=0.0)
    assert not any(is_two_storey(pinned, i) for i in range(70))


@pytest.mark.slow
def test_dataset_stats_count_the_episodes_that_change_floor(two_storey_dataset):
    from trajwp.data.benchmark_stats import dataset_statistics

    rows = {r["statistic"]: r for r in dataset_statistics(two_storey_dataset, "val_unseen")["episodes_vs_r2rce"]}
    row = rows["episodes changing floor (|dy| > 1 m)"]
    episodes = _episodes(two_storey_dataset, "val_unseen")
    crossing = [e for e in episodes if abs(e.start_position[1] - e.goal_position[1]) > 1]
    assert row["ours"] == pytest.approx(len(crossing) / len(episodes))
    assert row["ours"] > 0


def test_instructions_of_a_path_between_floors_say_the_stairs_and_name_rooms_of_its_storey(two_storey_dataset):
    from trajwp.sim.scene_io import load_scene

    episodes = _episodes(two_storey_dataset, "val_unseen")
    up = [e for e in episodes if e.goal_position[1] - e.start_position[1] > 1.0]
    down = [e for e in episodes if e.start_position[1] - e.goal_position[1] > 1.0]
    from trajwp.data.instructions.phrases import _DOWN_STAIRS, _UP_STAIRS

    def says(episode, phrases):
        return any(p in episode.instruction_text.lower() for p in phrases)

    assert all(says(e, _UP_STAIRS) for e in up) and all(says(e, _DOWN_STAIRS) for e in down)
    level = [e for e in episodes if np.ptp(np.asarray(e.reference_path)[:, 1]) < 0.5]  # never on the stairs
    assert level and not any(says(e, _UP_STAIRS + _DOWN_STAIRS) for e in level)
    scene = load_scene(two_storey_dataset / episodes[0].scene_id)
    upper = scene.metadata["storey_heights"][1]
    for e in up:  # the goal's room is the upper storey's
        room = scene.room_at(e.goal_position[0], e.goal_position[2], e.goal_position[1])
        assert room is not None and (room.floor == pytest.approx(upper) or room.type == "hallway")


def test_the_command_line_generates_a_house_and_walks_up_its_stairs(tmp_path, capsys):
    import json

    from trajwp.cli.main import main

    assert (
        main(["scene", "generate", "--seed", "4", "--stairs", "straight", "--out", str(tmp_path / "h"), "--json"]) == 0
    )
    assert json.loads(capsys.readouterr().out)["storeys"] == 2
    scene = load_scene_folder(tmp_path / "h")
    upper = scene.metadata["storey_heights"][1]
    pf = LayeredPathFinder(scene)
    rng = np.random.default_rng(0)
    points = [pf.random_navigable_point(rng) for _ in range(200)]
    below = next(p for p in points if p[1] < 0.5)
    above = next(p for p in points if p[1] > upper - 0.5)
    args = ["scene", "geodesic", str(tmp_path / "h"), "--from", *map(str, below), "--to", *map(str, above), "--json"]
    assert main(args) == 0
    geodesic = json.loads(capsys.readouterr().out)["geodesic_distance"]
    assert math.isfinite(geodesic) and geodesic >= np.linalg.norm(above - below)
    between = [str(below[0]), str(upper / 2), str(below[2])]
    assert main(["scene", "geodesic", str(tmp_path / "h"), "--from", *between, "--to", *map(str, above)]) == 2
    assert "off the navigable space" in capsys.readouterr().err


def load_scene_folder(folder):
    from trajwp.sim.scene_io import load_scene

    return load_scene(folder)


@pytest.mark.slow
def test_r2rce_files_on_a_z_up_scan_run_end_to_end_without_habitat(two_storey_dataset, tmp_path):
    """The R2R-CE route: episodes in Habitat's y-up frame on an MP3D-like .glb that holds z-up geometry."""
    import gzip
    import json
    import shutil

    from trajwp.eval.dataset_check import check_episodes
    from trajwp.eval.harness import EvalConfig, evaluate
    from trajwp.sim.scene_io import load_scene

    episodes = _episodes(two_storey_dataset, "val_unseen")
    scene = load_scene(two_storey_dataset / episodes[0].scene_id)
    world = scene.vertices.astype(np.float64)
    file_frame = np.stack([world[:, 0], -world[:, 2], world[:, 1]], axis=1)  # Habitat turns (x, y, z) -> (x, z, -y)
    scan = tmp_path / "scans" / "mp3d" / "house" / "house.glb"
    scan.parent.mkdir(parents=True)
    trimesh.Trimesh(file_frame, scene.faces, process=False).export(scan)
    data = tmp_path / "R2R_VLNCE_v1-3_preprocessed"
    shutil.copytree(two_storey_dataset / "val_unseen", data / "val_unseen")
    split_file = data / "val_unseen" / "val_unseen.json.gz"
    split = json.loads(gzip.decompress(split_file.read_bytes()))
    for episode in split["episodes"]:
        episode["scene_id"] = "mp3d/house/house.glb"
    split_file.write_bytes(gzip.compress(json.dumps(split).encode()))

    result = check_episodes(data, "val_unseen", scenes_dir=tmp_path / "scans")
    assert result["within"] >= 0.95 and result["off_navigable"] == 0
    assert next(iter((tmp_path / "scans" / "mp3d" / "house").glob("house.glb.navspace-*.npz")))  # cached beside it
    run = evaluate(data, "val_unseen", tmp_path / "run", EvalConfig(agent="oracle"), scenes_dir=tmp_path / "scans")
    assert run["sr"] == pytest.approx(1.0)


def test_a_house_is_drawn_storey_by_storey(tmp_path, capsys):
    from trajwp.cli.main import main
    from trajwp.sim.scene_io import save_scene

    scene = generate_two_storey(2, kind="landing")
    save_scene(scene, tmp_path / "h")
    pf = LayeredPathFinder(scene)
    floors = pf.storey_floors()
    assert floors == pytest.approx([0.0, scene.metadata["storey_heights"][1]], abs=0.1)
    ground, upper = pf.on_storey(pf.storey_band(0)), pf.on_storey(pf.storey_band(1))
    both = ground.navigable | upper.navigable
    np.testing.assert_array_equal(both, pf.navigable)  # the stairs' cells are in one band or the other
    assert ground.navigable.sum() > 0.3 * pf.navigable.sum() and upper.navigable.sum() > 0.3 * pf.navigable.sum()
    for storey in (0, 1):
        out = tmp_path / f"storey{storey}.png"
        assert main(["scene", "topdown", str(tmp_path / "h"), "--storey", str(storey), "--out", str(out)]) == 0
        assert out.stat().st_size > 10_000
    assert main(["scene", "topdown", str(tmp_path / "h"), "--storey", "2", "--out", str(tmp_path / "x.png")]) == 2
    assert "storey 2 does not exist" in capsys.readouterr().err
