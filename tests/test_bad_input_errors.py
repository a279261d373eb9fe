"""Issue 23 section 5: internal errors where a user error belongs (each now one line, exit 2, naming the
file, the field and the value), messages in one line with no side effects (a YAML error, a SIGTERM of a
pooled evaluation, a refused command's run folder), and a navigation benchmark that times warm decisions."""

from __future__ import annotations

import builtins
import errno
import gc
import gzip
import importlib.util
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import assert_user_error, digest, run_cli

TINY_CWP_YAML = (
    "model:\n  encoder: {rgb: none, image_size: 16, hidden: 32, layers: 1, heads: 2}\n"
    "train: {epochs: 1, batch_size: 8, val_samples: 0, calibration_samples: 8}\n"
)


def _write_json(path: Path, data) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


UNCACHED = shutil.ignore_patterns("train_cache*", ".lock")  # a shard folder's own files


def _edited_index(root: Path, shards: Path, name: str, edit) -> Path:
    """A copy of the shard folder ``shards`` with its index.json changed by ``edit``."""
    shutil.copytree(shards, root / name, ignore=UNCACHED)
    index = json.loads((shards / "index.json").read_text())
    first = sorted(index["shards"])[0]
    edited = edit(index, first)
    _write_json(root / name / "index.json", index if edited is None else edited)
    return root / name


def _edited_manifest(root: Path, data: Path, name: str, manifest) -> Path:
    """A copy of the dataset folder ``data`` with ``manifest`` as its dataset.json."""
    shutil.copytree(data, root / name)
    _write_json(root / name / "dataset.json", manifest)
    return root / name


@pytest.fixture(scope="module")
def spoiled(corpus, oracle_run, tmp_path_factory):
    """Spoiled copies of the corpus's inputs: manifests, shard indexes, reproduction records, configs and
    checkpoints of the wrong types or sizes."""
    from trajwp.models.weights import WEIGHTS_FILE

    root = tmp_path_factory.mktemp("spoiled")
    data, shards, twp = corpus["data"], corpus["shards"], corpus["twp"]
    manifest = json.loads((data / "dataset.json").read_text())
    _edited_manifest(root, data, "manifest_garbage", "{not json")
    _edited_manifest(root, data, "manifest_list", [1, 2])
    _edited_manifest(root, data, "manifest_scenes", manifest | {"scenes": {"val_unseen": 5}})
    _edited_manifest(root, data, "manifest_config", manifest | {"config": [1]})
    empty = root / "empty_split"
    split = json.loads(gzip.decompress((data / "val_unseen" / "val_unseen.json.gz").read_bytes()))
    (empty / "val_unseen").mkdir(parents=True)
    (empty / "val_unseen" / "val_unseen.json.gz").write_bytes(
        gzip.compress(json.dumps(split | {"episodes": []}).encode())
    )

    def set_shard(field, value):
        def edit(index, first):
            index["shards"][first][field] = value

        return edit

    _edited_index(root, shards, "index_list", lambda index, first: [index])
    _edited_index(root, shards, "index_shards_list", lambda index, first: index | {"shards": []})
    _edited_index(root, shards, "index_config_int", lambda index, first: index | {"config": 3})
    _edited_index(root, shards, "index_source_null", lambda index, first: index | {"source": None})
    _edited_index(root, shards, "index_resolution_text", lambda index, first: index["config"].update(resolution="x"))
    _edited_index(root, shards, "index_samples_text", set_shard("samples", "many"))
    _edited_index(root, shards, "index_file_int", set_shard("file", 5))
    _edited_index(root, shards, "index_entry_int", lambda index, first: index["shards"].update({first: 7}))
    _edited_index(
        root, shards, "index_stats_text", lambda index, first: index["shards"][first]["stats"].update(segments="x")
    )
    for name, record in {
        "record_garbage": "{not json",
        "record_list": [1, 2],
        "record_types": {"format": 1, "preset": 5, "seed": "zero", "stages": {}},
        "record_stage": {"format": 1, "preset": "tiny", "seed": 0, "stages": {"dataset": 3}},
    }.items():  # beside what the report reads of a reproduction: its data and two navigation runs
        shutil.copytree(data, root / name / "data")
        for run in ("twp_val_unseen", "cwp_val_unseen"):
            shutil.copytree(oracle_run, root / name / "tables" / "nav" / "runs" / run, ignore=UNCACHED)
        _write_json(root / name / "reproduce.json", record)
    for name, change in {"twp_horizon_huge": {"horizon": 10**12}}.items():
        shutil.copytree(twp, root / name)
        config = json.loads((twp / "config.json").read_text())
        config["config"] |= change
        _write_json(root / name / "config.json", config)
    shutil.copytree(twp, root / "twp_weights_folder")
    (root / "twp_weights_folder" / WEIGHTS_FILE).unlink()
    (root / "twp_weights_folder" / WEIGHTS_FILE).mkdir()
    for name, text in {
        "wd_nan.yaml": "train: {weight_decay: .nan}\n",
        "step_inf.yaml": "step: .inf\n",
        "broken.yaml": "train:\n  lr: [1, 2\n  x: 3\n",
        "tab.yaml": "train:\n\tlr: 1\n",
    }.items():
        (root / name).write_text(text)
    return root


