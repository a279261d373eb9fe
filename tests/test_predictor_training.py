"""Training, resuming, evaluating and benchmarking the predictors end to end on small shards."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from tiny_configs import CWP_TINY, QUICK
from trajwp.data.shard_dataset import TWPShardDataset
from trajwp.data.twp_samples import GRAPH_SOURCE
from trajwp.errors import TrajwpError
from trajwp.eval.predictor_eval import evaluate_predictor
from trajwp.eval.predictor_metrics import PredictorMetrics, chamfer_and_hausdorff
from trajwp.geometry.polyline import straight_line_path
from trajwp.models.checkpoint import load_checkpoint
from trajwp.models.predictor_config import EncoderConfig, TWPConfig
from trajwp.train.predictor_training import TrainConfig, train_predictor

ENCODER = EncoderConfig(image_size=16, hidden=32, layers=1, heads=2)
TWP_TINY = TWPConfig(encoder=ENCODER, denoiser_width=32, denoiser_layers=1)


def test_chamfer_and_hausdorff_known_answer_and_symmetry():
    p, g = np.array([[0.0, 1.0]]), np.array([[0.0, 1.0], [0.0, 3.0]])
    d_c, d_h = chamfer_and_hausdorff(p, g)
    assert d_c == pytest.approx(0.5) and d_h == pytest.approx(2.0)
    assert chamfer_and_hausdorff(g, p) == pytest.approx((d_c, d_h))


def test_open_counts_a_path_through_an_obstacle_as_closed():
    navigable = np.ones((128, 128), bool)
    navigable[64 + 10 : 64 + 12, :] = False  # a wall 0.5-0.6 m ahead
    tsdf = np.ones((128, 128), np.float32)
    tsdf[64 + 8 : 64 + 14, :] = 0.1  # close to it
    sample = {"waypoints": np.array([[0.0, 1.0]]), "navigable": navigable, "tsdf": tsdf}
    metrics = PredictorMetrics()
    ahead, right = np.array([0.0, 1.0]), np.array([1.0, 0.0])
    metrics.add(sample, np.array([ahead, right]), [straight_line_path(ahead), straight_line_path(right)])
    s = metrics.summary()
    assert s["open_waypoints"] == pytest.approx(50.0)  # the wall blocks the way ahead, not the one right
    assert s["open_waypoints_free"] == pytest.approx(100.0)  # both end points are free
    assert s["open_points"] == pytest.approx(100.0 * 7 / 8)  # 4 + 4 step points, one in the wall
    assert s["mean_delta"] == 1.0 and s["d_c"] == pytest.approx(0.5 * (np.hypot(1, 1) / 2 + 0.0))


@pytest.fixture(scope="module")
def runs(small_shards, tmp_path_factory):
    shards, _ = small_shards
    root = tmp_path_factory.mktemp("runs")
    twp = train_predictor("twp", shards, root / "twp", TWP_TINY, QUICK, val_shards=shards)
    cwp = train_predictor("cwp", shards, root / "cwp", CWP_TINY, QUICK, val_shards=shards)
    return root, twp, cwp


def test_training_writes_checkpoints_logs_and_a_calibrated_threshold(runs):
    root, twp, cwp = runs
    for name, row in (("twp", twp), ("cwp", cwp)):
        rows = list(csv.DictReader(open(root / name / "log.csv")))
        assert [int(r["epoch"]) for r in rows] == [1, 2]
        assert all(np.isfinite(float(r["train_loss"])) and np.isfinite(float(r["val_loss"])) for r in rows)
        config = json.loads((root / name / "config.json").read_text())
        assert config["model"] == name and config["epoch"] == 2
        assert config["config"]["nms_threshold"] == pytest.approx(row["nms_threshold"])
    _, model = load_checkpoint(root / "twp")
    assert (model.delta_max > model.delta_min).all()


def test_a_killed_run_resumes_and_an_existing_run_is_not_overwritten(small_shards, tmp_path):
    shards, _ = small_shards

    def kill_in_the_second_epoch(step, total, losses):
        if step > total // 2 + 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_predictor("cwp", shards, tmp_path / "run", CWP_TINY, QUICK, progress=kill_in_the_second_epoch)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["epoch"] == 1
    with pytest.raises(TrajwpError, match="--resume"):
        train_predictor("cwp", shards, tmp_path / "run", CWP_TINY, QUICK)
    row = train_predictor("cwp", shards, tmp_path / "run", CWP_TINY, QUICK, resume=True)
    assert row["epoch"] == 2
    assert [int(r["epoch"]) for r in csv.DictReader(open(tmp_path / "run" / "log.csv"))] == [1, 2]


def test_a_run_killed_inside_an_epoch_resumes_at_its_step_with_the_weights_of_an_unbroken_run(small_shards, tmp_path):
    from safetensors.torch import load_file

    shards, _ = small_shards
    config = replace(QUICK, checkpoint_every=3)  # 49 samples: 7 steps an epoch, saved after steps 3 and 6
    unbroken = train_predictor("twp", shards, tmp_path / "unbroken", TWP_TINY, config, val_shards=shards)

    def kill_at_step_5_of_epoch_2(step, total, losses):
        if step == 7 + 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_predictor("twp", shards, tmp_path / "run", TWP_TINY, config, shards, progress=kill_at_step_5_of_epoch_2)
    state = torch.load(tmp_path / "run" / "trainer.pt", weights_only=True)
    assert (state["epoch"], state["step"]) == (1, 3)  # the last checkpoint: step 3 of epoch 2
    assert json.loads((tmp_path / "run" / "config.json").read_text())["step"] == 3
    resumed = train_predictor("twp", shards, tmp_path / "run", TWP_TINY, config, shards, resume=True)
    assert resumed["train_loss"] == unbroken["train_loss"]  # the epoch's running sums carried over
    assert resumed["nms_threshold"] == unbroken["nms_threshold"]
    final, expected = (
        load_file(tmp_path / "run" / "model.safetensors"),
        load_file(tmp_path / "unbroken" / "model.safetensors"),
    )
    assert final.keys() == expected.keys() and all(torch.equal(final[k], expected[k]) for k in final)
    assert [int(r["epoch"]) for r in csv.DictReader(open(tmp_path / "run" / "log.csv"))] == [1, 2]


def test_training_batches_keep_the_earlier_runs_order_and_a_resume_skips_to_its_step(monkeypatch):
    from torch.utils.data import DataLoader

    import trajwp.train.predictor_training as training

    monkeypatch.setattr(training, "collate_samples", torch.tensor)
    samples = list(range(20))
    shuffled = DataLoader(samples, batch_size=4, shuffle=True, generator=torch.Generator().manual_seed(5))
    earlier = [batch.tolist() for batch in shuffled]  # how the shipped checkpoints were trained
    assert [batch.tolist() for batch in training._batches(samples, 4, True, 5)] == earlier
    assert [batch.tolist() for batch in training._batches(samples, 4, True, 5, skip=3)] == earlier[3:]
    assert torch.cat(list(training._batches(samples, 4, False, 5))).tolist() == samples


def test_the_threshold_is_calibrated_on_graph_nodes_spread_over_the_split():
    from trajwp.train.predictor_training import calibration_indices

    class Samples:  # a large preset's scene: 3 graph nodes, then 11 demonstration sources
        kinds = ([GRAPH_SOURCE] * 3 + [GRAPH_SOURCE + 1] * 11) * 10

        def __len__(self):
            return len(self.kinds)

        def indices_of_kind(self, kind):
            return [i for i, k in enumerate(self.kinds) if k == kind]

    picked = calibration_indices(Samples(), 6)
    assert len(picked) == 6 and all(Samples.kinds[i] == GRAPH_SOURCE for i in picked)
    assert picked[0] == 0 and picked[-1] == 9 * 14 + 2  # the first scene's first node to the last's last
    assert calibration_indices(Samples(), 1000) == Samples().indices_of_kind(GRAPH_SOURCE)
    assert calibration_indices(list(range(5)), 3) == [0, 2, 4]  # no kinds: any samples, spread


def test_evaluation_metrics_are_in_range_and_guidance_is_switchable(runs, small_shards):
    root, _, _ = runs
    shards, _ = small_shards
    guided = evaluate_predictor(root / "twp", shards, guidance=True, limit=12)
    unguided = evaluate_predictor(root / "twp", shards, guidance=False, limit=12)
    baseline = evaluate_predictor(root / "cwp", shards, limit=12)
    for result in (guided, unguided, baseline):
        assert result["nodes"] == 12
        for key in ("open_waypoints", "open_points", "near_obstacle", "open_waypoints_free"):
            assert 0.0 <= result[key] <= 100.0
        assert result["mean_abs_delta"] >= result["abs_mean_delta"]
    assert guided["guidance"] and not unguided["guidance"] and not baseline["guidance"]
    assert guided["predicted_waypoints"] == unguided["predicted_waypoints"]  # the same seeds
    split = [evaluate_predictor(root / "cwp", shards, limit=12, subset=s) for s in ("low-obstacles", "rest")]
    assert sum(r["nodes"] for r in split) == 12  # the low-obstacle nodes and the rest partition the split
    assert sum(r["predicted_waypoints"] for r in split) == baseline["predicted_waypoints"]
    dataset = TWPShardDataset(shards)
    nodes = dataset.indices_of_kind(GRAPH_SOURCE)
    first = dataset.scenes[0]
    others = sum(dataset.scenes[dataset.locate(i)[0]] != first for i in nodes)
    assert evaluate_predictor(root / "cwp", shards, exclude_scenes=[first])["nodes"] == others < len(nodes)
    # the models trained on these very shards: every scene scored is named as seen, the excluded one not
    assert baseline["seen_scenes"] == sorted({dataset.scenes[dataset.locate(i)[0]] for i in nodes[:12]})
    trained_on = json.loads((root / "cwp" / "config.json").read_text())["train_scenes"]
    assert trained_on == dataset.scene_digests() and len(set(trained_on.values())) == len(dataset.scenes)
    assert evaluate_predictor(root / "cwp", shards, exclude_scenes=[first])["seen_scenes"] == sorted(
        set(dataset.scenes) - {first}
    )
    with pytest.raises(TrajwpError, match=r"no shard of scene 'apt_9999' to exclude"):
        evaluate_predictor(root / "cwp", shards, exclude_scenes=["apt_9999"])


def benchmark_argv(shards, root) -> list[str]:
    """`benchmark predictor` of the tiny TWP against the tiny depth-only CWP (no --out yet)."""
    return [
        "benchmark",
        "predictor",
        "--shards",
        str(shards),
        "--twp",
        str(root / "twp"),
        "--cwp-depth",
        str(root / "cwp"),
    ]


@pytest.mark.slow
def test_cli_train_eval_benchmark_and_figure(runs, small_shards, tmp_path, capsys):
    from trajwp.cli.main import main

    root, _, _ = runs
    shards, _ = small_shards
    config = tmp_path / "tiny.yaml"
    config.write_text(
        "model:\n  encoder: {image_size: 16, hidden: 32, layers: 1, heads: 2}\n  denoiser_width: 32\n  denoiser_layers: 1\n"
        "train: {epochs: 1, batch_size: 8, val_samples: 0, calibration_samples: 8}\n"
    )
    assert (
        main(
            ["train", "twp", "--shards", str(shards), "--out", str(tmp_path / "cli"), "--config", str(config), "--json"]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["epoch"] == 1
    assert (
        main(["eval", "predictor", "--shards", str(shards), "--ckpt", str(tmp_path / "cli"), "--limit", "4", "--json"])
        == 0
    )
    assert json.loads(capsys.readouterr().out)["nodes"] == 4
    out = tmp_path / "tables"
    argv = benchmark_argv(shards, root)
    assert main([*argv, "--out", str(out), "--limit", "4"]) == 0
    table1 = (out / "table1.md").read_text()
    assert "CWP depth-only" in table1 and "TWP without guidance" in table1 and "95.84" in table1
    assert "Scored on scenes the models trained on" in table1  # the runs trained on these shards
    result = json.loads((out / "predictor_benchmark.json").read_text())
    assert len(result["table2"]) == 3 and len(result["guidance_steps"]) == 7
    split = [result[f"subset {s}"] for s in ("low-obstacles", "rest")]
    assert [[row["name"] for row in rows] for rows in split] == [
        ["CWP depth-only (ETPNav)", "TWP (guidance on the last 3 steps)"]
    ] * 2
    assert sum(rows[0]["metrics"]["nodes"] for rows in split) == 4
    assert "low-obstacles (" in (out / "table1_subsets.md").read_text()
    rows = {row["name"]: row["metrics"] for row in result["guidance_steps"] + result["table1"]}
    in_cells = rows["TWP (guidance on the last 3 steps)"]
    assert rows["last 3 of 10 steps, J_safe in metres"] != in_cells  # the units reach the sampler
    sampling = [row["name"] for row in result["sampling"]]
    assert sampling == [
        f"{s}, {n} steps (last {min(3, n)} guided)" for s, n in (("DDPM", 10), ("DDIM", 10), ("DDIM", 5), ("DDIM", 3))
    ]
    assert "DDIM, 5 steps" in (out / "sampling.md").read_text()
    capsys.readouterr()
    code = main(
        ["eval", "predictor", "--shards", str(shards), "--ckpt", str(root / "twp"), "--limit", "2"]
        + ["--sampler", "ddim", "--inference-steps", "4", "--json"]
    )
    assert code == 0 and json.loads(capsys.readouterr().out)["nodes"] == 2
    scene = sorted(p.name.split(".")[0] for p in shards.glob("*.zarr.zip"))[0]
    figure = tmp_path / "fig3.png"
    argv = ["viz", "candidates", "--shards", str(shards), "--scene", scene, "--twp", str(root / "twp")]
    assert main([*argv, "--cwp", str(root / "cwp"), "--sources", "3", "--out", str(figure)]) == 0
    assert figure.stat().st_size > 10_000
    close_up = tmp_path / "node.png"
    assert main([*argv, "--cwp", str(root / "cwp"), "--node", "0", "--out", str(close_up)]) == 0
    assert close_up.stat().st_size > 10_000
    capsys.readouterr()
    assert main([*argv, "--subset", "rest", "--node", "999", "--out", str(tmp_path / "none.png")]) == 2
    assert "node 999 out of range" in capsys.readouterr().err
    assert main(["eval", "predictor", "--shards", str(shards), "--ckpt", str(tmp_path / "nowhere")]) == 2


def test_shards_of_another_horizon_are_refused(small_shards, tmp_path):
    from trajwp.data.shards import ShardError

    shards, _ = small_shards
    with pytest.raises(ShardError, match=r"horizon = 12, expected 8"):
        train_predictor("twp", shards, tmp_path / "h8", TWPConfig(encoder=ENCODER, horizon=8), QUICK)


def test_path_shape_known_answers_and_the_reach_of_a_waypoint():
    from trajwp.eval.predictor_metrics import PredictorMetrics, path_shape

    turns, lengths = path_shape(np.array([[0.0, 0.25], [0.0, 0.5], [0.0, 0.5], [0.25, 0.5]]))
    np.testing.assert_allclose(turns, [0.0, 90.0])  # the repeated point is skipped
    np.testing.assert_allclose(lengths, [0.25, 0.25, 0.25])
    metrics = PredictorMetrics()
    free = np.ones((128, 128), bool)
    tsdf = np.ones((128, 128), np.float32)
    for rows in (slice(52, 57), slice(72, 77)):  # 0.1 m from an obstacle around (±0.5, ±0.5), either axis order
        for columns in (slice(52, 57), slice(72, 77)):
            tsdf[rows, columns] = 0.1
    sample = {
        "waypoints": np.array([[0.0, 1.0]]),
        "navigable": free,
        "tsdf": tsdf,
        "adjusted": np.array([[[0.0, 0.25]] * 2 + [[0.25, 0.0]] * 2 + [[0.0, 0.0]] * 8]),
        "steps": np.array([4]),
    }
    path = np.array([[0.0, 0.25], [0.0, 0.5], [0.0, 0.75], [0.0, 0.9]])
    metrics.add(sample, path[-1:], [path], seed_steps=[4])
    summary = metrics.summary()
    assert summary["turn_deg"] == 0.0 and summary["step_m"] == pytest.approx((0.75 + 0.15) / 4)
    assert summary["reach"] == pytest.approx(0.9 / 1.0)  # 4 steps of 0.25 m asked, 0.9 m reached
    assert summary["gt_turn_deg"] == pytest.approx(30.0)  # one 90° turn over three step pairs
    assert summary["gt_step_m"] == pytest.approx(0.25)
    assert summary["near_obstacle"] == 0.0  # the predicted path keeps to x = 0
    assert summary["gt_near_obstacle"] == pytest.approx(25.0)  # the ground truth's last of 4 points, (0.5, 0.5)


def test_stage_two_on_cached_features_is_the_joint_loss_with_a_frozen_encoder():
    from tiny_configs import TINY
    from trajwp.data.shard_dataset import synthetic_batch
    from trajwp.models.twp import TWP

    model = TWP(TINY).train()
    batch = synthetic_batch(batch=3)
    joint = model.losses(batch, torch.Generator().manual_seed(5))["diffusion"]
    with torch.no_grad():
        cached = model.encoder(batch["rgb"], batch["depth"])
    stage2 = model.diffusion_loss(cached, batch, torch.Generator().manual_seed(5))
    assert float(stage2.detach()) == pytest.approx(float(joint.detach()), rel=1e-6)


def test_two_stage_training_freezes_the_encoder_after_stage_one(small_shards, tmp_path):
    from safetensors.torch import load_file

    shards, _ = small_shards
    config = TrainConfig(
        epochs=2,
        batch_size=8,
        val_samples=0,
        calibration_samples=8,
        warmup_steps=2,
        stages="two_stage",
        stage1_epochs=1,
    )

    def keep_epoch_one(step: int, total: int, losses: dict[str, float]) -> None:
        if step == total // 2 + 1:  # the first step of stage 2: the epoch-1 checkpoint is on disk
            snapshot.update(load_file(tmp_path / "run" / "model.safetensors"))

    snapshot: dict = {}
    row = train_predictor("twp", shards, tmp_path / "run", TWP_TINY, config, progress=keep_epoch_one)
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").open()))
    assert rows[0]["train_prior"] and "train_diffusion" not in rows[0]  # stage 1: encoder and prior
    assert "train_diffusion" in row and "train_prior" not in row  # stage 2: the denoiser alone
    final = load_file(tmp_path / "run" / "model.safetensors")
    encoder = [k for k in final if k.startswith(("encoder.", "prior."))]
    denoiser = [k for k in final if k.startswith("denoiser.")]
    assert encoder and all(torch.equal(final[k], snapshot[k]) for k in encoder)
    assert any(not torch.equal(final[k], snapshot[k]) for k in denoiser)
    with pytest.raises(TrajwpError, match="two_stage"):
        train_predictor("cwp", shards, tmp_path / "cwp", CWP_TINY, config)


@pytest.mark.slow
def test_table1_on_shards_collected_from_a_z_up_scan_with_r2rce_episodes(runs, small_dataset, tmp_path, capsys):
    """Issue 26's real-scan route: R2R-CE episode files on an MP3D-like z-up .glb (no graph beside it),
    collected with --scenes and scored by `benchmark predictor` with its low-obstacle split."""
    import gzip
    import shutil

    import trimesh

    from trajwp.cli.main import main
    from trajwp.sim.scene_io import load_scene

    root, _, _ = runs
    data, _ = small_dataset
    split = json.loads(gzip.decompress((data / "val_unseen" / "val_unseen.json.gz").read_bytes()))
    scene = load_scene(data / split["episodes"][0]["scene_id"])
    world = scene.vertices.astype(np.float64)
    scan = tmp_path / "scans" / "mp3d" / "house" / "house.glb"
    scan.parent.mkdir(parents=True)
    trimesh.Trimesh(np.stack([world[:, 0], -world[:, 2], world[:, 1]], axis=1), scene.faces, process=False).export(scan)
    episodes = tmp_path / "R2R_VLNCE_v1-3_preprocessed"
    shutil.copytree(data / "val_unseen", episodes / "val_unseen")
    for episode in split["episodes"]:
        episode["scene_id"] = "mp3d/house/house.glb"
    (episodes / "val_unseen" / "val_unseen.json.gz").write_bytes(gzip.compress(json.dumps(split).encode()))

    shards = tmp_path / "shards"
    collect = ["collect", "--data", str(episodes), "--split", "val_unseen", "--out", str(shards), "--workers", "1"]
    assert main([*collect, "--scenes", str(tmp_path / "scans"), "--resolution", "32", "--demo-sources", "1"]) == 0
    capsys.readouterr()
    index = json.loads((shards / "index.json").read_text())
    assert list(index["shards"]) == ["house"] and index["shards"]["house"]["stats"]["graph_sources"] > 0
    out = tmp_path / "tables"
    argv = benchmark_argv(shards, root)
    assert main([*argv, "--out", str(out), "--limit", "4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["table1"][0]["metrics"]["nodes"] == 4
    assert sum(result[f"subset {s}"][0]["metrics"]["nodes"] for s in ("low-obstacles", "rest")) == 4
