"""The evaluation harness: runs an agent through a split's episodes and records the metrics.

Results go to ``RUN/episodes.jsonl``, one JSON line per episode (its id, the metrics, the executed
path and the actions), appended and flushed as each episode ends, so a killed run loses only the
episodes in flight, and a rerun skips the episodes the file already has (a torn last line is dropped).
``RUN/summary.json`` holds the means. Episodes of one scene share a simulator in each worker process.

An episode's result does not depend on where it runs (this process, which worker, how many workers, Ray):
a navigator agent's torch work runs on one CPU thread (:func:`trajwp.nav.episode_runner.episode_threads`;
torch's CPU reductions and matrix products split their sums by the thread count, so two counts give
results that differ in the last bits, and then in the actions) and from the episode's own random state,
so ``--workers 1`` and ``--workers 2`` write the same rows, and a run extended with another count is
one run.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Callable, Iterator
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.data.subsets import evenly_spaced
from trajwp.errors import require, require_finite_fields, require_seed
from trajwp.eval.collision_sites import collision_sites
from trajwp.nav.actions import STOP_RULES
from trajwp.nav.episode_runner import (
    BACKENDS,
    UnrunnableEpisode,
    make_simulator,
    run_episode,
    seeded_episode,
)
from trajwp.nav.policies import NAVIGATOR_POLICIES, make_policy
from trajwp.processes import ends_on_sigterm, ray_tasks, worker_pool
from trajwp.run_folder import claim_run, file_digest, locked_run
from trajwp.sim.config import CameraConfig
from trajwp.sim.episodes import Episode, EpisodeError, EpisodeSplit, GroundTruth, read_split, resolve_scenes
from trajwp.sim.measures import bootstrap_intervals, mean_metrics
from trajwp.sim.protocol import Simulator

logger = logging.getLogger(__name__)

SUMMARY_FILE = "summary.json"
RESULT_FILES = ("episodes.jsonl", SUMMARY_FILE)


@dataclass(frozen=True)
class EvalConfig:
    """How to run an evaluation.

    Attributes:
        agent: the ``--agent`` name of the navigation policy (see ``trajwp.nav.policies.POLICY_NAMES``).
        resolution: panorama image side, pixels.
        success_inclusive: count a stop at exactly 3.0 m as a success (ETPNav's <=) instead of VLN-CE's <.
        backend: "embedded" or "habitat".
        seed: seeds the agent.
        checkpoint: the navigator run of a navigator agent (``twp``, ``cwp``, ...).
        guidance_steps, guidance_end: override the TWP's guided denoising steps (Figure 5).
        guidance_step, guidance_substeps: override its gradient step per guided step and the gradient
            steps that one is split into (issue 26's ten small steps: 5.0 and 10).
        teacher: the navigator agent acts on its teacher's choices (STOP within its run's teacher_radius,
            1.5 m, of the goal, else the ghost geodesically closest to it; privileged): the ceiling of its
            candidates and executor.
        max_decisions: override the navigator's decision cap (None: its run's, ETPNav's 15).
        oracle_stop: the navigator agent stops where its teacher stops and chooses as itself elsewhere
            (privileged: what knowing when to stop is worth; not with ``teacher``).
        teacher_errors: with ``teacher``, the share of decisions (a draw per decision, seeded by the
            episode) at which the teacher takes another of its candidates, uniformly, instead of its own:
            what a student that errs that often, at random, would reach (in [0, 1)).
        stop_threshold: override the navigator's STOP threshold (None: its run's; see
            :class:`trajwp.nav.navigator.NavigatorActingConfig`), in (0, 1).
        teacher_path_weight: with ``teacher``, metres of goal distance per metre a ghost lies off the
            episode's reference path in the teacher's choice (:class:`trajwp.nav.teacher.Teacher`): a
            teacher that keeps to the described route; 0: ETPNav's.
        stop_rule: override the navigator's stop rule (None: its run's; see
            :class:`trajwp.nav.navigator.NavigatorActingConfig`).
    """

    agent: str = "oracle"
    resolution: int = 128
    success_inclusive: bool = False
    backend: str = "embedded"
    seed: int = 0
    checkpoint: str | None = None
    guidance_steps: int | None = None
    guidance_end: str | None = None
    teacher: bool = False
    max_decisions: int | None = None
    oracle_stop: bool = False
    guidance_step: float | None = None
    guidance_substeps: int | None = None
    teacher_errors: float = 0.0
    stop_threshold: float | None = None
    teacher_path_weight: float = 0.0
    stop_rule: str | None = None

    def __post_init__(self) -> None:
        require_finite_fields(self)
        require(
            self.stop_threshold is None or 0 < self.stop_threshold < 1,
            "EvalConfig",
            "stop_threshold",
            self.stop_threshold,
            "in (0, 1) or None",
        )
        require(0 <= self.teacher_errors < 1, "EvalConfig", "teacher_errors", self.teacher_errors, "in [0, 1)")
        require(
            self.teacher_errors == 0 or self.teacher,
            "EvalConfig",
            "teacher_errors",
            self.teacher_errors,
            "0 unless the teacher acts (--teacher)",
        )
        require(self.teacher_path_weight >= 0, "EvalConfig", "teacher_path_weight", self.teacher_path_weight, ">= 0")
        require(
            self.teacher_path_weight == 0 or self.teacher,
            "EvalConfig",
            "teacher_path_weight",
            self.teacher_path_weight,
            "0 unless the teacher acts (--teacher)",
        )
        require(
            self.max_decisions is None or self.max_decisions >= 1,
            "EvalConfig",
            "max_decisions",
            self.max_decisions,
            ">= 1 or None",
        )
        require(not (self.teacher and self.oracle_stop), "EvalConfig", "oracle_stop", True, "not with teacher")
        require(
            self.stop_threshold is None or not (self.teacher or self.oracle_stop),
            "EvalConfig",
            "stop_threshold",
            self.stop_threshold,
            "None with teacher or oracle_stop (they do not stop on TEN's STOP)",
        )
        require(
            self.stop_rule is None or self.stop_rule in STOP_RULES,
            "EvalConfig",
            "stop_rule",
            self.stop_rule,
            f"one of {STOP_RULES} or None",
        )
        overrides = ("guidance_step", "guidance_substeps", "stop_threshold", "stop_rule")
        for name in ("teacher", "max_decisions", "oracle_stop", *overrides):
            value = getattr(self, name)
            navigator = self.agent in NAVIGATOR_POLICIES
            require(value in (False, None) or navigator, "EvalConfig", name, value, "used with a navigator agent only")
        CameraConfig(resolution=self.resolution)  # validates the resolution
        require_seed("EvalConfig", self.seed)
        if self.backend not in BACKENDS:
            raise EpisodeError(f"unknown backend {self.backend!r} (choose from: {', '.join(BACKENDS)})")


_WORKER_SIMS: dict[tuple[str, str, int], Simulator] = {}  # (scene, backend, resolution)


def _run_in_worker(
    scene_path: str, episode: Episode, truth: GroundTruth | None, cfg: EvalConfig, agent_kwargs: dict
) -> dict[str, Any]:
    key = (scene_path, cfg.backend, cfg.resolution)
    sim = _WORKER_SIMS.get(key)
    if sim is None:
        _WORKER_SIMS.clear()  # one scene at a time per worker
        sim = _WORKER_SIMS[key] = make_simulator(Path(scene_path), cfg.backend, cfg.resolution)
    policy = make_policy(
        cfg.agent,
        seed=cfg.seed + episode.episode_id,
        checkpoint=cfg.checkpoint,
        guidance_steps=cfg.guidance_steps,
        guidance_end=cfg.guidance_end,
        teacher=cfg.teacher,
        max_decisions=cfg.max_decisions,
        oracle_stop=cfg.oracle_stop,
        guidance_step=cfg.guidance_step,
        guidance_substeps=cfg.guidance_substeps,
        teacher_errors=cfg.teacher_errors,
        stop_threshold=cfg.stop_threshold,
        teacher_path_weight=cfg.teacher_path_weight,
        stop_rule=cfg.stop_rule,
        **agent_kwargs,
    )
    if cfg.agent not in NAVIGATOR_POLICIES:
        return run_episode(sim, policy, episode, truth, cfg.success_inclusive)
    with seeded_episode(cfg.seed + episode.episode_id):  # the episode's own draws, whatever ran before
        return run_episode(sim, policy, episode, truth, cfg.success_inclusive)


def _run_or_skip(*job: Any) -> dict[str, Any]:
    """``_run_in_worker(*job)``, or ``{"episode_id", "skipped": message}`` for an :class:`UnrunnableEpisode`."""
    try:
        return _run_in_worker(*job)
    except UnrunnableEpisode as exc:
        return {"episode_id": job[1].episode_id, "skipped": str(exc)}


def read_results(path: Path, repair: bool = True) -> dict[int, dict[str, Any]]:
    """Rows of an ``episodes.jsonl`` by episode id; a torn last line (a killed run: no newline) is cut off
    the file (left there, and skipped, where ``repair`` is False: a reader that only shows the run).

    Raises:
        EpisodeError: a line before the last, or a whole last line, is not a result row (the file was
            damaged, not torn): the file is left as it is.
    """
    rows: dict[int, dict[str, Any]] = {}
    if not path.is_file():
        return rows
    lines = path.read_bytes().splitlines(keepends=True)
    good = 0
    for number, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
            episode_id = int(row["episode_id"])
        except (ValueError, KeyError, TypeError) as exc:
            if number < len(lines) or line.endswith(b"\n"):  # a row is written with its newline at once
                raise EpisodeError(
                    f"{path}: line {number} is not a result row ({type(exc).__name__}); the file is damaged "
                    "(--overwrite starts the run again)"
                ) from exc
            break
        if not line.endswith(b"\n"):
            break
        rows[episode_id] = row
        good += len(line)
    if good != path.stat().st_size and repair:
        logger.warning("%s: dropping a torn last line left by an interrupted run", path)
        with path.open("r+b") as handle:
            handle.truncate(good)
    return rows


def _run_jobs(jobs: list[tuple[Any, ...]], workers: int, use_ray: bool) -> Iterator[dict[str, Any]]:
    """The rows of ``_run_in_worker(*job)`` for every job, in the order they finish: in this process, a
    pool of ``workers`` processes, or Ray tasks (a navigator's episodes set their own torch threads:
    :func:`trajwp.nav.episode_runner.seeded_episode`)."""
    if use_ray:
        yield from ray_tasks(_run_or_skip, jobs, workers, "eval nav --ray")
    elif workers <= 1:
        for job in jobs:
            yield _run_or_skip(*job)
    else:
        with worker_pool(workers) as pool:
            futures = [pool.submit(_run_or_skip, *job) for job in jobs]
            for future in as_completed(futures):
                yield future.result()


def _append(handle, row: dict[str, Any]) -> None:
    handle.write(json.dumps(row, separators=(",", ":")) + "\n")
    handle.flush()
    os.fsync(handle.fileno())


def evaluate(
    data_dir: str | os.PathLike[str],
    split: str,
    out_dir: str | os.PathLike[str],
    config: EvalConfig | None = None,
    episodes: int | None = None,
    workers: int = 1,
    scenes_dir: str | os.PathLike[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    overwrite: bool = False,
    use_ray: bool = False,
    spread: bool = False,
) -> dict[str, Any]:
    """Evaluate an agent on a split; returns the means (``ne``, ``osr``, ``sr``, ``spl``, ``ndtw``,
    ``sdtw``, ``path_length``, ``steps``, ``cr``, ``episodes``).

    Args:
        data_dir: the dataset folder holding ``{split}/{split}.json.gz``.
        split: the split's name.
        out_dir: the run folder (``episodes.jsonl``, ``summary.json``).
        episodes: evaluate only N episodes of the split: its first N, or with ``spread`` N spread evenly
            over it (the split's episodes come scene by scene, so its first N may all be one scene's).
        workers: processes.
        scenes_dir: where ``scene_id`` resolves (default: ``data_dir``; for R2R-CE, the folder holding
            ``mp3d/``).
        progress: called with (done, total) as episodes finish.
        overwrite: remove the results already in ``out_dir`` (of this run or another) and start again,
            instead of resuming them or refusing a different run's.
        use_ray: run the episodes as Ray tasks (a local cluster of ``workers`` CPUs, or the cluster
            ``ray.init`` joins where Ray is already initialised) instead of a process pool; the same
            ``episodes.jsonl``, appended as tasks finish, and the same resume.

    Raises:
        EpisodeError: a bad split, episode or scene. RunFolderError: ``out_dir`` is in use, or holds a
            different run (another agent, checkpoint, split, dataset or setting) and ``overwrite`` is not set.
    """
    from trajwp.models.shipped import resolve_checkpoint

    cfg = config or EvalConfig()
    cfg = replace(cfg, checkpoint=resolve_checkpoint(cfg.checkpoint, cfg.agent))
    data = Path(data_dir)
    split_file = data / split / f"{split}.json.gz"
    if not split_file.is_file():
        available = (
            sorted(p.name for p in data.iterdir() if (p / f"{p.name}.json.gz").is_file()) if data.is_dir() else []
        )
        raise EpisodeError(f"unknown split {split!r}: no {split_file} (splits here: {', '.join(available) or 'none'})")
    require(episodes is None or episodes >= 1, "evaluate", "episodes", episodes, "None or >= 1")
    require(workers >= 1, "evaluate", "workers", workers, ">= 1 processes")
    if use_ray:  # an address where no cluster answers: refused now, not after minutes of Ray's retries
        from trajwp.ray_address import require_ray_address

        require_ray_address("eval nav --ray")
    loaded: EpisodeSplit = read_split(split_file)
    chosen = select_episodes(loaded.episodes, episodes, spread)
    if not chosen:
        raise EpisodeError(f"{split_file}: the split has no episodes to evaluate")
    if any(not e.goals for e in chosen):
        raise EpisodeError(f"{split_file}: the split has no goals (a test split cannot be scored)")
    policy = make_policy(  # fails first
        cfg.agent,
        cfg.seed,
        cfg.checkpoint,
        cfg.guidance_steps,
        cfg.guidance_end,
        cfg.teacher,
        cfg.max_decisions,
        cfg.oracle_stop,
        cfg.guidance_step,
        cfg.guidance_substeps,
        stop_threshold=cfg.stop_threshold,
        stop_rule=cfg.stop_rule,
    )
    unknown = unknown_word_share(policy, chosen)
    scenes = Path(scenes_dir) if scenes_dir else data
    paths = resolve_scenes(chosen, scenes)
    agent_kwargs: dict[str, Any] = {}
    if cfg.agent == "forward" and loaded.ground_truth:
        agent_kwargs["forward_steps"] = int(round(np.mean([g.forward_steps for g in loaded.ground_truth.values()])))
    with locked_run(out_dir, "eval nav") as out:
        recorded = {"data": str(data.resolve()), "scenes": str(scenes.resolve()), "checkpoint": cfg.checkpoint}
        claim_run(out, "eval nav", run_identity(cfg, split_file), overwrite, RESULT_FILES, recorded=recorded)
        return _evaluate_into(out, cfg, loaded, chosen, paths, agent_kwargs, workers, split, progress, use_ray, unknown)


UNKNOWN_WORDS_WARNING = 0.05  # the share of an instruction's words a navigator may not know before a warning


def unknown_word_share(policy: Any, episodes: list[Episode]) -> float | None:
    """The share of the episodes' instruction words that a navigator's vocabulary does not hold (they
    reach its word encoder as UNK), logged as a warning above :data:`UNKNOWN_WORDS_WARNING`; None for a
    policy that reads no words."""
    vocab = getattr(policy, "vocab", None)
    if vocab is None:
        return None
    share = vocab.unknown_share([e.instruction_text for e in episodes])
    if share > UNKNOWN_WORDS_WARNING:
        logger.warning(
            "%.1f %% of the instructions' words are not in the navigator's vocabulary of %d words: it reads them "
            "as <UNK> (a navigator trained on another benchmark's instructions?)",
            100 * share,
            len(vocab.word_list),
        )
    return share


def select_episodes(episodes: list[Episode], count: int | None, spread: bool = False) -> list[Episode]:
    """``count`` of ``episodes`` (None: all): the first ones, or evenly spaced over the list with ``spread``."""
    if count is None:
        return list(episodes)
    return evenly_spaced(episodes, count) if spread else list(episodes[:count])


def run_identity(cfg: EvalConfig, split_file: Path) -> dict[str, Any]:
    """What decides an evaluation's per-episode results (``run.json``): the agent and its checkpoints'
    hashes, the split and its file's hash, and the settings; not the episode count or the workers."""
    from trajwp.nav.navigator_checkpoint import navigator_identity

    settings = asdict(cfg)
    older = (
        ("teacher", False),
        ("max_decisions", None),
        ("oracle_stop", False),
        ("teacher_errors", 0.0),
        ("stop_threshold", None),
        ("teacher_path_weight", 0.0),
        ("stop_rule", None),
    )
    for name, default in older:  # (settings older runs did not have)
        if settings[name] == default:
            del settings[name]
    return settings | {
        "checkpoint": navigator_identity(cfg.checkpoint) if cfg.checkpoint else None,
        "split": split_file.parent.name,
        "split_sha256": file_digest(split_file),
    }


