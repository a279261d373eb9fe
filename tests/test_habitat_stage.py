"""What trajwp hands habitat-sim, checked without it: the y-up stage config (in trajwp's cache folder),
the collision rule, and the Habitat backend itself over a stand-in ``habitat_sim`` module (islands, a
``.navmesh`` baked for another body, an episode whose start is off the navmesh).

The stand-in is ``tests/fake_habitat_sim.py`` (what of habitat-sim's behaviour it reproduces is told
there); the ``fake_habitat`` fixture of ``tests/conftest.py`` imports the backend over it.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from fake_habitat_sim import FakeNavMeshSettings, FakePathFinder
from trajwp.sim.habitat_stage import cache_dir, ensure_y_up_stage, habitat_collided, stage_config_path
from trajwp.sim.scene_io import scene_up_axis


def _folder_state(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


# --- the collision rule and the stage config ---------------------------------------------------------


def test_the_collision_rule_is_habitat_sims():
    start, requested = np.zeros(3), np.array([0.25, 0.0, 0.0])
    assert not habitat_collided(start, requested, requested)  # the full step
    assert habitat_collided(start, requested, start)  # blocked
    assert habitat_collided(start, requested, np.array([0.2, 0.0, 0.05]))  # slid: shorter
    assert not habitat_collided(start, requested, np.array([0.25, 0.1, 0.0]))  # up a step: longer, no collision


def test_the_cache_folder_follows_trajwp_cache_dir_then_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("TRAJWP_CACHE_DIR", str(tmp_path / "own"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "own"
    monkeypatch.setenv("TRAJWP_CACHE_DIR", "")
    assert cache_dir() == tmp_path / "xdg" / "trajwp"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # the XDG rules: only an absolute path counts
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "trajwp"


def test_a_stage_config_goes_to_the_cache_folder_never_beside_the_scene(tmp_path, monkeypatch, apartments):
    from trajwp.sim.scene_io import HABITAT_STAGE_CONFIG, save_scene

    monkeypatch.setenv("TRAJWP_CACHE_DIR", str(tmp_path / "cache"))
    folder = save_scene(apartments[0], tmp_path / "scene")
    glb = folder / "scene.glb"
    assert scene_up_axis(glb) == "y"
    scans = tmp_path / "scans"
    scans.mkdir()
    scan = scans / "17DRP5sb8fy.glb"
    scan.write_bytes(glb.read_bytes())
    (scans / "17DRP5sb8fy.navmesh").write_bytes(b"navmesh")
    assert scene_up_axis(scan) == "z"  # no trajwp sidecar: an MP3D scan, habitat-sim's own frame
    before = {f: _folder_state(f) for f in (folder, scans)}
    for path in (glb, scan):
        config = ensure_y_up_stage(path)
        assert config == stage_config_path(path) and config.is_relative_to(tmp_path / "cache")
        data = json.loads(config.read_text())
        assert data["render_asset"] == str(path.absolute())  # habitat-sim joins a relative one to the config's folder
        assert data["up"] == [0, 1, 0] and data["front"] == [0, 0, -1]
        assert {k: data[k] for k in HABITAT_STAGE_CONFIG if k != "render_asset"} == {
            k: v for k, v in HABITAT_STAGE_CONFIG.items() if k != "render_asset"
        }
        assert data.get("nav_asset") == (str(scans / "17DRP5sb8fy.navmesh") if path == scan else None)
        mtime = config.stat().st_mtime_ns
        assert ensure_y_up_stage(path) == config and config.stat().st_mtime_ns == mtime  # already right: kept
    assert stage_config_path(glb) != stage_config_path(scan)
    assert {f: _folder_state(f) for f in (folder, scans)} == before  # nothing written beside either


def test_an_unwritable_cache_folder_is_a_scene_error(tmp_path, monkeypatch):
    from trajwp.errors import SceneError

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("TRAJWP_CACHE_DIR", str(blocker))
    scan = tmp_path / "scan.glb"
    scan.write_bytes(b"glb")
    with pytest.raises(SceneError, match="TRAJWP_CACHE_DIR"):
        ensure_y_up_stage(scan)


# --- the backend over the stand-in ------------------------------------------------------------------


def _scan(tmp_path: Path, apartments, navmesh: bool = False) -> Path:
    from trajwp.sim.scene_io import save_scene

    folder = save_scene(apartments[0], tmp_path / "trajwp_scene")
    scans = tmp_path / "scans"
    scans.mkdir(exist_ok=True)
    scan = scans / "scan.glb"
    scan.write_bytes((folder / "scene.glb").read_bytes())
    if navmesh:
        scan.with_suffix(".navmesh").write_bytes(b"baked")
    return scan


def test_loading_a_scan_y_up_writes_nothing_beside_it(fake_habitat, tmp_path, apartments):
    stub, habitat = fake_habitat
    scan = _scan(tmp_path, apartments, navmesh=True)
    before = _folder_state(scan.parent)
    habitat.HabitatSimulator(scan, up="y")
    assert _folder_state(scan.parent) == before
    scene_id = Path(stub.instances[-1].config.sim_cfg.scene_id)
    assert scene_id.is_relative_to(tmp_path / "cache") and scene_id.name == "scan.stage_config.json"
    assert stub.instances[-1].pathfinder.is_loaded and not stub.instances[-1].recomputed  # found via nav_asset
    habitat.HabitatSimulator(scan)  # z up: habitat-sim's own frame, the bare scan
    assert stub.instances[-1].config.sim_cfg.scene_id == str(scan)
    assert _folder_state(scan.parent) == before


def test_a_stale_stage_config_beside_a_z_up_scan_is_named(fake_habitat, tmp_path, apartments, caplog):
    _, habitat = fake_habitat
    scan = _scan(tmp_path, apartments)
    scan.with_name("scan.stage_config.json").write_text(json.dumps({"render_asset": "scan.glb", "up": [0, 1, 0]}))
    with caplog.at_level(logging.WARNING, logger="trajwp.sim.habitat"):
        habitat.HabitatSimulator(scan)
    assert "scan.stage_config.json" in caplog.text


@pytest.mark.parametrize(
    ("baked", "agent", "recomputed"),
    [
        ({}, {}, False),  # VLN-CE's body is habitat-sim's default: MP3D's navmeshes are used as they are
        ({"agent_radius": 0.18}, {}, True),
        ({"agent_height": 0.88}, {}, True),
        ({"agent_max_climb": 0.4}, {}, True),
        ({}, {"radius": 0.25}, True),
        ({"agent_radius": 0.25, "cell_size": 0.03}, {"radius": 0.25}, False),
    ],
)
def test_a_navmesh_baked_for_another_body_is_recomputed_for_the_agent(
    fake_habitat, tmp_path, apartments, caplog, baked, agent, recomputed
):
    from trajwp.sim.config import AgentConfig

    stub, habitat = fake_habitat
    settings = FakeNavMeshSettings()
    settings.__dict__.update(baked)
    stub.world["baked"] = settings
    scan = _scan(tmp_path, apartments, navmesh=True)
    config = AgentConfig(**agent)
    with caplog.at_level(logging.WARNING, logger="trajwp.sim.habitat"):
        habitat.HabitatSimulator(scan, agent=config)
    sim = stub.instances[-1]
    assert len(sim.recomputed) == int(recomputed)
    assert ("recomputing the navmesh" in caplog.text) == recomputed
    final = sim.pathfinder.nav_mesh_settings
    assert (final.agent_radius, final.agent_height, final.agent_max_climb) == pytest.approx(
        (config.radius, config.height, config.max_climb)
    )
    if recomputed:  # the baked voxel size is kept: only the body changes
        assert sim.recomputed[0].cell_size == pytest.approx(settings.cell_size)
        for field in ("agent_radius", "agent_height", "agent_max_climb"):
            if field in baked:
                assert field in caplog.text


@pytest.mark.parametrize(("max_climb", "says"), [(0.2, None), (0.1, "no step at all"), (0.3, "at most 0.2 m")])
def test_a_max_climb_the_cell_height_truncates_is_named(fake_habitat, tmp_path, apartments, caplog, max_climb, says):
    from trajwp.sim.config import AgentConfig

    _, habitat = fake_habitat
    scan = _scan(tmp_path, apartments)  # no .navmesh: built for the agent, cell height 0.2 m
    with caplog.at_level(logging.WARNING, logger="trajwp.sim.habitat"):
        habitat.HabitatSimulator(scan, agent=AgentConfig(max_climb=max_climb))
    if says is None:
        assert "max_climb" not in caplog.text
    else:
        assert f"max_climb {max_climb:g} m" in caplog.text and "cell height 0.2 m" in caplog.text
        assert says in caplog.text


# --- islands: the same meaning in both backends -------------------------------------------------------


def test_islands_are_numbered_by_size_largest_first_in_both_backends(fake_habitat):
    """Island 1 (and None) is the largest on both; habitat-sim's own order (here the small island first)
    and its -1 (the whole navmesh) never leak through; a bad number is a NavigationError, not an abort."""
    from conftest import build_scene
    from trajwp.errors import NavigationError
    from trajwp.sim.pathfinder import PathFinder

    _, habitat = fake_habitat
    rng = np.random.default_rng(0)
    # Embedded: a low wall across an 8 x 4 m room at z = 1 leaves a 1 m strip, first in raster order.
    polygon = [(0.0, 0.0), (8.0, 0.0), (8.0, 4.0), (0.0, 4.0)]
    scene = build_scene([(0.0, 0.0, 8.0, 4.0)], polygon, extra=[("low wall", (0.0, 0.0, 1.0, 8.0, 0.8, 1.1))])
    embedded = PathFinder(scene)
    assert len(embedded.island_sizes) == 2
    assert (embedded.island_of([4.0, 0.0, 0.5]), embedded.island_of([4.0, 0.0, 3.0])) == (2, 1)
    # Habitat: habitat-sim's island 0 is the small strip, 1 the large part, 2 a tiny one.
    fake = FakePathFinder()
    fake.load([(0.0, 0.0, 8.0, 0.9), (0.0, 1.2, 8.0, 4.0), (9.0, 0.0, 9.5, 0.5)], FakeNavMeshSettings())
    hpf = habitat.HabitatPathFinder(fake, 0.0)
    for island, large in ((None, True), (1, True), (2, False)):
        for _ in range(20):
            e_point = embedded.random_navigable_point(rng, island=island)
            h_point = hpf.random_navigable_point(rng, island=island)
            assert (e_point[2] > 1.0) == large and (h_point[2] > 1.0) == large and h_point[0] < 8.0
    for pf, count in ((embedded, 2), (hpf, 3)):
        for bad in (0, -1, count + 1, 99):
            with pytest.raises(NavigationError, match=f"no island {bad}"):
                pf.random_navigable_point(rng, island=bad)
    assert -1 not in fake.asked and all(0 <= i < 3 for i in fake.asked)  # never the whole navmesh, never an abort
    # The numbering as such, and the island queries that follow it.
    assert hpf.island_indices == [1, 0, 2]
    assert (hpf.island_of([4.0, 0.0, 0.5]), hpf.island_of([4.0, 0.0, 3.0]), hpf.island_of([9.2, 0.0, 0.2])) == (2, 1, 3)
    assert embedded.largest_island == hpf.largest_island == 1
    assert embedded.island_area(1) > embedded.island_area(2) and hpf.island_area(1) > hpf.island_area(2)


def test_an_island_with_no_area_is_a_navigation_error(fake_habitat):
    from trajwp.errors import NavigationError

    _, habitat = fake_habitat

    class NoArea(FakePathFinder):
        def get_random_navigable_point(self, max_tries=10, island_index=-1):
            self._check(island_index)
            raise RuntimeError("NavMesh has no navigable area, this indicates an issue with the NavMesh")

    fake = NoArea()
    fake.load([(0.0, 0.0, 1.0, 1.0)], FakeNavMeshSettings())
    with pytest.raises(NavigationError, match="no navigable area"):
        habitat.HabitatPathFinder(fake, 0.0).random_navigable_point(np.random.default_rng(0))


# --- an episode whose start is off the navmesh --------------------------------------------------------


def _episode(episode_id: int, start, goal):
    from trajwp.sim.episodes import Episode, Goal

    return Episode(
        episode_id=episode_id,
        trajectory_id=episode_id,
        scene_id="scans/scan.glb",
        start_position=tuple(start),
        start_rotation=(0.0, 0.0, 0.0, 1.0),
        instruction_text="walk ahead",
        goals=(Goal(tuple(goal)),),
        reference_path=(tuple(start), tuple(goal)),
        geodesic_distance=1.0,
    )


def test_an_episode_off_the_habitat_navmesh_is_that_episodes_error(fake_habitat, tmp_path, apartments):
    """The harness runs it as its own error (skipped, named) and the backend's reset refuses an
    off-navmesh start with the NavigationError the embedded backend raises."""
    from trajwp.errors import NavigationError
    from trajwp.nav import episode_runner
    from trajwp.nav.policies import make_policy
    from trajwp.sim.episodes import EpisodeError

    _, habitat = fake_habitat
    sim = habitat.HabitatSimulator(_scan(tmp_path, apartments))
    with pytest.raises(NavigationError, match="off the navigable space"):
        sim.reset([5.0, 0.0, 5.0], 0.0)
    with pytest.raises(NavigationError):
        sim.reset([math.nan, 0.0, 0.0], 0.0)
    off = _episode(7, (5.0, 0.0, 5.0), (0.5, 0.0, 0.5))
    with pytest.raises(EpisodeError, match=r"episode 7: start_position .* off the navigable space"):
        episode_runner.run_episode(sim, make_policy("oracle", seed=0), off, None)

    class Refusing:  # a backend whose reset refuses what its is_navigable let through
        pathfinder = sim.pathfinder

        def reset(self, position, heading, snap=False):
            raise NavigationError(f"position {list(position)} is off the navigable space")

    inside = _episode(8, (0.2, 0.0, 0.2), (0.5, 0.0, 0.5))
    with pytest.raises(EpisodeError, match="episode 8: position"):  # named as that episode's
        episode_runner.run_episode(Refusing(), make_policy("oracle", seed=0), inside, None)
    # Both are the error an evaluation skips (the next test), not one that ends the run.
    for episode, backend in ((off, sim), (inside, Refusing())):
        with pytest.raises(episode_runner.UnrunnableEpisode):
            episode_runner.run_episode(backend, make_policy("oracle", seed=0), episode, None)


def test_an_evaluation_skips_an_unrunnable_episode_and_goes_on(small_dataset, tmp_path, caplog):
    import gzip

    from trajwp.eval.harness import EvalConfig, evaluate
    from trajwp.sim.episodes import EpisodeError

    out, _ = small_dataset
    data = tmp_path / "data"
    (data / "val_unseen").mkdir(parents=True)
    with gzip.open(out / "val_unseen" / "val_unseen.json.gz", "rt") as handle:
        split = json.load(handle)
    bad = split["episodes"][1]
    bad["start_position"] = [50.0, 0.0, 50.0]
    with gzip.open(data / "val_unseen" / "val_unseen.json.gz", "wt") as handle:
        json.dump(split, handle)
    (data / "scenes").symlink_to(out / "scenes")
    config = EvalConfig(agent="oracle", resolution=8)
    with caplog.at_level(logging.WARNING, logger="trajwp.eval.harness"):
        summary = evaluate(data, "val_unseen", tmp_path / "run", config, episodes=3)
    assert summary["episodes"] == 2
    assert f"episode {bad['episode_id']}: start_position" in caplog.text
    recorded = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert list(recorded["skipped"]) == [str(bad["episode_id"])]
    rows = [json.loads(line) for line in (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()]
    assert sorted(r["episode_id"] for r in rows) == sorted(e["episode_id"] for e in split["episodes"][:3] if e != bad)
    # A run of nothing but unrunnable episodes is still an error, naming the episode.
    split["episodes"] = [bad]
    with gzip.open(data / "val_unseen" / "val_unseen.json.gz", "wt") as handle:
        json.dump(split, handle)
    with pytest.raises(EpisodeError, match=rf"episode {bad['episode_id']}: start_position .* none run"):
        evaluate(data, "val_unseen", tmp_path / "run2", config)
