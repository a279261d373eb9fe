"""How much of what the navigator learns carries over to episodes it was not trained on, by its inputs.

    python benchmarks/navigator_fit.py --run RUN [--data DATA] [--holdout 100 | --holdout-ids FIRST:LAST]
        [--epochs 8] [--inputs all]
        [--train-episodes N] [--paraphrases 0] [--feature-dropout 0] [--soft-targets 0] [--distance-loss 0]
        [--instruction-contrast 0] [--progress-loss 0 [--forced-progress] | --oracle-progress]
        [--masked-word-loss 0] [--masked-word-kind any|concepts] [--branch-epochs 0 [--branch-weight 1]]
        [--no-metric]
        [--threads 1] [--json] [--model FIELD=VALUE ...]

Reads the teacher's decisions cached by a ``trajwp train ten`` run (``RUN/cache/expert``) and keeps its
last ``--holdout`` episodes out. It then trains a fresh TEN of the run's model settings on the others
(or on the first ``--train-episodes`` of them: the decision-level learning curve),
with the run's batch size and learning rate. After every epoch it prints the decision accuracy (the
teacher's slot chosen) on the training decisions and on the held-out episodes' decisions, and on
their first decisions alone. Where the cache holds the teacher's goal distances (caches recorded since
they were kept), it also prints the held-out regret (how much farther from the goal, in geodesic
metres, the chosen slot is than the teacher's, on average) and the share of held-out decisions whose
chosen slot is within 0.5 m of the teacher's: a choice that is not the teacher's slot can be as good.
``--soft-targets T`` trains toward the teacher's soft targets at T metres (``train.soft_targets``).
``--distance-loss W`` adds the goal-distance head (``model.goal_distance_head``) and its regression at
weight W (``train.distance_loss``).

``--masked-word-loss W`` adds masked language modelling on the map (``model.masked_words``, with
``text_from_graph``) at weight W (``train.masked_word_loss``, 15 % of the words hidden; with
``--masked-word-kind concepts`` 15 % of the concept words, each with all its mentions); each epoch's
row then has the hidden words' training loss and accuracy.

``--progress-loss W`` adds the sentence-progress head (``model.sentence_progress``) and its
cross-entropy at weight W (``train.progress_loss``); ``--oracle-progress`` gives the navigator the true
sentence instead of its prediction, in training and held out: what knowing where the instruction is
would be worth; ``--forced-progress`` (with ``--progress-loss``) gives it the true sentence in training
only and its own prediction held out (teacher forcing). They read the dataset's sentence alignment
(``train/train_alignment.json.gz``).

``--branch-epochs E`` trains a navigator that reads neither words nor views for E epochs first
(:mod:`trajwp.train.branch_points`) and prints, every epoch, the held-out accuracy on its errors there
(``held_out_branch_points``: the decisions where geometry alone does not tell the teacher's choice);
``--branch-weight W`` weighs its errors on the training decisions W in the loss (``train.branch_weight``:
Just Train Twice).

``--model`` changes a field of the run's TEN config (``step_embedding=true``, ``text.kind=minilm``; the
value read as JSON, else as a string): model changes measured on the same cache.

``--inputs`` takes the navigator's words or views away:
- ``no-words``: every word reads as UNK;
- ``no-views``: the node features are zeros;
- ``geometry``: both;
- ``no-concepts``: the view features' columns after F_env are zeros (a navigator run with
  ``--view-features``: what the view encoder's concepts add);
- ``no-near``: the near block of the view features and its instruction match are zeros (a run with
  ``agent: {near_radius: R}``: what knowing the concepts within reach adds).

Every epoch's row also has the held-out word use (``held_out_word_use_*``, :func:`word_use`): how much
more likely the teacher's slot is under the decision's own instruction than under another episode's,
in nats, at the first decisions, the later ones and the teacher's STOPs (``benchmarks/word_use.py``
scores a trained navigator so).

A navigator that reads its inputs does better with them than without on held-out episodes. One that
fits its training episodes by heart does better on the training decisions only.
"""

