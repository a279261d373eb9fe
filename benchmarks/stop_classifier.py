"""Can STOP be decided apart from the ghost choice, on the states the student reaches itself?

    python benchmarks/stop_classifier.py --navigator RUN/stages/stage1 --run RUN [--round 0] [--holdout 0.5]
        [--label teacher|success] [--threads 1] [--json]

Reads the states a navigator reached when it rolled out a DAgger round (``RUN/cache/dagger_<round>``,
each with the teacher's label and every slot's geodesic goal distance; ``train: {teacher_base: 0}``
makes them the student's own choices alone), runs ``--navigator`` on them and splits them by episode.
On one part it fits STOP classifiers, each a binary cross-entropy (positives weighted up to balance)
toward the teacher's STOP (``--label teacher``: within its 1.5 m) or toward the agent being within the
3 m of success (``--label success``):

- ``ten``: no fit, TEN's own softmax probability of STOP;
- ``hand``: an MLP on twelve figures of the state: TEN's STOP margin over its best ghost and its
  p(STOP), the decision's index, the instruction's sentences, the index per sentence, the ghosts, and
  the last three sentences' concept match (:func:`trajwp.models.ten.sentence_concept_match`, mean and
  largest) of the current node and of TEN's best ghost;
- ``tokens``: an MLP on TEN's last topological STOP and current-node tokens beside those figures.

On the held-out episodes it prints each classifier's ROC AUC and, for each threshold, the offline SR:
an episode stops at its first state whose probability reaches the threshold and succeeds where that
state's own goal distance is within 3 m; an episode where it never fires is counted a failure and
``unresolved`` (what it would have done after its last cached state is not in the cache). The
student's own rule (TEN's largest logit) is scored the same way: on its own states it fires where the
student stopped, so its offline SR is the student's, but for the cap.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from navigator_fit import forward_in_chunks
from own_states import round_decisions
from trajwp.models.ten import KIND_CURRENT, sentence_concept_match
from trajwp.nav.nav_state import STOP_SLOT
from trajwp.nav.navigator_checkpoint import load_bundle

SUCCESS_RADIUS = 3.0  # metres (VLN-CE's)
MATCHED_SENTENCES = 3
THRESHOLDS = (0.1, 0.2, 0.3, 0.5, 0.7, 0.9)
CHUNK = 64  # decisions per forward pass


def state_rows(model: torch.nn.Module, items: list, env_width: int) -> list[dict]:
    """Per cached decision: its episode, index, teacher label, own goal distance, TEN's p(STOP) and
    largest-logit choice, the hand figures (12,) and TEN's STOP and current-node tokens (2 D,)
    (``env_width``: the node features' F_env columns, before the concepts)."""
    captured: dict[str, torch.Tensor] = {}
    hook = model.topo_score.register_forward_hook(lambda _m, inputs, _o: captured.__setitem__("x", inputs[0]))
    end = model.config.text.sentence_end_token
    rows = []
    try:
        starts = range(0, len(items), CHUNK)
        for start, (batch, out) in zip(starts, forward_in_chunks(model, items, CHUNK), strict=True):
            logits = out["logits"]
            probability = torch.softmax(logits, dim=1)[:, STOP_SLOT]
            ghosts = logits.clone()
            ghosts[:, STOP_SLOT] = -torch.inf
            best_ghost, ghost_count = ghosts.max(dim=1), torch.isfinite(ghosts).sum(dim=1)
            margin = logits[:, STOP_SLOT] - best_ghost.values
            margin = torch.where(torch.isfinite(margin), margin, 10.0)  # no ghost: STOP is the only choice
            current = (batch["node_kind"] == KIND_CURRENT).float().argmax(dim=1)
            match = sentence_concept_match(batch["node_features"], batch["texts"], MATCHED_SENTENCES, env_width)
            rows_of = torch.arange(len(logits))
            here, there = match[rows_of, current], match[rows_of, best_ghost.indices]
            tokens = torch.cat([captured["x"][:, STOP_SLOT], captured["x"][rows_of, current]], dim=1)
            for i, (state, _, ids) in enumerate(items[start : start + CHUNK]):
                sentences = max(1, int((np.asarray(ids) == end).sum()))
                hand = [
                    float(margin[i]),
                    float(probability[i]),
                    state["index"] / 15.0,
                    sentences / 6.0,
                    state["index"] / sentences,
                    float(ghost_count[i]) / 10.0,
                    *here[i].tolist(),
                    *there[i].tolist(),
                ]
                rows.append(
                    {
                        "episode": int(state["episode_id"]),
                        "index": int(state["index"]),
                        "teacher_stop": int(state["target"]) == STOP_SLOT,
                        "distance": float(state["goal_distance"][STOP_SLOT]),
                        "largest_logit": float(int(logits[i].argmax()) == STOP_SLOT),
                        "ten": float(probability[i]),
                        "hand": np.asarray(hand, np.float32),
                        "tokens": tokens[i].numpy(),
                    }
                )
    finally:
        hook.remove()
    return rows


def fit_classifier(train: np.ndarray, labels: np.ndarray, test: np.ndarray, seed: int = 0) -> np.ndarray:
    """An MLP (64 hidden, dropout 0.2) fitted for 60 epochs by balanced binary cross-entropy on
    standardised ``train`` (n, F) rows toward ``labels`` (n,) bool; its probabilities on ``test``."""
    torch.manual_seed(seed)
    x, y = torch.from_numpy(train), torch.from_numpy(labels.astype(np.float32))
    mean, std = x.mean(0), x.std(0) + 1e-6
    model = nn.Sequential(nn.Linear(x.shape[1], 64), nn.GELU(), nn.Dropout(0.2), nn.Linear(64, 1))
    optimiser = torch.optim.AdamW(model.parameters(), 3e-3, weight_decay=0.01)
    positive = float(y.mean())
    pos_weight = torch.tensor((1 - positive) / max(positive, 1e-6))
    for _ in range(60):
        order = torch.randperm(len(x))
        for start in range(0, len(x), 256):
            chunk = order[start : start + 256]
            logit = model((x[chunk] - mean) / std).squeeze(-1)
            loss = nn.functional.binary_cross_entropy_with_logits(logit, y[chunk], pos_weight=pos_weight)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    model.eval()
    with torch.no_grad():
        return torch.sigmoid(model((torch.from_numpy(test) - mean) / std).squeeze(-1)).numpy()


def roc_auc(score: np.ndarray, positive: np.ndarray) -> float:
    """The probability that a positive scores above a negative (ties count half)."""
    pos, neg = score[positive], score[~positive]
    if not len(pos) or not len(neg):
        return float("nan")
    return float(((pos[:, None] > neg[None]).sum() + 0.5 * (pos[:, None] == neg[None]).sum()) / (len(pos) * len(neg)))


def offline_success(rows: list[dict], score: np.ndarray, threshold: float) -> tuple[float, float]:
    """(SR, unresolved share) over the episodes of ``rows`` when each stops at its first state whose
    ``score`` reaches ``threshold`` (see the module docstring)."""
    episodes: dict[int, list[tuple[int, float, float]]] = {}
    for row, value in zip(rows, score, strict=True):
        episodes.setdefault(row["episode"], []).append((row["index"], float(value), row["distance"]))
    success = unresolved = 0
    for states in episodes.values():
        fired = [distance for _, value, distance in sorted(states) if value >= threshold]
        success += bool(fired) and fired[0] <= SUCCESS_RADIUS
        unresolved += not fired
    return success / len(episodes), unresolved / len(episodes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--navigator", type=Path, required=True, help="the navigator whose states and TEN are read")
    parser.add_argument("--run", type=Path, required=True, help="the run whose DAgger cache is read")
    parser.add_argument("--round", type=int, default=0)
    parser.add_argument("--holdout", type=float, default=0.5, help="share of the episodes held out")
    parser.add_argument("--label", choices=("teacher", "success"), default="teacher")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    items = round_decisions(args.run, args.round)
    if any("goal_distance" not in state for state, _, _ in items):
        raise SystemExit(f"{args.run}: a DAgger cache recorded before the teacher kept the goal distances")
    bundle = load_bundle(args.navigator)
    if not bundle.agent_config.instruction_match:
        raise SystemExit(f"{args.navigator}: the hand figures read the view concepts (view_features)")
    rows = state_rows(bundle.ten.eval(), items, bundle.twp.config.encoder.hidden)
    episodes = sorted({row["episode"] for row in rows})
    held = set(np.random.default_rng(0).choice(episodes, int(len(episodes) * args.holdout), replace=False).tolist())
    train = [row for row in rows if row["episode"] not in held]
    test = [row for row in rows if row["episode"] in held]

    def labels(part: list[dict]) -> np.ndarray:
        if args.label == "teacher":
            return np.array([row["teacher_stop"] for row in part])
        return np.array([row["distance"] <= SUCCESS_RADIUS for row in part])

    def fitted(figures) -> np.ndarray:  # figures(row) -> (F,): an MLP fitted on train, scored on test
        return fit_classifier(
            np.stack([figures(r) for r in train]), labels(train), np.stack([figures(r) for r in test])
        )

    scores = {
        "largest logit": np.array([row["largest_logit"] for row in test]),
        "ten": np.array([row["ten"] for row in test]),
        "hand": fitted(lambda row: row["hand"]),
        "tokens": fitted(lambda row: np.concatenate([row["tokens"], row["hand"]])),
    }
    result = {"states": len(rows), "held_out_episodes": len(held), "positives": float(labels(rows).mean())}
    for name, score in scores.items():
        row = {"auc": roc_auc(score, labels(test))}
        for threshold in (0.5,) if name == "largest logit" else THRESHOLDS:
            row[f"sr@{threshold}"], row[f"unresolved@{threshold}"] = offline_success(test, score, threshold)
        result[name] = row
    if args.json:
        print(json.dumps(result))
        return
    print(json.dumps({k: v for k, v in result.items() if not isinstance(v, dict)}))
    for name in scores:
        print(json.dumps({"classifier": name} | {k: round(v, 3) for k, v in result[name].items()}))


if __name__ == "__main__":
    main()
