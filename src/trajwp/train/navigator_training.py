"""Training the Trajectory-Enhanced Navigator (§5.1, ETPNav's two stages), with the TWP frozen.

Stage 1, offline: the agent walks the train episodes under the teacher (teacher-forced graphs: every
decision executes the teacher's choice, :class:`trajwp.nav.teacher.Teacher`), and every decision's
navigator state is cached with the teacher's label (``OUT/cache/expert/<episode>.pt``). Because the
TWP is frozen, the cached states hold everything it contributes (its candidates, F_env, the metric
map's features), so the epochs that follow read the cache and never render, encode or denoise again.
The navigator is trained on single-step action prediction (cross-entropy to the teacher's slot).

Stage 2, DAgger: rounds of episodes in the simulator in which each decision executes the teacher's
choice with probability 0.75^(⌊iteration / decay⌋ + 1) and the navigator's otherwise; every state is
labelled by the teacher and aggregated (``OUT/cache/dagger_<round>/``), and the navigator is trained on
everything aggregated so far.

Two augmentations keep the navigator from fitting its episodes by heart (:mod:`trajwp.train.augmentation`):
with ``paraphrases`` every epoch reads each decision under one of its episode's instructions (its own or
the generator's paraphrases, ``OUT/cache/paraphrases.json``), and with ``feature_dropout`` a share of
each decision's visual feature channels is zeroed (EnvDrop).

Every epoch writes ``model.safetensors`` + ``config.json`` + ``trainer.pt`` (the weights again, with the
optimiser, schedule, random state and where the run is) and a row of ``log.csv`` (loss, accuracy, val
SR / SPL), and the last epoch of each stage keeps its navigator in ``OUT/stages/<stage>`` (a run
folder ``eval nav --ckpt`` reads: the points of a learning curve); ``resume`` continues a killed run at
the last finished epoch, and the caches resume episode by episode. A resumed run ends with the weights an unbroken one ends with, wherever it was killed: every
episode of the decision cache computes on the same torch thread count in a worker as in this process
(:func:`trajwp.nav.episode_runner.episode_threads`) and from its own random state, the weights are those saved
with the optimiser, and ``log.csv`` is cut back to the epochs ``trainer.pt`` holds. A resume takes the
run's settings: see :class:`NavigatorTrainConfig` for what it may change.
Under ``torchrun`` (``WORLD_SIZE`` > 1) each process takes its share of every global batch and of the
cached episodes, gradients are averaged by DistributedDataParallel (gloo on CPU, nccl on CUDA), and rank 0
alone writes.
"""

from __future__ import annotations

import json
import logging
import random
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from trajwp.atomic import save_torch_atomic
from trajwp.config_fields import config_to_json
from trajwp.data.instruction_paraphrases import PARAPHRASES_FILE, read_paraphrases, write_paraphrases
from trajwp.errors import TrajwpError, require
from trajwp.models.checkpoint import (
    CONFIG_FILE,
    checkpoint_identity,
    read_checkpoint_config,
    require_checkpoint_kind,
)
from trajwp.models.navigator_config import TENConfig
from trajwp.nav.navigator import NavigatorActingConfig
from trajwp.nav.navigator_checkpoint import (
    build_navigator,
    load_bundle,
    save_navigator,
)
from trajwp.nav.teacher import teacher_forcing_probability
from trajwp.run_folder import file_digest, resume_changes, trim_log
from trajwp.train.augmentation import paraphrased_pool
from trajwp.train.branch_points import BRANCH_POINTS_FILE, read_or_find_branch_points, weigh_decisions
from trajwp.train.cached_labels import episode_routes, prepare_labels, training_alignments, with_progress_targets
from trajwp.train.decision_cache import CacheSettings, build_cache, load_cache
from trajwp.train.distributed import DistributedContext, barrier, distributed_model, init_distributed
from trajwp.train.navigator_epoch import train_epoch, warmup_factor
from trajwp.train.navigator_train_config import (
    DAGGER_SETTINGS,
    NEWER_TRAIN_FIELDS,
    RUNTIME_SETTINGS,
    NavigatorTrainConfig,
)
from trajwp.train.run_files import (
    LOG_FILE,
    TRAINER_STATE,
    append_log_row,
    check_optimiser_state,
    environment_count,
    read_torch_file,
    restoring_state,
    training_run,
)

