"""The diagnostic scripts under benchmarks/: what they count, on little states with known labels."""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from navigator_states import random_states
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.ten import TEN
from trajwp.nav.nav_state import collate_states

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _script(name: str):
    sys.path.insert(0, str(BENCHMARKS))  # the scripts import one another, as when run from there
    try:
        spec = importlib.util.spec_from_file_location(f"benchmark_{name}", BENCHMARKS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARKS))
    return module


def test_own_states_counts_each_decision_by_its_index_in_its_episode_and_scores_every_group():
    own_states = _script("own_states")
    items = random_states(7)
    for i, (state, _, _) in enumerate(items):  # episodes 10, 11, 10, 11, ... in the cache's order
        state["episode_id"] = 10 + i % 2
    indexed = own_states.indexed(items)
    assert [s["index"] for s, _, _ in indexed] == [0, 0, 1, 1, 2, 2, 3]
    torch.manual_seed(0)
    config = TENConfig(hidden=16, heads=2, layers=1, node_feature_dim=8, map_feature_dim=6, metric_grid=5)
    model = TEN(replace(config, text=TextConfig(vocab_size=50)))
    rows = own_states.scores_by_index(model, indexed)
    assert rows["all"]["decisions"] == 7
    assert rows["decisions 0-0"]["decisions"] == 2 and rows["decisions 1-2"]["decisions"] == 4
    assert rows["decisions 3-5"]["decisions"] == 1 and "decisions 6-99" not in rows
    # the accuracy is the share of argmax choices equal to the label, from one batch as in the script
    with torch.no_grad():
        batch = collate_states(*map(list, zip(*indexed, strict=True)))
        chosen = model.eval()(batch)["logits"].argmax(dim=1).tolist()
    right = sum(c == s["target"] for c, (s, _, _) in zip(chosen, indexed, strict=True))
    assert rows["all"]["accuracy"] == right / 7
    by_label = own_states.scores_by_label(model, indexed)
    assert sum(row["decisions"] for row in by_label.values()) == 7
    for name, row in by_label.items():  # every choice is of one kind; a right one is of the label's kind
        shares = [row[f"chose {kind}"] for kind in own_states.SLOT_KINDS]
        assert abs(sum(shares) - 1) < 1e-9 and row["accuracy"] <= row[f"chose {name.removeprefix('teacher: ')}"]


class _StopLogits(torch.nn.Module):
    """A stand-in navigator: STOP's logit given per decision (in the cache's order), 0 for every ghost."""

    def __init__(self, stop: list[float]) -> None:
        super().__init__()
        self.stop, self.seen = torch.tensor(stop), 0

    def forward(self, batch: dict) -> dict:
        mask = batch["candidate_mask"]
        logits = torch.where(mask, torch.zeros(mask.shape), torch.tensor(float("-inf")))
        logits[:, 0] = self.stop[self.seen : self.seen + len(mask)]
        self.seen += len(mask)
        return {"logits": logits}


def test_own_states_stop_rates_count_stops_by_the_teachers_label_and_by_a_threshold():
    own_states = _script("own_states")
    items = random_states(8)
    for i, (state, _, _) in enumerate(items):  # one episode; the teacher stops at the odd decisions
        state["episode_id"] = 3
        state["target"] = 0 if i % 2 else int(np.flatnonzero(state["candidate_mask"][1:])[0]) + 1
    items = own_states.indexed(items)
    stop_logits = [9.0, 9.0, 9.0, 0.5, -9.0, 9.0, -9.0, -9.0]  # STOP chosen at decisions 0-3 and 5
    probabilities = []  # STOP's softmax probability where it is chosen: near 1 at +9, about 1/4 at 0.5
    for (state, _, _), logit in zip(items, stop_logits, strict=True):
        ghosts = int(state["candidate_mask"][1:].sum())
        probabilities.append(np.exp(logit) / (np.exp(logit) + ghosts))
    assert max(probabilities[i] for i in (4, 6, 7)) < 0.01 < probabilities[3] < 0.5
    assert 0.5 < min(probabilities[i] for i in (0, 1, 2, 5))
    rows = own_states.stop_rates(_StopLogits(stop_logits), items, [None, 0.5, 0.01])
    plain, strict, loose = rows["stop threshold None"], rows["stop threshold 0.5"], rows["stop threshold 0.01"]
    assert plain["teacher_stops"] == plain["others"] == 4
    assert plain["recall"] == 3 / 4 and plain["false_stop"] == 2 / 4  # stops at 1, 3, 5; and at 0, 2
    assert strict["recall"] == 2 / 4 and strict["false_stop"] == 2 / 4  # not at 3 any more
    assert loose == plain  # at 0.01: STOP wherever its logit is 0.5 or 9, as the largest logit
    assert plain["false_stop d0-0"] == 1.0 and plain["false_stop d1-2"] == 1.0 and plain["false_stop d3-5"] == 0.0


