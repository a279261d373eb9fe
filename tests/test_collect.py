"""``trajwp collect``: shards, the Dataset over them, resume, checksums, Ray, bad input."""

from __future__ import annotations

import gzip
import json
import logging
import shutil
from dataclasses import replace

import numpy as np
import pytest

from conftest import SMALL_COLLECT as SMALL
from trajwp.data.clearance_refinement import SegmentOutcome
from trajwp.data.collect import collect
from trajwp.data.shard_dataset import TWPShardDataset, collate_samples
from trajwp.data.shards import ShardError, ShardIndex, ShardReader
from trajwp.data.twp_samples import DEMONSTRATION_SOURCE, GRAPH_SOURCE, CollectConfig
from trajwp.data.waypoint_targets import open_bins
from trajwp.errors import TrajwpError
from trajwp.geometry.polar import egocentric_to_world, polar_bin_of
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.scene_io import load_scene


@pytest.fixture(scope="module")
def dataset_dir(small_dataset):
    return small_dataset[0]


@pytest.fixture(scope="module")
def shards(small_shards):
    return small_shards


def test_index_stats_and_dataset(shards):
    out, stats = shards
    index = ShardIndex.load(out)
    assert len(index.shards) == 2 == stats["shards"]
    dataset = TWPShardDataset(out, horizon=12, tsdf_size=6.4, tsdf_resolution=0.05)
    assert len(dataset) == stats["samples"] == sum(e["samples"] for e in index.shards.values())
    assert stats["demonstration_sources"] == 4
    assert stats["trajectories"] == sum(e["trajectories"] for e in index.shards.values()) > 0
    assert json.loads((out / "stats.json").read_text()) == stats
    item = dataset[0]
    assert item["rgb"].shape == (12, 32, 32, 3) and item["depth"].dtype.is_floating_point
    assert item["tsdf"].shape == (128, 128) and item["heatmap"].shape == (120, 12)
    m = len(item["waypoints"])
    assert item["raw"].shape == (m, 12, 2) and item["adjusted"].shape == (m, 12, 2)
    batch = collate_samples([dataset[i] for i in range(4)])
    assert batch["raw"].shape[0] == 4 and batch["waypoint_mask"].sum() == sum(
        len(dataset[i]["waypoints"]) for i in range(4)
    )


def test_samples_are_consistent_with_the_scene(shards, dataset_dir):
    out, stats = shards
    assert stats["adjusted_points_off_navigable"] == 0
    assert stats["max_length_ratio"] <= 1 + SMALL.refinement.length_slack + 1e-6
    index = ShardIndex.load(out)
    for entry in index.shards.values():
        pathfinder = PathFinder(load_scene(dataset_dir / "scenes" / entry["scene"]))
        reader = ShardReader(out / entry["file"])
        for i in range(len(reader)):
            s = reader.sample(i)
            x, _, z, heading = s["pose"]
            assert int(s["kind"]) in (GRAPH_SOURCE, DEMONSTRATION_SOURCE)
            assert np.all(s["heatmap"][~open_bins(s["free_travel"])] == 0)
            direction, _, _ = polar_bin_of(s["waypoints"])
            np.testing.assert_array_equal(direction, s["direction_bin"])
            for m in range(len(s["waypoints"])):
                if s["outcome"][m] == SegmentOutcome.COLLISION:
                    continue
                filled, steps = int(s["filled"][m]), int(s["steps"][m])
                raw = np.cumsum(s["raw"][m][:filled], axis=0)
                adjusted = np.cumsum(s["adjusted"][m][:filled], axis=0)
                if int(s["kind"]) == GRAPH_SOURCE:  # forward steps of 0.25 m, ending short of the waypoint
                    np.testing.assert_allclose(np.linalg.norm(s["raw"][m][:filled], axis=1), 0.25, atol=1e-5)
                    gap = np.linalg.norm(raw[steps - 1] - s["waypoints"][m])
                    assert gap < 0.25 + 1e-5
                    np.testing.assert_allclose(adjusted[steps - 1], raw[steps - 1], atol=1e-5)
                world = egocentric_to_world(adjusted, np.array([x, z]), heading)
                assert pathfinder.navigable_xz(world).all()
                assert s["clearance_raw"][m] > 0 and s["clearance_adjusted"][m] > 0


def test_collection_is_deterministic_and_resumes(shards, dataset_dir, tmp_path):
    out, _ = shards
    reference = {name: e["sha256"] for name, e in ShardIndex.load(out).shards.items()}
    partial = tmp_path / "partial"

    def stop_after_first(done: int, total: int) -> None:
        if done == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        collect(dataset_dir, "train", partial, SMALL, workers=1, progress=stop_after_first)
    assert len(ShardIndex.load(partial).shards) == 1
    collect(dataset_dir, "train", partial, SMALL, workers=1)
    resumed = ShardIndex.load(partial).shards
    assert {name: e["sha256"] for name, e in resumed.items()} == reference
    assert len(TWPShardDataset(partial)) == len(TWPShardDataset(out))