SMALL = ["--resolution", "32", "--demo-sources", "2", "--workers", "1"]  # the corpus shards' collection

# (id, argv with {placeholders}, words the one-line error must hold)
CASES = [
    # dataset stats: a manifest that is not JSON, not a mapping, or of the wrong field types
    ("manifest-garbage", ["dataset", "stats", "--data", "{spoiled}/manifest_garbage"], "dataset.json: not a dataset"),
    ("manifest-list", ["dataset", "stats", "--data", "{spoiled}/manifest_list"], "a list, not a mapping"),
    ("manifest-scenes", ["dataset", "stats", "--data", "{spoiled}/manifest_scenes"], "'scenes.val_unseen'"),
    (
        "manifest-config",
        ["dataset", "stats", "--data", "{spoiled}/manifest_config"],
        "field 'config' must be a mapping",
    ),
    # dataset check: a split of no episodes
    ("check-empty-split", ["dataset", "check", "--data", "{spoiled}/empty_split"], "no episodes to check"),
    # a shard index of the wrong types, under each command that reads one
    (
        "index-list-viz",
        ["viz", "tsdf", "--shards", "{spoiled}/index_list", "--sample", "0", "--out", "{tmp}/t.png"],
        "a list",
    ),
    (
        "index-shards-list-eval",
        ["eval", "predictor", "--shards", "{spoiled}/index_shards_list", "--ckpt", "{twp}"],
        "field 'shards' must be a mapping",
    ),
    (
        "index-config-int-train",
        ["train", "twp", "--shards", "{spoiled}/index_config_int", "--out", "{tmp}/run"],
        "field 'config' must be a mapping",
    ),
    (
        "index-source-null-collect",
        ["collect", "--data", "{data}", "--split", "train", "--out", "{spoiled}/index_source_null", *SMALL],
        "field 'source' must be a mapping",
    ),
    (
        "index-resolution-text-train",
        ["train", "twp", "--shards", "{spoiled}/index_resolution_text", "--out", "{tmp}/run"],
        "resolution",
    ),
    (
        "index-samples-text-viz",
        ["viz", "tsdf", "--shards", "{spoiled}/index_samples_text", "--sample", "0", "--out", "{tmp}/t.png"],
        "samples must be an integer",
    ),
    (
        "index-file-int-eval",
        ["eval", "predictor", "--shards", "{spoiled}/index_file_int", "--ckpt", "{twp}"],
        "file must be a string",
    ),
    (
        "index-entry-int-viz",
        ["viz", "tsdf", "--shards", "{spoiled}/index_entry_int", "--sample", "0", "--out", "{tmp}/t.png"],
        "must be a mapping of the shard's fields",
    ),
    (
        "index-stats-text-collect",
        ["collect", "--data", "{data}", "--split", "train", "--out", "{spoiled}/index_stats_text", *SMALL],
        "stats.segments must be an integer",
    ),
    # trajwp report: a reproduction record that is not JSON, not a mapping, or of the wrong field types
    ("record-garbage", ["report", "--run", "{spoiled}/record_garbage"], "reproduce.json: not a reproduction record"),
    ("record-list", ["report", "--run", "{spoiled}/record_list"], "a list, not a mapping"),
    ("record-types", ["report", "--run", "{spoiled}/record_types"], "field 'preset'"),
    ("record-stage", ["report", "--run", "{spoiled}/record_stage"], "'stages.dataset'"),
    # non-finite and huge numbers
    (
        "weight-decay-nan-twp",
        ["train", "twp", "--shards", "{shards}", "--out", "{tmp}/run", "--config", "{spoiled}/wd_nan.yaml"],
        "weight_decay",
    ),
    (
        "weight-decay-nan-ten",
        [
            "train",
            "ten",
            "--data",
            "{data}",
            "--twp",
            "{twp}",
            "--out",
            "{tmp}/run",
            "--config",
            "{spoiled}/wd_nan.yaml",
        ],
        "weight_decay",
    ),
    (
        "step-inf-collect",
        ["collect", "--data", "{data}", "--split", "train", "--out", "{tmp}/c", "--config", "{spoiled}/step_inf.yaml"],
        "step",
    ),
    (
        "checkpoint-horizon-huge",
        ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{spoiled}/twp_horizon_huge"],
        "horizon",
    ),
    (
        "geodesic-1e308",
        ["scene", "geodesic", "{scene}", "--from", "1e308", "0", "0", "--to", "0", "0", "0"],
        "[1e+308, 0.0, 0.0]",
    ),
    (
        "weights-folder",
        ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{spoiled}/twp_weights_folder"],
        "model.safetensors: is a folder",
    ),
    # a YAML error in one line, with its line and column
    (
        "yaml-broken",
        ["train", "twp", "--shards", "{shards}", "--out", "{tmp}/run", "--config", "{spoiled}/broken.yaml"],
        "broken.yaml: not a readable config file (line 3, column 4: expected ',' or ']'",
    ),
    (
        "yaml-tab",
        ["collect", "--data", "{data}", "--split", "train", "--out", "{tmp}/c", "--config", "{spoiled}/tab.yaml"],
        "tab.yaml: not a readable config file (line 2, column 1:",
    ),
]


