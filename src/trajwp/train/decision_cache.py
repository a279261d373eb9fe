"""The navigator's decision cache: every decision of an episode run under the teacher (or a DAgger
mixture), its navigator state with the teacher's label, saved per episode as ``<episode>.pt`` so that
training epochs read it and never render, encode or denoise; the episodes run in worker processes or in
this one, each computing the same floats wherever it runs (:func:`trajwp.nav.episode_runner.seeded_episode`).

Each folder records what its decisions were built with (``cache.json``: the predictors' and the view
encoder's weights, the acting config, the split, the teacher's radius, the resolution, the mode, the
teacher probability and the seed), and a folder built with anything else, a linked one included, is
refused before a decision is added to it or read from it for training."""

from __future__ import annotations

import json
import logging
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from trajwp.atomic import link_or_copy, save_torch_atomic, write_bytes_atomic
from trajwp.config_fields import config_to_json
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import checkpoint_identity
from trajwp.nav.episode_runner import make_simulator, run_episode, seeded_episode
from trajwp.nav.navigator_checkpoint import NavigatorBundle, load_bundle
from trajwp.processes import worker_pool
from trajwp.run_folder import differences, file_digest
from trajwp.train.distributed import DistributedContext, barrier
from trajwp.train.run_files import read_torch_file

logger = logging.getLogger(__name__)

CACHE_RECORD = "cache.json"  # in each cache folder: what its decisions were built with


@dataclass(frozen=True)
class CacheSettings:
    """How episodes are run for the cache: in ``workers`` processes (each episode on one torch thread),
    with the teacher's STOP radius (metres) and panoramas of ``resolution`` pixels."""

    workers: int
    teacher_radius: float
    resolution: int


def _save_states(path: Path, states: list[dict[str, Any]], text: str, tokens: np.ndarray) -> None:
    save_torch_atomic({"states": states, "text": text, "tokens": tokens}, path)


def load_cache(folders: list[Path]) -> list[tuple[dict[str, Any], str, np.ndarray]]:
    """Every cached decision (state, instruction, tokens) of the folders, in a fixed order; each state
    carries its ``episode_id`` (its file's name)."""
    out = []
    for folder in folders:
        for file in sorted(folder.glob("*.pt"), key=lambda p: int(p.stem)):
            data = read_torch_file(file, "decision cache")
            out.extend((s | {"episode_id": int(file.stem)}, data["text"], data["tokens"]) for s in data["states"])
    return out


_WORKER: dict[str, Any] = {}


def _recording_worker_init(bundle_args: dict[str, Any]) -> None:
    """A worker's bundle (its episodes set their own torch threads: :func:`seeded_episode`)."""
    _WORKER["bundle"] = load_bundle(**bundle_args)


def _record_episodes(
    data: str,
    split: str,
    episode_ids: list[int],
    out: str,
    mode: str,
    beta: float,
    seed: int,
    teacher_radius: float,
    resolution: int,
    ten_state: dict[str, torch.Tensor] | None,
) -> int:
    """Run episodes (teacher-forced, or DAgger with teacher probability ``beta``) and cache their
    labelled states; returns the decisions cached. Runs in a worker or in the calling process."""
    from trajwp.sim.episodes import read_split, resolve_scene

    bundle: NavigatorBundle = _WORKER["bundle"]
    if ten_state is not None:
        bundle.ten.load_state_dict(ten_state)
    loaded = read_split(Path(data) / split / f"{split}.json.gz")
    episodes = {e.episode_id: e for e in loaded.episodes}
    decisions = 0
    sims: dict[str, Any] = {}
    for episode_id in episode_ids:
        target = Path(out) / f"{episode_id}.pt"
        if target.exists():
            continue
        episode = episodes[episode_id]
        scene = str(resolve_scene(episode.scene_id, Path(data), episode.episode_id))
        if scene not in sims:
            sims.clear()
            sims[scene] = make_simulator(Path(scene), resolution=resolution)
        student = bundle.policy()
        rng = random.Random(seed * 1_000_003 + episode_id)  # the episode's own: a resumed cache draws the same

        def policy(state, instruction, tokens, student=student, rng=rng):
            if mode == "expert" or rng.random() < beta:
                return int(state["target"])
            return student(state, instruction, tokens)

        navigator = bundle.navigator(policy, record=True, teacher_radius=teacher_radius, seed=seed + episode_id)
        # the episode's own draws, whatever ran in this process before, on the thread count of any process
        with seeded_episode(seed * 1_000_003 + episode_id):
            run_episode(sims[scene], navigator, episode, None)
        _save_states(target, navigator.records, navigator.instruction, navigator.tokens)
        decisions += len(navigator.records)
    return decisions


