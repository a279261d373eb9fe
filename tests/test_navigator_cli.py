"""End to end at tiny size: `trajwp train ten` (stage 1 + DAgger, resume), `eval nav` with the navigator
agents, `benchmark nav`, `viz episode` with decisions, and the bad inputs of the navigator."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from navigator_states import random_states
from tiny_configs import TINY_RUN, TINY_TWP
from trajwp.cli.main import main
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import save_checkpoint
from trajwp.models.cwp import CWP
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.predictor_config import CWPConfig, EncoderConfig
from trajwp.models.ten import TEN
from trajwp.models.twp import TWP
from trajwp.models.weights import WEIGHTS_FILE
from trajwp.nav.nav_state import collate_states
from trajwp.nav.navigator import NavigatorActingConfig, thresholded_choice
from trajwp.nav.policies import erring_teacher_choice, oracle_stop_choice


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def navigator_run(small_dataset, tmp_path_factory):
    """A tiny navigator trained on an untrained tiny TWP (and a CWP for the `cwp` agent's run)."""
    data, _ = small_dataset
    root = tmp_path_factory.mktemp("navigator")
    torch.manual_seed(0)  # the untrained models' candidates, whatever ran before in this process
    save_checkpoint(root / "twp", "twp", TWP(TINY_TWP))
    save_checkpoint(root / "cwp", "cwp", CWP(CWPConfig(encoder=EncoderConfig(rgb="none", image_size=16, hidden=32))))
    config = root / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY_RUN))
    args = ["train", "ten", "--data", str(data), "--twp", str(root / "twp"), "--config", str(config)]
    args += [
        "--episodes",
        "2",
        "--epochs",
        "1",
        "--dagger-rounds",
        "1",
        "--dagger-episodes",
        "1",
        "--val-episodes",
        "1",
    ]
    assert main([*args, "--out", str(root / "run")]) == 0
    return data, root, args


@pytest.mark.slow
def test_train_ten_writes_a_resumable_run(navigator_run, capsys):
    _, root, args = navigator_run
    run = root / "run"
    for name in ("model.safetensors", "config.json", "trainer.pt", "log.csv"):
        assert (run / name).is_file(), name
    rows = list(csv.DictReader((run / "log.csv").open()))
    assert [r["stage"] for r in rows] == ["stage1", "dagger0"]
    # each stage's navigator kept, loadable on its own; the last stage's is the run's
    from trajwp.nav.navigator_checkpoint import load_bundle

    final, first = load_bundle(run).ten.state_dict(), load_bundle(run / "stages" / "stage1").ten.state_dict()
    last = load_bundle(run / "stages" / "dagger0").ten.state_dict()
    assert all(torch.equal(final[k], last[k]) for k in final)
    assert not all(torch.equal(final[k], first[k]) for k in final)
    assert {"train_loss", "train_accuracy", "val_sr", "val_spl"} <= set(rows[0])
    assert len(list((run / "cache" / "expert").glob("*.pt"))) == 2
    config = json.loads((run / "config.json").read_text())
    assert config["model"] == "ten" and Path(config["twp"]) == root / "twp"
    assert main([*args, "--out", str(run)]) == 2  # a finished run is not overwritten
    assert "already holds a run" in capsys.readouterr().err
    before = (run / "log.csv").read_text()
    assert main([*args, "--out", str(run), "--resume"]) == 0
    assert (run / "log.csv").read_text() == before  # nothing redone, nothing duplicated


@pytest.mark.slow
def test_eval_nav_with_the_navigator_resumes_and_records_decisions(navigator_run, tmp_path, capsys):
    data, root, _ = navigator_run
    out = tmp_path / "eval"
    args = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "twp", "--ckpt", str(root / "run")]
    args += ["--episodes", "2", "--resolution", "32", "--out", str(out), "--json"]
    assert main(args) == 0
    rows = _lines(out / "episodes.jsonl")
    assert len(rows) == 2
    for row in rows:
        assert 1 <= len(row["decisions"]) <= 4  # max_decisions 3, then STOP
        executed = sum(len(a["trajectory"]) for a in row["actions"] if isinstance(a, dict))
        assert row["steps"] == executed + sum(1 for a in row["actions"] if not isinstance(a, dict))
    capsys.readouterr()
    assert main(args) == 0
    assert len(_lines(out / "episodes.jsonl")) == 2
    picture = tmp_path / "decisions.png"
    viz = ["viz", "episode", "--data", str(data), "--split", "val_unseen", "--episode", str(rows[0]["episode_id"])]
    assert main([*viz, "--run", str(out), "--out", str(picture)]) == 0
    assert picture.stat().st_size > 10_000