def test_own_states_tells_stop_a_ghost_proposed_here_and_an_older_one_apart():
    own_states = _script("own_states")
    # STOP, the node visited first (id 5), the current one (id 9), a ghost made between them (id 7:
    # proposed at the first decision) and one made after the current node (id 11: proposed here)
    state = {"node_kind": np.array([0, 1, 2, 3, 3]), "slot_ids": np.array([0, 5, 9, 7, 11])}
    kinds = [own_states.slot_kind(state, slot) for slot in (0, 3, 4)]
    assert kinds == ["stop", "older ghost", "ghost proposed here"]


class _TextLengthStop(torch.nn.Module):
    """A stand-in navigator that reads only the words: STOP's logit is the instruction's length / 10 (or
    0 with ``blind``), every candidate ghost's 0."""

    def __init__(self, blind: bool = False) -> None:
        super().__init__()
        self.blind = blind

    def forward(self, batch: dict) -> dict:
        mask = batch["candidate_mask"]
        logits = torch.where(mask, torch.zeros(mask.shape), torch.tensor(float("-inf")))
        logits[:, 0] = 0.0 if self.blind else torch.tensor([len(t) / 10 for t in batch["texts"]])
        return {"logits": logits}


def test_word_use_is_zero_for_a_navigator_blind_to_the_words_and_the_mean_log_ratio_otherwise():
    from trajwp.nav.navigator import NavigatorActingConfig

    fit = _script("navigator_fit")
    items = random_states(6)
    texts = ["go", "walk on past the sofa", "turn left", "stop here now please", "x", "enter the kitchen"]
    items = [
        (s | {"episode_id": i // 2, "target": 0 if i % 2 else s["target"]}, texts[i], k)
        for i, (s, _, k) in enumerate(items)
    ]
    items = fit.indexed(items)  # episodes 0, 0, 1, 1, 2, 2: indices 0, 1, 0, 1, 0, 1
    acting = NavigatorActingConfig()
    blind = fit.word_use(_TextLengthStop(blind=True), items, acting)
    assert all(blind[k] == 0.0 for k in ("all", "first", "later", "stop")) and blind["p_own"] == blind["p_other"]
    scores = fit.word_use(_TextLengthStop(), items, acting)
    order = np.random.default_rng(0).permutation(6)  # the function's shuffle; each reads the next one's words
    ratios, stops, firsts = [], [], []
    for place, i in enumerate(order):
        j = order[(place + 1) % 6]
        if items[i][0]["episode_id"] == items[j][0]["episode_id"]:
            continue  # the same episode's words: not contrasted
        state = items[i][0]
        ghosts = int(state["candidate_mask"].sum()) - 1

        def log_p(text: str, state=state, ghosts=ghosts) -> float:
            stop = len(text) / 10
            norm = np.log(np.exp(stop) + ghosts)
            return (stop if state["target"] == 0 else 0.0) - norm

        ratios.append(log_p(items[i][1]) - log_p(items[j][1]))
        stops.append(state["target"] == 0)
        firsts.append(state["index"] == 0)
    ratios, stops, firsts = np.array(ratios), np.array(stops), np.array(firsts)
    assert abs(scores["all"] - ratios.mean()) < 1e-5
    assert abs(scores["stop"] - ratios[stops].mean()) < 1e-5
    assert abs(scores["first"] - ratios[firsts].mean()) < 1e-5 and abs(scores["later"] - ratios[~firsts].mean()) < 1e-5


class _FirstSentence(torch.nn.Module):
    """A stand-in navigator whose progress head always names the first sentence."""

    def forward(self, batch: dict) -> dict:
        progress = torch.full(batch["progress_target"].shape, float("-inf"))
        progress[:, 0] = 1.0
        progress[:, 1] = 0.0
        return {"logits": torch.zeros(batch["candidate_mask"].shape), "progress": progress}


def test_the_progress_accuracy_counts_the_decisions_whose_target_holds_the_predicted_sentence():
    fit = _script("navigator_fit")
    items = random_states(4)
    targets = [np.array([1.0, 0.0]), np.array([0.5, 0.5]), np.array([0.0, 1.0]), None]  # the last: unknown
    items = [
        (s | {"progress_target": t} if t is not None else s, text, k)
        for (s, text, k), t in zip(items, targets, strict=True)
    ]
    assert abs(fit.progress_accuracy(_FirstSentence(), items) - 2 / 3) < 1e-9


def test_the_near_columns_are_the_near_block_and_its_match_only():
    """Layout F_env | concepts | near | concepts x words | near x words: no-near's columns are the
    second and the fourth block; without a near block there are none."""
    from trajwp.nav.navigator import NavigatorActingConfig
    from trajwp.sim.view_labels import CONCEPTS

    c, env = len(CONCEPTS), 16
    near = NavigatorActingConfig(view_features="labels", instruction_match=True, near_radius=2.0)
    assert near.near_columns(env) == [slice(env + c, env + 2 * c), slice(env + 3 * c, env + 4 * c)]
    unmatched = NavigatorActingConfig(view_features="labels", near_radius=2.0)
    assert unmatched.near_columns(env) == [slice(env + c, env + 2 * c)]
    assert NavigatorActingConfig(view_features="labels", instruction_match=True).near_columns(env) == []
    assert env + 4 * c == env + near.semantic_width  # the blocks fill the view features


def test_the_stop_classifiers_auc_and_offline_success_by_hand():
    stop_classifier = _script("stop_classifier")
    positive = np.array([True, False, True, False])
    assert stop_classifier.roc_auc(np.array([0.9, 0.1, 0.8, 0.2]), positive) == 1.0
    assert stop_classifier.roc_auc(np.array([0.1, 0.9, 0.2, 0.8]), positive) == 0.0
    assert stop_classifier.roc_auc(np.array([0.5, 0.5, 0.5, 0.5]), positive) == 0.5  # ties count half
    # episode 1 fires first at index 1, 2 m from the goal (a success, though index 2 would fail);
    # episode 2 first at index 0, 5 m away (a failure); episode 3 never: a failure, unresolved
    rows = [
        {"episode": 1, "index": 2, "distance": 6.0},
        {"episode": 1, "index": 0, "distance": 8.0},
        {"episode": 1, "index": 1, "distance": 2.0},
        {"episode": 2, "index": 0, "distance": 5.0},
        {"episode": 2, "index": 1, "distance": 1.0},
        {"episode": 3, "index": 0, "distance": 1.0},
    ]
    score = np.array([0.9, 0.1, 0.6, 0.7, 0.9, 0.2])
    assert stop_classifier.offline_success(rows, score, 0.5) == (1 / 3, 1 / 3)
    assert stop_classifier.offline_success(rows, score, 0.15) == (2 / 3, 0.0)  # episode 3 fires at 0.2


def test_the_stop_classifier_learns_a_rule_its_figures_hold():
    stop_classifier = _script("stop_classifier")
    rng = np.random.default_rng(0)
    train, test = rng.normal(size=(400, 3)).astype(np.float32), rng.normal(size=(200, 3)).astype(np.float32)

    def rare(x: np.ndarray) -> np.ndarray:  # about 16 % positives, as few as the teacher's STOPs
        return x[:, 0] > 1.0

    probability = stop_classifier.fit_classifier(train, rare(train), test)
    assert probability.shape == (200,) and ((probability >= 0) & (probability <= 1)).all()
    assert stop_classifier.roc_auc(probability, rare(test)) > 0.95
