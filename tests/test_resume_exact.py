"""A resume is exact and is the same run: a `train ten` killed with 5 of its 6 expert episodes cached, or
with part of a DAgger round cached, ends with the weights of an unbroken run; a run killed between a
`log.csv` row and `trainer.pt` does not repeat the row; a resume with another setting is refused (one
line naming the field and both values), one that extends the run is recorded; and `eval nav` writes the
same rows whatever its worker count."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
import torch
import yaml
from safetensors.torch import load_file

from tiny_configs import CWP_TINY, QUICK, TINY_RUN, TINY_TWP
from trajwp.cli.main import main
from trajwp.models.checkpoint import save_checkpoint
from trajwp.models.twp import TWP
from trajwp.run_folder import trim_log

pytestmark = pytest.mark.slow

NAV_ARGS = ["--episodes", "6", "--epochs", "1", "--dagger-rounds", "1", "--dagger-episodes", "2"]
NAV_ARGS += ["--val-episodes", "0", "--workers", "2"]
AUGMENTED = {"paraphrases": 2, "feature_dropout": 0.25}  # their draws are part of what a resume repeats


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_file(run / "model.safetensors")


def _same_weights(a: Path, b: Path) -> bool:
    first, second = _weights(a), _weights(b)
    return first.keys() == second.keys() and all(torch.equal(first[k], second[k]) for k in first)


def _same(a, b) -> bool:
    """Deep equality of cached decisions (tensors bit for bit)."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if hasattr(a, "shape"):  # numpy
        return bool((a == b).all()) and a.shape == b.shape
    return a == b


def _cache(path: Path) -> dict:
    return torch.load(path, weights_only=False)


def _log(run: Path) -> list[tuple[str, str]]:
    return [(r.get("stage", ""), r["epoch"]) for r in csv.DictReader((run / "log.csv").open())]


@pytest.fixture(scope="module")
def unbroken(small_dataset, tmp_path_factory):
    """A tiny `train ten` run of 6 episodes and a DAgger round of 2, its rollouts in 2 workers, unbroken."""
    data, _ = small_dataset
    root = tmp_path_factory.mktemp("exact")
    torch.manual_seed(0)  # the untrained TWP's candidates, whatever ran before in this process
    save_checkpoint(root / "twp", "twp", TWP(TINY_TWP))
    config = root / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY_RUN | {"train": TINY_RUN["train"] | AUGMENTED}))
    args = ["train", "ten", "--data", str(data), "--twp", str(root / "twp"), "--config", str(config), *NAV_ARGS]
    assert main([*args, "--out", str(root / "unbroken")]) == 0
    assert len(list((root / "unbroken" / "cache" / "expert").glob("*.pt"))) == 6
    return data, root, args


def test_train_ten_resumed_from_5_of_6_expert_episodes_ends_with_the_unbroken_weights(unbroken, tmp_path):
    _, root, args = unbroken
    run = tmp_path / "killed"
    shutil.copytree(root / "unbroken", run)  # as a kill during the expert cache leaves it: 5 episodes, no state
    for name in ("trainer.pt", "log.csv"):
        (run / name).unlink()
    shutil.rmtree(run / "cache" / "dagger_0")
    (run / "cache" / "expert" / "6.pt").unlink()
    assert main([*args, "--out", str(run), "--resume"]) == 0
    # the last episode ran in this process (one left), the others in workers: the same decisions
    assert _same(_cache(run / "cache" / "expert" / "6.pt"), _cache(root / "unbroken" / "cache" / "expert" / "6.pt"))
    assert _same_weights(run, root / "unbroken")
    assert _log(run) == _log(root / "unbroken") == [("stage1", "1"), ("dagger0", "1")]