@pytest.mark.slow
def test_eval_nav_teacher_acts_on_the_teachers_choices_under_a_cap(navigator_run, tmp_path, capsys):
    """``--teacher``: the navigator takes its teacher's choice, which STOPs only within 1.5 m (geodesic) of
    the goal; ``--max-decisions`` caps the decisions; both are recorded in summary.json."""
    data, root, _ = navigator_run
    out = tmp_path / "teacher"
    args = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "twp", "--ckpt", str(root / "run")]
    args += ["--episodes", "3", "--resolution", "32", "--teacher", "--max-decisions", "2", "--out", str(out)]
    assert main(args) == 0
    for row in _lines(out / "episodes.jsonl"):
        assert 1 <= len(row["decisions"]) <= 2
        last = row["decisions"][-1]
        if last["chosen"] == 0 and last["ghosts"]:  # the teacher's STOP (with no ghost, STOP is all it has)
            assert row["ne"] <= 1.5 + 1e-6  # the geodesic distance to the goal where it stopped
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["teacher"] is True and summary["config"]["max_decisions"] == 2
    erring = tmp_path / "erring"
    assert main([*args[: args.index("--out")], "--teacher-errors", "0.5", "--out", str(erring)]) == 0
    assert json.loads((erring / "summary.json").read_text())["config"]["teacher_errors"] == 0.5
    without = [a for a in args[: args.index("--out")] if a != "--teacher"]
    assert main([*without, "--teacher-errors", "0.5", "--out", str(tmp_path / "without")]) == 2
    assert "teacher_errors" in capsys.readouterr().err
    kept = tmp_path / "kept"
    assert main([*args[: args.index("--out")], "--teacher-path-weight", "1", "--out", str(kept)]) == 0
    assert json.loads((kept / "summary.json").read_text())["config"]["teacher_path_weight"] == 1.0
    assert main([*without, "--teacher-path-weight", "1", "--out", str(tmp_path / "without_teacher")]) == 2
    assert "teacher_path_weight" in capsys.readouterr().err
    refused = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "oracle", "--teacher"]
    assert main([*refused, "--out", str(tmp_path / "oracle")]) == 2
    assert "teacher" in capsys.readouterr().err


def test_eval_nav_oracle_stop_stops_only_where_the_teacher_stops(navigator_run, tmp_path, capsys):
    """``--oracle-stop``: the navigator chooses its own ghosts and STOPs only where its teacher would
    (within 1.5 m, geodesic, of the goal); it is refused with ``--teacher`` and for an agent that is not a
    navigator."""
    data, root, _ = navigator_run
    out = tmp_path / "oracle_stop"
    args = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "twp", "--ckpt", str(root / "run")]
    args += ["--episodes", "3", "--resolution", "32", "--max-decisions", "4"]
    assert main([*args, "--oracle-stop", "--out", str(out)]) == 0
    for row in _lines(out / "episodes.jsonl"):
        chosen = [d["chosen"] for d in row["decisions"]]
        assert 0 not in chosen[:-1]
        if chosen[-1] == 0 and row["decisions"][-1]["ghosts"]:  # (with no ghost left, STOP is all it has)
            assert row["ne"] <= 1.5 + 1e-6  # the geodesic distance to the goal where it stopped
    assert json.loads((out / "summary.json").read_text())["config"]["oracle_stop"] is True
    assert main([*args, "--oracle-stop", "--teacher", "--out", str(tmp_path / "both")]) == 2
    assert "oracle_stop" in capsys.readouterr().err
    refused = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "oracle", "--oracle-stop"]
    assert main([*refused, "--out", str(tmp_path / "oracle")]) == 2
    err = capsys.readouterr().err
    assert "oracle_stop" in err or "--oracle-stop" in err


