"""The branch points, weighted up (``train.branch_weight``, Just Train Twice): the weighted loss by hand,
what the geometry-only navigator reads (neither words nor views), its errors recorded for a resume, and a
tiny `train ten` that weighs them, resumed exactly."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
import torch.nn.functional as F
import yaml
from safetensors.torch import load_file

from navigator_states import batch_of, random_states
from tiny_configs import TINY_RUN, TINY_TWP
from trajwp.cli.main import main
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import save_checkpoint
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.ten import navigation_loss
from trajwp.models.twp import TWP
from trajwp.train import branch_points
from trajwp.train.augmentation import UNKNOWN_WORD
from trajwp.train.branch_points import (
    BRANCH_POINTS_FILE,
    VISUAL_FIELDS,
    geometry_errors,
    geometry_only,
    read_or_find_branch_points,
    weigh_decisions,
)
from trajwp.train.decision_cache import load_cache
from trajwp.train.navigator_train_config import NavigatorTrainConfig

TINY_TEN = TENConfig(
    text=TextConfig(vocab_size=50), hidden=16, heads=2, node_feature_dim=8, map_feature_dim=6, metric_branch=True
)


def test_the_weighted_loss_is_each_cross_entropy_times_its_weight_over_the_weights_sum():
    logits = torch.tensor([[2.0, 0.0, -1.0], [0.5, 1.5, 0.0]])
    target = torch.tensor([0, 0])
    each = F.cross_entropy(logits, target, reduction="none")
    weighted = navigation_loss({"logits": logits}, target, weight=torch.tensor([1.0, 3.0]))["loss"]
    assert float(weighted) == pytest.approx(float((each[0] + 3 * each[1]) / 4))
    ones = navigation_loss({"logits": logits}, target, weight=torch.ones(2))["loss"]
    assert float(ones) == pytest.approx(float(navigation_loss({"logits": logits}, target)["loss"]))


def test_a_batch_carries_the_loss_weights_1_where_a_state_has_none_and_none_where_no_state_has_one():
    items = random_states(3)
    assert "loss_weight" not in batch_of(items)
    weigh_decisions(items[:2], np.array([True, False]), 4.0)
    assert batch_of(items)["loss_weight"].tolist() == [4.0, 1.0, 1.0]


def test_the_geometry_only_decision_reads_no_word_and_no_view():
    state, text, tokens = random_states(2)[1]
    seen, _, unknown = geometry_only((state, text, tokens))
    assert ((unknown == UNKNOWN_WORD) == (tokens > 0)).all() and (unknown[tokens == 0] == 0).all()
    for key in VISUAL_FIELDS:
        assert not seen[key].any() and seen[key].shape == state[key].shape
        assert state[key].any()  # the cached state itself is left as it was
    for key in ("node_position", "node_kind", "graph_distance", "traj_points", "target"):
        assert np.array_equal(seen[key], state[key])


def test_the_geometry_errors_do_not_depend_on_the_words_or_views_and_leave_the_random_state_alone():
    items = random_states(12)
    rng = np.random.default_rng(1)
    other = [
        (s | {k: rng.normal(size=s[k].shape).astype(s[k].dtype) for k in VISUAL_FIELDS}, t, np.where(k > 0, 7, 0))
        for s, t, k in items
    ]
    before = torch.get_rng_state()
    cfg = NavigatorTrainConfig(batch_size=4)
    wrong = geometry_errors(items, TINY_TEN, cfg, 2, seed=3, lr=1e-3)
    assert torch.equal(torch.get_rng_state(), before)
    assert wrong.dtype == bool and wrong.shape == (12,)
    assert np.array_equal(geometry_errors(other, TINY_TEN, cfg, 2, seed=3, lr=1e-3), wrong)


def test_the_branch_points_are_recorded_read_back_without_training_and_refused_for_another_pool(tmp_path, monkeypatch):
    items, record = random_states(6), tmp_path / BRANCH_POINTS_FILE
    cfg = NavigatorTrainConfig(batch_size=4, branch_weight=2.0, branch_epochs=1)
    found = read_or_find_branch_points(record, items, TINY_TEN, cfg)
    assert json.loads(record.read_text()) == {"decisions": 6, "wrong": np.flatnonzero(found).tolist()}

    def no_training(*args, **kwargs):
        raise AssertionError("the geometry-only navigator was trained again")

    monkeypatch.setattr(branch_points, "geometry_errors", no_training)
    assert np.array_equal(read_or_find_branch_points(record, items, TINY_TEN, cfg), found)
    with pytest.raises(TrajwpError, match=rf"{BRANCH_POINTS_FILE}: branch points of 6 decisions, the stage has 5"):
        read_or_find_branch_points(record, items[:5], TINY_TEN, cfg)


def test_branch_settings_out_of_range_are_refused():
    with pytest.raises(TrajwpError, match="branch_weight"):
        NavigatorTrainConfig(branch_weight=0.5)
    with pytest.raises(TrajwpError, match="branch_epochs"):
        NavigatorTrainConfig(branch_epochs=0)


@pytest.mark.slow
def test_a_run_that_weighs_its_branch_points_records_them_and_resumes_to_the_same_weights(small_dataset, tmp_path):
    data, _ = small_dataset
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "twp", "twp", TWP(TINY_TWP))
    config = tmp_path / "branch.yaml"
    config.write_text(
        yaml.safe_dump(
            TINY_RUN | {"train": TINY_RUN["train"] | {"branch_weight": 5.0, "branch_epochs": 1, "epochs": 2}}
        )
    )
    args = ["train", "ten", "--data", str(data), "--twp", str(tmp_path / "twp"), "--config", str(config)]
    args += ["--episodes", "4", "--dagger-rounds", "0", "--val-episodes", "0", "--workers", "1"]
    run, killed = tmp_path / "run", tmp_path / "killed"
    assert main([*args, "--out", str(run)]) == 0
    record = json.loads((run / BRANCH_POINTS_FILE).read_text())
    assert record["decisions"] == len(load_cache([run / "cache" / "expert"])) > 0 and record["wrong"]
    shutil.copytree(run, killed)  # as a kill before the first epoch's state leaves it
    for name in ("trainer.pt", "log.csv"):
        (killed / name).unlink()
    assert main([*args, "--out", str(killed), "--resume"]) == 0
    first, second = load_file(run / "model.safetensors"), load_file(killed / "model.safetensors")
    assert all(torch.equal(first[k], second[k]) for k in first)
    plain = tmp_path / "plain"  # the same run, every decision weighing 1
    (plain / "cache").mkdir(parents=True)
    shutil.copytree(run / "cache" / "expert", plain / "cache" / "expert")
    config.write_text(yaml.safe_dump(TINY_RUN | {"train": TINY_RUN["train"] | {"epochs": 2}}))
    assert main([*args, "--out", str(plain)]) == 0
    assert not (plain / BRANCH_POINTS_FILE).exists()
    third = load_file(plain / "model.safetensors")
    assert not all(torch.equal(first[k], third[k]) for k in first)