from __future__ import annotations

import argparse
import json
import random
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from trajwp.config_fields import config_from_json, config_to_json
from trajwp.data.instruction_paraphrases import write_paraphrases
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import read_checkpoint_config
from trajwp.models.factory import build_model
from trajwp.models.navigator_config import TENConfig
from trajwp.models.ten import choice_regret
from trajwp.nav.nav_state import KIND_GHOST, STOP_SLOT, collate_states
from trajwp.nav.navigator import NavigatorActingConfig
from trajwp.nav.navigator_checkpoint import load_bundle, sized_ten_config, vocabulary_text_config
from trajwp.run_folder import file_digest
from trajwp.sim.episodes import read_split
from trajwp.train.augmentation import mismatched_instructions, paraphrased_pool
from trajwp.train.branch_points import geometry_navigator, weigh_decisions, wrong_decisions
from trajwp.train.cached_labels import episode_routes, training_alignments, with_progress_targets
from trajwp.train.decision_cache import load_cache
from trajwp.train.navigator_epoch import train_epoch, warmup_factor
from trajwp.train.navigator_train_config import MASKED_WORD_KINDS, NavigatorTrainConfig

INPUTS = ("all", "no-words", "no-views", "geometry", "no-concepts", "no-near")
STOP_RADIUS = NavigatorTrainConfig.teacher_radius  # metres: the teacher's default, for the distance head's rule


def indexed(items: list) -> list:
    """Cached decisions (state, text, tokens), each state with its ``index`` in its episode (the order
    the decisions were cached in)."""
    seen: dict[int, int] = {}
    out = []
    for state, text, tokens in items:
        index = seen.get(state["episode_id"], 0)
        seen[state["episode_id"]] = index + 1
        out.append((state | {"index": index}, text, tokens))
    return out


def forward_in_chunks(model: torch.nn.Module, items: list, size: int = 64):
    """(batch, the model's output) for ``items`` in chunks of ``size``, in eval mode without gradients;
    the model is back in training mode afterwards."""
    model.eval()
    with torch.no_grad():
        for start in range(0, len(items), size):
            chunk = items[start : start + size]
            batch = collate_states([s for s, _, _ in chunk], [t for _, t, _ in chunk], [k for _, _, k in chunk])
            yield batch, model(batch)
    model.train()


def cached_episodes(
    run: Path, inputs: str, env_width: int, acting: NavigatorActingConfig | None = None
) -> list[tuple[int, list]]:
    """(episode id, its decisions as (state, text, tokens)) of the run's expert cache, with ``inputs``
    (``env_width``: the node features' F_env columns, before the view features; ``acting``: the run's
    acting config, which ``no-near`` reads); each state carries its ``index`` in its episode."""
    hidden = acting.near_columns(env_width) if inputs == "no-near" and acting is not None else []
    episodes: dict[int, list] = {}
    for state, text, tokens in indexed(load_cache([run / "cache" / "expert"])):
        if inputs in ("no-words", "geometry"):
            tokens = np.where(np.asarray(tokens) > 0, 1, 0)  # every word UNK, the length kept
        if inputs in ("no-views", "geometry"):
            state["node_features"] = np.zeros_like(state["node_features"])
        if inputs == "no-concepts":
            state["node_features"] = state["node_features"].copy()
            state["node_features"][:, env_width:] = 0
        if hidden:
            state["node_features"] = state["node_features"].copy()
            for columns in hidden:
                state["node_features"][:, columns] = 0
        episodes.setdefault(state["episode_id"], []).append((state, text, tokens))
    return list(episodes.items())


def changed_config(config: TENConfig, changes: list[str]) -> TENConfig:
    """``config`` with each ``FIELD=VALUE`` of ``changes`` set (dotted fields reach nested sections)."""
    fields = config_to_json(config)
    for change in changes:
        name, sep, text = change.partition("=")
        if not sep:
            raise SystemExit(f"--model {change!r}: expected FIELD=VALUE")
        try:
            value = json.loads(text)
        except ValueError:
            value = text
        *sections, last = name.split(".")
        target = fields
        for section in sections:
            target = target[section]
        target[last] = value
    return config_from_json(TENConfig, fields, "--model")