def test_eval_nav_stop_threshold_is_recorded_and_refused_where_nothing_stops_on_tens_stop(
    navigator_run, tmp_path, capsys
):
    """``--stop-threshold P`` overrides the run's and is recorded; it is refused outside (0, 1), with
    ``--teacher`` or ``--oracle-stop`` (their STOPs are not TEN's), and for an agent that is not a navigator."""
    data, root, _ = navigator_run
    args = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "twp", "--ckpt", str(root / "run")]
    args += ["--episodes", "2", "--resolution", "32", "--max-decisions", "3"]
    out = tmp_path / "threshold"
    assert main([*args, "--stop-threshold", "0.9", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["config"]["stop_threshold"] == 0.9
    for extra in (["--stop-threshold", "1.0"], ["--stop-threshold", "0.9", "--teacher"]):
        assert main([*args, *extra, "--out", str(tmp_path / "refused")]) == 2
        assert "stop_threshold" in capsys.readouterr().err
    refused = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "oracle"]
    assert main([*refused, "--stop-threshold", "0.9", "--out", str(tmp_path / "oracle")]) == 2
    assert "stop_threshold" in capsys.readouterr().err


def test_a_stop_threshold_stops_exactly_at_or_above_it():
    """STOP's softmax probability against the threshold: [2, 1, -inf, 0] gives STOP
    e^2 / (e^2 + e + 1) = 0.665, so STOP at 0.6 and without a threshold, slot 1 (the best ghost) at 0.7;
    [0, 1, 0.5] gives STOP 1 / (1 + e + e^0.5) = 0.186, the largest logit a ghost's, so STOP at 0.15;
    without a ghost, STOP at any threshold."""
    logits = torch.tensor([2.0, 1.0, float("-inf"), 0.0])
    stop = float(np.exp(2) / (np.exp(2) + np.exp(1) + 1))
    assert abs(float(torch.softmax(logits, 0)[0]) - stop) < 1e-6 and 0.6 < stop < 0.7
    assert thresholded_choice(logits, None) == 0
    assert thresholded_choice(logits, 0.6) == 0
    assert thresholded_choice(logits, 0.7) == 1
    below = torch.tensor([0.0, 1.0, 0.5])
    assert 0.15 < float(torch.softmax(below, 0)[0]) < 0.2
    assert thresholded_choice(below, None) == 1 and thresholded_choice(below, 0.2) == 1
    assert thresholded_choice(below, 0.15) == 0  # STOP below the largest logit, above the threshold
    assert thresholded_choice(torch.tensor([1.0, float("-inf")]), 0.99) == 0
    with pytest.raises(TrajwpError, match="stop_threshold"):
        NavigatorActingConfig(stop_threshold=1.0)


def test_oracle_stop_choice_takes_the_teachers_stop_and_otherwise_tens_best_ghost():
    torch.manual_seed(0)
    config = TENConfig(hidden=16, heads=2, layers=1, node_feature_dim=8, map_feature_dim=6, metric_grid=5)
    ten = TEN(replace(config, text=TextConfig(vocab_size=50)))
    ten.eval()
    choose = oracle_stop_choice(ten)
    for state, text, tokens in random_states(6):
        with torch.no_grad():
            logits = ten(collate_states([state], [text], [tokens]))["logits"][0]
        ghosts = logits.clone()
        ghosts[0] = float("-inf")
        assert choose(state | {"target": 0}, text, tokens) == 0
        ghost_target = int(np.nonzero(state["candidate_mask"][1:])[0][0]) + 1
        assert choose(state | {"target": ghost_target}, text, tokens) == int(ghosts.argmax()) != 0


def test_the_erring_teacher_takes_another_candidate_at_the_share_of_decisions_it_is_given():
    states = [state for state, _, _ in random_states(6)]
    for state in states:
        label = int(np.flatnonzero(state["candidate_mask"])[-1])
        state["target"] = label
        never = erring_teacher_choice(0.0, seed=3)
        assert all(never(state, "", None) == label for _ in range(20))
        always = erring_teacher_choice(0.999999, seed=3)
        picks = [always(state, "", None) for _ in range(50)]
        assert all(state["candidate_mask"][p] and p != label for p in picks)  # another candidate, every time
    # about the share asked for, the same draws for the same seed, and the label when it is all there is
    state = states[0]
    choose = erring_teacher_choice(0.3, seed=1)
    draws = [choose(state, "", None) for _ in range(2000)]
    assert abs(np.mean(np.array(draws) != state["target"]) - 0.3) < 0.04  # 2000 draws: 4 sd ~ 0.04
    again = erring_teacher_choice(0.3, seed=1)
    assert [again(state, "", None) for _ in range(2000)] == draws
    alone = state | {"candidate_mask": np.eye(len(state["candidate_mask"]), dtype=bool)[0], "target": 0}
    assert erring_teacher_choice(0.999999, seed=0)(alone, "", None) == 0


@pytest.mark.slow
def test_benchmark_nav_writes_the_tables_and_figure_5(navigator_run, tmp_path):
    data, root, _ = navigator_run
    out = tmp_path / "bench"
    args = ["benchmark", "nav", "--data", str(data), "--agent", f"twp={root / 'run'}", "--agent"]
    args += [f"twp-no-guidance={root / 'run'}", "--episodes", "1", "--resolution", "32", "--sweep", "0", "3"]
    assert main([*args, "--out", str(out)]) == 0
    table3 = (out / "table3.md").read_text()
    assert "paper: TWP + TEN (R2R-CE)" in table3 and "| twp |" in table3
    table4 = (out / "table4.md").read_text()
    assert "w/o TSDF (`twp-no-guidance`)" in table4 and "4.67 / 67.1 / 59.2 / 50.7 / 0.05" in table4
    assert (out / "figure5.png").stat().st_size > 5_000
    result = json.loads((out / "nav_benchmark.json").read_text())
    assert {"twp_val_seen", "twp_val_unseen", "twp_val_unseen_guided_first_0", "twp_val_unseen_guided_last_3"} <= set(
        result["runs"]
    )
    assert result["runs"]["twp_val_unseen_guided_first_3"]["guidance_steps"] == 3


@pytest.mark.slow
def test_navigator_bad_inputs_get_one_line_and_exit_2(navigator_run, tmp_path, capsys):
    data, root, _ = navigator_run
    base = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--episodes", "1", "--resolution", "32"]
    cases = [
        (["--agent", "twp", "--out", str(tmp_path / "a")], "needs --ckpt"),
        (["--agent", "teleport", "--out", str(tmp_path / "b")], "unknown agent 'teleport'"),
        (["--agent", "twp", "--ckpt", str(tmp_path / "none"), "--out", str(tmp_path / "c")], "not a navigator run"),
        (
            ["--agent", "twp-no-ten", "--ckpt", str(root / "run"), "--out", str(tmp_path / "d")],
            "without the trajectory",
        ),
        (["--agent", "cwp", "--ckpt", str(root / "run"), "--out", str(tmp_path / "e")], "names a CWP checkpoint"),
    ]
    wide = tmp_path / "wide"
    wide.mkdir()
    for name in ("model.safetensors", "config.json"):
        (wide / name).write_bytes((root / "run" / name).read_bytes())
    config = json.loads((wide / "config.json").read_text())
    config["config"]["node_feature_dim"] = 64
    (wide / "config.json").write_text(json.dumps(config))
    cases.append((["--agent", "twp", "--ckpt", str(wide), "--out", str(tmp_path / "f")], "'config.node_feature_dim'"))
    for extra, message in cases:
        assert main(base + extra) == 2, extra
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    not_bert = tmp_path / "gpt"
    not_bert.mkdir()
    (not_bert / "config.json").write_text(json.dumps({"model_type": "gpt2"}))
    args = ["train", "ten", "--data", str(data), "--twp", str(root / "twp"), "--text", "bert"]
    assert main([*args, "--text-weights", str(not_bert), "--out", str(tmp_path / "g")]) == 2
    assert "not a BERT-family" in capsys.readouterr().err
    assert (
        main(["train", "ten", "--data", str(data), "--twp", str(tmp_path / "none"), "--out", str(tmp_path / "h")]) == 2
    )
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.slow
def test_the_cache_keeps_the_teachers_goal_distances_and_soft_targets_and_the_distance_loss_need_them(
    navigator_run, tmp_path, capsys
):
    _, root, args = navigator_run
    files = sorted((root / "run" / "cache" / "expert").glob("*.pt"))
    states = [s for f in files for s in torch.load(f, weights_only=False)["states"]]
    for state in states:  # the label is the distances' choice: STOP within 1.5 m (or with no reachable
        distance = state["goal_distance"]  # ghost), else a nearest ghost
        ghosts = np.where(state["node_kind"] == 3, distance, np.inf)
        assert (state["target"] == 0) == (distance[0] <= 1.5 or np.isinf(ghosts).all())
        if state["target"] != 0:  # (compared by distance: float32 may round a near tie to equals)
            assert state["node_kind"][state["target"]] == 3 and distance[state["target"]] == ghosts.min()
        assert np.isinf(distance[~state["candidate_mask"]]).all()  # the visited nodes are no candidates
        assert np.isfinite(distance[0]) and (distance[state["candidate_mask"]] >= 0).all()  # inf: unreachable

    def with_config(name: str, train: dict, model: dict) -> list[str]:
        config = tmp_path / f"{name}.yaml"
        fields = TINY_RUN | {"train": TINY_RUN["train"] | train, "model": TINY_RUN.get("model", {}) | model}
        config.write_text(yaml.safe_dump(fields))
        return [*args[: args.index("--config")], "--config", str(config), *args[args.index("--config") + 2 :]]

    # soft targets and the goal-distance regression together, both reading the cached distances
    soft_fields = {"soft_targets": 0.5, "distance_loss": 1.0, "stop_radius": 2.5}  # the relabelled STOPs too
    soft = with_config("soft", soft_fields, {"goal_distance_head": True})
    headless = with_config("headless", {"distance_loss": 1.0}, {})
    assert main([*headless, "--out", str(tmp_path / "headless")]) == 2
    assert "NavigatorTrainConfig.distance_loss must be 0 unless" in capsys.readouterr().err
    for name, strip in (("soft", False), ("old", True)):
        cache = tmp_path / name / "cache" / "expert"
        cache.mkdir(parents=True)
        for file in files:
            data = torch.load(file, weights_only=False)
            if strip:
                data["states"] = [{k: v for k, v in s.items() if k != "goal_distance"} for s in data["states"]]
            torch.save(data, cache / file.name)
    assert main([*soft, "--out", str(tmp_path / "soft")]) == 0
    assert main([*soft, "--out", str(tmp_path / "old")]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'old' / 'cache' / 'expert' / files[0].name}: train.soft_targets" in err, err


@pytest.mark.slow
def test_a_cache_built_with_other_settings_is_refused_even_linked_and_one_without_a_record_is_read(
    navigator_run, tmp_path, capsys, caplog
):
    """The run's expert cache records what built it (the TWP by its weights, the mode, the seed...); a
    run with another seed refuses it, linked into its folder, naming the field and both values."""
    from trajwp.models.checkpoint import checkpoint_identity
    from trajwp.train.decision_cache import CACHE_RECORD, claim_cache

    _, root, args = navigator_run
    expert = root / "run" / "cache" / "expert"
    record = json.loads((expert / CACHE_RECORD).read_text())
    assert record["twp"] == checkpoint_identity(root / "twp") and record["cwp"] is None
    assert (record["mode"], record["beta"], record["seed"]) == ("expert", 1.0, 0)
    dagger = json.loads((root / "run" / "cache" / "dagger_0" / CACHE_RECORD).read_text())
    assert (dagger["mode"], dagger["beta"]) == ("dagger", 0.75)  # train.teacher_base: stage 1 is no iteration
    config = tmp_path / "seed1.yaml"
    config.write_text(yaml.safe_dump(TINY_RUN | {"train": TINY_RUN["train"] | {"seed": 1}}))
    (tmp_path / "seed1" / "cache").mkdir(parents=True)
    (tmp_path / "seed1" / "cache" / "expert").symlink_to(expert)
    seeded = [*args[: args.index("--config")], "--config", str(config), *args[args.index("--config") + 2 :]]
    assert main([*seeded, "--out", str(tmp_path / "seed1")]) == 2
    err = capsys.readouterr().err
    assert "this decision cache was built with seed = 0, and this run builds with 1" in err, err
    # train.cache_seed: a seed sweep on the one cache (its own initialisation, shuffling and draws)
    shared = tmp_path / "seed1_shared"
    config.write_text(yaml.safe_dump(TINY_RUN | {"train": TINY_RUN["train"] | {"seed": 1, "cache_seed": 0}}))
    (shared / "cache").mkdir(parents=True)
    (shared / "cache" / "expert").symlink_to(expert)
    assert main([*seeded, "--out", str(shared)]) == 0, capsys.readouterr().err
    assert json.loads((expert / CACHE_RECORD).read_text())["seed"] == 0  # the cache as it was
    assert (shared / WEIGHTS_FILE).read_bytes() != (root / "run" / WEIGHTS_FILE).read_bytes()
    # another TWP's weights: the first field that differs is named by its dotted key
    other = record | {"twp": record["twp"] | {"weights_sha256": "0" * 64}}
    with pytest.raises(TrajwpError, match=r"twp\.weights_sha256"):
        claim_cache(expert, other)
    legacy = tmp_path / "legacy"  # decisions recorded before records were kept: read, not checked
    legacy.mkdir()
    (legacy / "3.pt").write_bytes(next(expert.glob("*.pt")).read_bytes())
    claim_cache(legacy, record)
    assert not (legacy / CACHE_RECORD).exists() and "not checked" in caplog.text


@pytest.mark.slow
def test_a_merged_dataset_reuses_the_benchmarks_cache_for_its_first_episodes_and_only_those(
    navigator_run, tmp_path, capsys
):
    """`train ten --cache-from` links the episodes another run cached as this run would record them (a
    merged dataset's first dataset keeps its ids and tokens) and runs the rest; a file of another
    episode under the same id is run again, and a cache of other settings is refused, naming the field."""
    from trajwp.data.dataset import DatasetConfig, generate_dataset
    from trajwp.data.dataset_merge import merge_datasets
    from trajwp.sim.episodes import read_split
    from trajwp.train.decision_cache import CACHE_RECORD, reuse_cached_episodes

    data, root, args = navigator_run
    expert = root / "run" / "cache" / "expert"
    cached = sorted(int(f.stem) for f in expert.glob("*.pt"))
    config = DatasetConfig(
        train_scenes=1, val_unseen_scenes=1, episodes_per_scene=2, val_seen_per_scene=1, seed=5, two_storey_share=0.0
    )
    generate_dataset(tmp_path / "other", config, workers=1)
    merge_datasets(tmp_path / "merged", [data, tmp_path / "other"])
    merged_ids = [e.episode_id for e in read_split(tmp_path / "merged" / "train" / "train.json.gz").episodes]
    assert merged_ids[: len(cached)] == cached  # the benchmark's episodes first, with their ids
    run = [*args[: args.index("--data")], "--data", str(tmp_path / "merged"), *args[args.index("--data") + 2 :]]
    for flag, value in (("--episodes", str(len(cached) + 1)), ("--dagger-rounds", "0"), ("--val-episodes", "0")):
        run[run.index(flag) + 1] = value
    out = tmp_path / "run"
    assert main([*run, "--out", str(out), "--cache-from", str(expert)]) == 0
    mine = out / "cache" / "expert"
    for episode_id in cached:  # the very files, not a recording of them
        assert (mine / f"{episode_id}.pt").samefile(expert / f"{episode_id}.pt")
    new = mine / f"{merged_ids[len(cached)]}.pt"
    assert new.exists() and not any(new.samefile(f) for f in expert.glob("*.pt"))  # recorded by this run
    assert (
        json.loads((mine / CACHE_RECORD).read_text())["split_sha256"]
        != json.loads((expert / CACHE_RECORD).read_text())["split_sha256"]
    )
    record = json.loads((mine / CACHE_RECORD).read_text())
    vocab = read_split(tmp_path / "merged" / "train" / "train.json.gz").vocab
    swapped = tmp_path / "swapped"  # another episode's decisions under the first id: not that episode's
    swapped.mkdir()
    (swapped / CACHE_RECORD).write_text((expert / CACHE_RECORD).read_text())
    shutil.copy(expert / f"{cached[1]}.pt", swapped / f"{cached[0]}.pt")
    target = tmp_path / "target"
    target.mkdir()
    assert reuse_cached_episodes([swapped], target, record, str(tmp_path / "merged"), "train", cached, vocab) == 0
    other = tmp_path / "other_seed_cache"
    other.mkdir()
    (other / CACHE_RECORD).write_text(json.dumps(json.loads((expert / CACHE_RECORD).read_text()) | {"seed": 1}))
    with pytest.raises(TrajwpError, match="built with seed = 1, and this run builds with 0"):
        reuse_cached_episodes([other], target, record, str(tmp_path / "merged"), "train", cached, vocab)
    assert main([*run, "--out", str(tmp_path / "missing"), "--cache-from", str(tmp_path / "nothing")]) == 2
    assert "nothing: not a decision-cache folder (--cache-from)" in capsys.readouterr().err
    assert not (tmp_path / "missing").exists()  # refused before the run folder is claimed


def test_relabel_stops_labels_stop_within_the_radius_and_keeps_every_other_label():
    """Own distances 1.0 (already STOP), 2.0, 2.5 and 3.5 m: at 2.5 m the second and third become STOP,
    the fourth keeps its ghost; a radius below the teacher's is refused."""
    from trajwp.train.cached_labels import relabel_stops
    from trajwp.train.navigator_train_config import NavigatorTrainConfig

    items = [
        ({"target": target, "goal_distance": np.array([own, 9.0, 8.0])}, "", None)
        for target, own in ((0, 1.0), (1, 2.0), (2, 2.5), (2, 3.5))
    ]
    assert relabel_stops(items, 2.5) == 2
    assert [s["target"] for s, _, _ in items] == [0, 0, 0, 2]
    assert relabel_stops(items, 2.5) == 0  # (again: nothing left to change)
    with pytest.raises(TrajwpError, match="stop_radius"):
        NavigatorTrainConfig(stop_radius=1.0)  # below the teacher's 1.5 m


def test_an_empty_instruction_is_an_error_naming_the_episode(small_dataset):
    from dataclasses import replace

    from trajwp.nav.navigator import Navigator
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.episodes import EpisodeError, read_split, resolve_scene

    data, _ = small_dataset
    episode = read_split(Path(data) / "val_unseen" / "val_unseen.json.gz").episodes[0]
    sim = EmbeddedSimulator.from_path(resolve_scene(episode.scene_id, Path(data), episode.episode_id))
    navigator = Navigator(
        TWP(TINY_TWP),
        lambda state, instruction, tokens: 0,
        vocab=read_split(Path(data) / "train" / "train.json.gz").vocab,
    )
    with pytest.raises(EpisodeError, match=f"episode {episode.episode_id}: the instruction is empty"):
        navigator.reset(replace(episode, instruction_text="   "), sim)


@pytest.mark.slow
def test_eval_overrides_the_guidance_of_its_navigator_and_not_of_the_shared_twp(navigator_run):
    from trajwp.eval.harness import EvalConfig
    from trajwp.nav.policies import make_policy

    _, root, _ = navigator_run
    plain = make_policy("twp", checkpoint=str(root / "run"))
    assert plain.guidance == TINY_TWP.guidance
    ten_steps = make_policy("twp", checkpoint=str(root / "run"), guidance_step=5.0, guidance_substeps=10)
    assert (ten_steps.guidance.step, ten_steps.guidance.substeps) == (5.0, 10)
    assert ten_steps.guidance.steps == TINY_TWP.guidance.steps  # what is not overridden stays the TWP's
    assert ten_steps.twp.config.guidance == TINY_TWP.guidance
    with pytest.raises(TrajwpError, match="guidance_substeps"):
        EvalConfig(agent="oracle", guidance_substeps=10)


@pytest.mark.slow
def test_eval_keeps_the_guidance_its_navigator_run_acts_with_unless_told_otherwise(navigator_run, tmp_path):
    from trajwp.nav.policies import make_policy

    _, root, _ = navigator_run
    run = tmp_path / "ten_steps"
    shutil.copytree(root / "run", run, ignore=shutil.ignore_patterns("cache", "stages"))
    config = json.loads((run / "config.json").read_text())
    config["agent"] |= {"guidance_step": 5.0, "guidance_substeps": 10}
    (run / "config.json").write_text(json.dumps(config))
    own = make_policy("twp", checkpoint=str(run))
    assert (own.guidance.step, own.guidance.substeps) == (5.0, 10)
    told = make_policy("twp", checkpoint=str(run), guidance_step=2.0)
    assert (told.guidance.step, told.guidance.substeps) == (2.0, 10)  # the run's substeps kept


@pytest.mark.slow
def test_train_ten_under_torchrun_with_two_gloo_processes(navigator_run, tmp_path):
    import subprocess
    import sys

    data, root, _ = navigator_run
    config = root / "tiny.yaml"
    out = tmp_path / "ddp"
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "-m", "trajwp.cli.main"]
    command += ["train", "ten", "--data", str(data), "--twp", str(root / "twp"), "--config", str(config)]
    command += ["--episodes", "3", "--epochs", "1", "--dagger-rounds", "0", "--val-episodes", "0", "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = list(csv.DictReader((out / "log.csv").open()))
    assert [r["stage"] for r in rows] == ["stage1"]  # one process writes
    assert len(list((out / "cache" / "expert").glob("*.pt"))) == 3  # the processes shared the episodes
    assert done.stdout.count("wrote ") == 1


@pytest.mark.slow
def test_the_navigator_runs_episodes_that_change_floor(navigator_run, tmp_path):
    from dataclasses import replace

    from trajwp.data.dataset import DatasetConfig, generate_dataset
    from trajwp.sim.episodes import read_split, write_split

    small, root, _ = navigator_run
    data = tmp_path / "houses"
    generate_dataset(
        data, DatasetConfig(train_scenes=1, val_unseen_scenes=1, episodes_per_scene=24, two_storey_share=1.0, seed=3), 2
    )
    episodes = read_split(data / "val_unseen" / "val_unseen.json.gz").episodes
    upstairs = [e for e in episodes if abs(e.goal_position[1] - e.start_position[1]) > 1.0]
    assert upstairs
    # In the navigator's vocabulary (its train split's), the floor-changing episodes first.
    vocab = read_split(small / "train" / "train.json.gz").vocab
    episodes = [replace(e, instruction_tokens=tuple(vocab.encode(e.instruction_text))) for e in upstairs + episodes]
    write_split(data / "val_unseen" / "val_unseen.json.gz", list({e.episode_id: e for e in episodes}.values()), vocab)
    out = tmp_path / "eval"
    args = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "twp", "--ckpt", str(root / "run")]
    assert main([*args, "--out", str(out), "--resolution", "32", "--episodes", "3"]) == 0
    rows = _lines(out / "episodes.jsonl")
    assert len(rows) == 3 and all(0.0 <= r["ndtw"] <= 1.0 and r["steps"] >= 1 for r in rows)
    # Every point of every path stands on the house's surfaces at their height: on the upper floor and the
    # stairs too, not at the ground floor's height.
    from trajwp.sim.config import AgentConfig
    from trajwp.sim.navigable_space import build_pathfinder
    from trajwp.sim.scene_io import load_scene

    pathfinder = build_pathfinder(load_scene(data / upstairs[0].scene_id), AgentConfig())
    points = [p for r in rows for p in r["path"]]
    assert all(pathfinder.is_navigable(p) for p in points)
    # Whether a barely trained navigator climbs is up to its floating point; the execution of a
    # trajectory that climbs is not: the episode's own reference path, executed as one trajectory the way
    # the navigator's chosen ones are, ends upstairs, every point on the surfaces at their height.
    from trajwp.nav.actions import STOP, TrajectoryAction
    from trajwp.nav.episode_runner import make_simulator, run_episode
    from trajwp.sim.episodes import read_ground_truth

    truth = read_ground_truth(data / "val_unseen" / "val_unseen_gt.json.gz")[upstairs[0].episode_id]

    class ReferencePath:
        def reset(self, episode, simulator):
            self.plan = [TrajectoryAction(np.asarray(truth.locations, np.float64)[1:]), STOP]

        def act(self, observation):
            return self.plan.pop(0)

    sim = make_simulator(data / upstairs[0].scene_id, resolution=16)
    row = run_episode(sim, ReferencePath(), upstairs[0], truth)
    climbed = [p for p in row["path"] if abs(p[1] - upstairs[0].start_position[1]) > 1.0]
    assert row["sr"] == 1.0 and row["called_stop"]
    assert climbed and all(pathfinder.is_navigable(p) for p in row["path"])
    assert abs(row["path"][-1][1] - upstairs[0].goal_position[1]) < 0.3  # on the goal's storey


