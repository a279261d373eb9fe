"""The shipped checkpoints: ``trajwp ship`` writes a reproduction's models in half precision with their
provenance, ``--ckpt shipped`` loads them by name, ``make demo``'s episodes are the benchmark's own, and
the checkpoints in the repository are what the README says they are."""

from __future__ import annotations

import csv
import gzip
import json
import re
import shutil

import pytest
import torch
from safetensors.torch import load_file

from trajwp.cli.main import main
from trajwp.eval.harness import EvalConfig, evaluate
from trajwp.models.checkpoint import load_checkpoint
from trajwp.models.shipped import MODELS, SHIPPED_DIR, SHIPPED_DIR_VARIABLE
from trajwp.pipeline.ship import ship_reproduction
from trajwp.run_folder import file_digest
from trajwp.sim.view_labels import CONCEPTS

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def shipped_tiny(tiny_reproduction, tmp_path_factory):
    out, _, _ = tiny_reproduction
    target = tmp_path_factory.mktemp("shipped") / "shipped"
    return out, target, ship_reproduction(out, target, half=True)


def test_ship_writes_models_that_name_their_predictors_in_half_precision_if_asked(shipped_tiny, tmp_path):
    run, target, provenance = shipped_tiny
    shipped = (*MODELS, "encoder")  # the tiny preset's navigators read the view encoder: it ships with them
    assert provenance["preset"] == "tiny" and provenance["seed"] == 0
    assert set(provenance["float32_sha256"]) == set(shipped)
    for name in shipped:
        tensors = load_file(str(target / name / "model.safetensors"))
        full = load_file(str(run / "models" / name / "model.safetensors"))
        assert tensors.keys() == full.keys()
        for key, value in tensors.items():
            assert value.dtype == (torch.float16 if full[key].is_floating_point() else full[key].dtype), key
            torch.testing.assert_close(value.float(), full[key].float(), rtol=1e-3, atol=1e-3)
    full_precision = ship_reproduction(run, tmp_path / "full")
    assert full_precision["precision"] == "float32" and provenance["precision"].startswith("float16")
    assert (tmp_path / "full" / "twp" / "model.safetensors").read_bytes() == (
        run / "models/twp/model.safetensors"
    ).read_bytes()
    assert json.loads((target / "ten" / "config.json").read_text())["twp"] == "../twp"
    assert json.loads((target / "ten" / "config.json").read_text())["view_encoder"] == "../encoder"
    assert json.loads((target / "ten_cwp" / "config.json").read_text())["cwp"] == "../cwp_depth"
    assert (target / "tables" / "nav" / "table3.md").read_text() == (run / "tables" / "nav" / "table3.md").read_text()
    vocab = json.loads((target / "vocab.json").read_text())["word_list"]
    with gzip.open(run / "data" / "train" / "train.json.gz", "rt") as handle:
        assert vocab == json.load(handle)["instruction_vocab"]["word_list"]


def test_ckpt_shipped_evaluates_the_shipped_navigator_of_each_agent(shipped_tiny, monkeypatch, tmp_path):
    run, target, _ = shipped_tiny
    monkeypatch.setenv(SHIPPED_DIR_VARIABLE, str(target))
    config = EvalConfig(agent="cwp", resolution=32, checkpoint="shipped")
    metrics = evaluate(run / "data", "val_unseen", tmp_path / "cwp", config, episodes=1)
    recorded = json.loads((tmp_path / "cwp" / "run.json").read_text())
    assert metrics["episodes"] == 1 and recorded["recorded"]["checkpoint"] == str(target / "ten_cwp")


def test_ckpt_shipped_without_shipped_checkpoints_is_one_line(small_dataset, monkeypatch, tmp_path, capsys):
    monkeypatch.setenv(SHIPPED_DIR_VARIABLE, str(tmp_path / "empty"))
    argv = ["eval", "nav", "--data", str(small_dataset[0]), "--split", "val_unseen", "--agent", "twp"]
    assert main([*argv, "--ckpt", "shipped", "--out", str(tmp_path / "run")]) == 2
    assert "no shipped 'ten' checkpoint" in capsys.readouterr().err


def test_held_out_scenes_alone_give_the_benchmarks_own_val_unseen_files(small_dataset, tmp_path):
    from trajwp.data.dataset import DatasetConfig, generate_dataset
    from trajwp.sim.episodes import read_split

    data, _ = small_dataset
    config = DatasetConfig(  # the small_dataset fixture's
        train_scenes=2, val_unseen_scenes=1, episodes_per_scene=8, val_seen_per_scene=3, seed=3, two_storey_share=0.0
    )
    vocab = read_split(data / "train" / "train.json.gz").vocab
    generate_dataset(tmp_path / "held_out", config, workers=1, held_out_only=True, vocab=vocab)
    for name in ("val_unseen.json.gz", "val_unseen_gt.json.gz"):
        assert (tmp_path / "held_out" / "val_unseen" / name).read_bytes() == (data / "val_unseen" / name).read_bytes()
    assert not (tmp_path / "held_out" / "train").exists()


