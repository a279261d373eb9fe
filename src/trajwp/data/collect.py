"""``trajwp collect``: the TWP training shards of a split, scene by scene, in processes or Ray tasks.

A scene is the unit of work: a worker collects its samples and writes its shard; the parent records
the shard in ``index.json`` (atomically) as it arrives. A killed run therefore resumes at the scenes
not yet indexed: a shard written but not indexed is simply collected again (the seed makes it
identical), and an indexed shard whose checksum no longer matches is reported and collected again.
"""

from __future__ import annotations

import json
import logging
import os
import resource
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import as_completed
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

from trajwp.atomic import pid_alive, write_bytes_atomic
from trajwp.data.collection_stats import SceneStats
from trajwp.data.shards import (
    INDEX_FILE,
    STATS_FILE,
    ShardError,
    ShardIndex,
    end_on_sigterm,
    remove_orphaned_shards,
    shard_file_name,
    write_shard,
)
from trajwp.data.twp_samples import CollectConfig, collect_scene_samples
from trajwp.errors import TrajwpError, require
from trajwp.processes import ray_tasks, worker_pool
from trajwp.run_folder import file_digest, first_difference, locked_run
from trajwp.sim.episodes import read_split, resolve_scene

logger = logging.getLogger(__name__)

TIMING_KEY = "timing"
LOG_FILE = "collect_log.jsonl"  # per shard as it arrives: scene, seconds, worker memory (not part of the data)


def split_scenes(data_dir: Path, split: str, scenes_dir: Path | None = None) -> dict[str, Path]:
    """Scene name -> scene file of every scene the split's episodes use (``scene_id`` resolved in
    ``scenes_dir``, default ``data_dir``); a scan ``mp3d/<scan>/<scan>.glb`` is named ``<scan>``.

    Raises:
        TrajwpError: no split file, a split without episodes, or a scene that does not resolve.
    """
    split_file = Path(data_dir) / split / f"{split}.json.gz"
    if not split_file.is_file():
        raise TrajwpError(f"{split_file}: no such split file (is {data_dir} a dataset folder and {split!r} a split?)")
    episodes = read_split(split_file).episodes
    if not episodes:
        raise TrajwpError(f"{split_file}: split {split!r} has no episodes, so no scenes to collect")
    scenes: dict[str, Path] = {}
    for episode in episodes:
        path = resolve_scene(episode.scene_id, Path(scenes_dir or data_dir), episode.episode_id)
        scenes.setdefault(path.parent.name if path.name == "scene.glb" else path.stem, path)
    return dict(sorted(scenes.items()))


def collect_scene_shard(scene_path: str, scene_name: str, config: dict[str, Any], out: str) -> dict[str, Any]:
    """Collect one scene and write its shard (runs in a worker process or a Ray task); its index entry,
    with the worker's time and memory under :data:`TIMING_KEY` (they go to the log, not the index)."""
    cfg = CollectConfig.from_json(config)
    start = time.perf_counter()
    samples, stats = collect_scene_samples(Path(scene_path), scene_name, cfg)
    file = shard_file_name(scene_name)
    checksum = write_shard(Path(out) / file, samples, {"scene": scene_name, "config": config})
    return {
        "file": file,
        "scene": scene_name,
        "scene_path": str(scene_path),
        "scene_sha256": file_digest(scene_path),  # which scenes a model trained on, whatever their names
        "samples": len(samples),
        "trajectories": stats.trajectories,
        "sha256": checksum,
        "stats": asdict(stats),
        TIMING_KEY: {
            "seconds": time.perf_counter() - start,
            "worker_max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "worker_rss_mb": _current_rss_mb(),
        },
    }


def _current_rss_mb() -> float | None:
    """The worker's resident memory now (Linux ``/proc``; None elsewhere), to show it stays flat."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return None
    return pages * resource.getpagesize() / 2**20


def _run_processes(jobs: list[tuple[str, str, dict, str]], workers: int) -> Iterator[dict[str, Any]]:
    if workers <= 1:
        for job in jobs:
            yield collect_scene_shard(*job)
        return
    out = Path(jobs[0][3]) if jobs else None
    with worker_pool(workers, start_method="fork") as pool, _workers_end_on_sigterm(pool, out):
        futures = [pool.submit(collect_scene_shard, *job) for job in jobs]
        for future in as_completed(futures):
            yield future.result()


SIGTERM_GRACE_S = 5.0  # how long a SIGTERM'd collection waits for its workers to remove their shards


@contextmanager
def _workers_end_on_sigterm(pool: Any, out: Path | None) -> Iterator[None]:
    """A SIGTERM to the collecting process in the block is passed on to its workers, which remove the
    shards they are writing and end (:func:`~trajwp.data.shards.end_on_sigterm`); then it ends too, as
    SIGTERM ends a process. Without this, the workers would die by ``SIGKILL`` with their parent and leave
    their temporary shards until the next run. A handler of the program's own is left in place."""
    owner = os.getpid()
    main = threading.current_thread() is threading.main_thread()
    if not main or signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, None):
        yield
        return

    def forward(signum: int, frame: Any) -> None:
        if os.getpid() != owner:  # a forked worker, which inherited the handler
            end_on_sigterm(signum, frame)
            return
        try:
            children = list(getattr(pool, "_processes", None) or {})  # the pool's workers (pid -> process)
        except RuntimeError:  # changed size while copied: the pool is replacing a worker
            children = list(getattr(pool, "_processes", None) or {})
        for pid in children:
            try:
                os.kill(pid, signal.SIGTERM)
            except OSError:
                pass
        deadline = time.monotonic() + SIGTERM_GRACE_S
        while time.monotonic() < deadline and any(pid_alive(pid) for pid in children):
            time.sleep(0.02)
        if out is not None:
            remove_orphaned_shards(out)
        end_on_sigterm(signum, frame)

    signal.signal(signal.SIGTERM, forward)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _run_ray(jobs: list[tuple[str, str, dict, str]], workers: int) -> Iterator[dict[str, Any]]:
    return ray_tasks(collect_scene_shard, jobs, workers)


