"""The navigator's training augmentations: the generator's paraphrases of the train episodes (each
episode's own draws, refused when written with other settings or for a scene with nothing to name), the
epoch's decisions under them (the instruction-match columns recomputed for the new words, the cached
states untouched), and environmental dropout (the same channels at every node of a decision, the map's
channels shared by trajectories and cells, survivors scaled)."""

from __future__ import annotations

import random
import re
from collections import Counter

import numpy as np
import pytest
import torch

from navigator_states import batch_of, random_states
from trajwp.data.instruction_paraphrases import read_paraphrases, write_paraphrases
from trajwp.errors import TrajwpError
from trajwp.nav.navigator import NavigatorActingConfig, rematched_node_features
from trajwp.run_folder import file_digest
from trajwp.sim.episodes import InstructionVocab, read_split
from trajwp.sim.view_labels import CONCEPTS, mentioned_concepts
from trajwp.train.augmentation import drop_feature_channels, paraphrased_pool


def _train(data):
    path = data / "train" / "train.json.gz"
    return read_split(path), file_digest(path)


def test_paraphrases_are_each_episodes_own_draws_and_reused_only_for_the_same_settings(small_dataset, tmp_path):
    data, _ = small_dataset
    split, digest = _train(data)
    ids = [e.episode_id for e in split.episodes][:4]
    both = write_paraphrases(data, "train", ids, 3, 0, tmp_path / "all.json", digest)
    alone = write_paraphrases(data, "train", ids[2:3], 3, 0, tmp_path / "one.json", digest)
    assert alone[ids[2]] == both[ids[2]]  # whatever else was written before it
    assert all(len(texts) == 3 and all(t.strip() for t in texts) for texts in both.values())
    own = {e.episode_id: e.instruction_text for e in split.episodes}
    assert any(text != own[i] for i in ids for text in both[i])
    assert len({t for texts in both.values() for t in texts}) > 3  # not one sentence over and over
    assert read_paraphrases(tmp_path / "all.json")[1] == both
    again = write_paraphrases(data, "train", ids, 3, 0, tmp_path / "all.json", digest)
    assert again == both
    with pytest.raises(TrajwpError, match=r"'count': 3.*'count': 2"):
        write_paraphrases(data, "train", ids, 2, 0, tmp_path / "all.json", digest)


def test_paraphrases_name_the_scene_that_has_no_rooms_and_a_file_that_is_not_theirs(small_dataset, tmp_path):
    import shutil

    data, _ = small_dataset
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    split, digest = _train(copy)
    first = split.episodes[0]
    sidecar = (copy / first.scene_id).with_suffix(".json")
    import json

    document = json.loads(sidecar.read_text())
    document["rooms"] = []
    sidecar.write_text(json.dumps(document))
    with pytest.raises(TrajwpError, match=rf"{re.escape(first.scene_id)}.*none: set train\.paraphrases to 0"):
        write_paraphrases(copy, "train", [first.episode_id], 2, 0, tmp_path / "p.json", digest)
    assert not (tmp_path / "p.json").exists()
    (tmp_path / "bad.json").write_text('{"paraphrases": {}}')
    with pytest.raises(TrajwpError, match=r"bad\.json: not a paraphrases file"):
        read_paraphrases(tmp_path / "bad.json")


def _matched_state(rng: np.random.Generator, own_text: str) -> dict:
    """A state whose node features are [F_env (4) | concepts | concepts x named by own_text]."""
    width = len(CONCEPTS)
    concepts = (rng.random((3, width)) < 0.2).astype(np.float16)
    f_env = rng.normal(size=(3, 4)).astype(np.float16)
    features = np.concatenate([f_env, concepts, concepts * mentioned_concepts(own_text)], axis=1)
    return {"node_features": features, "episode_id": 7}


