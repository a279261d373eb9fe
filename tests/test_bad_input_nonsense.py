"""Issue 23 section 5: nothing of the user's deleted and no temporary file left (``ship``, ``collect``),
no nonsense accepted (non-finite config values, impossible radii and distances, a ``_gt`` file with a gap,
a damaged training cache, an unfinished reproduction, a bad shipped vocabulary), and no count without a
bound (scenes, episodes, an unreachable ``--min-distance``, a ``RAY_ADDRESS`` where no cluster answers)."""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import assert_user_error, digest, run_cli
from trajwp.errors import TrajwpError

# -- data loss: ship writes only where it may, and leaves no temporary file ---------------------------


@pytest.fixture
def finished_reproduction(tmp_path):
    """A reproduction folder that passes for finished: every stage ship reads recorded, with the
    checksums of its outputs (placeholder weights and tables, a readable train split)."""
    from trajwp.data.dataset import SPLITS
    from trajwp.models.shipped import MODELS
    from trajwp.pipeline.reproduce import STAGES, output_checksums
    from trajwp.report.reproduction_record import RECORD_FILE
    from trajwp.sim.episodes import InstructionVocab, write_ground_truth, write_split

    run = tmp_path / "reproduction"
    for stage in STAGES:
        for name in stage.outputs:
            file = run / name
            file.parent.mkdir(parents=True, exist_ok=True)
            file.write_text(json.dumps({"model": "ten", "config": {}}) if name.endswith("config.json") else name)
    for split in SPLITS:
        write_split(run / "data" / split / f"{split}.json.gz", [], InstructionVocab(("<PAD>", "<UNK>", "go")))
        write_ground_truth(run / "data" / split / f"{split}_gt.json.gz", {})
    assert {"twp", "ten_cwp"} <= set(MODELS)
    stages = {
        stage.name: {"settings": {}, "outputs": output_checksums(run, stage)}
        for stage in STAGES
        if stage.name in ("dataset", *MODELS, "predictor_benchmark", "nav_benchmark")
    }
    (run / RECORD_FILE).write_text(json.dumps({"format": 1, "preset": "tiny", "seed": 0, "stages": stages}))
    return run


def _temporary_leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") or p.name.endswith(".tmp"))


def test_ship_refuses_a_folder_it_did_not_write_and_deletes_nothing(finished_reproduction, tmp_path, capsys):
    target = tmp_path / "sp"
    target.mkdir()
    (target / ".bashrc").write_text("x\n")
    (target / "notes.txt").write_text("mine\n")
    before = digest(target)
    code, _, err = run_cli(capsys, ["ship", "--run", str(finished_reproduction), "--to", str(target)])
    assert_user_error(code, err, "did not write")
    assert digest(target) == before and (target / ".bashrc").read_text() == "x\n"
    assert _temporary_leftovers(tmp_path) == []


def test_ship_writes_a_new_or_empty_folder_and_its_own_again_keeping_other_things(
    finished_reproduction, tmp_path, capsys
):
    from trajwp.models.shipped import MODELS, PROVENANCE_FILE

    empty = tmp_path / "empty"
    empty.mkdir()
    for target in (tmp_path / "new" / "shipped", empty):
        code, _, err = run_cli(capsys, ["ship", "--run", str(finished_reproduction), "--to", str(target)])
        assert code == 0, err
        assert (target / PROVENANCE_FILE).is_file() and all(
            (target / m / "model.safetensors").is_file() for m in MODELS
        )
    (empty / "large").mkdir()
    (empty / "large" / "keep.txt").write_text("another set\n")
    (empty / "README.txt").write_text("mine\n")
    code, _, err = run_cli(capsys, ["ship", "--run", str(finished_reproduction), "--to", str(empty)])
    assert code == 0, err  # a folder ship wrote: written again
    assert (empty / "large" / "keep.txt").read_text() == "another set\n"
    assert (empty / "README.txt").read_text() == "mine\n"  # not ship's: kept
    assert _temporary_leftovers(tmp_path) == [] and _temporary_leftovers(tmp_path / "new") == []