def _evaluate_into(
    out: Path,
    cfg: EvalConfig,
    loaded: EpisodeSplit,
    chosen: list[Episode],
    paths: dict[int, Path],
    agent_kwargs: dict[str, Any],
    workers: int,
    split: str,
    progress: Callable[[int, int], None] | None,
    use_ray: bool = False,
    unknown_words: float | None = None,
) -> dict[str, Any]:
    results_file = out / "episodes.jsonl"
    done = read_results(results_file)
    todo = sorted((e for e in chosen if e.episode_id not in done), key=lambda e: (e.scene_id, e.episode_id))
    total, finished = len(chosen), len(chosen) - len(todo)
    if progress:
        progress(finished, total)
    jobs = [(str(paths[e.episode_id]), e, loaded.ground_truth.get(e.episode_id), cfg, agent_kwargs) for e in todo]
    skipped: dict[int, str] = {}
    results = _run_jobs(jobs, workers, use_ray)
    with ends_on_sigterm(), results_file.open("a", encoding="utf-8") as handle:
        try:
            for row in results:
                if "skipped" in row:  # that episode's error, not the run's: the run goes on without it
                    logger.warning("skipping %s", row["skipped"])
                    skipped[row["episode_id"]] = row["skipped"]
                else:
                    _append(handle, row)
                finished += 1
                if progress:
                    progress(finished, total)
        finally:
            results.close()  # a pool stopped here, before a SIGTERM ends the process
    rows = read_results(results_file)
    wanted = [rows[e.episode_id] for e in chosen if e.episode_id in rows]
    if skipped and not wanted:
        raise UnrunnableEpisode(
            f"{next(iter(skipped.values()))} ({len(skipped)} of {total} episodes skipped, none run)"
        )
    summary = mean_metrics({k: (math.nan if v is None else v) for k, v in row.items()} for row in wanted)
    record = {"split": split, "agent": cfg.agent, "config": asdict(cfg), "metrics": summary}
    record["intervals_95"] = bootstrap_intervals(wanted)  # of the episode means, by resampling episodes
    record["collision_sites"] = collision_sites(wanted)
    if skipped:
        record["skipped"] = {str(k): v for k, v in sorted(skipped.items())}
    if unknown_words is not None:  # the share of the instructions' words the navigator reads as <UNK>
        record["unknown_words"] = round(unknown_words, 4)
    write_bytes_atomic(out / SUMMARY_FILE, json.dumps(record, indent=1).encode())
    return summary


__all__ = ["SUMMARY_FILE", "EvalConfig", "evaluate", "read_results", "select_episodes", "unknown_word_share"]
