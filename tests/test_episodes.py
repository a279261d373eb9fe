"""R2R-CE episode files: the schema, validation with clear errors, the vocabulary."""

import gzip
import json
import math

import pytest

from conftest import REAL_EPISODE
from trajwp.sim.episodes import (
    MAX_INSTRUCTION_TOKENS,
    PAD_INDEX,
    UNK_INDEX,
    Episode,
    EpisodeError,
    Goal,
    GroundTruth,
    InstructionVocab,
    read_split,
    tokenize,
    write_ground_truth,
    write_split,
)


def write_raw(path, episodes, vocab=None):
    data = {"episodes": episodes, "instruction_vocab": vocab or {"word_list": ["<PAD>", "<UNK>"]}}
    with gzip.open(path, "wt") as handle:
        json.dump(data, handle)


def test_reads_a_real_r2r_ce_episode(tmp_path):
    path = tmp_path / "val_unseen.json.gz"
    write_raw(path, [REAL_EPISODE])
    episode = read_split(path).episodes[0]
    assert episode.scene_id.startswith("mp3d/") and episode.geodesic_distance == pytest.approx(7.96)
    assert episode.start_heading == pytest.approx(math.remainder(2 * math.atan2(0.6199, -0.7847), 2 * math.pi))
    assert episode.goal_position.tolist() == [13.0464, 0.1716, 1.8740]


def test_test_split_episodes_have_no_goals(tmp_path):
    raw = {k: v for k, v in REAL_EPISODE.items() if k not in ("goals", "info", "reference_path")}
    path = tmp_path / "test.json.gz"
    write_raw(path, [raw])
    episode = read_split(path).episodes[0]
    assert episode.goals == () and episode.geodesic_distance is None
    with pytest.raises(EpisodeError, match="no goal"):
        _ = episode.goal_position


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda e: e.pop("scene_id"), "episode 1: missing field 'scene_id'"),
        (lambda e: e.update(start_position=[1, 2]), "episode 1: field 'start_position' must be 3 numbers"),
        (lambda e: e.update(start_position="here"), "field 'start_position' must be list"),
        (lambda e: e.update(start_rotation=[0, 2, 0, 0]), "not a unit quaternion"),
        (lambda e: e["goals"][0].pop("position"), "episode 1: goals\\[0\\]: missing field 'position'"),
        (lambda e: e["info"].update(geodesic_distance="far"), "field 'geodesic_distance' must be"),
        (lambda e: e.update(start_position=[float("nan"), 0, 0]), "NaN"),
        (lambda e: e["instruction"].pop("instruction_text"), "missing field 'instruction_text'"),
    ],
)
def test_bad_fields_are_named_with_their_episode(tmp_path, change, message):
    raw = json.loads(json.dumps(REAL_EPISODE))
    change(raw)
    path = tmp_path / "bad.json.gz"
    write_raw(path, [raw])
    with pytest.raises(EpisodeError, match=message):
        read_split(path)


def test_duplicate_ids_missing_and_corrupt_files(tmp_path):
    path = tmp_path / "dup.json.gz"
    write_raw(path, [REAL_EPISODE, REAL_EPISODE])
    with pytest.raises(EpisodeError, match="duplicate episode_id"):
        read_split(path)
    with pytest.raises(EpisodeError, match="not found"):
        read_split(tmp_path / "none.json.gz")
    (tmp_path / "junk.json.gz").write_bytes(b"junk")
    with pytest.raises(EpisodeError, match="not a readable"):
        read_split(tmp_path / "junk.json.gz")


def test_tokenizer_and_vocabulary():
    assert tokenize("Walk past the sofa, then stop at John's desk?") == [
        "walk",
        "past",
        "the",
        "sofa",
        "then",
        "stop",
        "at",
        "john",
        "'",
        "s",
        "desk",
    ]
    vocab = InstructionVocab.build(["walk to the sofa", "walk to the bed"])
    assert vocab.word_list[:2] == ("<PAD>", "<UNK>") and vocab.word_list[2:5] == ("the", "to", "walk")
    ids = vocab.encode("walk to the fridge")
    assert len(ids) == MAX_INSTRUCTION_TOKENS
    assert ids[:4] == [vocab.stoi["walk"], vocab.stoi["to"], vocab.stoi["the"], UNK_INDEX]
    assert set(ids[4:]) == {PAD_INDEX}
    data = vocab.to_json()
    assert data["num_vocab"] == len(vocab.word_list) and data["itos"][data["stoi"]["sofa"]] == "sofa"


def test_write_read_round_trip(tmp_path):
    vocab = InstructionVocab.build(["go left"])
    episode = Episode(7, 3, "scenes/a/scene.glb", (1.0, 0.0, 2.0), (0.0, 0.5, 0.0, math.sqrt(0.75)), "go left", tuple(vocab.encode("go left")),
                      (Goal((3.0, 0.0, 4.0), 3.0),), ((1.0, 0.0, 2.0), (3.0, 0.0, 4.0)), 2.9)  # fmt: skip
    truth = GroundTruth(((1.0, 0.0, 2.0), (1.2, 0.0, 2.1)), (2, 1, 0), 1)
    write_split(tmp_path / "s" / "s.json.gz", [episode], vocab)
    write_ground_truth(tmp_path / "s" / "s_gt.json.gz", {7: truth})
    split = read_split(tmp_path / "s" / "s.json.gz")
    assert split.episodes == [episode] and split.vocab == vocab and split.ground_truth == {7: truth}