def test_a_corrupt_shard_is_reported_and_collected_again(shards, tmp_path, dataset_dir, caplog):
    out, _ = shards
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    index = ShardIndex.load(copy)
    name, entry = sorted(index.shards.items())[0]
    with open(copy / entry["file"], "r+b") as handle:
        handle.seek(1000)
        handle.write(b"\x00" * 64)
    with caplog.at_level(logging.WARNING):
        collect(dataset_dir, "train", copy, SMALL, workers=1)
    assert name in caplog.text and "checksum" in caplog.text
    assert ShardIndex.load(copy).shards[name]["sha256"] == entry["sha256"]


def test_ray_collects_the_same_shards(shards, dataset_dir, tmp_path):
    pytest.importorskip("ray")
    out, _ = shards
    stats = collect(dataset_dir, "train", tmp_path / "ray", SMALL, workers=2, use_ray=True)
    assert stats["samples"] == json.loads((out / "stats.json").read_text())["samples"]
    ray_index = ShardIndex.load(tmp_path / "ray").shards
    assert {n: e["sha256"] for n, e in ray_index.items()} == {
        n: e["sha256"] for n, e in ShardIndex.load(out).shards.items()
    }


def test_bad_input_is_named(shards, dataset_dir, tmp_path):
    out, _ = shards
    with pytest.raises(ShardError, match="horizon"):
        collect(dataset_dir, "train", out, replace(SMALL, horizon=8), workers=1)
    with pytest.raises(ShardError, match=r"horizon = 12, expected 8"):
        TWPShardDataset(out, horizon=8)
    with pytest.raises(ShardError, match=r"tsdf\.resolution"):
        TWPShardDataset(out, tsdf_resolution=0.1)
    with pytest.raises(ShardError, match="no shard index"):
        TWPShardDataset(tmp_path)
    with pytest.raises(TrajwpError, match="no such split file"):
        collect(dataset_dir, "test", tmp_path / "x", SMALL)
    empty = tmp_path / "empty"
    shutil.copytree(dataset_dir, empty, ignore=shutil.ignore_patterns("scenes"))
    with gzip.open(empty / "train" / "train.json.gz", "wt") as handle:
        json.dump({"episodes": [], "instruction_vocab": {"word_list": ["<PAD>", "<UNK>"]}}, handle)
    with pytest.raises(TrajwpError, match="has no episodes"):
        collect(empty, "train", tmp_path / "y", SMALL)


@pytest.mark.slow
def test_cli_collect_and_viz_tsdf(dataset_dir, tmp_path, capsys):
    from trajwp.cli.main import main

    out = tmp_path / "cli"
    config = tmp_path / "collect.yaml"
    config.write_text("resolution: 32\nrefinement:\n  iterations: 5\n")
    argv = ["collect", "--data", str(dataset_dir), "--split", "val_unseen", "--out", str(out), "--config", str(config)]
    assert main([*argv, "--workers", "1", "--demo-sources", "1", "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["shards"] == 1 and stats["samples"] == len(TWPShardDataset(out))
    index = ShardIndex.load(out)
    assert index.config["refinement"]["iterations"] == 5 and index.config["resolution"] == 32
    assert index.config["demonstrations"]["sources_per_scene"] == 1
    picture = tmp_path / "tsdf.png"
    assert main(["viz", "tsdf", "--shards", str(out), "--sample", "0", "--out", str(picture)]) == 0
    assert picture.stat().st_size > 10_000
    assert main(["viz", "tsdf", "--shards", str(out), "--sample", "10000", "--out", str(picture)]) == 2
    assert "sample 10000" in capsys.readouterr().err
    assert main(["collect", "--data", str(tmp_path / "nowhere"), "--split", "train", "--out", str(out)]) == 2
    assert "no such split file" in capsys.readouterr().err


def test_config_from_a_partial_mapping():
    cfg = CollectConfig.from_json({"refinement": {"iterations": 30}, "seed": 4})
    assert cfg.refinement.iterations == 30 and cfg.refinement.length_slack == 0.15 and cfg.seed == 4
    assert CollectConfig.from_json(cfg.to_json()) == cfg
    with pytest.raises(TrajwpError, match=r"CollectConfig\.refinement: unknown field 'eta'"):
        CollectConfig.from_json({"refinement": {"eta": 0.1}})
    with pytest.raises(TrajwpError, match=r"RefinementConfig\.initial_step"):
        CollectConfig.from_json({"refinement": {"initial_step": -1}})