logger = logging.getLogger(__name__)


# -- training -------------------------------------------------------------------------------------


@dataclass
class _Progress:
    """Where a run is: finished epochs per stage (resumable)."""

    stage1_epochs: int = 0
    dagger_round: int = 0
    dagger_epoch: int = 0
    iterations: int = 0


STAGES_FOLDER = "stages"  # OUT/stages/<stage>: the navigator at the end of each stage (stage1, dagger0, ...)
DERIVED_MODEL_FIELDS = ("node_feature_dim", "map_feature_dim", "max_trajectory_points", "concept_offset")
DERIVED_TEXT_FIELDS = ("vocab_size", "sentence_end_token")  # build_navigator's, from the vocabulary


def _resumed_settings(
    out: Path, run: _Progress, ten_config: TENConfig, cfg: NavigatorTrainConfig, agent_cfg: NavigatorActingConfig
) -> list[dict[str, Any]]:
    """Check a resume's settings against the run's ``config.json`` (see :class:`NavigatorTrainConfig`);
    returns the run's record of accepted changes, this resume's appended.

    Raises:
        RunFolderError: a setting differs that decides the weights (named, with both values).
    """
    saved_run = read_checkpoint_config(out)
    model = config_to_json(ten_config)
    for name in DERIVED_MODEL_FIELDS:
        model[name] = saved_run["config"].get(name, model[name])
    if isinstance(model.get("text"), dict) and isinstance(saved_run["config"].get("text"), dict):
        for name in DERIVED_TEXT_FIELDS:
            model["text"][name] = saved_run["config"]["text"].get(name, model["text"][name])
    saved = {"model": saved_run["config"], "train": saved_run.get("train"), "agent": saved_run.get("agent")}
    saved = {section: fields for section, fields in saved.items() if isinstance(fields, dict)}
    for name, default in NEWER_TRAIN_FIELDS.items():  # (runs from before they existed trained without them)
        saved.get("train", {}).setdefault(name, default)
    dagger_begun = run.dagger_round > 0 or run.dagger_epoch > 0 or any((out / "cache" / "dagger_0").glob("*.pt"))
    extensible = {
        "train.epochs": "DAgger has begun, on the navigator of the stage-1 epochs done" if dagger_begun else None,
        "train.dagger_rounds": None,
    }
    wanted = {"model": model, "train": asdict(cfg), "agent": asdict(agent_cfg)}
    # DAgger's settings do nothing before its first round: a stage-1 run goes on into any rounds
    free = RUNTIME_SETTINGS if dagger_begun else (*RUNTIME_SETTINGS, *DAGGER_SETTINGS)
    changed = resume_changes(out, saved, wanted, free, extensible)
    history = saved_run.get("resumed")
    history = list(history) if isinstance(history, list) else []
    if changed:
        logger.info("%s: resuming with %s", out, ", ".join(f"{k} {a!r} -> {b!r}" for k, (a, b) in changed.items()))
        history.append({"after": asdict(run), "changed": changed})
    return history


def _logged_epoch_done(row: dict[str, str], run: _Progress) -> bool:
    """Whether a ``log.csv`` row is of an epoch the trainer state ``run`` holds."""
    stage, epoch = str(row.get("stage")), int(row.get("epoch") or "")
    if stage == "stage1":
        return epoch <= run.stage1_epochs
    if stage.startswith("dagger"):
        round_index = int(stage.removeprefix("dagger"))
        return round_index < run.dagger_round or (round_index == run.dagger_round and epoch <= run.dagger_epoch)
    return False


def _paraphrases(
    data: str, out: Path, ids: list[int], cfg: NavigatorTrainConfig, ctx: DistributedContext, split_digest: str
) -> dict[int, list[str]]:
    """The run's paraphrases of its train episodes (``cfg.paraphrases`` each; written once by rank 0 to
    ``OUT/cache/paraphrases.json``); empty without them."""
    if cfg.paraphrases == 0:
        return {}
    path = out / "cache" / PARAPHRASES_FILE
    if ctx.main:
        write_paraphrases(data, "train", ids, cfg.paraphrases, cfg.seed, path, split_digest)
    barrier(ctx)
    return read_paraphrases(path)[1]


