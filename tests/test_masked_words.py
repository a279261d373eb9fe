"""Masked language modelling on the map (``model.masked_words``, ``train.masked_word_loss``): which words
are hidden, the loss by hand, the head's shape, and the epoch's term."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from navigator_states import batch_of, random_states
from trajwp.errors import TrajwpError
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.ten import TEN, masked_word_loss
from trajwp.train.augmentation import UNKNOWN_WORD, concept_words, mask_words
from trajwp.train.navigator_epoch import train_epoch
from trajwp.train.navigator_train_config import NavigatorTrainConfig

END = 2  # the tiny vocabulary's sentence end


def _tiny(masked_words: bool = True) -> TEN:
    torch.manual_seed(0)
    config = TENConfig(
        text=TextConfig(vocab_size=50, sentence_end_token=END),
        hidden=16,
        heads=2,
        node_feature_dim=8,
        map_feature_dim=6,
        metric_branch=False,
        text_from_graph=True,
        masked_words=masked_words,
    )
    return TEN(config)


def test_mask_words_hides_words_only_and_gives_their_ids_back():
    tokens = torch.tensor([[7, 8, END, 9, UNKNOWN_WORD, 0, 0]] * 2000)
    masked, hidden = mask_words(tokens, 0.15, torch.Generator().manual_seed(0), (END,))
    was_hidden = hidden >= 0
    # PAD (0), UNK and the sentence end are never hidden; a hidden word reads as UNK, its id is kept
    assert not was_hidden[:, [2, 4, 5, 6]].any()
    assert (masked[was_hidden] == UNKNOWN_WORD).all() and (hidden[was_hidden] == tokens[was_hidden]).all()
    assert (masked[~was_hidden] == tokens[~was_hidden]).all() and (hidden[~was_hidden] == -1).all()
    # at the rate asked, over the 6,000 hideable words (three binomial standard deviations: 0.014)
    assert abs(float(was_hidden[:, [0, 1, 3]].float().mean()) - 0.15) < 0.014
    again, _ = mask_words(tokens, 0.15, torch.Generator().manual_seed(0), (END,))
    assert torch.equal(again, masked)  # the generator's draws: a resumed epoch hides the same words
    unchanged, none = mask_words(tokens, 0.0, torch.Generator().manual_seed(0), (END,))
    assert torch.equal(unchanged, tokens) and (none == -1).all()


def test_the_concept_words_are_the_words_of_the_concepts_names():
    words = ["<pad>", "<unk>", ".", "the", "red", "sofa", "kitchen", "island", "walk", "left", "wall"]
    assert concept_words(words).tolist() == [False] * 4 + [True] * 4 + [False, False, True]


def test_concept_masking_hides_a_concept_word_with_every_mention_and_nothing_else():
    words = ["<pad>", "<unk>", ".", "the", "red", "sofa", "by", "wall"]
    red, sofa, wall = 4, 5, 7
    row = [3, red, sofa, 6, 3, red, wall, END, 0]  # "the red sofa by the red wall ." and a PAD
    tokens = torch.tensor([row] * 2000)
    whole = concept_words(words)
    masked, hidden = mask_words(tokens, 0.5, torch.Generator().manual_seed(0), (END,), whole)
    was_hidden = hidden >= 0
    assert not was_hidden[:, [0, 3, 4, 7, 8]].any()  # "the", "by", the sentence end and PAD: never
    assert torch.equal(was_hidden[:, 1], was_hidden[:, 5])  # both mentions of "red", always together
    assert (masked[was_hidden] == UNKNOWN_WORD).all() and (hidden[was_hidden] == tokens[was_hidden]).all()
    for column in (1, 2, 6):  # each concept word at the rate asked (three binomial standard deviations)
        assert abs(float(was_hidden[:, column].float().mean()) - 0.5) < 0.034
    # the words are drawn apart: "red" and "sofa" hidden together about a quarter of the time
    assert abs(float((was_hidden[:, 1] & was_hidden[:, 2]).float().mean()) - 0.25) < 0.03
    unchanged, none = mask_words(tokens, 0.0, torch.Generator().manual_seed(0), (END,), whole)
    assert torch.equal(unchanged, tokens) and (none == -1).all()


def test_a_masked_word_kind_that_is_not_one_or_concepts_without_the_vocabulary_is_refused():
    with pytest.raises(TrajwpError, match="masked_word_kind"):
        NavigatorTrainConfig(masked_word_kind="nouns")
    ten = _tiny()
    optimiser = torch.optim.SGD(ten.parameters(), lr=0.0)
    schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda s: 1.0)
    cfg = NavigatorTrainConfig(batch_size=4, masked_word_loss=1.0, masked_word_kind="concepts")
    with pytest.raises(TrajwpError, match="vocabulary"):
        train_epoch(ten, optimiser, schedule, random_states(4), cfg, 0)
    every_word_a_concept = ["red"] * ten.config.text.vocab_size
    done = train_epoch(ten, optimiser, schedule, random_states(4), cfg, 0, words=every_word_a_concept)
    assert math.isfinite(done["masked_words"]) and done["masked_words"] > 0


def test_masked_word_loss_is_the_cross_entropy_of_the_hidden_words_by_hand():
    logits = torch.tensor([[[2.0, 0.0, 0.0], [0.0, 3.0, 1.0], [1.5, 1.0, 1.0]]], requires_grad=True)
    target = torch.tensor([[-1, 2, 0, 1]])  # the last column is past the encoder's three: dropped
    out = masked_word_loss(logits, target)
    word_1 = -math.log(math.exp(1) / (1 + math.exp(3) + math.exp(1)))
    word_2 = -math.log(math.exp(1.5) / (math.exp(1.5) + 2 * math.exp(1)))
    assert float(out["loss"].detach()) == pytest.approx((word_1 + word_2) / 2)
    assert float(out["accuracy"]) == 0.5  # word 1 read as id 1 (it is 2), word 2 as id 0 (right)
    out["loss"].backward()
    assert torch.all(logits.grad[0, 0] == 0)  # a word not hidden gets no gradient
    none = masked_word_loss(logits, torch.full((1, 3), -1))
    assert float(none["loss"].detach()) == 0.0 and none["loss"].requires_grad


def test_the_head_predicts_every_word_after_the_words_read_the_graph():
    ten = _tiny()
    batch = batch_of(random_states(4))
    out = ten(batch)
    words = int((batch["tokens"] > 0).sum(dim=1).max())
    assert out["masked_words"].shape == (4, words, 50)
    assert "masked_words" not in _tiny(masked_words=False)(batch)


def test_masked_words_needs_the_words_to_read_the_graph_and_the_word_transformer():
    with pytest.raises(TrajwpError, match="masked_words"):
        TENConfig(masked_words=True)  # text_from_graph off
    with pytest.raises(TrajwpError, match="masked_words"):
        TENConfig(text=TextConfig(kind="minilm"), text_from_graph=True, masked_words=True)
    for field, value in (("masked_word_loss", -1.0), ("masked_word_rate", 0.0), ("masked_word_rate", 1.0)):
        with pytest.raises(TrajwpError, match=field):
            NavigatorTrainConfig(**{field: value})


def test_train_epoch_adds_the_masked_words_term_only_when_asked():
    items = random_states(8)

    def epoch(weight: float, ten: TEN) -> dict[str, float]:
        optimiser = torch.optim.SGD(ten.parameters(), lr=0.0)  # no step: every run scores the same model
        schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda s: 1.0)
        return train_epoch(
            ten, optimiser, schedule, items, NavigatorTrainConfig(batch_size=4, masked_word_loss=weight), 0
        )

    plain = epoch(0.0, _tiny())
    assert set(plain) == {"loss", "accuracy"}
    asked = epoch(1.0, _tiny())
    # 15 % of about 50 words: some are hidden, and an untrained head is about uniform over 50 ids
    assert asked["masked_words"] == pytest.approx(math.log(50), rel=0.3)
    assert asked["loss"] > plain["loss"]  # the term, and the choices read a few words less
    with pytest.raises(TrajwpError, match=r"masked_word_loss needs a navigator with model\.masked_words"):
        epoch(1.0, _tiny(masked_words=False))


def test_the_head_learns_a_word_that_only_the_graph_tells():
    """Every instruction is "go to the X": X is the id of the node features' sign, which the text cannot
    tell. With every X hidden, the words can only say it by reading the graph."""
    ten = _tiny()
    items = []
    for i, (state, text, _) in enumerate(random_states(16)):
        sign = i % 2
        state = state | {"node_features": np.abs(state["node_features"]) * (1 if sign else -1)}
        items.append((state, text, np.array([10, 11, 12, 20 + sign])))
    batch = batch_of(items)
    target = torch.full_like(batch["tokens"], -1)
    target[:, 3] = batch["tokens"][:, 3]
    hidden = batch | {"tokens": batch["tokens"].masked_fill(target >= 0, UNKNOWN_WORD)}
    optimiser = torch.optim.Adam(ten.parameters(), lr=1e-2)
    for _ in range(150):
        loss = masked_word_loss(ten(hidden)["masked_words"], target)["loss"]
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        logits = ten(hidden)["masked_words"]
    assert float(masked_word_loss(logits, target)["accuracy"]) == 1.0
    assert float(F.softmax(logits[:, 3], dim=-1).max(dim=-1).values.min()) > 0.5