@pytest.mark.slow
def test_the_navigator_reads_the_words_whatever_vocabulary_the_file_holds(navigator_run, tmp_path, capsys):
    """The same episodes written under a permuted vocabulary (every token id changed) give the same
    actions: the navigator tokenises the text with its own vocabulary, never the file's ids."""
    import random
    from dataclasses import replace

    from trajwp.sim.episodes import InstructionVocab, read_split, write_split

    data, root, _ = navigator_run
    run = root / "run"
    assert InstructionVocab.read(run / "vocab.json") == read_split(data / "train" / "train.json.gz").vocab
    split = read_split(data / "val_unseen" / "val_unseen.json.gz")
    words = list(split.vocab.word_list[2:])
    random.Random(0).shuffle(words)
    permuted = InstructionVocab((*split.vocab.word_list[:2], *words))
    copy = tmp_path / "permuted"
    shutil.copytree(data, copy)
    episodes = [replace(e, instruction_tokens=tuple(permuted.encode(e.instruction_text))) for e in split.episodes]
    assert episodes[0].instruction_tokens != split.episodes[0].instruction_tokens
    write_split(copy / "val_unseen" / "val_unseen.json.gz", episodes, permuted)
    rows = {}
    for name, folder in (("original", data), ("permuted", copy)):
        argv = ["eval", "nav", "--data", str(folder), "--split", "val_unseen", "--agent", "twp", "--ckpt", str(run)]
        assert main([*argv, "--out", str(tmp_path / name), "--resolution", "32", "--episodes", "2"]) == 0
        rows[name] = [(r["episode_id"], r["actions"], r["path"]) for r in _lines(tmp_path / name / "episodes.jsonl")]
    assert rows["original"] == rows["permuted"]
    capsys.readouterr()
    # What the word encoder reads: the navigator's own ids for the text, whatever ids the file holds.
    from trajwp.nav.navigator_checkpoint import load_bundle
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.episodes import resolve_scene

    bundle = load_bundle(run)
    navigator = bundle.navigator()
    sim = EmbeddedSimulator.from_path(resolve_scene(episodes[0].scene_id, copy, episodes[0].episode_id))
    for original, rewritten in zip(split.episodes[:3], episodes[:3], strict=True):
        navigator.reset(rewritten, sim)
        assert navigator.tokens.tolist() == bundle.vocab.encode(original.instruction_text)
    share = bundle.vocab.unknown_share([e.instruction_text for e in split.episodes[:2]])
    assert 0.0 < share < 1.0  # val_unseen's words that the two train scenes never used
    for name in ("original", "permuted"):
        assert json.loads((tmp_path / name / "summary.json").read_text())["unknown_words"] == round(share, 4)