def _validate(out: Path, data: str, cfg: NavigatorTrainConfig, agent: str) -> dict[str, float]:
    """SR and SPL of the run's current checkpoint on the first val_unseen episodes, as ``agent``."""
    if cfg.val_episodes <= 0:
        return {}
    from trajwp.eval.harness import EvalConfig, evaluate

    metrics = evaluate(
        data,
        "val_unseen",
        out / "val",
        EvalConfig(agent=agent, resolution=cfg.resolution, seed=cfg.seed, checkpoint=str(out)),
        episodes=cfg.val_episodes,
        workers=cfg.workers,
        overwrite=True,  # the previous epoch's checkpoint's results
    )
    return {"val_sr": metrics["sr"], "val_spl": metrics["spl"]}


def train_navigator(
    data: str | Path,
    out: str | Path,
    twp_checkpoint: str | Path,
    ten_config: TENConfig | None = None,
    train_config: NavigatorTrainConfig | None = None,
    agent_config: NavigatorActingConfig | None = None,
    cwp_checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: Callable[[str, int, int, dict[str, float]], None] | None = None,
    view_encoder_checkpoint: str | Path | None = None,
    cache_from: tuple[str | Path, ...] = (),
) -> dict[str, Any]:
    """Train TEN (stage 1, then DAgger); returns the last log row. ``view_encoder_checkpoint``: the
    frozen view encoder of ``agent_config.view_features = "encoder"``. ``cache_from``: other runs'
    expert caches whose episodes this run's cache would record the same are linked into it instead of
    run again (:func:`trajwp.train.decision_cache.reuse_cached_episodes`: a merged dataset's first
    dataset); the decisions, and so the run, are the same either way.

    Raises:
        TrajwpError: ``out`` holds a run and ``resume`` is not set; a checkpoint that does not fit.
        RunFolderError: ``out`` is in use, or holds a run on other data or predictors.
    """
    for path, kind, owner in ((twp_checkpoint, "twp", "--twp"), (cwp_checkpoint, "cwp", "--cwp")):
        if path:  # refused before the run folder is claimed
            require_checkpoint_kind(path, kind, owner)
    if view_encoder_checkpoint:
        require_checkpoint_kind(view_encoder_checkpoint, "view_encoder", "--view-encoder")
    for folder in cache_from:  # (reuse_cached_episodes checks each again, and its record, once the cache is claimed)
        if not Path(folder).is_dir():
            raise TrajwpError(f"{folder}: not a decision-cache folder (--cache-from)")
    train_split = Path(data) / "train" / "train.json.gz"
    identity = {
        "train_split_sha256": file_digest(train_split),
        "twp": checkpoint_identity(twp_checkpoint),
        "cwp": checkpoint_identity(cwp_checkpoint) if cwp_checkpoint else None,
    }
    recorded = {
        "data": str(Path(data).resolve()),
        "twp": str(twp_checkpoint),
        "cwp": cwp_checkpoint and str(cwp_checkpoint),
    }
    if view_encoder_checkpoint:  # (a run without one keeps the identity it always had)
        identity["view_encoder"] = checkpoint_identity(view_encoder_checkpoint)
        recorded["view_encoder"] = str(view_encoder_checkpoint)
    acting = agent_config or NavigatorActingConfig()
    if acting.view_features == "encoder" and not view_encoder_checkpoint:
        raise TrajwpError("view_features 'encoder' needs --view-encoder: a run folder of 'trajwp train encoder'")
    if view_encoder_checkpoint and acting.view_features != "encoder":
        raise TrajwpError(f"--view-encoder is read with view_features 'encoder' only, not {acting.view_features!r}")
    with training_run(Path(out), "train ten", identity, recorded, environment_count("RANK", 0) == 0):
        return _train_navigator(
            data,
            out,
            twp_checkpoint,
            ten_config,
            train_config,
            agent_config,
            cwp_checkpoint,
            resume,
            progress,
            view_encoder_checkpoint,
            cache_from,
        )