def test_a_paraphrased_decision_reads_the_new_words_in_its_match_columns_and_the_cache_is_untouched():
    rng = np.random.default_rng(0)
    own, other = "walk to the red sofa", "stop by the blue bed in the bedroom"
    state = _matched_state(rng, own)
    before = state["node_features"].copy()
    vocab = InstructionVocab.build([own, other])
    acting = NavigatorActingConfig(view_features="labels", instruction_match=True)
    pool = [(state, own, np.asarray(vocab.encode(own))), ({"node_features": before, "episode_id": 3}, own, None)]
    seen = Counter()
    for seed in range(40):
        out = paraphrased_pool(pool, {7: [other]}, vocab, acting, random.Random(seed))
        (new_state, text, tokens), untouched = out
        seen[text] += 1
        assert untouched[0]["episode_id"] == 3 and untouched[1] == own  # episode 3 has no paraphrases
        if text == other:
            width = len(CONCEPTS)
            concepts = before[:, 4 : 4 + width].astype(np.float32)
            assert np.array_equal(new_state["node_features"][:, -width:], concepts * mentioned_concepts(other))
            assert np.array_equal(new_state["node_features"][:, : 4 + width], before[:, : 4 + width])
            assert list(tokens) == vocab.encode(other)
        else:
            assert new_state is state
    assert seen[own] > 5 and seen[other] > 5
    assert np.array_equal(state["node_features"], before)


def test_rematching_names_what_the_new_instruction_names_and_nothing_without_instruction_match():
    rng = np.random.default_rng(1)
    state = _matched_state(rng, "walk to the red sofa")
    sofa = CONCEPTS.index(next(c for c in CONCEPTS if c.endswith(":sofa")))
    state["node_features"][:, 4 + sofa] = 1.0
    plain = NavigatorActingConfig(view_features="labels")
    bed_words = mentioned_concepts("go to the bed")
    assert rematched_node_features(state["node_features"], bed_words, plain) is state["node_features"]
    match = NavigatorActingConfig(view_features="labels", instruction_match=True)
    width = len(CONCEPTS)
    sofa_named = rematched_node_features(state["node_features"], mentioned_concepts("walk to the red sofa"), match)
    assert (sofa_named[:, 4 + width + sofa] == 1).all()
    bed_named = rematched_node_features(sofa_named, bed_words, match)
    assert (bed_named[:, 4 + width + sofa] == 0).all()
    bed = CONCEPTS.index("category:bed")
    assert np.array_equal(bed_named[:, 4 + width + bed], state["node_features"][:, 4 + bed])


def test_rematching_with_near_concepts_renames_both_blocks_from_their_own_concepts():
    """Layout F_env | concepts | near concepts | both times the instruction's: a new instruction's match
    is each block times what it names, the blocks themselves untouched."""
    c = len(CONCEPTS)
    rng = np.random.default_rng(2)
    features = np.concatenate([rng.normal(size=(3, 4)), rng.random((3, 2 * c)), np.zeros((3, 2 * c))], axis=1)
    acting = NavigatorActingConfig(view_features="labels", instruction_match=True, near_radius=1.5)
    sofa_words = mentioned_concepts("stop beside the red sofa")
    matched = rematched_node_features(features, sofa_words, acting)
    assert np.array_equal(matched[:, : 4 + 2 * c], features[:, : 4 + 2 * c])
    assert np.allclose(matched[:, 4 + 2 * c : 4 + 3 * c], features[:, 4 : 4 + c] * sofa_words)
    assert np.allclose(matched[:, 4 + 3 * c :], features[:, 4 + c : 4 + 2 * c] * sofa_words)
    assert (matched[:, 4 + 2 * c :] > 0).sum() > 0 and sofa_words.sum() >= 2


def test_environmental_dropout_zeroes_the_same_channels_at_every_node_and_scales_the_rest():
    batch = batch_of(random_states(6))
    batch["node_features"] = torch.ones_like(batch["node_features"])
    batch["traj_features"] = torch.ones_like(batch["traj_features"])
    batch["bev_features"] = torch.ones_like(batch["bev_features"])
    assert drop_feature_channels(batch, 0.0, torch.Generator()) is batch
    out = drop_feature_channels(batch, 0.5, torch.Generator().manual_seed(0))
    nodes, traj, bev = out["node_features"], out["traj_features"], out["bev_features"]
    assert set(nodes.unique().tolist()) <= {0.0, 2.0} and set(bev.unique().tolist()) <= {0.0, 2.0}
    assert torch.equal(nodes, nodes[:, :1].expand_as(nodes))  # one mask per decision, every node
    assert torch.equal(traj, bev[:, :1, None, :].expand_as(traj))  # trajectories and cells: the map's mask
    dropped = float((nodes[:, 0] == 0).float().mean())
    assert 0.2 < dropped < 0.8
    assert not torch.equal(nodes[0, 0], nodes[1, 0])  # each decision its own draw
    assert torch.equal(batch["node_features"], torch.ones_like(nodes))  # the input batch kept
    again = drop_feature_channels(batch, 0.5, torch.Generator().manual_seed(0))
    assert torch.equal(again["node_features"], nodes)