def cache_record(
    bundle_args: dict[str, Any], data: str, split: str, settings: CacheSettings, mode: str, beta: float, seed: int
) -> dict[str, Any]:
    """What a cache folder's decisions depend on, as JSON: the checkpoints by their files' sha256 (not
    their paths), the acting config, the split file's sha256, the teacher's radius (m), the panorama's
    resolution (px), the mode, the teacher probability and the seed (not the workers: any count
    computes the same)."""
    checkpoints = {name: bundle_args.get(name) for name in ("twp", "cwp", "view_encoder")}
    record = {name: checkpoint_identity(path) if path else None for name, path in checkpoints.items()}
    return record | {
        "agent_config": config_to_json(bundle_args["agent_config"]),
        "split_sha256": file_digest(Path(data) / split / f"{split}.json.gz"),
        "teacher_radius": settings.teacher_radius,
        "resolution": settings.resolution,
        "mode": mode,
        "beta": beta,
        "seed": seed,
    }


def _record_difference(
    file: Path, record: dict[str, Any], advice: str, unchecked: tuple[str, ...] = ()
) -> tuple[str, Any, Any] | None:
    """The first (field, saved, wanted) where the cache record ``file`` differs from ``record``, the
    ``unchecked`` fields left out; None where they agree.

    Raises:
        TrajwpError: the record cannot be read (``advice`` appended to the message).
    """
    try:
        saved = json.loads(file.read_text())
    except (OSError, ValueError) as exc:
        raise TrajwpError(f"{file}: not a readable decision-cache record ({exc}){advice}") from exc
    kept = {k: v for k, v in saved.items() if k not in unchecked}
    return next(differences(kept, {k: v for k, v in record.items() if k not in unchecked}), None)


def claim_cache(out: Path, record: dict[str, Any], write: bool = True) -> None:
    """Check ``out``'s ``cache.json`` against ``record`` (:func:`cache_record`), writing it (atomically,
    with ``write``) where the folder has none and no decisions yet. A folder of decisions recorded
    before records were kept is used as it is, with a warning.

    Raises:
        TrajwpError: the folder was built with anything else, naming the first field that differs.
    """
    file = out / CACHE_RECORD
    if not file.exists():
        if any(out.glob("*.pt")):
            logger.warning(
                "%s: a decision cache without %s (recorded before they were kept): not checked", out, CACHE_RECORD
            )
        elif write:
            write_bytes_atomic(file, (json.dumps(record, indent=1, sort_keys=True) + "\n").encode())
        return
    found = _record_difference(file, record, f"; delete {out} to build it again")
    if found:
        key, was, now = found
        raise TrajwpError(
            f"{out}: this decision cache was built with {key} = {was!r}, and this run builds with {now!r}; "
            f"delete it (or the link) to build it again, or give the run the settings it was built with"
        )


REUSE_UNCHECKED = ("split_sha256",)  # a merged dataset's split file differs; its episodes are compared one by one
START_DISTANCE_TOLERANCE = 1e-3  # metres: the first decision's distance to the goal against the episode's


def _same_episode(cached: dict[str, Any], episode: Any, tokens: np.ndarray) -> bool:
    """Whether a cached episode's file is this episode's: the same instruction and tokens, and the first
    decision's distance to the goal (STOP's slot) the episode's geodesic distance."""
    states = cached.get("states") or []
    if cached.get("text") != episode.instruction_text or not np.array_equal(cached.get("tokens"), tokens):
        return False
    if not states or episode.geodesic_distance is None:
        return False
    start = float(np.asarray(states[0]["goal_distance"])[0])
    return abs(start - episode.geodesic_distance) <= START_DISTANCE_TOLERANCE