def test_ship_to_a_file_or_failing_midway_leaves_no_temporary_file(
    finished_reproduction, tmp_path, capsys, monkeypatch
):
    import trajwp.pipeline.ship as ship

    file = tmp_path / "shipped.txt"
    file.write_text("precious\n")
    code, _, err = run_cli(capsys, ["ship", "--run", str(finished_reproduction), "--to", str(file)])
    assert_user_error(code, err, "is a file")
    assert file.read_text() == "precious\n" and _temporary_leftovers(tmp_path) == []

    target = tmp_path / "out"
    code, _, err = run_cli(capsys, ["ship", "--run", str(finished_reproduction), "--to", str(target)])
    assert code == 0, err
    before = digest(target)

    def disk_full(*_args, **_kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ship, "_copy_tables", disk_full)
    with pytest.raises(OSError, match="No space"):
        ship.ship_reproduction(finished_reproduction, target)
    assert digest(target) == before and _temporary_leftovers(tmp_path) == []


@pytest.mark.parametrize("damage", ["unrecorded", "tables-missing", "tables-changed"])
def test_ship_refuses_a_reproduction_without_its_predictor_benchmark(finished_reproduction, tmp_path, capsys, damage):
    from trajwp.report.reproduction_record import RECORD_FILE

    run = finished_reproduction
    if damage == "unrecorded":
        record = json.loads((run / RECORD_FILE).read_text())
        del record["stages"]["predictor_benchmark"]
        (run / RECORD_FILE).write_text(json.dumps(record))
    elif damage == "tables-missing":
        shutil.rmtree(run / "tables" / "predictor")
    else:
        (run / "tables" / "predictor" / "table1.md").write_text("edited by hand\n")
    code, _, err = run_cli(capsys, ["ship", "--run", str(run), "--to", str(tmp_path / "sp")])
    assert_user_error(code, err, "predictor_benchmark")
    assert not (tmp_path / "sp").exists() and _temporary_leftovers(tmp_path) == []


# -- data loss: a killed collection's temporary shards ----------------------------------------------


@pytest.fixture(scope="module")
def one_scene_dataset(tmp_path_factory):
    from trajwp.data.dataset import DatasetConfig, generate_dataset

    out = tmp_path_factory.mktemp("one_scene")
    config = DatasetConfig(
        train_scenes=1, val_unseen_scenes=1, episodes_per_scene=2, val_seen_per_scene=1, seed=3, two_storey_share=0.0
    )
    generate_dataset(out, config, workers=1)
    return out


def _dead_pid() -> int:
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


def test_a_collection_removes_the_temporary_shards_of_dead_writers_only(one_scene_dataset, tmp_path):
    from conftest import SMALL_COLLECT
    from trajwp.data.collect import collect

    out = tmp_path / "shards"
    out.mkdir()
    dead = out / f".apt_0000.zarr.zip.{_dead_pid()}.tmp"
    alive = out / f".apt_0099.zarr.zip.{os.getpid()}.tmp"  # a living writer's (this process)
    mine = out / f".notes.{_dead_pid()}.tmp"  # not a shard's
    for file in (dead, alive, mine):
        file.write_bytes(b"\0" * 1000)
    collect(one_scene_dataset, "val_unseen", out, SMALL_COLLECT, workers=1)
    assert not dead.exists() and alive.exists() and mine.exists()


def _collect_with_slow_writes(data: str, out: str) -> None:
    """A collection (2 workers) whose shards take long to write: the window a kill test needs."""
    import trajwp.data.shards as shards
    from conftest import SMALL_COLLECT
    from trajwp.data.collect import collect

    real = shards._normalise_zip

    def slow(path):
        time.sleep(60)
        real(path)

    shards._normalise_zip = slow
    collect(data, "val_unseen", out, SMALL_COLLECT, workers=2)


def _wait_for_temporary_shard(out: Path, process, timeout: float = 60.0) -> list[Path]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.is_alive():
        found = list(out.glob(".*.zarr.zip.*.tmp"))
        if found:
            return found
        time.sleep(0.05)
    raise AssertionError("no temporary shard appeared")


@pytest.mark.slow
def test_sigterm_mid_shard_removes_the_temporary_shard_and_kill_9_s_goes_at_the_next_run(one_scene_dataset, tmp_path):
    from conftest import SMALL_COLLECT
    from trajwp.data.collect import collect

    context = multiprocessing.get_context("fork")
    for sig in (signal.SIGTERM, signal.SIGKILL):
        out = tmp_path / f"shards_{sig.name}"
        process = context.Process(target=_collect_with_slow_writes, args=(str(one_scene_dataset), str(out)))
        process.start()
        try:
            _wait_for_temporary_shard(out, process)
            os.kill(process.pid, sig)
            process.join(30)
        finally:
            if process.is_alive():
                process.kill()
                process.join()
        assert process.exitcode == -sig
        time.sleep(0.5)  # a SIGKILL's workers die with their parent (PR_SET_PDEATHSIG)
        left = list(out.glob(".*.tmp"))
        if sig == signal.SIGTERM:
            assert left == []  # the workers were told, and removed their own
        else:
            assert left  # kill -9: nobody could clean; the next run does
            collect(one_scene_dataset, "val_unseen", out, SMALL_COLLECT, workers=1)
            assert list(out.glob(".*.tmp")) == [] and len(list(out.glob("*.zarr.zip"))) == 1