def test_train_ten_killed_between_a_log_row_and_its_state_in_dagger_resumes_exactly(unbroken, tmp_path, monkeypatch):
    import trajwp.train.navigator_training as navigator_training

    _, root, args = unbroken
    run = tmp_path / "killed"
    real_append = navigator_training.append_log_row

    def killed_after_the_dagger_row(path, row):
        real_append(path, row)
        if row["stage"] == "dagger0":  # the row is written, trainer.pt (and its progress) is not
            raise KeyboardInterrupt

    monkeypatch.setattr(navigator_training, "append_log_row", killed_after_the_dagger_row)
    assert main([*args, "--out", str(run)]) == 130
    monkeypatch.undo()
    assert _log(run) == [("stage1", "1"), ("dagger0", "1")]
    assert torch.load(run / "trainer.pt", weights_only=False)["progress"]["dagger_round"] == 0
    dagger = sorted((run / "cache" / "dagger_0").glob("*.pt"), key=lambda p: int(p.stem))
    assert len(dagger) == 2
    dagger[-1].unlink()  # as a kill when the round's first cache file appeared leaves it
    assert main([*args, "--out", str(run), "--resume"]) == 0
    rebuilt = dagger[-1].relative_to(run)
    assert _same(_cache(run / rebuilt), _cache(root / "unbroken" / rebuilt))
    assert _log(run) == [("stage1", "1"), ("dagger0", "1")]  # the row once
    assert _same_weights(run, root / "unbroken")  # the weights saved with the optimiser, not the newer file's


def test_train_ten_resume_refuses_another_setting_and_records_an_extension(unbroken, tmp_path, capsys):
    _, root, args = unbroken
    run = tmp_path / "run"
    shutil.copytree(root / "unbroken", run)
    config = (run / "config.json").read_text()
    changed = [*args[: args.index("--episodes") + 1], "3", *args[args.index("--episodes") + 2 :]]
    cases = [
        (changed, "train.episodes is 6 there, 3 here"),
        ([*args, "--seed", "5"], "train.seed is 0 there, 5 here"),
        ([*args, "--no-trajectory"], "model.trajectory_embedding is True there, False here"),
        ([*args, "--epochs", "2"], "train.epochs is 1 there, 2 here); it may not grow now: DAgger has begun"),
        ([*args, "--dagger-episodes", "3"], "train.dagger_episodes is 2 there, 3 here"),  # its round has run
    ]
    capsys.readouterr()
    for argv, message in cases:
        assert main([*argv, "--out", str(run), "--resume"]) == 2, argv[-4:]
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
        assert (run / "config.json").read_text() == config  # nothing rewritten
    assert main([*args, "--out", str(run), "--resume", "--dagger-rounds", "2"]) == 0  # one more round: accepted
    saved = json.loads((run / "config.json").read_text())
    assert saved["train"]["dagger_rounds"] == 2
    assert saved["resumed"][-1]["changed"] == {"train.dagger_rounds": [1, 2]}
    assert _log(run) == [("stage1", "1"), ("dagger0", "1"), ("dagger1", "1")]


def test_a_stage_1_run_goes_on_into_dagger_rounds_of_other_settings_on_the_students_own_choices(
    unbroken, tmp_path, capsys
):
    """Before its first round nothing has read DAgger's settings: a run trained without rounds resumes into
    rounds of any size, and with ``teacher_base: 0`` every rolled-out decision is the student's."""
    _, root, args = unbroken
    run = tmp_path / "stage1"
    stage1 = [*args[: args.index("--dagger-rounds") + 1], "0", *args[args.index("--dagger-rounds") + 2 :]]
    stage1 += ["--cache-from", str(root / "unbroken" / "cache" / "expert")]
    assert main([*stage1, "--out", str(run)]) == 0
    config = tmp_path / "own.yaml"
    own = yaml.safe_load(Path(args[args.index("--config") + 1]).read_text())
    config.write_text(yaml.safe_dump(own | {"train": own["train"] | {"teacher_base": 0.0}}))
    onward = [*stage1[: stage1.index("--config") + 1], str(config), *stage1[stage1.index("--config") + 2 :]]
    onward = [*onward, "--dagger-rounds", "1", "--dagger-episodes", "3", "--out", str(run), "--resume"]
    assert main(onward) == 0, capsys.readouterr().err
    saved = json.loads((run / "config.json").read_text())
    assert saved["resumed"][-1]["changed"] == {
        "train.dagger_episodes": [2, 3],
        "train.dagger_rounds": [0, 1],
        "train.teacher_base": [0.75, 0.0],
    }
    record = json.loads((run / "cache" / "dagger_0" / "cache.json").read_text())
    assert (record["mode"], record["beta"]) == ("dagger", 0.0)
    assert len(list((run / "cache" / "dagger_0").glob("*.pt"))) == 3
    assert _log(run) == [("stage1", "1"), ("dagger0", "1")]