def decision_scores(model: torch.nn.Module, items: list, first_only: bool = False) -> dict[str, float]:
    """Over ``items`` (or their first decisions): ``accuracy``, the share where the model picks the
    teacher's slot; ``stop_recall``, the share of the teacher's STOPs the model takes, and
    ``false_stop``, the share of the teacher's moves where it stops instead; with a goal-distance head,
    the same two for the rule "STOP where the predicted distance of the agent is within the teacher's
    STOP_RADIUS" (``distance_rule_*``); with the teacher's goal distances, ``regret`` (metres, the mean
    over the choices the goal can be reached from) and ``within_half_metre``, the share whose choice is
    at most 0.5 m farther."""
    items = [x for x in items if x[0]["index"] == 0] if first_only else items
    right, extra, near, reachable = 0, 0.0, 0, 0
    stops = {"stop_recall": [], "false_stop": [], "distance_rule_stop_recall": [], "distance_rule_false_stop": []}
    for batch, out in forward_in_chunks(model, items):
        chosen = out["logits"].argmax(dim=1)
        right += int((chosen == batch["target"]).sum())
        teacher_stops = batch["target"] == STOP_SLOT
        stops["stop_recall"] += (chosen[teacher_stops] == STOP_SLOT).tolist()
        stops["false_stop"] += (chosen[~teacher_stops] == STOP_SLOT).tolist()
        if "goal_distance" in out:  # STOP by the teacher's own rule, read from the predicted distance
            rule = out["goal_distance"][:, STOP_SLOT] <= STOP_RADIUS
            stops["distance_rule_stop_recall"] += rule[teacher_stops].tolist()
            stops["distance_rule_false_stop"] += rule[~teacher_stops].tolist()
        if "goal_distance" in batch:
            more = choice_regret(chosen, batch["target"], batch["goal_distance"])
            finite = torch.isfinite(more)
            extra += float(more[finite].sum())
            reachable += int(finite.sum())
            near += int((more <= 0.5).sum())
    scores = {"accuracy": right / max(1, len(items))} | {k: float(np.mean(v)) for k, v in stops.items() if v}
    if reachable:
        scores |= {"regret": extra / reachable, "within_half_metre": near / max(1, len(items))}
    return scores


def progress_accuracy(model: torch.nn.Module, items: list) -> float:
    """The share of ``items`` with a progress target whose predicted sentence (the model's
    ``progress`` head) carries target mass."""
    hits = []
    for batch, out in forward_in_chunks(model, items):
        known = batch["progress_target"].sum(dim=1) > 0
        chosen = out["progress"].argmax(dim=1, keepdim=True)
        hits += (batch["progress_target"].gather(1, chosen).squeeze(1) > 0)[known].tolist()
    return float(np.mean(hits)) if hits else float("nan")


def word_use(model: torch.nn.Module, items: list, acting, seed: int = 0) -> dict[str, float]:
    """How much the model's probability of its teacher's slot rests on the decision's own words: the mean
    of log p(target | own instruction) - log p(target | another episode's), the other instruction that of
    the next decision in a seeded shuffle of ``items`` (:func:`trajwp.train.augmentation.mismatched_instructions`,
    the node features rematched per ``acting``), over the decisions whose episodes differ. ``all``, and
    by the decision's ``index`` in its episode (``first``: 0; ``later``: 1 on) and where the teacher
    STOPs (``stop``); 0 where the words change nothing (nats). Also ``p_own`` and ``p_other``, the mean
    probabilities of the teacher's slot."""
    order = np.random.default_rng(seed).permutation(len(items))
    shuffled = [items[i] for i in order]
    others, differs = mismatched_instructions(shuffled, acting)

    def target_log_p(chosen: list) -> np.ndarray:
        parts = [
            torch.log_softmax(out["logits"], 1).gather(1, batch["target"][:, None]).squeeze(1)
            for batch, out in forward_in_chunks(model, chosen)
        ]
        return torch.cat(parts).numpy()

    own, other = target_log_p(shuffled)[differs], target_log_p(others)[differs]
    ratio = own - other
    index = np.array([s["index"] for s, _, _ in shuffled])[differs]
    stop = np.array([s["target"] == STOP_SLOT for s, _, _ in shuffled])[differs]
    scores = {"p_own": float(np.exp(own).mean()), "p_other": float(np.exp(other).mean())} if len(ratio) else {}
    for name, mask in (("all", index >= 0), ("first", index == 0), ("later", index > 0), ("stop", stop)):
        if mask.any():
            scores[name] = float(ratio[mask].mean())
    return scores


