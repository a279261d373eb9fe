"""Bad input across the command table: every user error is one line and exit 2, nothing already
written is touched, and no traceback reaches the user (issue 14's classes, one table row each)."""

from __future__ import annotations

import argparse
import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_user_error, digest, run_cli
from trajwp.cli.main import build_parser
from trajwp.models.weights import WEIGHTS_FILE
from trajwp.run_folder import locked_run

# (id, argv with {placeholders}, words the one-line error must hold)
CASES = [
    # 1. corrupt checkpoints: refused at load, naming the tensor
    ("nan-weights", ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{root}/twp_corrupt"], "non-finite"),
    (
        "nan-weights-unguided",
        ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{root}/twp_corrupt", "--no-guidance"],
        "tensor",
    ),
    (
        "config-horizon-text",
        ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{root}/twp_horizon_text"],
        "horizon",
    ),
    (
        "config-horizon-half",
        ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{root}/twp_horizon_half"],
        "integer",
    ),
    ("config-kind", ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{root}/twp_kind"], "field 'model'"),
    (
        "weights-truncated",
        ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{root}/twp_truncated"],
        "damaged, truncated or not a safetensors file",
    ),
    ("ckpt-missing", ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{root}/nowhere"], "nowhere"),
    (
        "viz-wrong-kind",
        [
            "viz",
            "candidates",
            "--shards",
            "{shards}",
            "--scene",
            "{shard_scene}",
            "--twp",
            "{root}/cwp",
            "--out",
            "{tmp}/c.png",
        ],
        "expected 'twp'",
    ),
    (
        "benchmark-baseline-kind",
        [
            "benchmark",
            "predictor",
            "--shards",
            "{shards}",
            "--twp",
            "{twp}",
            "--cwp-depth",
            "{twp}",
            "--out",
            "{tmp}/b",
        ],
        "expected 'cwp'",
    ),
    (
        "rgb-weights-not-transformers",
        ["train", "twp", "--shards", "{shards}", "--rgb", "dinov3", "--rgb-weights", "{twp}", "--out", "{tmp}/r"],
        "not a transformers config",
    ),
    (
        "ddppo-weights-garbage",
        [
            "train",
            "twp",
            "--shards",
            "{shards}",
            "--depth",
            "ddppo",
            "--depth-weights",
            "{garbage}",
            "--out",
            "{tmp}/r",
        ],
        "torch checkpoint",
    ),
    # 4. shard readers verify what they open
    ("shard-swapped-eval", ["eval", "predictor", "--shards", "{root}/shards_swapped", "--ckpt", "{twp}"], "checksum"),
    ("shard-flipped-eval", ["eval", "predictor", "--shards", "{root}/shards_flipped", "--ckpt", "{twp}"], "checksum"),
    (
        "shard-flipped-train",
        ["train", "twp", "--shards", "{root}/shards_flipped", "--out", "{tmp}/run", "--epochs", "1"],
        "checksum",
    ),
    (
        "shard-flipped-viz",
        ["viz", "tsdf", "--shards", "{root}/shards_flipped", "--sample", "0", "--out", "{tmp}/t.png"],
        "checksum",
    ),
    ("shard-index-missing", ["viz", "tsdf", "--shards", "{root}", "--sample", "0", "--out", "{tmp}/t.png"], "index"),
    (
        "shard-sample-range",
        ["viz", "tsdf", "--shards", "{shards}", "--sample", "99999", "--out", "{tmp}/t.png"],
        "range",
    ),
    # 5. non-finite numbers
    (
        "nan-position-snap",
        ["scene", "render", "{scene}", "--position", "nan", "0", "0", "--snap", "--out", "{tmp}/x.npz"],
        "finite",
    ),
    ("inf-position", ["scene", "geodesic", "{scene}", "--from", "inf", "0", "0", "--to", "0", "0", "0"], "finite"),
    ("nan-position", ["scene", "walk", "{scene}", "--position", "0", "nan", "0", "--actions", "STOP"], "finite"),
    (
        "nan-heading",
        ["scene", "render", "{scene}", "--position", "{p}", "--heading", "nan", "--out", "{tmp}/x.npz"],
        "finite",
    ),
    ("nan-floor", ["scene", "topdown", "{scene}", "--floor-height", "nan", "--out", "{tmp}/t.png"], "finite"),
    ("density-range", ["scene", "generate", "--out", "{tmp}/s", "--clutter-density", "2"], "[0, 1]"),
    ("two-storey-share", ["dataset", "generate", "--out", "{tmp}/d", "--two-storey-share", "1.5"], "[0, 1]"),
    ("stairs-kind", ["scene", "generate", "--out", "{tmp}/s", "--stairs", "spiral"], "invalid choice"),
    ("storey-negative", ["scene", "topdown", "{tmp}/nothing", "--storey", "-1", "--out", "{tmp}/t.png"], ">= 0"),
    # 6. wrong types in configuration files
    (
        "collect-iterations-text",
        [
            "collect",
            "--data",
            "{data}",
            "--split",
            "train",
            "--out",
            "{tmp}/c",
            "--config",
            "{root}/iterations_text.yaml",
        ],
        "iterations",
    ),
    (
        "collect-horizon-half",
        ["collect", "--data", "{data}", "--split", "train", "--out", "{tmp}/c", "--config", "{root}/horizon_half.yaml"],
        "horizon",
    ),
    (
        "collect-config-garbage",
        ["collect", "--data", "{data}", "--split", "train", "--out", "{tmp}/c", "--config", "{garbage}"],
        "not a readable config file",
    ),
    (
        "train-epochs-text",
        ["train", "twp", "--shards", "{shards}", "--out", "{tmp}/run", "--config", "{root}/epochs_text.yaml"],
        "epochs",
    ),
    (
        "train-lr-list",
        ["train", "twp", "--shards", "{shards}", "--out", "{tmp}/run", "--config", "{root}/lr_list.yaml"],
        "lr",
    ),
    (
        "train-unknown-section",
        ["train", "twp", "--shards", "{shards}", "--out", "{tmp}/run", "--config", "{root}/unknown_section.yaml"],
        "optimiser",
    ),
    (
        "train-unknown-encoder",
        ["train", "twp", "--shards", "{shards}", "--out", "{tmp}/run", "--config", "{root}/unknown_kind.yaml"],
        "rgb",
    ),
    (
        "ten-unknown-section",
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
            "{root}/unknown_section.yaml",
        ],
        "optimiser",
    ),
    (
        "collect-seed-negative",
        [
            "collect",
            "--data",
            "{data}",
            "--split",
            "train",
            "--out",
            "{tmp}/c",
            "--config",
            "{root}/seed_negative.yaml",
        ],
        "seed",
    ),
    (
        "train-lr-nan",
        ["train", "twp", "--shards", "{shards}", "--out", "{tmp}/run", "--config", "{root}/lr_nan.yaml"],
        "lr",
    ),
    # 7. file-system errors
    ("out-is-file-train", ["train", "twp", "--shards", "{shards}", "--out", "{garbage}"], "is a file"),
    ("out-is-file-scene", ["scene", "generate", "--out", "{garbage}"], "is a file"),
    ("out-is-dir-render", ["scene", "render", "{scene}", "--position", "{p}", "--out", "{root}"], "is a folder"),
    ("out-is-dir-topdown", ["scene", "topdown", "{scene}", "--out", "{root}"], "is a folder"),
    (
        "out-under-file",
        ["eval", "nav", "--data", "{data}", "--split", "val_unseen", "--agent", "oracle", "--out", "{garbage}/run"],
        "garbage.txt",
    ),
    ("out-suffix", ["scene", "render", "{scene}", "--position", "{p}", "--out", "{tmp}/x.png"], ".npz"),
    # 9. limits and counts
    (
        "resolution-huge",
        ["scene", "render", "{scene}", "--position", "{p}", "--resolution", "100000", "--out", "{tmp}/x.npz"],
        "1024",
    ),
    (
        "resolution-zero",
        [
            "eval",
            "nav",
            "--data",
            "{data}",
            "--split",
            "val_unseen",
            "--agent",
            "oracle",
            "--out",
            "{tmp}/e",
            "--resolution",
            "0",
        ],
        ">= 1",
    ),
    ("seed-negative", ["scene", "generate", "--out", "{tmp}/s", "--seed", "-1"], ">= 0"),
    ("seed-huge", ["dataset", "generate", "--out", "{tmp}/d", "--seed", "99999999999"], "<="),
    (
        "episodes-zero",
        [
            "eval",
            "nav",
            "--data",
            "{data}",
            "--split",
            "val_unseen",
            "--agent",
            "oracle",
            "--out",
            "{tmp}/e",
            "--episodes",
            "0",
        ],
        ">= 1",
    ),
    (
        "episodes-negative",
        [
            "eval",
            "nav",
            "--data",
            "{data}",
            "--split",
            "val_unseen",
            "--agent",
            "oracle",
            "--out",
            "{tmp}/e",
            "--episodes",
            "-2",
        ],
        ">= 1",
    ),
    ("limit-zero", ["eval", "predictor", "--shards", "{shards}", "--ckpt", "{twp}", "--limit", "0"], ">= 1"),
    (
        "workers-zero",
        [
            "eval",
            "nav",
            "--data",
            "{data}",
            "--split",
            "val_unseen",
            "--agent",
            "oracle",
            "--out",
            "{tmp}/e",
            "--workers",
            "0",
        ],
        ">= 1",
    ),
    (
        "workers-negative",
        ["collect", "--data", "{data}", "--split", "train", "--out", "{tmp}/c", "--workers", "-1"],
        ">= 1",
    ),
    ("workers-text", ["dataset", "generate", "--out", "{tmp}/d", "--workers", "two"], "integer"),
    (
        "floor-height-ignored",
        ["scene", "topdown", "{scene}", "--floor-height", "0.3", "--out", "{tmp}/t.png"],
        "scene.json",
    ),
    # 10. messages in the user's words
    ("mesh-garbage", ["scene", "topdown", "{root}/garbage.glb", "--out", "{tmp}/t.png"], "damaged"),
    ("mesh-truncated", ["scene", "topdown", "{root}/truncated.glb", "--out", "{tmp}/t.png"], "damaged"),
    ("mesh-suffix", ["scene", "topdown", "{garbage}", "--out", "{tmp}/t.png"], "unsupported"),
    # and the ones that already held
    (
        "split-unknown",
        ["eval", "nav", "--data", "{data}", "--split", "val_nowhere", "--agent", "oracle", "--out", "{tmp}/e"],
        "unknown split",
    ),
    (
        "agent-unknown",
        ["eval", "nav", "--data", "{data}", "--split", "val_unseen", "--agent", "wizard", "--out", "{tmp}/e"],
        "unknown agent",
    ),
    (
        "agent-needs-ckpt",
        ["eval", "nav", "--data", "{data}", "--split", "val_unseen", "--agent", "twp", "--out", "{tmp}/e"],
        "--ckpt",
    ),
    (
        "off-navmesh",
        ["scene", "geodesic", "{scene}", "--from", "99", "0", "99", "--to", "0", "0", "0"],
        "off the navigable space",
    ),
    ("action-unknown", ["scene", "walk", "{scene}", "--position", "{p}", "--actions", "JUMP"], "unknown action"),
    ("collect-no-split", ["collect", "--data", "{data}", "--split", "val_nowhere", "--out", "{tmp}/c"], "split"),
]


@pytest.mark.parametrize(("argv", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_exit_2(corpus, tmp_path, capsys, argv, expected):
    root = corpus["root"]
    (root / "garbage.glb").write_bytes(b"glTF\x02\x00\x00\x00" + b"\x00" * 40)
    (root / "truncated.glb").write_bytes((corpus["scene"] / "scene.glb").read_bytes()[:4000])
    before = {name: digest(corpus[name]) for name in ("garbage", "shards", "twp")}
    expanded: list[str] = []
    for item in argv:
        if item == "{p}":
            expanded += corpus["point"]
        else:
            expanded.append(item.format(tmp=tmp_path, **{k: v for k, v in corpus.items() if k != "point"}))
    code, _, err = run_cli(capsys, expanded)
    assert_user_error(code, err, expected)
    assert {name: digest(corpus[name]) for name in before} == before  # nothing the user had was touched
    assert not (tmp_path / "c" / "index.json").exists()  # a refused collection leaves no half-made folder


def test_non_finite_numbers_are_refused_by_the_library(corpus):
    from trajwp.errors import NavigationError
    from trajwp.sim.embedded import EmbeddedSimulator

    sim = EmbeddedSimulator.from_path(corpus["scene"])
    with pytest.raises(NavigationError, match="finite"):
        sim.pathfinder.snap_point([np.nan, 0.0, 0.0])
    assert not sim.pathfinder.is_navigable([np.inf, 0.0, 0.0])
    with pytest.raises(NavigationError, match="heading"):
        sim.reset([float(v) for v in corpus["point"]], float("nan"))


def test_a_run_folder_refuses_another_run_and_a_second_process(corpus, tmp_path, capsys):
    data, out = str(corpus["data"]), str(tmp_path / "run")
    base = ["eval", "nav", "--data", data, "--split", "val_unseen", "--episodes", "2", "--resolution", "16"]
    code, text, err = run_cli(capsys, [*base, "--agent", "oracle", "--out", out, "--json"])
    assert code == 0, err
    assert json.loads(text)["sr"] == 1.0
    results = digest(Path(out) / "episodes.jsonl")
    moved = tmp_path / "moved"
    shutil.copytree(data, moved)  # the same dataset elsewhere: the run resumes, by the split's hash
    code, _, err = run_cli(capsys, [*base[:2], "--data", str(moved), *base[4:], "--agent", "oracle", "--out", out])
    assert code == 0, err
    assert digest(Path(out) / "episodes.jsonl") == results
    code, _, err = run_cli(capsys, [*base, "--agent", "random", "--out", out])
    assert_user_error(code, err, "agent is 'oracle' there, 'random' here")
    code, _, err = run_cli(capsys, [*base[:4], "--split", "val_seen", *base[6:], "--agent", "oracle", "--out", out])
    assert_user_error(code, err, "split")
    assert digest(Path(out) / "episodes.jsonl") == results  # the refused runs changed nothing
    with locked_run(out, "a test holding the lock"):
        code, _, err = run_cli(capsys, [*base, "--agent", "oracle", "--out", out])
        assert_user_error(code, err, "in use by pid")
        assert "a test holding the lock" in err
    code, text, err = run_cli(capsys, [*base, "--agent", "random", "--out", out, "--overwrite", "--json"])
    assert code == 0, err
    rows = [json.loads(line) for line in (Path(out) / "episodes.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(len(r["actions"]) > 0 for r in rows)
    assert json.loads((Path(out) / "run.json").read_text())["identity"]["agent"] == "random"


def test_a_run_record_resumes_refuses_or_starts_again(tmp_path):
    from trajwp.run_folder import RUN_FILE, RunFolderError, claim_run

    outputs = ("episodes.jsonl",)
    assert claim_run(tmp_path, "eval nav", {"agent": "oracle"}, False, outputs) is False
    assert claim_run(tmp_path, "eval nav", {"agent": "random"}, False, outputs) is False  # nothing written yet
    (tmp_path / "episodes.jsonl").write_text("{}\n")
    assert claim_run(tmp_path, "eval nav", {"agent": "random"}, False, outputs) is True  # a resume
    with pytest.raises(RunFolderError, match=r"agent is 'random' there, 'oracle' here.*--overwrite"):
        claim_run(tmp_path, "eval nav", {"agent": "oracle"}, False, outputs)
    with pytest.raises(RunFolderError, match=r"new --out$"):  # a command without --overwrite says so
        claim_run(tmp_path, "eval nav", {"agent": "oracle"}, None, outputs)
    assert claim_run(tmp_path, "eval nav", {"agent": "oracle"}, True, outputs) is False
    assert not (tmp_path / "episodes.jsonl").exists()
    (tmp_path / "episodes.jsonl").write_text("{}\n")
    (tmp_path / RUN_FILE).unlink()
    with pytest.raises(RunFolderError, match=r"no run\.json"):
        claim_run(tmp_path, "eval nav", {"agent": "oracle"}, False, outputs)
    assert claim_run(tmp_path, "eval nav", {"agent": "oracle"}, None, outputs, adopt_unrecorded=True) is True
    assert json.loads((tmp_path / RUN_FILE).read_text())["identity"] == {"agent": "oracle"}


def test_a_damaged_results_file_is_refused_not_truncated(tmp_path):
    from trajwp.eval.harness import read_results
    from trajwp.sim.episodes import EpisodeError

    results = tmp_path / "episodes.jsonl"
    results.write_text('{"episode_id": 1}\nnot json\n{"episode_id": 3}\n')
    before = results.read_bytes()
    with pytest.raises(EpisodeError, match="line 2"):
        read_results(results)
    assert results.read_bytes() == before
    results.write_text('{"episode_id": 1}\n{"episode_id": 2')  # torn by a kill: the tail goes
    assert list(read_results(results)) == [1] and results.read_text() == '{"episode_id": 1}\n'


@pytest.mark.skipif(importlib.util.find_spec("habitat_sim") is not None, reason="habitat-sim is installed here")
def test_the_habitat_backend_without_habitat_sim_is_a_user_error(corpus, tmp_path, capsys):
    argv = ["eval", "nav", "--data", str(corpus["data"]), "--split", "val_unseen", "--agent", "oracle"]
    code, _, err = run_cli(capsys, [*argv, "--backend", "habitat", "--out", str(tmp_path / "run")])
    assert_user_error(code, err, "habitat-sim")


def test_collect_and_train_folders_are_locked_and_identified(corpus, small_dataset, tmp_path, capsys):
    out = tmp_path / "train"
    with locked_run(out, "another trainer"):
        code, _, err = run_cli(capsys, ["train", "twp", "--shards", str(corpus["shards"]), "--out", str(out)])
        assert_user_error(code, err, "another trainer")
    with locked_run(corpus["shards"], "another collector"):
        code, _, err = run_cli(
            capsys, ["collect", "--data", str(corpus["data"]), "--split", "train", "--out", str(corpus["shards"])]
        )
        assert_user_error(code, err, "another collector")
    code, _, err = run_cli(  # the train shards' folder asked to take val_unseen's scenes
        capsys,
        ["collect", "--data", str(corpus["data"]), "--split", "val_unseen", "--out", str(corpus["shards"])]
        + ["--resolution", "32", "--demo-sources", "2"],
    )
    assert_user_error(code, err, "split is 'train' there, 'val_unseen' here")


def test_a_resume_refuses_another_config_and_a_damaged_trainer_state(corpus, tmp_path, capsys):
    config = tmp_path / "tiny.yaml"
    config.write_text(
        "model:\n  encoder: {rgb: none, image_size: 16, hidden: 32, layers: 1, heads: 2}\n"
        "train: {epochs: 1, batch_size: 8, val_samples: 0, calibration_samples: 8}\n"
    )
    run = tmp_path / "run"
    argv = ["train", "twp", "--model", "cwp", "--shards", str(corpus["shards"]), "--out", str(run)]
    code, _, err = run_cli(capsys, [*argv, "--config", str(config)])
    assert code == 0, err
    weights = digest(run / WEIGHTS_FILE)
    code, _, err = run_cli(capsys, [*argv, "--resume", "--epochs", "2"])  # without the tiny model config
    assert_user_error(code, err, "model.encoder.heads is 2 there, 4 here")
    (run / "trainer.pt").write_bytes(b"damaged")
    code, _, err = run_cli(capsys, [*argv, "--config", str(config), "--resume", "--epochs", "2"])
    assert_user_error(code, err, "trainer state")
    assert digest(run / WEIGHTS_FILE) == weights


def test_unexpected_errors_are_one_line_exit_1_with_the_traceback_under_vv(monkeypatch, capsys, tmp_path):
    import trajwp.cli.scene_cmd as scene_cmd

    def broken(*_args, **_kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(scene_cmd, "_simulator", broken)
    argv = ["scene", "geodesic", str(tmp_path), "--from", "0", "0", "0", "--to", "1", "0", "1"]
    code, _, err = run_cli(capsys, argv)
    assert code == 1 and err.strip().count("\n") == 0 and "internal error" in err and "Traceback" not in err
    code, _, err = run_cli(capsys, ["-vv", *argv])
    assert code == 1 and "Traceback" in err and "ZeroDivisionError: a bug" in err


def test_an_unwritable_folder_is_named(monkeypatch, capsys, tmp_path):
    import os

    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if "locked" in str(path) else real_access(path, mode))
    code, _, err = run_cli(capsys, ["scene", "generate", "--out", str(tmp_path / "locked")])
    assert_user_error(code, err, "not writable")
    monkeypatch.undo()

    def refuse(*_args, **_kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / "denied"))

    monkeypatch.setattr(Path, "mkdir", refuse)
    code, _, err = run_cli(capsys, ["scene", "generate", "--out", str(tmp_path / "denied")])
    assert_user_error(code, err, "Permission denied")


def test_the_same_seed_gives_byte_identical_datasets(tmp_path):
    from trajwp.data.dataset import DatasetConfig, generate_dataset

    config = DatasetConfig(
        train_scenes=1, val_unseen_scenes=1, episodes_per_scene=2, val_seen_per_scene=1, seed=5, two_storey_share=0.0
    )
    files = {}
    for name in ("a", "b"):
        manifest = generate_dataset(tmp_path / name, config, workers=1)
        assert manifest["seconds"] > 0 and "seconds" not in json.loads((tmp_path / name / "dataset.json").read_text())
        files[name] = {
            p.relative_to(tmp_path / name): p.read_bytes() for p in sorted((tmp_path / name).rglob("*")) if p.is_file()
        }
    assert files["a"].keys() == files["b"].keys()
    for path in files["a"]:
        assert files["a"][path] == files["b"][path], path


# -- the whole command table against two corpora ------------------------------------------------


def _leaf_commands(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _leaf_commands(sub, (*prefix, name))
            return
    yield prefix, parser


def _argv_for(parser: argparse.ArgumentParser, command: tuple[str, ...], path: str, out: str) -> list[str]:
    """The command with every required argument (and --out) filled: paths with ``path``, outputs with
    ``out``, numbers with small valid ones."""
    argv = list(command)
    positionals = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            continue
        option = action.option_strings[-1] if action.option_strings else None
        if option is None:
            positionals.append(path)
            continue
        if not action.required and option != "--out":
            continue
        if option == "--out":
            values = [out]
        elif action.choices:
            values = [str(next(iter(action.choices)))]
        elif action.type is not None and getattr(action.type, "__name__", "").startswith(("integer", "finite")):
            values = ["0"] * (action.nargs if isinstance(action.nargs, int) else 1)
        elif option == "--split":
            values = ["train"]
        elif option == "--actions":
            values = ["STOP"]
        else:
            values = [path]
        argv += [option, *values]
    return argv + positionals


@pytest.mark.parametrize("inputs", ["missing", "garbage"])
def test_every_command_refuses_bad_paths_in_one_line(corpus, tmp_path, capsys, inputs):
    """Each leaf command, its inputs a missing path or a garbage file, its output a garbage file: exit 2,
    one line, the garbage untouched."""
    garbage = tmp_path / "garbage.txt"
    garbage.write_text("precious\n")
    path = str(tmp_path / "nowhere" / "x") if inputs == "missing" else str(garbage)
    commands = list(_leaf_commands(build_parser()))
    assert len(commands) >= 15
    for command, parser in commands:
        argv = _argv_for(parser, command, path, str(garbage))
        code, _, err = run_cli(capsys, argv)
        assert code == 2, (argv, err)
        assert "Traceback" not in err and "internal error" not in err, (argv, err)
        assert len(err.strip().splitlines()) == 1 and err.startswith("trajwp: error:"), (argv, err)
        assert garbage.read_text() == "precious\n", argv