def test_ship_navigators_replaces_the_navigators_and_tables_of_the_set_they_were_trained_on(
    shipped_tiny, tmp_path, capsys
):
    from trajwp.errors import TrajwpError
    from trajwp.pipeline.ship import ship_navigators

    run, half_set, _ = shipped_tiny
    models, tables = run / "models", run / "tables" / "nav"
    target = tmp_path / "set"
    ship_reproduction(run, target)  # float32: the very predictors and encoder the navigators were trained on
    before = {p.relative_to(target): p.read_bytes() for p in target.rglob("*") if p.is_file()}
    navigators = {"twp": models / "ten", "twp-no-ten": models / "ten_no_trajectory", "cwp": models / "ten_cwp"}
    partial = tmp_path / "partial"  # the benchmark of two of the three navigators
    shutil.copytree(tables, partial)
    record = json.loads((partial / "nav_benchmark.json").read_text())
    record["agents"].pop("cwp")
    (partial / "nav_benchmark.json").write_text(json.dumps(record))
    refusals = [
        ({"twp": models / "ten"}, tables, target, "its 'twp-no-ten' rows were run with"),  # a navigator not given
        (navigators, partial, target, "has no 'cwp' rows, and --navigator cwp="),  # one the tables do not describe
        (navigators, run / "tables" / "predictor", target, "no readable nav_benchmark.json"),
        (navigators | {"twp": models / "ten_cwp"}, tables, target, "whose weights are not those of --navigator twp="),
        (navigators, tables, half_set, f"its twp ({models / 'twp'}) is not the 'twp' of"),  # the set's is float16
        (navigators | {"twp-no-guidance": models / "ten"}, tables, target, "'twp-no-guidance' has no navigator"),
        ({**navigators, "twp": run / "data"}, tables, target, "config.json"),  # not a checkpoint at all
    ]
    for given, benchmark, where, message in refusals:
        with pytest.raises(TrajwpError, match=re.escape(message)):
            ship_navigators(given, benchmark, where)
    assert {p.relative_to(target): p.read_bytes() for p in target.rglob("*") if p.is_file()} == before  # untouched
    assert not list(tmp_path.glob(".set.*"))  # and no staging folder left
    argv = ["ship", "--to", str(target), "--nav-tables", str(tables)]
    argv += [f"--navigator={agent}={folder}" for agent, folder in navigators.items()]
    assert main([*argv, "--json"]) == 0
    provenance = json.loads(capsys.readouterr().out)
    for agent, name in (("twp", "ten"), ("twp-no-ten", "ten_no_trajectory"), ("cwp", "ten_cwp")):
        assert (target / name / "model.safetensors").read_bytes() == (
            navigators[agent] / "model.safetensors"
        ).read_bytes()
        assert provenance["float32_sha256"][name] == file_digest(navigators[agent] / "model.safetensors")
        settings = provenance["stages"][name]["settings"]
        assert settings["train"] == json.loads((navigators[agent] / "config.json").read_text())["train"]
        assert "stage1" in provenance["stages"][name]["log"]  # the run's log.csv
        trained_on = provenance["stages"][name]["train_split_sha256"]  # the split it learned from, recorded
        assert trained_on == file_digest(run / "data" / "train" / "train.json.gz")
    assert json.loads((target / "ten_cwp" / "config.json").read_text())["cwp"] == "../cwp_depth"
    shipped_tables = json.loads((target / "tables" / "nav" / "nav_benchmark.json").read_text())
    assert shipped_tables["agents"]["twp-no-guidance"] == "shipped:ten"  # not a path on the training machine
    assert (target / "tables" / "nav" / "table4.md").read_bytes() == (tables / "table4.md").read_bytes()
    kept = ("twp", "cwp_depth", "cwp_rgbd", "encoder", "vocab.json", "tables/predictor/table1.md")
    for name in kept:  # the predictors, the encoder, the vocabulary and Tables 1-2 stay as they were
        for path, content in before.items():
            if str(path) == name or str(path).startswith(f"{name}/"):
                assert (target / path).read_bytes() == content, path
    assert main(["ship", "--to", str(target), "--navigator", f"twp={models / 'ten'}"]) == 2  # no --nav-tables
    assert "needs --nav-tables" in capsys.readouterr().err