# -- nonsense: non-finite numbers in any config field -------------------------------------------------


def _config_classes():
    from trajwp.data.clearance_refinement import RefinementConfig
    from trajwp.data.connectivity import GraphConfig
    from trajwp.data.dataset import DatasetConfig
    from trajwp.data.demonstrations import DemonstrationConfig
    from trajwp.data.episode_generation import EpisodeConfig
    from trajwp.data.twp_samples import CollectConfig
    from trajwp.eval.harness import EvalConfig
    from trajwp.geometry.tsdf import TSDFConfig
    from trajwp.models.navigator_config import TENConfig, TextConfig
    from trajwp.models.predictor_config import CWPConfig, EncoderConfig, GuidanceConfig, TWPConfig
    from trajwp.sim.config import AgentConfig, CameraConfig, NavGridConfig
    from trajwp.world.procedural import ApartmentConfig
    from trajwp.world.two_storey import StairConfig

    return [
        RefinementConfig,
        GraphConfig,
        DatasetConfig,
        DemonstrationConfig,
        EpisodeConfig,
        CollectConfig,
        EvalConfig,
        TSDFConfig,
        CWPConfig,
        EncoderConfig,
        GuidanceConfig,
        TWPConfig,
        TENConfig,
        TextConfig,
        AgentConfig,
        CameraConfig,
        NavGridConfig,
        ApartmentConfig,
        StairConfig,
    ]


def _float_fields(cls) -> list[str]:
    import typing

    hints = typing.get_type_hints(cls)
    return [f.name for f in dataclasses.fields(cls) if f.init and hints[f.name] in (float, float | None)]


def test_every_config_refuses_non_finite_floats_at_construction_and_from_files():
    from trajwp.config_fields import config_from_json

    checked = 0
    for cls in _config_classes():
        for name in _float_fields(cls):
            for bad in (math.inf, -math.inf, math.nan):
                with pytest.raises(TrajwpError, match=rf"{cls.__name__}\.{name} must be a finite number"):
                    dataclasses.replace(cls(), **{name: bad})
                with pytest.raises(TrajwpError, match=rf"section\.{name} must be a finite number"):
                    config_from_json(cls, {name: bad}, "section")
            checked += 1
    assert checked >= 30


def test_configs_of_other_modules_refuse_non_finite_floats_from_files():
    from trajwp.config_fields import config_from_json
    from trajwp.nav.navigator import NavigatorActingConfig
    from trajwp.train.navigator_train_config import NavigatorTrainConfig
    from trajwp.train.predictor_training import TrainConfig

    for cls in (TrainConfig, NavigatorTrainConfig, NavigatorActingConfig):
        for name in _float_fields(cls):
            with pytest.raises(TrajwpError, match=rf"train\.{name} must be a finite number, got inf"):
                config_from_json(cls, {name: math.inf}, "train")


def test_tuples_of_floats_are_checked_too():
    from trajwp.data.episode_generation import EpisodeConfig

    with pytest.raises(TrajwpError, match=r"geodesic_quantiles\[1\]\[1\] must be a finite number"):
        EpisodeConfig(geodesic_quantiles=((0.0, 5.0), (1.0, np.float32("inf"))))


@pytest.fixture(scope="module")
def nonsense_configs(tmp_path_factory):
    root = tmp_path_factory.mktemp("nonsense_configs")
    files = {
        "lr_inf": {"train": {"lr": math.inf}},
        "weight_decay_nan": {"train": {"weight_decay": math.nan}},
        "ten_weight_decay_nan": {"train": {"weight_decay": math.nan}},
        "guidance_inf": {"model": {"guidance": {"weight": math.inf}}},
    }
    for name, content in files.items():
        (root / f"{name}.yaml").write_text(yaml.safe_dump(content))
    assert ".inf" in (root / "lr_inf.yaml").read_text() and ".nan" in (root / "weight_decay_nan.yaml").read_text()
    return root


