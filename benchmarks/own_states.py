"""How often a trained navigator agrees with its teacher on the states it reaches itself, against the
teacher's own states of the same episodes.

    python benchmarks/own_states.py --navigator RUN/stages/stage1 --run RUN [--round 0] [--threads 1] [--json]
        [--stop-thresholds 0.5,0.7,0.9]

A ``trajwp train ten`` run with DAgger caches, in ``RUN/cache/dagger_<round>``, the states its
navigator reached when it rolled out those episodes (the navigator at the end of the stage before:
``stages/stage1`` for round 0, ``stages/dagger<r-1>`` for round r), each with the teacher's label.
``RUN/cache/expert`` holds the teacher's own states of the same episodes. This script scores
``--navigator`` on both sets, by the index of the decision in its episode: the teacher's slot chosen
(accuracy) and, where the caches hold the teacher's goal distances, the share of choices within
0.5 m of it; and by what the teacher's label is (STOP, a ghost the current decision proposed, or an
older one, which walks back), with the share of the navigator's choices of each kind. A navigator
that fits its teacher's states but not its own is led off them by its own errors: what the closed
loop pays and a held-out score of the teacher's states does not show. With ``--stop-thresholds``, it
also prints, for each STOP threshold (``agent: {stop_threshold}``, ``eval nav --stop-threshold``),
how often the navigator stops where its teacher does (recall) and where it does not (false stops),
by decision index: on its own states, where a false stop ends the episode.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from navigator_fit import decision_scores, forward_in_chunks, indexed
from trajwp.nav.nav_state import STOP_SLOT, node_steps
from trajwp.nav.navigator import thresholded_choice
from trajwp.nav.navigator_checkpoint import load_bundle
from trajwp.train.decision_cache import load_cache

INDEX_GROUPS = ((0, 0), (1, 2), (3, 5), (6, 99))  # decisions by their index in the episode (inclusive)
SLOT_KINDS = ("stop", "ghost proposed here", "older ghost")  # what a slot is, for the teacher and the choice


def slot_kind(state: dict, slot: int) -> str:
    """Which of :data:`SLOT_KINDS` ``slot`` of ``state`` is: STOP, a ghost the current decision proposed,
    or one an earlier decision proposed (going there walks back along the map)."""
    if slot == STOP_SLOT:
        return SLOT_KINDS[0]
    steps = node_steps(state["slot_ids"], state["node_kind"])
    return SLOT_KINDS[1] if steps[slot] == steps.max() else SLOT_KINDS[2]


def scores_by_label(model: torch.nn.Module, items: list) -> dict[str, dict[str, float]]:
    """For the decisions where the teacher's label is each of :data:`SLOT_KINDS`: their count, the
    accuracy, and the share of the model's choices of each kind."""
    picked = [p for _, out in forward_in_chunks(model, items) for p in out["logits"].argmax(dim=1).tolist()]
    # (the teacher's label, the model's choice, their kinds), each decision's kinds read once
    decisions = [
        (x[0]["target"], p, slot_kind(x[0], x[0]["target"]), slot_kind(x[0], p))
        for x, p in zip(items, picked, strict=True)
    ]
    rows = {}
    for kind in SLOT_KINDS:
        mine = [d for d in decisions if d[2] == kind]
        if not mine:
            continue
        row = {"decisions": len(mine), "accuracy": sum(label == p for label, p, _, _ in mine) / len(mine)}
        for chosen in SLOT_KINDS:
            row[f"chose {chosen}"] = sum(d[3] == chosen for d in mine) / len(mine)
        rows[f"teacher: {kind}"] = row
    return rows


def scores_by_index(model: torch.nn.Module, items: list) -> dict[str, dict[str, float]]:
    """:func:`navigator_fit.decision_scores` of all ``items`` and of each :data:`INDEX_GROUPS` group."""
    rows = {"all": decision_scores(model, items) | {"decisions": len(items)}}
    for first, last in INDEX_GROUPS:
        group = [x for x in items if first <= x[0]["index"] <= last]
        if group:
            rows[f"decisions {first}-{last}"] = decision_scores(model, group) | {"decisions": len(group)}
    return rows


def stop_rates(model: torch.nn.Module, items: list, thresholds: list[float | None]) -> dict[str, dict[str, float]]:
    """For each of ``thresholds`` (None: the largest logit), the share of the teacher's STOPs at which the
    navigator stops (``recall``) and of its other decisions (``false_stop``), overall and for each
    :data:`INDEX_GROUPS` group (``false_stop d<first>-<last>``)."""
    logits = [row for _, out in forward_in_chunks(model, items) for row in out["logits"]]
    stops = [int(x[0]["target"]) == STOP_SLOT for x in items]
    index = [x[0]["index"] for x in items]
    rows = {}
    for threshold in thresholds:
        chose = [thresholded_choice(row, threshold) == STOP_SLOT for row in logits]
        row = {"teacher_stops": sum(stops), "others": len(stops) - sum(stops)}
        row["recall"] = _share([c for c, s in zip(chose, stops, strict=True) if s])
        row["false_stop"] = _share([c for c, s in zip(chose, stops, strict=True) if not s])
        for first, last in INDEX_GROUPS:
            group = [c for c, s, i in zip(chose, stops, index, strict=True) if not s and first <= i <= last]
            row[f"false_stop d{first}-{last}"] = _share(group)
        rows[f"stop threshold {threshold}"] = row
    return rows


def round_decisions(run: Path, round_index: int) -> list:
    """The decisions a run's DAgger round ``round_index`` cached (``RUN/cache/dagger_<round>``), each
    state with its ``index`` in its episode; exits naming the folder where it holds none."""
    folder = run / "cache" / f"dagger_{round_index}"
    decisions = indexed(load_cache([folder]))
    if not decisions:
        raise SystemExit(f"{folder}: no cached DAgger decisions")
    return decisions


def _share(flags: list[bool]) -> float:
    return sum(flags) / len(flags) if flags else float("nan")


def _thresholds(text: str) -> list[float | None]:
    return [None, *(float(t) for t in text.split(","))] if text else []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--navigator", type=Path, required=True, help="the navigator scored (a run or a stage)")
    parser.add_argument("--run", type=Path, required=True, help="the run whose caches are read")
    parser.add_argument("--round", type=int, default=0, help="the DAgger round whose rollouts are the own states")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    parser.add_argument(
        "--stop-thresholds",
        type=_thresholds,
        default=[],
        metavar="P,P,...",
        help="STOP thresholds whose recall and false stops to print (beside the largest logit's)",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    own = round_decisions(args.run, args.round)
    episodes = {state["episode_id"] for state, _, _ in own}
    expert = [x for x in indexed(load_cache([args.run / "cache" / "expert"])) if x[0]["episode_id"] in episodes]
    model = load_bundle(args.navigator).ten
    result = {
        "episodes": len(episodes),
        "teacher_states": scores_by_index(model, expert) | scores_by_label(model, expert),
        "own_states": scores_by_index(model, own) | scores_by_label(model, own),
    }
    if args.stop_thresholds:
        result["own_states_stops"] = stop_rates(model, own, args.stop_thresholds)
    if args.json:
        print(json.dumps(result))
        return
    for name in ("teacher_states", "own_states", "own_states_stops"):
        for group, row in result.get(name, {}).items():
            print(json.dumps({"states": name, "group": group} | {k: round(v, 3) for k, v in row.items()}))


if __name__ == "__main__":
    main()
