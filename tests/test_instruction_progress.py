"""Where the instruction is: the generator's sentence-to-path alignment, each decision's progress target,
and the navigator's sentence-progress head (``model: {sentence_progress: true}``, ``train:
{progress_loss: w}``)."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest
import torch

from navigator_states import batch_of, random_states
from trajwp.data.instruction_alignment import (
    alignment_path,
    path_segment,
    progress_target,
    read_alignment,
    write_alignment,
)
from trajwp.data.instructions.generator import InstructionGenerator
from trajwp.errors import TrajwpError
from trajwp.models.instruction_encoder import MAX_SENTENCES
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.ten import TEN, progress_loss
from trajwp.sim.episodes import read_split, tokenize
from trajwp.train.cached_labels import with_progress_targets
from trajwp.train.navigator_epoch import train_epoch
from trajwp.train.navigator_train_config import NavigatorTrainConfig

END = 3  # the sentence-end token id of the tiny navigators below


def test_the_aligned_instruction_is_the_same_draw_with_one_segment_per_sentence(apartments):
    for scene in list(apartments.values())[:3]:
        writer = InstructionGenerator(scene)
        nodes = np.array([[r.center[0], 0.0, r.center[1]] for r in scene.rooms[:4]])
        for seed in range(40):
            text = writer.describe(nodes, 0.5, np.random.default_rng(seed))
            again, _, segments = writer.describe_aligned(nodes, 0.5, np.random.default_rng(seed))
            assert again == text
            assert segments is not None and len(segments) == text.count(".") == tokenize(text).count(".")
            assert segments[-1] == len(nodes) - 1  # the stop sentence: the goal
            assert list(segments) == sorted(segments)  # the sentences follow the path
            assert all(0 <= s < len(nodes) - 1 for s in segments[:-1])


def test_a_sentence_that_names_the_turn_ends_on_the_segment_after_it(apartments):
    scene = apartments[1]
    writer = InstructionGenerator(scene)
    # facing along the first segment (no turn to set off), then left at node 1: the only turn is segment 1's
    nodes = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -3.0], [-3.0, 0.0, -3.0]])
    found = 0
    for seed in range(60):
        text, _, segments = writer.describe_aligned(nodes, 0.0, np.random.default_rng(seed))
        sentences = [s for s in text.split(".") if s.strip()]
        for sentence, segment in zip(sentences, segments, strict=True):
            words = sentence.lower().split()
            if "left" in words and not {"your", "you"} & set(words) and segment != len(nodes) - 1:
                assert segment == 1, (text, segments)
                found += 1
    assert found > 10


def test_the_agents_segment_is_read_from_its_distance_to_go():
    path = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -4.0], [6.0, 0.0, -4.0]])  # segments of 4 m and 6 m
    assert path_segment(path, 10.0, 10.0) == 0
    assert path_segment(path, 10.0, 7.0) == 0
    assert path_segment(path, 10.0, 6.0) == 1  # at node 1: 6 m to go
    assert path_segment(path, 10.0, 0.5) == 1
    assert path_segment(path, 10.0, 12.0) == 0  # farther than the start: still the first
    # a geodesic of 5 m for the 10 m path: 3 m to go reads as 6 m along it
    assert path_segment(path, 5.0, 3.0) == 1
    assert path_segment(path, 5.0, 3.5) == 0


def test_the_progress_target_shares_a_segments_sentences_or_points_at_the_next():
    np.testing.assert_allclose(progress_target((0, 0, 2, 3), 0), [0.5, 0.5, 0, 0])
    np.testing.assert_allclose(progress_target((0, 0, 2, 3), 1), [0, 0, 1, 0])  # none on 1: the next
    np.testing.assert_allclose(progress_target((0, 0, 2, 3), 2), [0, 0, 1, 0])
    np.testing.assert_allclose(progress_target((0, 3), 2), [0, 1])  # only the stop is left


def test_alignment_files_round_trip_and_bad_ones_are_named(tmp_path):
    path = write_alignment(tmp_path / "train_alignment.json.gz", {2: (0, 1, 3), 1: (0, 2)})
    assert read_alignment(path) == {1: (0, 2), 2: (0, 1, 3)}
    bad = tmp_path / "bad.json.gz"
    bad.write_bytes(gzip.compress(b'{"5": [0, -1]}'))
    with pytest.raises(TrajwpError, match=r"bad.json.gz: episode '5'"):
        read_alignment(bad)
    with pytest.raises(TrajwpError, match="not a sentence alignment file"):
        read_alignment(tmp_path / "missing.json.gz")


def test_a_generated_dataset_aligns_every_instruction(small_dataset):
    data, _ = small_dataset
    for split in ("train", "val_unseen"):
        episodes = read_split(data / split / f"{split}.json.gz").episodes
        alignment = read_alignment(alignment_path(data, split))
        assert set(alignment) == {e.episode_id for e in episodes}
        for episode in episodes:
            segments = alignment[episode.episode_id]
            assert len(segments) == episode.instruction_text.count(".")
            assert segments[-1] == len(episode.reference_path) - 1


def _tiny(sentence_progress: bool = True, layers: int = 2) -> TEN:
    torch.manual_seed(0)
    text = TextConfig(vocab_size=50, sentence_end_token=END)
    return TEN(
        TENConfig(
            text=text,
            hidden=16,
            heads=2,
            layers=layers,
            node_feature_dim=8,
            map_feature_dim=6,
            metric_branch=False,
            sentence_progress=sentence_progress,
        )
    )


def _three_sentences(items):
    """The states with instructions of three sentences (4, 3 and 2 tokens, each ended by END)."""
    tokens = np.zeros(20, np.int64)
    tokens[:9] = [10, 11, 12, END, 20, 21, END, 30, END]
    return [(state, text, tokens) for state, text, _ in items]


def test_the_progress_head_scores_the_sentences_there_are_and_a_focus_marks_the_words():
    ten = _tiny()
    items = _three_sentences(random_states(3))
    batch = batch_of(items)
    out = ten(batch)
    assert out["progress"].shape == (3, MAX_SENTENCES)
    assert torch.isfinite(out["progress"][:, :3]).all() and torch.isinf(out["progress"][:, 3:]).all()
    words = torch.zeros(1, 9, 16)
    sentence = torch.tensor([[0, 0, 0, 0, 1, 1, 1, 2, 2]])
    focus = torch.zeros(1, MAX_SENTENCES)
    focus[0, 1] = 1.0  # carrying out the second sentence: the first is done, the third to come
    marked = ten.marked_words(words, sentence, focus)[0]
    for i in range(4):
        torch.testing.assert_close(marked[i], ten.sentence_done.detach())
    for i in range(4, 7):
        torch.testing.assert_close(marked[i], ten.sentence_current.detach())
    assert torch.all(marked[7:] == 0)
    # a focus given in the batch (teacher forcing) replaces the prediction, and changes the choice's scores
    forced = batch | {"progress_focus": torch.nn.functional.one_hot(torch.tensor([2, 2, 2]), MAX_SENTENCES).float()}
    assert not torch.allclose(ten(forced)["logits"].nan_to_num(), out["logits"].nan_to_num())
    with pytest.raises(TrajwpError, match="layers"):
        _tiny(layers=1)
    with pytest.raises(TrajwpError, match="sentence_progress"):
        TENConfig(text=TextConfig(kind="minilm"), sentence_progress=True)


def test_the_progress_loss_is_the_soft_cross_entropy_of_the_known_targets():
    inf = float("-inf")
    logits = torch.tensor([[0.0, 0.0, inf], [5.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    target = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.5, 0.5], [0.0, 0.0, 0.0]])  # the last unknown
    out = progress_loss(logits, target)
    second = -0.5 * (torch.log_softmax(logits[1], 0)[1] + torch.log_softmax(logits[1], 0)[2])
    assert out["loss"].item() == pytest.approx((math.log(2) + second.item()) / 2)
    assert out["accuracy"].item() == pytest.approx(0.5)  # the first's argmax (a tie: 0) is right, the second's not
    with pytest.raises(TrajwpError, match="sentence 2, which its instruction's tokens do not have"):
        progress_loss(logits, torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.5, 0.5], [0.0, 0.0, 0.0]]))
    unknown = torch.zeros_like(target)
    live = logits.clone().requires_grad_(True)
    zero = progress_loss(live, unknown)["loss"]
    zero.backward()
    assert zero.item() == 0.0 and torch.all(live.grad == 0)


def test_decisions_get_their_sentence_from_the_alignment_and_the_batch_folds_long_instructions():
    items = [(s | {"episode_id": 4}, t, k) for s, t, k in random_states(2)]
    items = [(s, t, np.array([5, END, 6, END, 7, END] + [0] * 14)) for s, t, _ in items[:1]] + [
        (items[1][0], items[1][1], np.array([5, END] * 10))
    ]
    items[0][0]["goal_distance"] = np.array([9.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])[
        : len(items[0][0]["node_kind"])
    ]
    items[1][0]["goal_distance"] = np.full(len(items[1][0]["node_kind"]), 2.0)
    path = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -4.0], [6.0, 0.0, -4.0]])
    alignments = {(4, items[0][1]): (0, 1, 2), (4, items[1][1]): (0, 0, 1, 1, 1, 1, 1, 1, 1, 2)}
    labelled = with_progress_targets(items, alignments, {4: (path, 10.0)}, END)
    assert items[0][0] is not labelled[0][0] and "progress_target" not in items[0][0]
    np.testing.assert_allclose(labelled[0][0]["progress_target"], [1, 0, 0])  # 9 m to go: segment 0
    assert "progress_focus" not in labelled[0][0]
    batch = batch_of(labelled)
    torch.testing.assert_close(batch["progress_target"][0], torch.tensor([1.0, 0, 0, 0, 0, 0, 0, 0]))
    # 2 m to go: segment 1, shared by seven sentences; the two past the eighth fold into it
    torch.testing.assert_close(batch["progress_target"][1], torch.tensor([0, 0, 1, 1, 1, 1, 1, 2]) / 7.0)
    assert "progress_focus" not in batch
    forced = with_progress_targets(items, alignments, {4: (path, 10.0)}, END, focus=True)
    np.testing.assert_array_equal(forced[0][0]["progress_focus"], forced[0][0]["progress_target"])
    # no alignment for the words (another instruction), no label
    other = with_progress_targets([(items[0][0], "other words", items[0][2])], alignments, {4: (path, 10.0)}, END)
    assert "progress_target" not in other[0][0]
    # tokens of other sentences than the alignment's (a truncated instruction): no label either
    short = with_progress_targets([(items[0][0], items[0][1], np.array([5, END]))], alignments, {4: (path, 10.0)}, END)
    assert "progress_target" not in short[0][0]


def test_train_epoch_adds_the_progress_term_only_when_asked_and_refuses_without_targets():
    def epoch(weight: float, items):
        ten = _tiny()
        optimiser = torch.optim.SGD(ten.parameters(), lr=0.0)  # no step: both runs score the same model
        schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda s: 1.0)
        return train_epoch(ten, optimiser, schedule, items, NavigatorTrainConfig(batch_size=4, progress_loss=weight), 0)

    items = _three_sentences(random_states(8))
    plain = epoch(0.0, items)
    assert set(plain) == {"loss", "accuracy"}
    unlabelled = epoch(1.0, items)  # no decision with a target: the term is zero
    assert unlabelled["progress"] == 0.0 and unlabelled["loss"] == pytest.approx(plain["loss"])
    ten = _tiny(sentence_progress=False)
    optimiser = torch.optim.SGD(ten.parameters(), lr=0.0)
    schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda s: 1.0)
    with pytest.raises(TrajwpError, match=r"progress_loss needs a navigator with model\.sentence_progress"):
        train_epoch(ten, optimiser, schedule, items, NavigatorTrainConfig(batch_size=4, progress_loss=1.0), 0)
    target = np.array([0.0, 1.0, 0.0], np.float32)
    labelled = [(s | {"progress_target": target}, t, k) for s, t, k in items]
    asked = epoch(1.0, labelled)
    assert 0 < asked["progress"] and math.isfinite(asked["progress"])
    assert asked["loss"] == pytest.approx(plain["loss"] + asked["progress"])  # weight 1
    with pytest.raises(TrajwpError, match="progress_loss"):
        NavigatorTrainConfig(progress_loss=-1.0)


def test_paraphrases_are_aligned_from_their_own_draws_and_a_missing_alignment_is_named(small_dataset, tmp_path):
    from trajwp.data.instruction_paraphrases import paraphrase_alignments, write_paraphrases
    from trajwp.run_folder import file_digest
    from trajwp.train.cached_labels import training_alignments

    data, _ = small_dataset
    split = data / "train" / "train.json.gz"
    episodes = read_split(split).episodes
    ids = [e.episode_id for e in episodes[:4]]
    paraphrases = write_paraphrases(data, "train", ids, 3, 5, tmp_path / "p.json", file_digest(split))
    aligned = paraphrase_alignments(data, "train", paraphrases, 5)
    assert len(aligned) == 12
    for (episode_id, text), segments in aligned.items():
        assert text in paraphrases[episode_id] and len(segments) == text.count(".")
    everything = training_alignments(data, episodes, paraphrases, 5)
    assert everything[episodes[0].episode_id, episodes[0].instruction_text][-1] == len(episodes[0].reference_path) - 1
    with pytest.raises(TrajwpError, match=f"episode {ids[0]}: paraphrase"):
        paraphrase_alignments(data, "train", paraphrases, 6)  # another seed writes other words
    with pytest.raises(TrajwpError, match=r"train_alignment\.json\.gz: train\.progress_loss needs"):
        training_alignments(tmp_path, episodes, {}, 5)