@pytest.mark.parametrize(
    ("command", "config", "expected"),
    [
        ("twp", "lr_inf", "train.lr must be a finite number, got inf"),
        ("twp", "weight_decay_nan", "train.weight_decay must be a finite number, got nan"),
        ("twp", "guidance_inf", "model.guidance.weight must be a finite number"),
        ("ten", "ten_weight_decay_nan", "train.weight_decay must be a finite number, got nan"),
    ],
)
def test_train_refuses_a_non_finite_config_value(corpus, nonsense_configs, tmp_path, capsys, command, config, expected):
    inputs = ["--shards", str(corpus["shards"])] if command == "twp" else ["--data", str(corpus["data"])]
    inputs += ["--twp", str(corpus["twp"])] if command == "ten" else []
    argv = [
        "train",
        command,
        *inputs,
        "--out",
        str(tmp_path / "run"),
        "--config",
        str(nonsense_configs / f"{config}.yaml"),
    ]
    code, _, err = run_cli(capsys, argv)
    assert_user_error(code, err, expected)
    assert str(nonsense_configs / f"{config}.yaml") in err
    assert not (tmp_path / "run" / "model.safetensors").exists()


def test_a_checkpoint_with_a_nan_nms_threshold_is_refused_naming_file_and_field(corpus, tmp_path, capsys):
    ckpt = tmp_path / "twp_nan_nms"
    shutil.copytree(corpus["twp"], ckpt)
    config = json.loads((ckpt / "config.json").read_text())
    config["config"]["nms_threshold"] = math.nan
    (ckpt / "config.json").write_text(json.dumps(config))  # json writes NaN, and reads it back
    code, _, err = run_cli(capsys, ["eval", "predictor", "--shards", str(corpus["shards"]), "--ckpt", str(ckpt)])
    assert_user_error(code, err, "config.nms_threshold must be a finite number, got nan")
    assert str(ckpt / "config.json") in err


# -- nonsense: episodes that cannot be scored ---------------------------------------------------------


def _episode():
    from conftest import REAL_EPISODE

    return json.loads(json.dumps(REAL_EPISODE))


def _write_split(path: Path, episodes: list[dict]) -> None:
    with gzip.open(path, "wt") as handle:
        json.dump({"episodes": episodes, "instruction_vocab": {"word_list": ["<PAD>", "<UNK>"]}}, handle)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda e: e["goals"][0].update(radius=-3.0),
            r"episode 1: goals\[0\]: field 'radius' must be a finite number > 0",
        ),
        (
            lambda e: e["goals"][0].update(radius=float("nan")),
            "field 'radius' must be a finite number > 0 metres, got nan",
        ),
        (lambda e: e["goals"][0].update(radius=0), "field 'radius' must be a finite number > 0"),
        (lambda e: e["info"].update(geodesic_distance=-7.96), "episode 1: info: field 'geodesic_distance' must be"),
        (
            lambda e: e["info"].update(geodesic_distance=float("inf")),
            "'geodesic_distance' must be a finite number >= 0",
        ),
        (
            lambda e: e["info"].update(geodesic_distance=float("nan")),
            "'geodesic_distance' must be a finite number >= 0",
        ),
    ],
)
def test_goal_radius_and_geodesic_distance_must_be_finite_lengths(tmp_path, change, message):
    from trajwp.sim.episodes import EpisodeError, read_split

    episode = _episode()
    change(episode)
    path = tmp_path / "val_unseen.json.gz"
    _write_split(path, [episode])
    with pytest.raises(EpisodeError, match=message) as info:
        read_split(path)
    assert str(path) in str(info.value)


def test_a_gt_file_without_an_episode_is_refused_naming_the_episode(tmp_path):
    from trajwp.sim.episodes import EpisodeError, GroundTruth, read_split, write_ground_truth

    episodes = [_episode() | {"episode_id": i} for i in (1, 2, 3)]
    path = tmp_path / "val_unseen.json.gz"
    _write_split(path, episodes)
    truth = GroundTruth(((0.0, 0.0, 0.0), (0.25, 0.0, 0.0)), (1, 0), 1)
    write_ground_truth(tmp_path / "val_unseen_gt.json.gz", {1: truth, 3: truth})
    with pytest.raises(EpisodeError, match=r"val_unseen_gt\.json\.gz: no entry for episode 2 of val_unseen\.json\.gz"):
        read_split(path)
    write_ground_truth(tmp_path / "val_unseen_gt.json.gz", {1: truth, 2: truth, 3: truth, 4: truth})
    assert sorted(read_split(path).ground_truth) == [1, 2, 3, 4]  # more entries than episodes: a subset