def test_eval_nav_gives_the_same_rows_with_1_or_2_workers_and_an_extended_run(unbroken, tmp_path):
    data, root, _ = unbroken
    base = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "twp"]
    base += ["--ckpt", str(root / "unbroken"), "--resolution", "32"]

    def rows(out: Path) -> dict[int, dict]:
        lines = (out / "episodes.jsonl").read_text().splitlines()
        return {row["episode_id"]: row for row in map(json.loads, lines)}

    assert main([*base, "--episodes", "4", "--workers", "1", "--out", str(tmp_path / "one")]) == 0
    assert main([*base, "--episodes", "4", "--workers", "2", "--out", str(tmp_path / "two")]) == 0
    one, two = rows(tmp_path / "one"), rows(tmp_path / "two")
    assert len(one) == 4 and one == two  # every float of every episode
    mixed = tmp_path / "mixed"
    assert main([*base, "--episodes", "2", "--workers", "2", "--out", str(mixed)]) == 0
    assert main([*base, "--episodes", "4", "--workers", "1", "--out", str(mixed)]) == 0  # extended
    assert rows(mixed) == one


# -- the predictors ---------------------------------------------------------------------------------


def test_train_twp_killed_between_a_log_row_and_its_state_does_not_repeat_the_row(small_shards, tmp_path, monkeypatch):
    import trajwp.train.predictor_training as predictor_training
    from trajwp.train.predictor_training import train_predictor

    shards, _ = small_shards
    unbroken = train_predictor("cwp", shards, tmp_path / "unbroken", CWP_TINY, QUICK)
    real_save = predictor_training._save_run

    def killed_before_the_second_state(out, kind, model, cfg, shards, optimiser, schedule, epoch, *rest):
        if epoch == 2:  # epoch 2's row is in log.csv, its state is not
            raise KeyboardInterrupt
        real_save(out, kind, model, cfg, shards, optimiser, schedule, epoch, *rest)

    monkeypatch.setattr(predictor_training, "_save_run", killed_before_the_second_state)
    with pytest.raises(KeyboardInterrupt):
        train_predictor("cwp", shards, tmp_path / "run", CWP_TINY, QUICK)
    monkeypatch.undo()
    assert [e for _, e in _log(tmp_path / "run")] == ["1", "2"]
    resumed = train_predictor("cwp", shards, tmp_path / "run", CWP_TINY, QUICK, resume=True)
    assert [e for _, e in _log(tmp_path / "run")] == ["1", "2"]  # not 1 2 2
    assert resumed["train_loss"] == unbroken["train_loss"]
    assert _same_weights(tmp_path / "run", tmp_path / "unbroken")