def test_a_navigator_refuses_a_vocabulary_of_another_size(navigator_run, tmp_path):
    from trajwp.errors import TrajwpError
    from trajwp.nav.navigator_checkpoint import load_bundle
    from trajwp.sim.episodes import InstructionVocab

    _, root, _ = navigator_run
    run = tmp_path / "run"
    shutil.copytree(root / "run", run, ignore=shutil.ignore_patterns("cache"))
    InstructionVocab(("<PAD>", "<UNK>", "walk")).write(run / "vocab.json")
    with pytest.raises(TrajwpError, match="3 words, but the navigator's word encoder has"):
        load_bundle(run, twp=root / "twp")
    (run / "vocab.json").unlink()
    with pytest.raises(TrajwpError, match=r"has no vocab\.json"):
        load_bundle(run, twp=root / "twp")


def test_words_the_navigator_does_not_know_are_counted_and_warned_of(navigator_run, tmp_path, caplog):
    from dataclasses import replace

    from trajwp.eval.harness import unknown_word_share
    from trajwp.nav.policies import make_policy
    from trajwp.sim.episodes import read_split

    data, root, _ = navigator_run
    navigator = make_policy("twp", checkpoint=str(root / "run"))
    episodes = read_split(data / "train" / "train.json.gz").episodes[:2]
    with caplog.at_level("WARNING"):
        assert unknown_word_share(navigator, episodes) == 0.0  # the words of its own train split
        assert not caplog.records
        known = episodes[0].instruction_text.split()[:3]  # three known words and one unknown: 25 %
        odd = [replace(e, instruction_text=" ".join([*known, "zorblax"])) for e in episodes]
        assert unknown_word_share(navigator, odd) == pytest.approx(0.25)
    assert "25.0 % of the instructions' words are not in the navigator's vocabulary" in caplog.text
    assert unknown_word_share(make_policy("oracle"), odd) is None


def test_name_equals_run_arguments_are_parsed_once_each_and_only_allowed_names():
    from trajwp.cli.common import named_runs
    from trajwp.errors import TrajwpError

    assert named_runs(["twp=runs/a=b", "cwp=runs/c"], "--agent", ("twp", "cwp")) == {"twp": "runs/a=b", "cwp": "runs/c"}
    for items, message in (
        (["twp"], "expected NAME=RUN"),
        (["=runs/a"], "expected NAME=RUN"),
        (["twp="], "expected NAME=RUN"),
        (["twp=a", "twp=b"], "each name once"),
        (["teleport=a"], "NAME one of twp, cwp"),
    ):
        with pytest.raises(TrajwpError, match=message):
            named_runs(items, "--agent", ("twp", "cwp"))
