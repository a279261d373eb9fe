"""More train data merged into a benchmark: the benchmark's own episodes and token ids unchanged, the
others' numbered after them with their scenes beside, val_unseen the benchmark's, one seed refused."""

import json
from dataclasses import replace

import pytest

from trajwp.data.dataset import DatasetConfig, generate_dataset
from trajwp.data.dataset_merge import merge_datasets
from trajwp.data.instruction_alignment import alignment_path, read_alignment
from trajwp.errors import TrajwpError
from trajwp.sim.episodes import InstructionVocab, read_split


@pytest.fixture(scope="module")
def other_seed(tmp_path_factory):
    out = tmp_path_factory.mktemp("other_seed")
    config = DatasetConfig(
        train_scenes=1, val_unseen_scenes=1, episodes_per_scene=3, val_seen_per_scene=1, seed=4, two_storey_share=0.0
    )
    generate_dataset(out, config)
    return out


def assert_kept(merged, base):
    """The same episodes; a word the benchmark's train split lacked (UNK outside it) may now be known."""
    for new, old in zip(merged, base, strict=True):
        assert replace(new, instruction_tokens=()) == replace(old, instruction_tokens=())
        assert all(a == b for a, b in zip(new.instruction_tokens, old.instruction_tokens, strict=True) if b != 1)


def test_extended_vocabulary_keeps_every_id_and_appends_the_new_words_by_frequency():
    vocab = InstructionVocab.build(["walk to the sofa", "walk past the sofa"])
    extended = vocab.extended(["walk into the study", "the study and the hall"])
    assert extended.word_list[: len(vocab.word_list)] == vocab.word_list
    assert extended.word_list[len(vocab.word_list) :] == ("study", "and", "hall", "into")  # 2, 1, 1, 1


def test_merge_keeps_the_benchmark_and_numbers_the_others_after_it(small_dataset, other_seed, tmp_path, capsys):
    from trajwp.cli.main import main

    data, _ = small_dataset
    out = tmp_path / "merged"
    assert main(["dataset", "merge", str(data), str(other_seed), "--out", str(out), "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    base = {split: read_split(data / split / f"{split}.json.gz") for split in ("train", "val_seen", "val_unseen")}
    more = {split: read_split(other_seed / split / f"{split}.json.gz") for split in ("train", "val_seen")}
    merged = {split: read_split(out / split / f"{split}.json.gz") for split in ("train", "val_seen", "val_unseen")}
    aligned = {split: read_alignment(alignment_path(out, split)) for split in ("train", "val_seen", "val_unseen")}
    aligned_more = {split: read_alignment(alignment_path(other_seed, split)) for split in ("train", "val_seen")}
    assert aligned["val_unseen"] == read_alignment(alignment_path(data, "val_unseen"))

    for split in ("train", "val_seen"):
        mine, theirs = len(base[split].episodes), len(more[split].episodes)
        assert manifest["episodes"][split] == mine + theirs == len(merged[split].episodes)
        assert_kept(merged[split].episodes[:mine], base[split].episodes)
        assert split != "train" or merged[split].episodes[:mine] == base[split].episodes  # tokens too
        added = merged[split].episodes[mine:]
        assert [e.episode_id for e in added] == list(range(mine + 1, mine + theirs + 1))
        assert min(e.trajectory_id for e in added) > max(e.trajectory_id for e in base[split].episodes)
        for new, old in zip(added, more[split].episodes, strict=True):
            assert new.scene_id == "scenes/d1/" + old.scene_id.removeprefix("scenes/")
            assert (new.instruction_text, new.goals, new.reference_path) == (
                old.instruction_text,
                old.goals,
                old.reference_path,
            )
            assert merged[split].ground_truth[new.episode_id] == more[split].ground_truth[old.episode_id]
            assert aligned[split][new.episode_id] == aligned_more[split][old.episode_id]  # sentences to the path
            assert (out / new.scene_id).read_bytes() == (other_seed / old.scene_id).read_bytes()
            assert (out / new.scene_id).with_name("connectivity.json").is_file()
    assert_kept(merged["val_unseen"].episodes, base["val_unseen"].episodes)
    assert manifest["scenes"]["val_unseen"] == json.loads((data / "dataset.json").read_text())["scenes"]["val_unseen"]
    assert merged["train"].vocab.word_list[: len(base["train"].vocab.word_list)] == base["train"].vocab.word_list
    assert [m["config"]["seed"] for m in manifest["merged_from"]] == [3, 4]


def test_merge_refuses_two_datasets_of_one_seed_and_a_merge_of_a_merge(small_dataset, other_seed, tmp_path):
    data, _ = small_dataset
    with pytest.raises(TrajwpError, match=r"field 'config.seed' is 3.*another --seed"):
        merge_datasets(tmp_path / "twice", [data, data])
    assert not (tmp_path / "twice" / "dataset.json").exists()
    merge_datasets(tmp_path / "merged", [data, other_seed])
    with pytest.raises(TrajwpError, match="already a merged dataset"):
        merge_datasets(tmp_path / "again", [tmp_path / "merged", other_seed])
    with pytest.raises(TrajwpError, match="is one of the datasets merged"):
        merge_datasets(other_seed, [data, other_seed])