def test_train_twp_resume_refuses_another_batch_size_seed_or_lr_and_records_more_epochs(small_shards, tmp_path, capsys):
    shards, _ = small_shards
    config = tmp_path / "tiny.yaml"
    train = {"epochs": 1, "batch_size": 8, "val_samples": 0, "calibration_samples": 8, "warmup_steps": 2}
    config.write_text(
        yaml.safe_dump({"model": {"encoder": {"image_size": 16, "hidden": 32, "layers": 1}}, "train": train})
    )
    run = tmp_path / "run"
    argv = ["train", "twp", "--model", "cwp", "--shards", str(shards), "--out", str(run), "--config", str(config)]
    assert main(argv) == 0
    saved = (run / "config.json").read_text()
    other_lr = tmp_path / "lr.yaml"
    other_lr.write_text(yaml.safe_dump({**yaml.safe_load(config.read_text()), "train": {**train, "lr": 1e-3}}))
    capsys.readouterr()
    cases = [
        ([*argv, "--batch-size", "4"], "train.batch_size is 8 there, 4 here"),
        ([*argv, "--seed", "3"], "train.seed is 0 there, 3 here"),
        ([*argv[:-1], str(other_lr)], "train.lr is 0.0005 there, 0.001 here"),
    ]
    for case, message in cases:
        assert main([*case, "--resume"]) == 2, case
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
        assert (run / "config.json").read_text() == saved  # the run's settings stay the run's
    assert main([*argv, "--resume", "--epochs", "2"]) == 0  # more epochs: the run goes on, recorded
    record = json.loads((run / "config.json").read_text())
    assert record["train"]["epochs"] == 2 and record["epoch"] == 2
    assert record["resumed"] == [{"after_epoch": 1, "after_step": 0, "changed": {"train.epochs": [1, 2]}}]
    assert [e for _, e in _log(run)] == ["1", "2"]
    assert main([*argv, "--resume", "--epochs", "2", "--epochs", "1"]) == 2  # and never shrinks
    assert "may only grow" in capsys.readouterr().err


def test_train_cwp_extended_under_a_constant_rate_ends_where_a_run_planned_that_long_ends(small_shards, tmp_path):
    """Issue 26's extendable schedule: one epoch, then resumed to two, under ``schedule: constant`` gives
    the weights of a two-epoch run; under the cosine decay the first epoch's rates depend on the planned
    length, so the same extension does not."""
    from dataclasses import replace

    from trajwp.train.predictor_training import _lr_factor, train_predictor

    shards, _ = small_shards
    constant = replace(QUICK, schedule="constant")
    planned = train_predictor("cwp", shards, tmp_path / "planned", CWP_TINY, constant)
    train_predictor("cwp", shards, tmp_path / "extended", CWP_TINY, replace(constant, epochs=1))
    extended = train_predictor("cwp", shards, tmp_path / "extended", CWP_TINY, constant, resume=True)
    assert _same_weights(tmp_path / "extended", tmp_path / "planned")
    assert extended["train_loss"] == planned["train_loss"]
    cosine = replace(QUICK, schedule="cosine")
    train_predictor("cwp", shards, tmp_path / "cosine_planned", CWP_TINY, cosine)
    train_predictor("cwp", shards, tmp_path / "cosine_extended", CWP_TINY, replace(cosine, epochs=1))
    train_predictor("cwp", shards, tmp_path / "cosine_extended", CWP_TINY, cosine, resume=True)
    assert not _same_weights(tmp_path / "cosine_extended", tmp_path / "cosine_planned")
    assert [_lr_factor(s, 10, 2, "constant") for s in (0, 1, 2, 9, 50)] == [0.5, 1.0, 1.0, 1.0, 1.0]
    assert _lr_factor(9, 10, 2) < 0.05 < _lr_factor(2, 10, 2) == 1.0


def test_trim_log_keeps_the_rows_the_state_covers(tmp_path):
    log = tmp_path / "log.csv"
    log.write_text("epoch,loss\r\n1,0.5\r\n1,0.4\r\n2,0.3\r\n3,0.2\r\n4,0.")  # a repeated row, a torn last line
    assert trim_log(log, lambda row: int(row["epoch"]) <= 3) == 3
    assert log.read_bytes() == b"epoch,loss\r\n1,0.4\r\n2,0.3\r\n3,0.2\r\n"
    before = log.stat().st_mtime_ns
    assert trim_log(log, lambda row: int(row["epoch"]) <= 3) == 3 and log.stat().st_mtime_ns == before
    assert trim_log(log, lambda row: False) == 0 and not log.exists()  # a run starting again: no rows