def summarise(index: ShardIndex) -> dict[str, Any]:
    """The ``stats.json`` figures over every indexed shard."""
    total = SceneStats()
    for entry in index.shards.values():
        total.merge(SceneStats(**entry["stats"]))
    return total.summary() | {"shards": len(index.shards)}


def collect(
    data_dir: str | Path,
    split: str,
    out: str | Path,
    config: CollectConfig | None = None,
    workers: int = 1,
    use_ray: bool = False,
    progress: Callable[[int, int], None] | None = None,
    scenes_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Collect (or finish collecting) the shards of ``split`` into ``out``; returns ``stats.json``.

    Args:
        data_dir: a dataset folder (``trajwp dataset generate``'s layout, or R2R-CE's episode files).
        split: the split whose scenes to collect.
        out: the shard folder.
        config: the collection settings (must equal those of a run being resumed).
        workers: processes (or Ray CPUs).
        use_ray: run the scenes as Ray tasks instead of a process pool.
        progress: called with (scenes done, scenes in all) as shards arrive.
        scenes_dir: where the episodes' ``scene_id`` resolves (default ``data_dir``): the folder holding
            ``mp3d/`` for R2R-CE's episodes on real scans.

    Raises:
        TrajwpError: a bad split, or ``out`` holding shards of another configuration, dataset or split.
        RunFolderError: another process is collecting into ``out``.
    """
    cfg = config or CollectConfig()
    require(workers >= 1, "collect", "workers", workers, ">= 1 processes")
    if use_ray:  # an address where no cluster answers: refused now, not after minutes of Ray's retries
        from trajwp.ray_address import require_ray_address

        require_ray_address("collect --ray")
    scenes = split_scenes(Path(data_dir), split, Path(scenes_dir) if scenes_dir else None)
    with locked_run(out, "collect", scaffolding=(INDEX_FILE,)) as folder:  # an index of no shards yet
        return _collect_into(folder, Path(data_dir), split, scenes, cfg, workers, use_ray, progress)


def _collect_into(
    out: Path,
    data_dir: Path,
    split: str,
    scenes: dict[str, Path],
    cfg: CollectConfig,
    workers: int,
    use_ray: bool,
    progress: Callable[[int, int], None] | None,
) -> dict[str, Any]:
    split_file = data_dir / split / f"{split}.json.gz"
    source = {"data": str(data_dir.resolve()), "split": split, "split_sha256": file_digest(split_file)}
    index = ShardIndex.load(out)
    if index is None:
        index = ShardIndex(out, cfg.to_json(), source, {})
    else:
        compared = ("split", "split_sha256")  # not the data folder's path: a moved dataset still resumes
        mismatch = first_difference(cfg.to_json(), index.config) or first_difference(
            {key: source[key] for key in compared}, {key: index.source.get(key, source[key]) for key in compared}
        )
        if mismatch:
            raise ShardError(
                f"{out / 'index.json'}: collected with another configuration or data ({mismatch}); use a new --out"
            )
        for name in index.verify():
            logger.warning("%s: shard %s is missing or fails its checksum; collecting it again", out, name)
    index.source = source
    index.save()
    for tmp in remove_orphaned_shards(out):  # under the lock: a killed collection's half-written shards
        logger.info("%s: removed %s, the temporary shard of a killed collection", out, tmp.name)
    todo = [name for name in scenes if name not in index.shards]
    logger.info("%s: %d of %d scenes to collect", out, len(todo), len(scenes))
    jobs = [(str(scenes[name]), name, cfg.to_json(), str(out)) for name in todo]
    runner = _run_ray if use_ray else _run_processes
    done = len(scenes) - len(todo)
    if progress:
        progress(done, len(scenes))
    for entry in runner(jobs, workers):
        timing = entry.pop(TIMING_KEY)
        index.shards[entry["scene"]] = entry
        index.save()
        with (out / LOG_FILE).open("a") as log:
            log.write(json.dumps({"scene": entry["scene"], **timing}) + "\n")
        done += 1
        if progress:
            progress(done, len(scenes))
    stats = summarise(index)
    write_bytes_atomic(out / STATS_FILE, json.dumps(stats, indent=1).encode())
    return stats