def reuse_cached_episodes(
    sources: list[Path], out: Path, record: dict[str, Any], data: str, split: str, episode_ids: list[int], vocab: Any
) -> int:
    """Link into ``out`` the episodes that other decision caches (``sources``) hold as ``out`` would
    record them, so that they are not run again: a source's ``cache.json`` must equal ``record``
    (:func:`cache_record`) in every field but the split file's digest, and each file must hold this
    split's episode of its id: its instruction, its tokens under ``vocab`` and, at the first decision,
    the episode's geodesic distance to the goal (within 1 mm). ``dataset merge`` keeps the first
    dataset's episode ids and token ids, so a navigator's cache of the benchmark serves the merged
    dataset's first episodes. A source without a record (written before records were kept) has its
    episodes compared, not its settings, with a warning. Returns the episodes linked.

    Raises:
        TrajwpError: a source that is not a folder, has an unreadable record, or was built with other
            predictors or settings (naming the first field that differs).
    """
    from trajwp.sim.episodes import read_split

    episodes = {e.episode_id: e for e in read_split(Path(data) / split / f"{split}.json.gz").episodes}
    linked = 0
    for source in sources:
        if not source.is_dir():
            raise TrajwpError(f"{source}: not a decision-cache folder (--cache-from)")
        file = source / CACHE_RECORD
        if file.exists():
            found = _record_difference(file, record, "", REUSE_UNCHECKED)
            if found:
                key, was, now = found
                raise TrajwpError(
                    f"{source}: this decision cache was built with {key} = {was!r}, and this run builds with "
                    f"{now!r}: its decisions are not this run's (--cache-from)"
                )
        else:
            logger.warning(
                "%s: a decision cache without %s: its episodes are compared, not its settings", source, CACHE_RECORD
            )
        for episode_id in episode_ids:
            target, found_file = out / f"{episode_id}.pt", source / f"{episode_id}.pt"
            if target.exists() or not found_file.exists() or episode_id not in episodes:
                continue
            episode = episodes[episode_id]
            tokens = np.asarray(vocab.encode(episode.instruction_text), np.int64)
            if _same_episode(read_torch_file(found_file, "decision cache"), episode, tokens):
                link_or_copy(found_file, target)
                linked += 1
    logger.info("%s: %d cached episodes reused from %s", out, linked, ", ".join(map(str, sources)))
    return linked


def build_cache(
    bundle_args: dict[str, Any],
    data: str,
    split: str,
    episode_ids: list[int],
    out: Path,
    settings: CacheSettings,
    mode: str = "expert",
    beta: float = 1.0,
    seed: int = 0,
    ten_state: dict[str, torch.Tensor] | None = None,
    ctx: DistributedContext | None = None,
    reuse: tuple[Path, ...] = (),
) -> int:
    """Cache the labelled decisions of ``episode_ids`` into ``out`` (episodes already there are kept,
    and those that the caches ``reuse`` hold as this one would are linked: :func:`reuse_cached_episodes`;
    a folder built with other settings is refused: :func:`claim_cache`)."""
    ctx = ctx or DistributedContext()
    out.mkdir(parents=True, exist_ok=True)
    record = cache_record(bundle_args, data, split, settings, mode, beta, seed)
    claim_cache(out, record, write=ctx.main)
    if reuse and ctx.main:
        reuse_cached_episodes(list(reuse), out, record, data, split, episode_ids, bundle_args["vocab"])
    barrier(ctx)
    mine = episode_ids[ctx.rank :: ctx.world]
    todo = [e for e in mine if not (out / f"{e}.pt").exists()]
    args = (data, split)
    common = (str(out), mode, beta, seed, settings.teacher_radius, settings.resolution, ten_state)
    decisions = 0
    if todo and (settings.workers <= 1 or len(todo) < 2):
        if _WORKER.get("args") != bundle_args:  # this process's bundle, for these predictors
            with torch.random.fork_rng(devices=[]):  # building it leaves the training's draws as they were
                _WORKER.update(bundle=load_bundle(**bundle_args), args=bundle_args)
        decisions = _record_episodes(*args, todo, *common)
    elif todo:
        chunks = [todo[i :: settings.workers] for i in range(settings.workers)]
        with worker_pool(settings.workers, _recording_worker_init, (bundle_args,)) as pool:
            futures = [pool.submit(_record_episodes, *args, chunk, *common) for chunk in chunks if chunk]
            decisions = sum(f.result() for f in futures)
    barrier(ctx)
    return decisions