def test_eval_refuses_a_negative_goal_radius_or_a_missing_gt_entry(corpus, tmp_path, capsys):
    from trajwp.sim.episodes import read_ground_truth, write_ground_truth

    for damage in ("radius", "gt"):
        data = tmp_path / damage
        shutil.copytree(corpus["data"], data)
        split = data / "val_unseen" / "val_unseen.json.gz"
        if damage == "radius":
            with gzip.open(split, "rt") as handle:
                content = json.load(handle)
            content["episodes"][0]["goals"][0]["radius"] = -3.0
            with gzip.open(split, "wt") as handle:
                json.dump(content, handle)
        else:
            truth = read_ground_truth(data / "val_unseen" / "val_unseen_gt.json.gz")
            del truth[sorted(truth)[1]]
            write_ground_truth(data / "val_unseen" / "val_unseen_gt.json.gz", truth)
        argv = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "oracle", "--episodes", "3"]
        code, _, err = run_cli(capsys, [*argv, "--resolution", "16", "--out", str(tmp_path / f"run_{damage}")])
        assert_user_error(code, err, "radius" if damage == "radius" else "no entry for episode")
        assert not (tmp_path / f"run_{damage}" / "episodes.jsonl").exists()


def test_dataset_stats_of_a_split_without_episodes_is_refused(corpus, tmp_path, capsys):
    from trajwp.sim.episodes import InstructionVocab, write_split

    data = tmp_path / "data"
    shutil.copytree(corpus["data"], data)
    write_split(data / "val_seen" / "val_seen.json.gz", [], InstructionVocab(("<PAD>", "<UNK>")))
    code, out, err = run_cli(capsys, ["dataset", "stats", "--data", str(data), "--split", "val_seen"])
    assert_user_error(code, err, "has no episodes")
    assert "nan" not in out.lower()


# -- nonsense: a damaged training cache, a teacher radius, a shipped vocabulary ---------------------