def _train_navigator(
    data: str | Path,
    out: str | Path,
    twp_checkpoint: str | Path,
    ten_config: TENConfig | None,
    train_config: NavigatorTrainConfig | None,
    agent_config: NavigatorActingConfig | None,
    cwp_checkpoint: str | Path | None,
    resume: bool,
    progress: Callable[[str, int, int, dict[str, float]], None] | None,
    view_encoder_checkpoint: str | Path | None,
    cache_from: tuple[str | Path, ...],
) -> dict[str, Any]:
    cfg = train_config or NavigatorTrainConfig()
    agent_cfg = agent_config or NavigatorActingConfig()
    data, out = str(data), Path(out)
    ctx = init_distributed(cfg.device)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    if (out / CONFIG_FILE).exists() and not resume:
        raise TrajwpError(f"{out}: already holds a run (use --resume to continue it, or a new --out)")
    from trajwp.sim.episodes import read_split

    train_split = read_split(Path(data) / "train" / "train.json.gz")
    state_file = out / TRAINER_STATE
    resuming = resume and state_file.is_file()
    saved = read_torch_file(state_file, "trainer state") if resuming else {}
    with restoring_state(state_file):  # another run's state (another model, a list) named, not a traceback
        run = _Progress(**saved["progress"]) if resuming else _Progress()
    history: list[dict[str, Any]] = []
    if resume and (out / CONFIG_FILE).is_file():  # the run's own settings (a resume may change a few)
        history = _resumed_settings(out, run, ten_config or TENConfig(), cfg, agent_cfg)
    split_digest = file_digest(Path(data) / "train" / "train.json.gz")  # the split it learns from, kept with it
    extra = {"train": asdict(cfg), "train_split_sha256": split_digest}
    extra |= {"resumed": history} if history else {}
    if ctx.main:  # the rows of the epochs the state holds (a kill between a row and the state repeats none)
        trim_log(out / LOG_FILE, lambda row: _logged_epoch_done(row, run), ("stage", "epoch"))
    if resuming:  # the run's own navigator, with the weights saved with its optimiser
        saved_bundle = load_bundle(out)
        ten, vocab = saved_bundle.ten.train(), saved_bundle.vocab
        if "model" in saved:  # (a kill between model.safetensors and trainer.pt leaves the older weights here)
            with restoring_state(state_file):
                ten.load_state_dict(saved["model"])
        ten.requires_grad_(True)
        if ten.config.text.kind != "word":
            ten.text.backbone.requires_grad_(False)
        ten_cfg = ten.config
    else:
        vocab = train_split.vocab  # the navigator's own from now on: it tokenises every instruction's text
        ten, ten_cfg = build_navigator(
            twp_checkpoint,
            ten_config,
            vocab.word_list,
            cwp_checkpoint,
            agent_cfg.semantic_width,
            agent_cfg.concept_blocks,
        )
    require(
        cfg.distance_loss == 0 or ten_cfg.goal_distance_head,
        "NavigatorTrainConfig",
        "distance_loss",
        cfg.distance_loss,
        "0 unless the navigator has model.goal_distance_head",
    )
    require(
        cfg.progress_loss == 0 or ten_cfg.sentence_progress,
        "NavigatorTrainConfig",
        "progress_loss",
        cfg.progress_loss,
        "0 unless the navigator has model.sentence_progress",
    )
    params = [p for p in ten.parameters() if p.requires_grad]
    optimiser = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    if resuming:
        with restoring_state(state_file):
            optimiser.load_state_dict(saved["optimiser"])
            check_optimiser_state(optimiser)
            torch.set_rng_state(saved["rng"])
        logger.info("%s: resuming after %s", out, saved["progress"])
    ten.to(cfg.device)
    model: torch.nn.Module = ten
    if ctx.world > 1:
        model = distributed_model(ten)
    bundle_args = {
        "twp": str(twp_checkpoint),
        "cwp": str(cwp_checkpoint) if cwp_checkpoint else None,
        "ten_config": ten_cfg,
        "agent_config": agent_cfg,
        "vocab": vocab,
        "view_encoder": str(view_encoder_checkpoint) if view_encoder_checkpoint else None,
    }
    if ctx.main:
        save_navigator(out, ten, twp_checkpoint, cwp_checkpoint, agent_cfg, vocab, extra, view_encoder_checkpoint)
    barrier(ctx)
    ids = [e.episode_id for e in train_split.episodes][: cfg.episodes]
    if agent_cfg.candidates == "cwp":
        val_agent = "cwp"
    elif not (ten_cfg.trajectory_embedding or ten_cfg.trajectory_to_cell):
        val_agent = "twp-no-ten"
    else:
        val_agent = "twp" if agent_cfg.guidance else "twp-no-guidance"
    expert = out / "cache" / "expert"
    caching = CacheSettings(cfg.workers, cfg.teacher_radius, cfg.resolution)
    reuse = tuple(Path(p) for p in cache_from)
    cache_seed = cfg.seed if cfg.cache_seed is None else cfg.cache_seed
    decisions = build_cache(
        bundle_args, data, "train", ids, expert, caching, "expert", 1.0, cache_seed, None, ctx, reuse
    )
    folders = [expert]
    loaded: dict[Path, list[tuple[dict[str, Any], str, np.ndarray]]] = {}

    def pooled(chosen: list[Path]) -> list[tuple[dict[str, Any], str, np.ndarray]]:
        """The decisions cached in ``chosen``, each folder read from disk once."""
        for folder in chosen:
            if folder not in loaded:
                loaded[folder] = load_cache([folder])
                reads_distances = cfg.soft_targets > 0 or cfg.distance_loss > 0 or cfg.progress_loss > 0
                prepare_labels(folder, loaded[folder], reads_distances, cfg.stop_radius)
        return [item for folder in chosen for item in loaded[folder]]

    pool = pooled(folders)
    if not pool:
        raise TrajwpError(f"{expert}: the teacher produced no decisions to learn from")
    logger.info("stage 1: %d decisions cached (%d new)", len(pool), decisions)
    if cfg.branch_weight > 1:
        record = out / BRANCH_POINTS_FILE
        wrong = read_or_find_branch_points(record, pool, ten_cfg, cfg) if ctx.main else None
        barrier(ctx)  # (the main process found and wrote them; the others read them)
        wrong = read_or_find_branch_points(record, pool, ten_cfg, cfg) if wrong is None else wrong
        weigh_decisions(pool, wrong, cfg.branch_weight)  # the expert cache's states: DAgger keeps them weighed
        logger.info("stage 1: %d of the decisions are branch points, weight %g", int(wrong.sum()), cfg.branch_weight)
    paraphrases = _paraphrases(data, out, ids, cfg, ctx, split_digest)
    encoded: dict[str, tuple[np.ndarray, np.ndarray | None]] = {}  # each paraphrase tokenised once a run
    alignments = (
        training_alignments(Path(data), train_split.episodes, paraphrases, cfg.seed) if cfg.progress_loss else {}
    )
    routes = episode_routes(train_split.episodes)

    def instructed(items: list[tuple[dict[str, Any], str, np.ndarray]], epoch_seed: int):
        """The epoch's decisions, each under one of its episode's instructions (``paraphrases``), with
        their progress targets (``progress_loss``)."""
        if paraphrases:
            rng = random.Random(f"paraphrases {epoch_seed}")
            items = paraphrased_pool(items, paraphrases, vocab, agent_cfg, rng, encoded)
        end = ten_cfg.text.sentence_end_token
        return with_progress_targets(items, alignments, routes, end) if cfg.progress_loss else items

    schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, warmup_factor)
    if resuming:  # (a new scheduler sets its first step's rate: the saved one's is put back)
        with restoring_state(state_file):
            schedule.load_state_dict(saved["schedule"])
        for group, lr in zip(optimiser.param_groups, schedule.get_last_lr(), strict=True):
            group["lr"] = lr
    row: dict[str, Any] = {}

    twp_path, cwp_path, encoder_path = (
        str(Path(p).resolve()) if p else None for p in (twp_checkpoint, cwp_checkpoint, view_encoder_checkpoint)
    )

    def finish_epoch(stage: str, epoch: int, losses: dict[str, float], last: bool) -> dict[str, Any]:
        row = {"stage": stage, "epoch": epoch, "decisions": len(pool), "lr": schedule.get_last_lr()[0]}
        row |= {f"train_{k}": v for k, v in losses.items()}
        if ctx.main:
            save_navigator(out, ten, twp_checkpoint, cwp_checkpoint, agent_cfg, vocab, extra, view_encoder_checkpoint)
            if last:  # the stage's navigator kept (the learning curve's points), its predictors by absolute path
                stage_folder = out / STAGES_FOLDER / stage
                save_navigator(stage_folder, ten, twp_path, cwp_path, agent_cfg, vocab, extra, encoder_path)
            validated = _validate(out, data, cfg, val_agent) if last or epoch % cfg.val_every == 0 else {}
            row |= {"val_sr": validated.get("val_sr", ""), "val_spl": validated.get("val_spl", "")}
            append_log_row(out / LOG_FILE, row)
            save_torch_atomic(  # a full disk: named, no .tmp left
                {
                    "model": {k: v.detach().cpu() for k, v in ten.state_dict().items()},
                    "optimiser": optimiser.state_dict(),
                    "schedule": schedule.state_dict(),
                    "rng": torch.get_rng_state(),
                    "progress": asdict(run),
                },
                state_file,
            )
            logger.info("%s epoch %d: %s", stage, epoch, json.dumps(row))
        barrier(ctx)
        return row

    def report(stage: str) -> Callable[[int, int, dict[str, float]], None] | None:
        if progress is None or not ctx.main:
            return None
        return lambda step, steps, losses: progress(stage, step, steps, losses)

    while run.stage1_epochs < cfg.epochs:
        seed = cfg.seed + run.stage1_epochs
        epoch_pool = instructed(pool, seed)
        losses = train_epoch(
            model, optimiser, schedule, epoch_pool, cfg, seed, ctx, report("stage1"), agent_cfg, vocab.word_list
        )
        run.stage1_epochs += 1
        row = finish_epoch("stage1", run.stage1_epochs, losses, run.stage1_epochs == cfg.epochs)
    for round_index in range(cfg.dagger_rounds):
        folder = out / "cache" / f"dagger_{round_index}"
        folders.append(folder)
        if round_index < run.dagger_round:
            continue
        if run.dagger_epoch == 0:
            beta = teacher_forcing_probability(run.iterations, cfg.teacher_decay, cfg.teacher_base)
            rng = np.random.default_rng([cfg.seed, round_index])
            chosen = sorted(rng.choice(ids, size=min(cfg.dagger_episodes, len(ids)), replace=False).tolist())
            state = {k: v.cpu() for k, v in ten.state_dict().items()}
            build_cache(
                bundle_args, data, "train", chosen, folder, caching, "dagger", beta, cfg.seed + round_index, state, ctx
            )
            new = len(pooled([folder]))  # the whole round's, those cached before a kill included
            run.iterations += new
            logger.info("DAgger round %d: %d decisions at teacher probability %.3f", round_index, new, beta)
        pool = pooled(folders)
        while run.dagger_epoch < cfg.dagger_epochs:
            seed = cfg.seed + 1000 * (round_index + 1) + run.dagger_epoch
            epoch_pool = instructed(pool, seed)
            stage = f"dagger{round_index}"
            losses = train_epoch(
                model, optimiser, schedule, epoch_pool, cfg, seed, ctx, report(stage), agent_cfg, vocab.word_list
            )
            run.dagger_epoch += 1
            row = finish_epoch(f"dagger{round_index}", run.dagger_epoch, losses, run.dagger_epoch == cfg.dagger_epochs)
        run.dagger_round, run.dagger_epoch = round_index + 1, 0
    if ctx.world > 1:
        import torch.distributed as dist

        dist.destroy_process_group()
    return row