def teacher_margins(items: list, within: tuple[float, ...] = (0.25, 0.5, 1.0)) -> dict[str, float]:
    """How often the teacher's label is a near tie: over the decisions where it moves, the share whose
    second-nearest reachable ghost is at most each of ``within`` metres farther from the goal than its
    nearest (empty without the teacher's goal distances)."""
    gaps = []
    for state, _, _ in items:
        if "goal_distance" not in state or state["target"] == STOP_SLOT:
            continue
        ghosts = np.sort(state["goal_distance"][state["node_kind"] == KIND_GHOST])
        ghosts = ghosts[np.isfinite(ghosts)]
        gaps.append(ghosts[1] - ghosts[0] if len(ghosts) > 1 else np.inf)
    if not gaps:
        return {}
    return {"moving_decisions": len(gaps)} | {
        f"second_within_{m}m": float(np.mean(np.array(gaps) <= m)) for m in within
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a 'trajwp train ten' run folder with its cache")
    parser.add_argument("--data", type=Path, default=None, help="the run's dataset (default: the one it recorded)")
    parser.add_argument("--holdout", type=int, default=100, help="the cache's last episodes, kept out")
    parser.add_argument(
        "--holdout-ids",
        default=None,
        metavar="FIRST:LAST",
        help="keep these episode ids out instead (inclusive): the same held-out episodes for caches of any size",
    )
    parser.add_argument("--train-episodes", type=int, default=None, help="the first N of the others (default: all)")
    parser.add_argument("--epochs", type=int, default=8)
    parser.add_argument("--inputs", choices=INPUTS, default="all")
    parser.add_argument("--paraphrases", type=int, default=0, help="the generator's instructions more per episode")
    parser.add_argument("--feature-dropout", type=float, default=0.0)
    parser.add_argument("--soft-targets", type=float, default=0.0, help="metres (train.soft_targets; 0: off)")
    parser.add_argument("--distance-loss", type=float, default=0.0, help="train.distance_loss (0: off)")
    parser.add_argument(
        "--instruction-contrast", type=float, default=0.0, help="train.instruction_contrast's weight (0: off)"
    )
    parser.add_argument(
        "--progress-loss",
        type=float,
        default=0.0,
        help="train.progress_loss's weight, with model.sentence_progress (0: off); needs the dataset's alignment",
    )
    parser.add_argument(
        "--oracle-progress",
        action="store_true",
        help="the navigator reads the true sentence (progress_focus) in training and held out: an upper bound",
    )
    parser.add_argument(
        "--forced-progress",
        action="store_true",
        help="the true sentence read in training only (teacher forcing), the predicted one held out; with --progress-loss",
    )
    parser.add_argument(
        "--masked-word-loss",
        type=float,
        default=0.0,
        help="train.masked_word_loss's weight, with model.masked_words and text_from_graph (0: off)",
    )
    parser.add_argument(
        "--masked-word-kind",
        choices=MASKED_WORD_KINDS,
        default="any",
        help="train.masked_word_kind: any word alone, or the concept words with every mention (default any)",
    )
    parser.add_argument(
        "--branch-epochs",
        type=int,
        default=0,
        help="train a geometry-only navigator this many epochs first and score the held-out branch points (0: off)",
    )
    parser.add_argument(
        "--branch-weight",
        type=float,
        default=1.0,
        help="train.branch_weight: the branch points' loss weight, with --branch-epochs (1: off)",
    )
    parser.add_argument("--no-metric", action="store_true", help="the topological branch alone (faster)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--model", action="append", default=[], metavar="FIELD=VALUE", help="a TEN config change")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    if args.paraphrases and args.inputs in ("no-words", "geometry"):
        raise SystemExit(f"--paraphrases would give back the words that --inputs {args.inputs} takes away")
    saved = read_checkpoint_config(args.run)
    bundle = load_bundle(args.run)
    if args.inputs == "no-concepts" and bundle.agent_config.view_features == "none":
        raise SystemExit(f"--inputs no-concepts: {args.run} reads no view features")
    if args.inputs == "no-near" and bundle.agent_config.near_radius is None:
        raise SystemExit(f"--inputs no-near: {args.run} reads no near concepts (agent.near_radius)")
    episodes = cached_episodes(args.run, args.inputs, bundle.twp.config.encoder.hidden, bundle.agent_config)
    needs_distances = args.soft_targets or args.distance_loss
    if needs_distances and any("goal_distance" not in x[0] for _, decisions in episodes for x in decisions):
        raise SystemExit(
            f"--soft-targets / --distance-loss: {args.run}'s cache was recorded without the teacher's goal distances"
        )
    if args.holdout_ids:
        first, _, last = args.holdout_ids.partition(":")
        held_ids = set(range(int(first), int(last) + 1))
    else:
        if len(episodes) <= args.holdout:
            raise SystemExit(f"{args.run}: {len(episodes)} cached episodes, not more than --holdout {args.holdout}")
        held_ids = {episode_id for episode_id, _ in episodes[-args.holdout :]}
    training_episodes = [item for item in episodes if item[0] not in held_ids][: args.train_episodes]
    train = [x for _, decisions in training_episodes for x in decisions]
    held = [x for episode_id, decisions in episodes if episode_id in held_ids for x in decisions]
    if not held:
        raise SystemExit(f"{args.run}: no cached episode among the held-out ids {args.holdout_ids}")
    margins = {k: round(v, 3) for k, v in teacher_margins(train + held).items()}
    if margins and not args.json:
        print(json.dumps({"teacher_margins": margins}), flush=True)
    ten_config = replace(
        bundle.ten.config,
        metric_branch=bundle.ten.config.metric_branch and not args.no_metric,
        goal_distance_head=bundle.ten.config.goal_distance_head or args.distance_loss > 0,
        sentence_progress=bundle.ten.config.sentence_progress or args.progress_loss > 0 or args.oracle_progress,
        text_from_graph=bundle.ten.config.text_from_graph or args.masked_word_loss > 0,
        masked_words=bundle.ten.config.masked_words or args.masked_word_loss > 0,
    )
    try:
        ten_config = sized_ten_config(
            changed_config(ten_config, args.model),
            bundle.twp,
            bundle.agent_config.semantic_width,
            bundle.agent_config.concept_blocks,
        )
        ten_config = replace(
            ten_config,
            text=vocabulary_text_config(
                ten_config.text, bundle.vocab.word_list, ten_config.sentence_progress, ten_config.masked_words
            ),
        )
    except TrajwpError as error:
        raise SystemExit(f"--model: {error}") from None
    model = build_model("ten", ten_config)
    run_train = saved.get("train", {})
    cfg = NavigatorTrainConfig(
        batch_size=int(run_train.get("batch_size", 32)),
        lr=float(run_train.get("lr", 5e-4)),
        weight_decay=float(run_train.get("weight_decay", 1e-2)),
        feature_dropout=args.feature_dropout,
        soft_targets=args.soft_targets,
        distance_loss=args.distance_loss,
        instruction_contrast=args.instruction_contrast,
        progress_loss=args.progress_loss,
        masked_word_loss=args.masked_word_loss,
        masked_word_kind=args.masked_word_kind,
        threads=args.threads,
    )
    paraphrases = {}
    data = args.data or Path(json.loads((args.run / "run.json").read_text())["recorded"]["data"])
    split = data / "train" / "train.json.gz"
    if args.paraphrases:
        ids = [episode_id for episode_id, _ in training_episodes]
        target = args.run / "fit" / f"paraphrases_{args.paraphrases}_{len(ids)}.json"
        paraphrases = write_paraphrases(data, "train", ids, args.paraphrases, args.seed, target, file_digest(split))
    if args.forced_progress and not args.progress_loss:
        raise SystemExit("--forced-progress: the predicted sentence is read held out; train it with --progress-loss W")
    labelled = args.progress_loss > 0 or args.oracle_progress
    if labelled:
        episodes_read = read_split(split).episodes
        alignments = training_alignments(data, episodes_read, paraphrases, args.seed)
        routes = episode_routes(episodes_read)
        end = ten_config.text.sentence_end_token
        held = with_progress_targets(held, alignments, routes, end, focus=args.oracle_progress)
    held_branch = []
    if args.branch_epochs:
        geometry = geometry_navigator(train, ten_config, cfg, args.branch_epochs, args.seed, cfg.lr)
        wrong = wrong_decisions(geometry, train)
        if args.branch_weight > 1:
            weigh_decisions(train, wrong, args.branch_weight)
        held_branch = [x for x, hard in zip(held, wrong_decisions(geometry, held), strict=True) if hard]
        branch_counts = {
            "train": int(wrong.sum()),
            "of": len(train),
            "held_out": len(held_branch),
            "of_held": len(held),
        }
        if not args.json:
            print(json.dumps({"branch_points": branch_counts}), flush=True)
    elif args.branch_weight > 1:
        raise SystemExit("--branch-weight: the branch points are found by --branch-epochs E (> 0)")
    params = [p for p in model.parameters() if p.requires_grad]
    optimiser = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, warmup_factor)  # the training's own warm-up
    rows, encoded = [], {}
    for epoch in range(args.epochs):
        started = time.perf_counter()
        rng = random.Random(epoch)
        pool = paraphrased_pool(train, paraphrases, bundle.vocab, bundle.agent_config, rng, encoded)
        if labelled:
            pool = with_progress_targets(
                pool, alignments, routes, end, focus=args.oracle_progress or args.forced_progress
            )
        seed = args.seed + epoch
        losses = train_epoch(
            model, optimiser, schedule, pool, cfg, seed, acting=bundle.agent_config, words=bundle.vocab.word_list
        )
        held_out = decision_scores(model, held)
        row = {
            "epoch": epoch + 1,
            "loss": round(losses["loss"], 4),
            **({"contrast": round(losses["contrast"], 4)} if "contrast" in losses else {}),
            **{
                k: round(losses[k], 3)
                for k in ("progress", "progress_accuracy", "masked_words", "masked_word_accuracy")
                if k in losses
            },
            **({"held_out_progress_accuracy": round(progress_accuracy(model, held), 3)} if labelled else {}),
            "train_accuracy": round(decision_scores(model, train[:1500])["accuracy"], 3),
            "held_out_accuracy": round(held_out.pop("accuracy"), 3),
            "held_out_first_decision": round(decision_scores(model, held, first_only=True)["accuracy"], 3),
            **(
                {"held_out_branch_points": round(decision_scores(model, held_branch)["accuracy"], 3)}
                if held_branch
                else {}
            ),
            **{f"held_out_{k}": round(v, 3) for k, v in held_out.items()},
            **{f"held_out_word_use_{k}": round(v, 3) for k, v in word_use(model, held, bundle.agent_config).items()},
            "seconds": round(time.perf_counter() - started, 1),
        }
        rows.append(row)
        if not args.json:
            print(json.dumps(row), flush=True)
    if args.json:
        summary = {"inputs": args.inputs, "train": len(train), "held_out": len(held), "epochs": rows}
        print(json.dumps(summary | ({"teacher_margins": margins} if margins else {})))


if __name__ == "__main__":
    main()
