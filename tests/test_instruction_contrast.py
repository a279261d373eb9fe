"""The instruction contrast (``train: {instruction_contrast: w}``): each training decision read under
another episode's instruction, and the loss that asks the teacher's choice to be likelier under its own."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from navigator_states import random_states
from trajwp.errors import TrajwpError
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.ten import TEN, instruction_contrast_loss
from trajwp.nav.navigator import NavigatorActingConfig
from trajwp.sim.view_labels import CONCEPTS, mentioned_concepts
from trajwp.train.augmentation import mismatched_instructions
from trajwp.train.navigator_epoch import train_epoch
from trajwp.train.navigator_train_config import NavigatorTrainConfig


def test_the_contrast_is_log_two_where_the_words_change_nothing_and_falls_as_they_favour_the_teacher():
    target = torch.tensor([1, 0])
    same = torch.tensor([[0.0, 2.0, -1.0], [1.0, 0.0, float("-inf")]])
    everyone = torch.tensor([True, True])
    assert instruction_contrast_loss(same, same, target, everyone).item() == pytest.approx(math.log(2))
    # the teacher's slot far likelier under the decision's own instruction: near zero; the other way: large
    own = torch.tensor([[-5.0, 5.0, -5.0], [5.0, -5.0, float("-inf")]])
    other = torch.tensor([[5.0, -5.0, -5.0], [-5.0, 5.0, float("-inf")]])
    assert instruction_contrast_loss(own, other, target, everyone).item() < 1e-3
    assert instruction_contrast_loss(other, own, target, everyone).item() > 9.0
    # only the contrasted decisions count; none contrasted is zero, and still differentiable
    one = torch.tensor([True, False])
    expected = torch.nn.functional.softplus(torch.log_softmax(other, 1)[0, 1] - torch.log_softmax(own, 1)[0, 1]).item()
    assert instruction_contrast_loss(own, other, target, one).item() == pytest.approx(expected)
    logits = own.clone().requires_grad_(True)
    zero = instruction_contrast_loss(logits, other, target, torch.tensor([False, False]))
    zero.backward()
    assert zero.item() == 0.0 and torch.all(logits.grad == 0)


def _with_concepts(items, episode_ids):
    """The states with node features [F (8), the views' concepts, the instruction's] as instruction_match
    makes them, and the given episode ids."""
    width = len(CONCEPTS)
    rng = np.random.default_rng(1)
    out = []
    for (state, _, tokens), episode, text in zip(
        items, episode_ids, ["walk past the sofa", "stop at the kitchen island", "enter the bedroom"], strict=False
    ):
        n = len(state["node_kind"])
        concepts = rng.uniform(size=(n, width)).astype(np.float32)
        features = np.concatenate([state["node_features"][:, :8], concepts, concepts * mentioned_concepts(text)], 1)
        out.append((state | {"node_features": features, "episode_id": episode}, text, tokens))
    return out


def test_mismatched_instructions_give_each_decision_the_next_ones_words_and_rematch_its_features():
    items = _with_concepts(random_states(3), [7, 7, 9])
    acting = NavigatorActingConfig(view_features="encoder", instruction_match=True)
    others, differs = mismatched_instructions(items, acting)
    assert [t for _, t, _ in others] == [items[1][1], items[2][1], items[0][1]]
    assert all(np.array_equal(o[2], items[(i + 1) % 3][2]) for i, o in enumerate(others))
    assert differs.tolist() == [False, True, True]  # decision 0 drew its own episode's words
    width = len(CONCEPTS)
    for (state, _, _), (other, text, _) in zip(items, others, strict=True):
        concepts = state["node_features"][:, 8 : 8 + width]
        np.testing.assert_array_equal(other["node_features"][:, :-width], state["node_features"][:, :-width])
        np.testing.assert_array_equal(other["node_features"][:, -width:], concepts * mentioned_concepts(text))
        assert other["target"] == state["target"]  # the same state and label: only the words differ
    # without instruction_match nothing in the features reads the words
    plain, _ = mismatched_instructions(items, NavigatorActingConfig(view_features="encoder"))
    assert all(p[0]["node_features"] is s[0]["node_features"] for p, s in zip(plain, items, strict=True))


def test_train_epoch_adds_the_contrast_only_when_asked_and_needs_the_acting_settings():
    def epoch(weight: float, acting: NavigatorActingConfig | None):
        torch.manual_seed(0)
        config = TENConfig(
            hidden=16, heads=2, layers=1, node_feature_dim=8, map_feature_dim=6, metric_branch=False, dropout=0.0
        )
        ten = TEN(replace(config, text=TextConfig(vocab_size=50)))
        optimiser = torch.optim.SGD(ten.parameters(), lr=0.0)  # no step: both runs score the same model
        schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda s: 1.0)
        cfg = NavigatorTrainConfig(batch_size=4, instruction_contrast=weight)
        return train_epoch(ten, optimiser, schedule, random_states(8), cfg, 0, acting=acting)

    plain = epoch(0.0, None)
    assert set(plain) == {"loss", "accuracy"}
    with pytest.raises(TrajwpError, match="instruction_contrast needs"):
        epoch(1.0, None)
    contrasted = epoch(1.0, NavigatorActingConfig())
    assert 0 < contrasted["contrast"] and math.isfinite(contrasted["contrast"])
    assert contrasted["loss"] == pytest.approx(plain["loss"] + contrasted["contrast"])  # weight 1
    assert contrasted["accuracy"] == plain["accuracy"]
    with pytest.raises(TrajwpError, match="instruction_contrast"):
        NavigatorTrainConfig(instruction_contrast=-1.0)
