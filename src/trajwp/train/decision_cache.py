"""The navigator's decision cache: every decision of an episode run under the teacher (or a DAgger
mixture), its navigator state with the teacher's label, saved per episode as ``<episode>.pt`` so that
training epochs read it and never render, encode or denoise; the episodes run in worker processes or in
this one, each computing the same floats wherever it runs (:func:`trajwp.nav.episode_runner.seeded_episode`)."""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from trajwp.atomic import save_torch_atomic
from trajwp.nav.episode_runner import make_simulator, run_episode, seeded_episode
from trajwp.nav.navigator_checkpoint import NavigatorBundle, load_bundle
from trajwp.processes import worker_pool
from trajwp.train.distributed import DistributedContext, barrier
from trajwp.train.run_files import read_torch_file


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
) -> int:
    """Cache the labelled decisions of ``episode_ids`` into ``out`` (episodes already there are kept)."""
    ctx = ctx or DistributedContext()
    out.mkdir(parents=True, exist_ok=True)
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