def _unlocked_digest(folder: Path) -> str:
    """The digest of a folder's files but the run locks (a refused collect takes the folder's lock)."""
    return digest_files(p for p in folder.rglob("*") if p.is_file() and p.name != ".lock")


def digest_files(files) -> str:
    import hashlib

    return hashlib.sha256(b"".join(str(p).encode() + p.read_bytes() for p in sorted(files))).hexdigest()


@pytest.mark.parametrize(("argv", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_internal_errors_become_one_line_user_errors(corpus, spoiled, tmp_path, capsys, argv, expected):
    before = {name: digest(corpus[name]) for name in ("shards", "twp")} | {"spoiled": _unlocked_digest(spoiled)}
    places = {k: v for k, v in corpus.items() if k != "point"} | {"spoiled": spoiled, "tmp": tmp_path}
    with warnings.catch_warnings(record=True) as caught:  # no RuntimeWarning (overflow) on the way either
        warnings.simplefilter("always")
        code, _, err = run_cli(capsys, [item.format(**places) for item in argv])
    assert_user_error(code, err, expected)
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in caught]
    after = {name: digest(corpus[name]) for name in ("shards", "twp")} | {"spoiled": _unlocked_digest(spoiled)}
    assert after == before  # nothing read was changed
    assert list(tmp_path.iterdir()) == []  # and nothing was left behind (no run folder, no lock)


def test_an_allocators_refusal_is_out_of_memory_not_an_internal_error(monkeypatch, capsys, tmp_path):
    import trajwp.cli.scene_cmd as scene_cmd

    def refuse(*_args, **_kwargs):
        raise RuntimeError(
            "[enforce fail at alloc_cpu.cpp:127] err == 0. DefaultCPUAllocator: can't allocate memory: you tried "
            "to allocate 128000000000128 bytes. Error code 12 (Cannot allocate memory)"
        )

    monkeypatch.setattr(scene_cmd, "_simulator", refuse)
    argv = ["scene", "geodesic", str(tmp_path), "--from", "0", "0", "0", "--to", "1", "0", "1"]
    code, _, err = run_cli(capsys, argv)
    assert_user_error(code, err, "out of memory")
    assert "DefaultCPUAllocator: can't allocate memory" in err and "enforce fail" not in err


def test_snapping_a_far_point_keeps_its_side(corpus, layered_mesh):
    from trajwp.sim.config import AgentConfig
    from trajwp.sim.navigable_space import build_pathfinder
    from trajwp.sim.scene_io import load_scene

    for scene in (load_scene(corpus["scene"]), load_scene(layered_mesh)):
        pathfinder = build_pathfinder(scene, AgentConfig())
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no overflow on the way
            for sign in (1.0, -1.0):
                far = pathfinder.snap_point([sign * 1e308, 0.0, 0.0])
                near = pathfinder.snap_point([sign * 1e3, 0.0, 0.0])
                assert abs(far[0] - near[0]) < 0.5, (far, near)  # the side the point is on, not a corner
                assert not pathfinder.is_navigable([sign * 1e308, 0.0, 0.0])


# -- a damaged cache of a layered space is rebuilt, with a warning ---------------------------------------


@pytest.fixture(scope="module")
def layered_mesh(tmp_path_factory):
    """A two-storey home as a bare mesh file (so that its layered space is cached beside it)."""
    from trajwp.sim.scene_io import save_scene
    from trajwp.world.two_storey import generate_two_storey

    root = tmp_path_factory.mktemp("layered")
    folder = save_scene(generate_two_storey(1, kind="straight"), root / "scene")
    (root / "mesh").mkdir()
    shutil.copyfile(folder / "scene.glb", root / "mesh" / "home.glb")
    return root / "mesh" / "home.glb"


@pytest.mark.parametrize("damage", ["truncated", "flipped"])
def test_a_damaged_navigable_space_cache_is_rebuilt_with_a_warning(layered_mesh, tmp_path, capsys, caplog, damage):
    mesh = tmp_path / "home.glb"
    shutil.copyfile(layered_mesh, mesh)
    argv = ["scene", "geodesic", str(mesh), "--from", "0", "0", "0", "--to", "1", "0", "1", "--snap", "--json"]
    code, first, err = run_cli(capsys, argv)
    assert code == 0, err
    (cache,) = tmp_path.glob("home.glb.navspace-*.npz")
    good = cache.read_bytes()
    if damage == "truncated":
        cache.write_bytes(good[:5000])
    else:
        blob = bytearray(good)
        blob[len(blob) // 2 : len(blob) // 2 + 2000] = b"\x00" * 2000  # a member fails its CRC
        cache.write_bytes(bytes(blob))
    with caplog.at_level("WARNING", logger="trajwp.sim.navigable_space"):
        code, again, err = run_cli(capsys, argv)
    assert code == 0, err
    assert json.loads(again) == json.loads(first)
    assert any(
        "rebuilding the navigable space" in r.getMessage() and str(cache) in r.getMessage() for r in caplog.records
    )
    assert cache.read_bytes() == good  # rebuilt in place


# -- a trainer state of another run -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def trained_cwp(corpus, tmp_path_factory):
    """A finished one-epoch run of a tiny CWP and its config file."""
    root = tmp_path_factory.mktemp("trained")
    config = root / "tiny.yaml"
    config.write_text(TINY_CWP_YAML)
    run = root / "run"
    argv = [
        "train",
        "twp",
        "--model",
        "cwp",
        "--shards",
        str(corpus["shards"]),
        "--out",
        str(run),
        "--config",
        str(config),
    ]
    from trajwp.cli.main import main

    assert main(argv) == 0
    return run, config


def _other_state(run: Path, how: str) -> None:
    from trajwp.models.cwp import CWP
    from trajwp.models.predictor_config import CWPConfig, EncoderConfig

    file = run / "trainer.pt"
    state = torch.load(file, weights_only=False)
    if how == "list":
        state = [state]
    elif how == "model":  # another run's: a wider model
        state["model"] = CWP(CWPConfig(encoder=EncoderConfig(rgb="none", image_size=16, hidden=48))).state_dict()
    elif how == "moments":  # the optimiser's of another model with as many parameters
        for moments in state["optimiser"]["state"].values():
            for name, value in list(moments.items()):
                if torch.is_tensor(value) and value.dim() > 0:
                    moments[name] = torch.zeros(value.numel() + 1)
    elif how == "no-rng":
        del state["rng"]
    torch.save(state, file)


@pytest.mark.parametrize("how", ["list", "model", "moments", "no-rng"])
def test_a_trainer_state_of_another_shape_is_refused_naming_the_file(corpus, trained_cwp, tmp_path, capsys, how):
    run = tmp_path / "run"
    shutil.copytree(trained_cwp[0], run)
    _other_state(run, how)
    before = _unlocked_digest(run)
    argv = ["train", "twp", "--model", "cwp", "--shards", str(corpus["shards"]), "--out", str(run)]
    code, _, err = run_cli(capsys, [*argv, "--config", str(trained_cwp[1]), "--resume", "--epochs", "2"])
    assert_user_error(code, err, f"{run / 'trainer.pt'}: the trainer state does not fit this run")
    assert _unlocked_digest(run) == before


# -- a damaged episodes.jsonl under viz episode --------------------------------------------------------


@pytest.fixture(scope="module")
def oracle_run(corpus, tmp_path_factory):
    from trajwp.cli.main import main

    run = tmp_path_factory.mktemp("oracle") / "run"
    argv = ["eval", "nav", "--data", str(corpus["data"]), "--split", "val_unseen", "--agent", "oracle"]
    assert main([*argv, "--episodes", "1", "--resolution", "16", "--out", str(run)]) == 0
    return run


def _spoil_row(row: dict, how: str) -> dict | str:
    if how == "no-path":
        del row["path"]
    elif how == "path-text":
        row["path"] = "x"
    elif how == "path-2d":
        row["path"] = [[1.0, 2.0]]
    elif how == "path-nan":
        row["path"] = [[float("nan"), 0.0, 0.0]]
    elif how == "sr-text":
        row["sr"] = "yes"
    elif how == "no-spl":
        del row["spl"]
    elif how == "decisions-int":
        row["decisions"] = 7
    elif how == "candidates-int":
        row["decisions"] = [{"candidates": 5, "ghosts": [], "position": [0.0, 0.0]}]
    elif how == "ghost-ragged":
        row["decisions"] = [{"candidates": [], "ghosts": [[1.0, "a"]], "position": [0.0, 0.0]}]
    elif how == "not-json":
        return "not json"
    return row


SPOILED_ROWS = {
    "no-path": "field 'path' must be a list of [x, y, z] points",
    "path-text": "field 'path' must be a list",
    "path-2d": "field 'path' must be a list",
    "path-nan": "field 'path' must hold finite numbers",
    "sr-text": "field 'sr' must be a finite number, got 'yes'",
    "no-spl": "field 'spl' must be a finite number, got none",
    "decisions-int": "field 'decisions' must be a list, got 7",
    "candidates-int": "decisions[0].candidates must be a list, got 5",
    "ghost-ragged": "decisions[0].ghosts[0] must be a list of [x, z] points",
    "not-json": "line 1 is not a result row",
}


@pytest.mark.parametrize("how", list(SPOILED_ROWS))
def test_a_damaged_results_row_under_viz_episode_is_named_and_left_alone(corpus, oracle_run, tmp_path, capsys, how):
    run = tmp_path / "run"
    shutil.copytree(oracle_run, run)
    results = run / "episodes.jsonl"
    row = json.loads(results.read_text().splitlines()[0])
    spoiled = _spoil_row(row, how)
    results.write_text((spoiled if isinstance(spoiled, str) else json.dumps(spoiled)) + "\n")
    before = results.read_bytes()
    argv = ["viz", "episode", "--data", str(corpus["data"]), "--split", "val_unseen", "--run", str(run)]
    code, _, err = run_cli(capsys, [*argv, "--episode", str(row["episode_id"]), "--out", str(tmp_path / "e.png")])
    assert_user_error(code, err, SPOILED_ROWS[how])
    assert str(results) in err
    assert results.read_bytes() == before  # a damaged file is not cut, nor changed by a picture of it
    assert not (tmp_path / "e.png").exists()


def test_viz_episode_leaves_a_torn_last_line_where_it_is(corpus, oracle_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(oracle_run, run)
    results = run / "episodes.jsonl"
    results.write_bytes(results.read_bytes() + b'{"episode_id": 99, "pa')  # a killed run's
    before = results.read_bytes()
    episode = json.loads(results.read_text().splitlines()[0])["episode_id"]
    argv = ["viz", "episode", "--data", str(corpus["data"]), "--split", "val_unseen", "--run", str(run)]
    code, _, err = run_cli(capsys, [*argv, "--episode", str(episode), "--out", str(tmp_path / "e.png")])
    assert code == 0, err
    assert results.read_bytes() == before and (tmp_path / "e.png").is_file()


# -- an unreadable weights file is named as such ------------------------------------------------------


def test_an_unreadable_weights_file_is_not_reported_missing(corpus, monkeypatch, tmp_path, capsys):
    from trajwp.models.weights import WEIGHTS_FILE

    ckpt = tmp_path / "twp"
    shutil.copytree(corpus["twp"], ckpt)
    weights = ckpt / WEIGHTS_FILE
    weights.chmod(0)
    real_access = os.access  # root reads a file of mode 000: deny it as the kernel denies anyone else
    monkeypatch.setattr(os, "access", lambda path, mode: False if Path(path) == weights else real_access(path, mode))
    try:
        code, _, err = run_cli(capsys, ["eval", "predictor", "--shards", str(corpus["shards"]), "--ckpt", str(ckpt)])
    finally:
        weights.chmod(0o644)
    assert_user_error(code, err, f"{weights}: the weights file cannot be read (permission denied")
    assert "no weights file" not in err
    weights.unlink()
    code, _, err = run_cli(capsys, ["eval", "predictor", "--shards", str(corpus["shards"]), "--ckpt", str(ckpt)])
    assert_user_error(code, err, f"{weights}: the checkpoint has no weights file")  # the missing one still is


# -- distributed training's environment --------------------------------------------------------------


@pytest.mark.parametrize(("name", "value"), [("WORLD_SIZE", "abc"), ("WORLD_SIZE", "0"), ("RANK", "one")])
def test_a_bad_distributed_environment_variable_is_named(corpus, monkeypatch, tmp_path, capsys, name, value):
    monkeypatch.setenv(name, value)
    out = tmp_path / "run"
    code, _, err = run_cli(
        capsys, ["train", "ten", "--data", str(corpus["data"]), "--twp", str(corpus["twp"]), "--out", str(out)]
    )
    assert_user_error(code, err, f"environment variable {name}={value!r}: must be an integer")
    assert not out.exists()


def test_distributed_environment_counts_parse(monkeypatch):
    from trajwp.errors import TrajwpError
    from trajwp.train.run_files import environment_count

    monkeypatch.delenv("WORLD_SIZE", raising=False)
    assert environment_count("WORLD_SIZE", 1, 1) == 1
    monkeypatch.setenv("WORLD_SIZE", " 2 ")
    assert environment_count("WORLD_SIZE", 1, 1) == 2
    monkeypatch.setenv("WORLD_SIZE", "1.5")
    with pytest.raises(TrajwpError, match=r"WORLD_SIZE='1\.5'"):
        environment_count("WORLD_SIZE", 1, 1)


# -- a full disk ------------------------------------------------------------------------------------------


class _FullDisk:
    """A file whose writes fail with ENOSPC once ``room`` bytes are written (as a full disk's do)."""

    def __init__(self, handle, room: int) -> None:
        self._handle, self._room = handle, room

    def write(self, data) -> int:
        if len(data) > self._room:
            self._room = 0
            raise OSError(errno.ENOSPC, "No space left on device")
        self._room -= len(data)
        return self._handle.write(data)

    def __getattr__(self, name):
        return getattr(self._handle, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self._handle.close()


def _fill_disk(monkeypatch, marker: str, room: int = 2000) -> None:
    """Writes to files whose name holds ``marker`` fail with ENOSPC after ``room`` bytes (open, io.open,
    and os.fdopen of a descriptor, which write_bytes_atomic's temporary files use)."""
    real_open, real_fdopen = io.open, os.fdopen

    def full_open(file, mode="r", *args, **kwargs):
        handle = real_open(file, mode, *args, **kwargs)
        writing = any(c in mode for c in "wax+")
        return (
            _FullDisk(handle, room)
            if writing and isinstance(file, (str, os.PathLike)) and marker in str(file)
            else handle
        )

    def full_fdopen(fd, mode="r", *args, **kwargs):
        try:
            name = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            name = ""
        handle = real_fdopen(fd, mode, *args, **kwargs)
        return _FullDisk(handle, room) if any(c in mode for c in "wax+") and marker in name else handle

    monkeypatch.setattr(io, "open", full_open)
    monkeypatch.setattr(builtins, "open", full_open)
    monkeypatch.setattr(os, "fdopen", full_fdopen)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="names a descriptor's file through /proc")
@pytest.mark.parametrize("marker", ["trainer.pt", "model.safetensors"])
def test_a_full_disk_under_train_is_one_line_naming_the_file_and_leaves_no_partial_file(
    corpus, monkeypatch, tmp_path, capsys, marker
):
    config = tmp_path / "tiny.yaml"
    config.write_text(TINY_CWP_YAML)
    out = tmp_path / "run"
    argv = [
        "train",
        "twp",
        "--model",
        "cwp",
        "--shards",
        str(corpus["shards"]),
        "--out",
        str(out),
        "--config",
        str(config),
    ]
    _fill_disk(monkeypatch, marker)
    code, _, err = run_cli(capsys, argv)
    monkeypatch.undo()
    assert_user_error(code, err, f"{out / marker}: No space left on device")
    assert [p.name for p in out.rglob("*tmp*")] == []
    assert not (out / marker).exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="names a descriptor's file through /proc")
def test_a_full_disk_under_collect_is_one_line_and_leaves_nothing(corpus, monkeypatch, tmp_path, capsys):
    out = tmp_path / "shards"
    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)  # ZipFile.__del__'s traceback lands here
    _fill_disk(monkeypatch, ".zarr.zip")
    argv = ["collect", "--data", str(corpus["data"]), "--split", "train", "--out", str(out), "--workers", "1"]
    code, _, err = run_cli(capsys, [*argv, "--resolution", "32", "--demo-sources", "2"])
    gc.collect()
    assert not unraisable, [str(u.exc_value) for u in unraisable]
    monkeypatch.undo()
    assert_user_error(code, err, f"{out}/apt_")
    assert ".zarr.zip: No space left on device" in err
    assert not out.exists()  # the folder this collection made, with its lock and its index of no shards


def test_save_torch_atomic_names_the_file_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    from trajwp.atomic import save_torch_atomic

    target = tmp_path / "state.pt"
    save_torch_atomic({"a": torch.arange(4)}, target)
    assert torch.equal(torch.load(target)["a"], torch.arange(4))
    before = target.read_bytes()
    _fill_disk(monkeypatch, "state.pt", room=100)
    with pytest.raises(OSError) as raised:
        save_torch_atomic({"a": torch.zeros(10_000)}, target)
    monkeypatch.undo()
    assert raised.value.errno == errno.ENOSPC and raised.value.filename == str(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.pt"] and target.read_bytes() == before


# -- a refused command leaves no run folder behind --------------------------------------------------


def test_a_refused_command_removes_the_run_folder_it_made(corpus, tmp_path, capsys):
    from trajwp.models.checkpoint import save_checkpoint
    from trajwp.models.cwp import CWP
    from trajwp.models.predictor_config import CWPConfig, EncoderConfig

    cwp = tmp_path / "cwp"
    save_checkpoint(cwp, "cwp", CWP(CWPConfig(encoder=EncoderConfig(rgb="none", image_size=16, hidden=32))))
    refused = [
        (
            ["train", "twp", "--shards", str(corpus["shards"]), "--rgb", "dinov3", "--rgb-weights", str(corpus["twp"])],
            "transformers",
        ),
        (["train", "ten", "--data", str(corpus["data"]), "--twp", str(cwp)], "expected 'twp'"),
    ]
    for argv, expected in refused:
        out = tmp_path / "new" / "deeper" / "run"
        code, _, err = run_cli(capsys, [*argv, "--out", str(out)])
        assert_user_error(code, err, expected)
        assert not (tmp_path / "new").exists(), sorted(p.name for p in (tmp_path / "new").rglob("*"))
        mine = tmp_path / "mine"  # a folder that was there before is left as it is
        mine.mkdir(exist_ok=True)
        (mine / "notes.txt").write_text("keep\n")
        code, _, err = run_cli(capsys, [*argv, "--out", str(mine)])
        assert_user_error(code, err, expected)
        assert (mine / "notes.txt").read_text() == "keep\n"


def test_locked_run_removes_only_a_folder_of_no_work(tmp_path):
    from trajwp.run_folder import locked_run

    for scaffolding, files, removed in [
        ((), {"run.json": "{}", "empty.jsonl": ""}, True),
        (("index.json",), {"index.json": "{}"}, True),
        ((), {"index.json": "{}"}, False),  # another command's output
        ((), {"episodes.jsonl": "{}\n"}, False),  # work done before the failure
    ]:
        out = tmp_path / "made" / "run"
        with pytest.raises(ZeroDivisionError), locked_run(out, "test", scaffolding) as folder:
            for name, text in files.items():
                (folder / name).write_text(text)
            raise ZeroDivisionError
        assert (tmp_path / "made").exists() != removed, files
        shutil.rmtree(tmp_path / "made", ignore_errors=True)
    with locked_run(tmp_path / "ok", "test"):  # a block that ends well keeps its folder, empty or not
        pass
    assert (tmp_path / "ok").is_dir()


# -- SIGTERM of a pooled evaluation ------------------------------------------------------------------


@pytest.mark.slow
def test_sigterm_of_eval_nav_with_workers_shuts_the_pool_down_cleanly(corpus, tmp_path):
    out = tmp_path / "run"
    argv = ["eval", "nav", "--data", str(corpus["data"]), "--split", "train", "--agent", "random"]
    argv += ["--workers", "2", "--resolution", "128", "--out", str(out)]
    process = subprocess.Popen(
        [sys.executable, "-m", "trajwp.cli.main", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 180
        results = out / "episodes.jsonl"
        while time.monotonic() < deadline and process.poll() is None:
            if results.is_file() and results.stat().st_size > 0:
                break
            time.sleep(0.05)
        assert process.poll() is None, "the evaluation ended before the SIGTERM"
        os.kill(process.pid, signal.SIGTERM)
        _, err = process.communicate(timeout=60)  # to the end of stderr: the workers' and the tracker's too
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == -signal.SIGTERM, err
    assert "resource_tracker" not in err and "leaked" not in err, err
    assert "Traceback" not in err, err


# -- the navigation benchmark times warm decisions ---------------------------------------------------


def _benchmark_module():
    folder = Path(__file__).resolve().parents[1] / "benchmarks"
    sys.path.insert(0, str(folder))
    try:
        spec = importlib.util.spec_from_file_location("benchmark_nav", folder / "nav.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(folder))
    return module


class _FakeSim:
    def __init__(self) -> None:
        self.done = False
        self.pathfinder = self

    def random_navigable_point(self, rng):
        return np.array([float(rng.uniform()), 0.0, 0.0])

    def reset(self, position, heading) -> None:
        self.done = False

    def step(self, action) -> None:
        self.done = True

    def move_along(self, points) -> None:
        pass


class _FakeAgent:
    """Decides on every other act() (plan steps between), the very first decision slow (a compilation),
    and stops after 3 decisions an episode."""

    def __init__(self) -> None:
        self.decisions = self.calls = 0
        self.total = 0

    def reset(self, episode, sim) -> None:
        self.decisions = self.calls = 0

    def act(self, observation):
        from trajwp.nav.actions import STOP, TrajectoryAction

        self.calls += 1
        if self.calls % 2 == 0:
            return TrajectoryAction(np.zeros((2, 2)))  # a plan made before: no decision
        self.decisions += 1
        self.total += 1
        if self.total == 1:
            time.sleep(0.3)
        return STOP if self.decisions == 3 else TrajectoryAction(np.zeros((2, 2)))


def test_the_navigation_benchmark_times_decisions_after_a_warm_up(monkeypatch):
    from trajwp.sim.episodes import Episode, Goal

    nav = _benchmark_module()
    monkeypatch.setattr(nav, "observe", lambda sim, text: {})
    episode = Episode(1, 1, "apt", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), "go", (2,), (Goal((1.0, 0.0, 1.0)),))
    agent = _FakeAgent()
    times, episodes = nav.time_decisions(agent, _FakeSim(), episode, np.random.default_rng(0), "go", 7, warmup=2)
    assert len(times) == 7 and max(times) < 0.1  # the slow first decision is not timed
    assert agent.total == 9 and episodes == 3  # plan steps are not decisions; an episode's end starts another


@pytest.mark.skipif(
    not (Path(__file__).resolve().parents[1] / "src/trajwp/shipped/ten/model.safetensors").is_file(),
    reason="no shipped navigator",
)
def test_the_navigation_benchmark_takes_the_shipped_navigator():
    from trajwp.models.shipped import resolve_checkpoint
    from trajwp.nav.navigator_checkpoint import load_bundle

    nav = _benchmark_module()
    _, ten, vocab, acting, view_encoder = nav.navigator_models("shipped")
    shipped = load_bundle(resolve_checkpoint("shipped", "twp"))
    assert ten.config == shipped.ten.config and vocab == shipped.vocab
    assert acting == shipped.agent_config and acting.view_features == "encoder"  # issue 24's recipe: the concepts
    assert view_encoder is not None and view_encoder.config == shipped.view_encoder.config
    assert all(
        torch.equal(a, b) for a, b in zip(ten.state_dict().values(), shipped.ten.state_dict().values(), strict=True)
    )


# -- a truncated training cache -----------------------------------------------------------------------


@pytest.mark.parametrize("size", [10, 100_000])  # inside the .npy header, inside the data
def test_a_truncated_training_cache_is_a_user_error(corpus, trained_cwp, tmp_path, capsys, size):
    shards = tmp_path / "shards"
    shutil.copytree(corpus["shards"], shards, ignore=shutil.ignore_patterns(".lock"))
    (cache,) = shards.glob("train_cache*")  # built by the trained_cwp run
    array = cache / "tsdf.npy"
    with open(array, "r+b") as handle:
        handle.truncate(min(size, array.stat().st_size - 1))
    argv = ["train", "twp", "--model", "cwp", "--shards", str(shards), "--out", str(tmp_path / "run")]
    code, _, err = run_cli(capsys, [*argv, "--config", str(trained_cwp[1])])
    assert_user_error(code, err, str(array))
    assert not (tmp_path / "run").exists()