@pytest.mark.skipif(not (SHIPPED_DIR / "ten" / "model.safetensors").is_file(), reason="no shipped checkpoints")
def test_the_repositorys_checkpoints_and_the_demo(tmp_path, capsys):
    provenance = json.loads((SHIPPED_DIR / "PROVENANCE.json").read_text())
    assert provenance["preset"] == "small" and "commit" in provenance
    size = sum(f.stat().st_size for f in SHIPPED_DIR.rglob("*") if f.is_file())
    assert size <= 80 * 2**20  # float32: three navigators of three members, the predictors, the large set
    large = json.loads((SHIPPED_DIR / "large" / "PROVENANCE.json").read_text())["models"]
    for name in ("twp", "cwp_depth", "cwp_rgbd"):  # the predictors of benchmarks/large.sh, as trained
        assert file_digest(SHIPPED_DIR / "large" / name / "model.safetensors") == large[name]["float32_sha256"]
        assert load_checkpoint(SHIPPED_DIR / "large" / name)[0] == ("twp" if name == "twp" else "cwp")
    encoder = json.loads((SHIPPED_DIR / "encoder" / "PROVENANCE.json").read_text())  # issue 24's view encoder
    assert file_digest(SHIPPED_DIR / "encoder" / "model.safetensors") == encoder["float32_sha256"]
    kind, model = load_checkpoint(SHIPPED_DIR / "encoder")
    assert kind == "view_encoder" and model.config.concepts == len(CONCEPTS)  # today's concepts, in their order
    held_out = json.loads((SHIPPED_DIR / "encoder" / "accuracy.json").read_text())
    with open(SHIPPED_DIR / "encoder" / "log.csv", newline="") as handle:
        last = list(csv.DictReader(handle))[-1]
    assert held_out["epoch"] == int(last["epoch"]) and held_out["category_f1"] == pytest.approx(
        float(last["val_category_f1"])
    )
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--episodes", "2", "--resolution", "32", "--workers", "1", "--json"]
    assert main(argv) == 0
    shown = json.loads(capsys.readouterr().out)
    assert set(shown["metrics"]) == {"TWP + TEN (twp)", "CWP + TEN (cwp)"}
    again = evaluate(
        out / "data", "val_unseen", tmp_path / "eval", EvalConfig(agent="twp", resolution=32, checkpoint="shipped"), 2
    )
    assert again == shown["metrics"]["TWP + TEN (twp)"]  # the demo's figures are what eval nav prints
    page = (out / "report.html").read_text()
    assert "Table 3: navigation" in page and page.count('<details class="episode"') == 2


def test_shipped_name_references_resolve_inside_the_shipped_folder_only(monkeypatch, tmp_path):
    from trajwp.errors import TrajwpError
    from trajwp.models.shipped import resolve_checkpoint, shipped_names

    for name in ("twp", "cwp_depth", "large/twp"):
        (tmp_path / name).mkdir(parents=True)
        (tmp_path / name / "model.safetensors").write_bytes(b"")
    (tmp_path / "tables").mkdir()
    monkeypatch.setenv(SHIPPED_DIR_VARIABLE, str(tmp_path))
    assert shipped_names() == ["cwp_depth", "large/twp", "twp"]
    assert resolve_checkpoint("shipped:large/twp") == str(tmp_path / "large" / "twp")
    assert resolve_checkpoint("shipped") == str(tmp_path / "twp") == resolve_checkpoint("shipped:twp")
    assert resolve_checkpoint("runs/twp") == "runs/twp"
    for wrong in ("shipped:tables", "shipped:../twp", "shipped:large"):
        with pytest.raises(TrajwpError, match=r"it has cwp_depth, large/twp, twp"):
            resolve_checkpoint(wrong)
    assert set(MODELS) <= set(shipped_names(SHIPPED_DIR))  # the repository's own


def test_ship_predictors_writes_a_named_set_that_a_new_ship_keeps(shipped_tiny, monkeypatch, tmp_path):
    from trajwp.errors import TrajwpError
    from trajwp.models.shipped import resolve_checkpoint
    from trajwp.pipeline.ship import ship_predictors

    run, _, _ = shipped_tiny
    target = tmp_path / "shipped"
    ship_reproduction(run, target)
    runs = {"twp": run / "models" / "twp", "cwp_depth": run / "models" / "cwp_depth"}
    provenance = ship_predictors(runs, {"default": run / "tables" / "predictor"}, target / "large", {"data": "tiny"})
    for name, source in runs.items():
        assert (target / "large" / name / "model.safetensors").read_bytes() == (
            source / "model.safetensors"
        ).read_bytes()
        assert "shards" not in json.loads((target / "large" / name / "config.json").read_text())
        assert provenance["models"][name]["log"] == (source / "log.csv").read_text()
    assert json.loads((target / "large" / "PROVENANCE.json").read_text())["data"] == "tiny"
    table = (target / "large" / "tables" / "default" / "table1.md").read_text()
    assert table == (run / "tables" / "predictor" / "table1.md").read_text()
    ship_reproduction(run, target)  # the reproduction's models again: the named set stays
    monkeypatch.setenv(SHIPPED_DIR_VARIABLE, str(target))
    assert resolve_checkpoint("shipped:large/twp") == str(target / "large" / "twp")
    with pytest.raises(TrajwpError, match="not a finished 'trajwp train twp' run"):
        ship_predictors({"ten": run / "models" / "ten"}, {}, tmp_path / "navigator", {})