def test_a_training_cache_with_flipped_bytes_is_refused_naming_the_file(small_shards, tmp_path):
    from trajwp.data.shards import ShardError
    from trajwp.data.training_cache import CACHE_DIR, TrainingCacheDataset, build_training_cache

    shards = tmp_path / "shards"
    shutil.copytree(small_shards[0], shards, ignore=shutil.ignore_patterns(f"{CACHE_DIR}*"))
    folder = build_training_cache(shards)
    assert len(TrainingCacheDataset(folder)) > 0
    target = folder / "heatmap.npy"
    blob = bytearray(target.read_bytes())
    blob[len(blob) // 2] ^= 0xFF  # a value inside the array, not its header: np.load reads it happily
    target.write_bytes(bytes(blob))
    assert build_training_cache(shards) == folder  # the manifest still matches the shards
    with pytest.raises(ShardError, match=r"heatmap\.npy: training cache file does not match its checksum") as info:
        TrainingCacheDataset(folder)
    assert str(folder) in str(info.value) and len(str(info.value).splitlines()) == 1
    target.write_bytes(bytes(blob[: len(blob) // 2]))  # truncated
    with pytest.raises(ShardError, match=r"heatmap\.npy: training cache file does not match"):
        TrainingCacheDataset(folder)


def test_the_teacher_refuses_a_stop_radius_that_is_not_a_positive_length(box_room):
    from trajwp.nav.teacher import Teacher
    from trajwp.sim.pathfinder import PathFinder

    pathfinder = PathFinder(box_room)
    goal = np.array([0.0, 0.0, 0.0])
    for bad in (-1.5, 0.0, math.nan, math.inf):
        with pytest.raises(TrajwpError, match="teacher_radius"):
            Teacher(pathfinder, goal, bad)
    assert Teacher(pathfinder, goal, 1.5).stop_radius == 1.5


def test_train_ten_refuses_a_negative_teacher_radius(corpus, tmp_path, capsys):
    config = tmp_path / "radius.yaml"
    config.write_text("train: {teacher_radius: -1.5, workers: 1, epochs: 1, dagger_rounds: 0, val_episodes: 0}\n")
    argv = ["train", "ten", "--data", str(corpus["data"]), "--twp", str(corpus["twp"]), "--out", str(tmp_path / "run")]
    code, _, err = run_cli(capsys, [*argv, "--config", str(config)])
    assert_user_error(code, err, "teacher_radius")
    assert "-1.5" in err


def test_a_shipped_folder_with_a_bad_vocabulary_is_refused_naming_the_file(corpus, tmp_path, capsys, monkeypatch):
    from trajwp.models.shipped import SHIPPED_DIR, SHIPPED_DIR_VARIABLE

    if not (SHIPPED_DIR / "ten" / "model.safetensors").is_file():
        pytest.skip("no shipped checkpoints")
    shipped = tmp_path / "shipped"
    shutil.copytree(SHIPPED_DIR, shipped, ignore=shutil.ignore_patterns("large", "tables"))
    words = json.loads((SHIPPED_DIR / "vocab.json").read_text())["word_list"]
    for folder in ("ten", "ten_cwp", "ten_no_trajectory"):
        (shipped / folder / "vocab.json").write_text(json.dumps({"word_list": words[:-5]}))  # another split's size
    monkeypatch.setenv(SHIPPED_DIR_VARIABLE, str(shipped))
    argv = [
        "eval",
        "nav",
        "--data",
        str(corpus["data"]),
        "--split",
        "val_unseen",
        "--agent",
        "twp",
        "--ckpt",
        "shipped",
    ]
    code, _, err = run_cli(capsys, [*argv, "--episodes", "1", "--resolution", "16", "--out", str(tmp_path / "run")])
    assert_user_error(code, err, str(shipped / "ten" / "vocab.json"))
    (shipped / "ten" / "vocab.json").write_text("not json")
    code, _, err = run_cli(capsys, [*argv, "--episodes", "1", "--resolution", "16", "--out", str(tmp_path / "run")])
    assert_user_error(code, err, str(shipped / "ten" / "vocab.json"))


# -- no bound ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("option", "value", "expected"),
    [
        ("--train-scenes", "100000000000", "train_scenes must be <= 10000"),
        ("--val-unseen-scenes", "100000000000", "val_unseen_scenes must be <= 10000"),
        ("--episodes-per-scene", "1000000000", "episodes_per_scene must be <= 1000"),
    ],
)
def test_dataset_generate_bounds_its_counts_before_any_work(tmp_path, capsys, monkeypatch, option, value, expected):
    import trajwp.data.dataset as dataset

    def never(*_args, **_kwargs):
        raise AssertionError("generation started")

    monkeypatch.setattr(dataset, "generate_dataset", never)
    code, _, err = run_cli(capsys, ["dataset", "generate", "--out", str(tmp_path / "d"), option, value])
    assert_user_error(code, err, expected)
    assert not (tmp_path / "d").exists()


def test_the_oracle_demo_refuses_an_unreachable_min_distance(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--oracle", "--seed", "3", "--resolution", "16", "--out", str(out)]
    code, _, err = run_cli(capsys, [*argv, "--min-distance", "1e9"])
    assert_user_error(code, err, "--min-distance 1e+09: no goal that far")
    assert not out.exists()
    code, text, err = run_cli(capsys, [*argv, "--min-distance", "5", "--json"])
    assert code == 0, err
    assert json.loads(text)["geodesic_distance"] >= 5 and (out / "topdown.png").is_file()


@pytest.mark.parametrize("address", ["garbage:1", "127.0.0.1:1", "garbage", "ray://127.0.0.1:1"])
def test_a_ray_address_where_no_cluster_answers_is_refused_at_once(corpus, tmp_path, capsys, monkeypatch, address):
    ray = pytest.importorskip("ray")

    def never(*_args, **_kwargs):
        raise AssertionError("ray.init called")  # it would retry for minutes

    monkeypatch.setattr(ray, "init", never)
    monkeypatch.setenv("RAY_ADDRESS", address)
    out = tmp_path / "run"
    argv = ["eval", "nav", "--data", str(corpus["data"]), "--split", "val_unseen", "--agent", "oracle", "--ray"]
    started = time.monotonic()
    code, _, err = run_cli(capsys, [*argv, "--episodes", "1", "--out", str(out)])
    assert_user_error(code, err, "RAY_ADDRESS")
    assert time.monotonic() - started < 15 and not out.exists()
    code, _, err = run_cli(
        capsys, ["collect", "--data", str(corpus["data"]), "--split", "val_unseen", "--out", str(out), "--ray"]
    )
    assert_user_error(code, err, "RAY_ADDRESS")
    assert not out.exists()
