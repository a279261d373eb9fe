"""The embedded benchmark: R2R-CE schema, split rules, ground truth, determinism."""

import json
import math

import numpy as np
import pytest

from trajwp.data.dataset import SPLITS, DatasetConfig, generate_dataset
from trajwp.data.episode_generation import EpisodeConfig
from trajwp.geometry import heading_from_quaternion
from trajwp.sim.episodes import MAX_INSTRUCTION_TOKENS, read_split
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.scene_io import load_scene


def test_files_and_manifest(small_dataset):
    out, manifest = small_dataset
    for split in SPLITS:
        assert (out / split / f"{split}.json.gz").is_file() and (out / split / f"{split}_gt.json.gz").is_file()
    on_disk = json.loads((out / "dataset.json").read_text())
    assert on_disk["config"]["seed"] == 3 and on_disk["generator"]
    assert set(on_disk["scenes"]["val_unseen"]).isdisjoint(on_disk["scenes"]["train"])
    assert set(on_disk["scenes"]["val_seen"]) <= set(on_disk["scenes"]["train"])
    assert manifest["episodes"]["train"] == 16 and manifest["episodes"]["val_unseen"] == 8


@pytest.mark.slow
def test_episodes_follow_the_r2r_rules(small_dataset):
    out, _ = small_dataset
    pairs = {}
    for split in SPLITS:
        data = read_split(out / split / f"{split}.json.gz")
        assert len({e.episode_id for e in data.episodes}) == len(data.episodes)
        for e in data.episodes:
            scene_file = out / e.scene_id
            assert scene_file.is_file()
            assert EpisodeConfig().min_nodes <= len(e.reference_path) <= EpisodeConfig().max_nodes
            assert 5.0 <= e.geodesic_distance <= 20.0
            assert e.goals[0].radius == 3.0
            assert np.allclose(e.reference_path[0], e.start_position) and np.allclose(
                e.reference_path[-1], e.goals[0].position
            )
            assert e.start_rotation[0] == 0.0 and e.start_rotation[2] == 0.0
            assert len(e.instruction_tokens) == MAX_INSTRUCTION_TOKENS and e.instruction_text.endswith(".")
            truth = data.ground_truth[e.episode_id]
            assert truth.actions[-1] == 0 and truth.forward_steps == sum(a == 1 for a in truth.actions)
            assert len(truth.locations) == truth.forward_steps + 1
            assert np.allclose(truth.locations[0], e.start_position)
            pairs.setdefault(split, set()).add((e.scene_id, e.reference_path[0], e.reference_path[-1]))
        # Episodes of one trajectory share the path and start pose, as in R2R-CE.
        by_traj = {}
        for e in data.episodes:
            by_traj.setdefault(e.trajectory_id, set()).add((e.start_position, e.start_rotation, e.reference_path))
        assert all(len(v) == 1 for v in by_traj.values())
    assert pairs["train"].isdisjoint(pairs["val_seen"])  # val_seen: new episodes in train scenes


def test_geodesic_distance_and_goal_agree_with_the_scene(small_dataset):
    out, _ = small_dataset
    data = read_split(out / "val_unseen" / "val_unseen.json.gz")
    episode = data.episodes[0]
    pf = PathFinder(load_scene(out / episode.scene_id))
    assert pf.is_navigable(episode.goal_position)
    assert pf.geodesic_distance(episode.start_position, episode.goal_position) == pytest.approx(
        episode.geodesic_distance, rel=1e-6
    )
    assert math.isfinite(heading_from_quaternion(episode.start_rotation))


def test_train_vocabulary_encodes_every_split(small_dataset):
    out, _ = small_dataset
    train = read_split(out / "train" / "train.json.gz")
    unseen = read_split(out / "val_unseen" / "val_unseen.json.gz")
    assert unseen.vocab == train.vocab
    episode = train.episodes[0]
    assert list(episode.instruction_tokens) == train.vocab.encode(episode.instruction_text)


def test_same_seed_same_files(small_dataset, tmp_path):
    out, _ = small_dataset
    config = DatasetConfig(
        train_scenes=2, val_unseen_scenes=1, episodes_per_scene=8, val_seen_per_scene=3, seed=3, two_storey_share=0.0
    )
    generate_dataset(tmp_path / "again", config, workers=1)
    for split in SPLITS:
        for name in (f"{split}.json.gz", f"{split}_gt.json.gz"):
            assert (tmp_path / "again" / split / name).read_bytes() == (out / split / name).read_bytes()


def test_a_killed_generation_resumes_scene_by_scene_to_the_same_files(tmp_path, monkeypatch):
    import trajwp.data.dataset as dataset_module
    from trajwp.data.dataset import SCENES_DONE, DatasetConfig, generate_dataset

    config = DatasetConfig(
        train_scenes=2, val_unseen_scenes=1, episodes_per_scene=2, val_seen_per_scene=1, seed=4, two_storey_share=0.0
    )
    generate_dataset(tmp_path / "whole", config)
    real, built = dataset_module._generate_scene_result, []

    def dies_at_the_third(out, index, held_out, cfg):
        if len(built) == 2:
            raise KeyboardInterrupt  # the kill
        built.append(index)
        return real(out, index, held_out, cfg)

    monkeypatch.setattr(dataset_module, "_generate_scene_result", dies_at_the_third)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(tmp_path / "killed", config)
    assert sorted(p.stem for p in (tmp_path / "killed" / SCENES_DONE).iterdir()) == ["0", "1"]
    built.clear()
    monkeypatch.setattr(dataset_module, "_generate_scene_result", lambda *a: built.append(a[1]) or real(*a))
    generate_dataset(tmp_path / "killed", config)
    assert built == [2]  # only the scene the kill stopped is built again
    assert not (tmp_path / "killed" / SCENES_DONE).exists()
    for name in ("train/train.json.gz", "val_unseen/val_unseen_gt.json.gz", "dataset.json"):
        assert (tmp_path / "killed" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name


def test_swapped_instructions_keep_starts_goals_and_paths_and_come_from_another_path_of_the_scene(
    small_dataset, tmp_path, capsys
):
    """The words ablation: every episode keeps what it is (start, goal, reference, geodesic, ground
    truth) and reads an instruction written for another path of its own scene."""
    from trajwp.cli.main import main
    from trajwp.sim.episodes import read_split

    data, _ = small_dataset
    argv = ["dataset", "swap-instructions", "--data", str(data), "--split", "train", "--out", str(tmp_path)]
    assert main([*argv, "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    original = read_split(data / "train" / "train.json.gz")
    swapped = read_split(tmp_path / "train" / "train.json.gz")
    assert shown["episodes"] == len(original.episodes) and shown["kept_their_own"] == 0
    assert len({e.scene_id for e in original.episodes}) == 2  # swapped within each of two scenes
    assert [e.episode_id for e in swapped.episodes] == [e.episode_id for e in original.episodes]
    texts = {(e.scene_id, e.instruction_text): e.trajectory_id for e in original.episodes}
    for before, after in zip(original.episodes, swapped.episodes, strict=True):
        assert (after.start_position, after.start_rotation, after.goals) == (
            before.start_position,
            before.start_rotation,
            before.goals,
        )
        assert (after.reference_path, after.geodesic_distance) == (before.reference_path, before.geodesic_distance)
        assert after.instruction_text != before.instruction_text
        assert texts[(after.scene_id, after.instruction_text)] != before.trajectory_id  # another path's, same scene
    assert swapped.ground_truth == original.ground_truth
    assert main([*argv[:-2], "--out", str(data)]) == 2  # never over the dataset's own split
