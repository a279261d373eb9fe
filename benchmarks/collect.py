"""Speed of the TWP data pipeline (medians of repeated runs, on this machine's cores).

    python benchmarks/collect.py [--scenes 8] [--workers 2] [--repeats 7] [--json]

Figures: the local TSDF from a 12-view depth panorama at 64², 128² and 224²; Algorithm 1's refinement
of one 12-step trajectory; the free-travel ("open") distances along 120 directions; and the throughput
of ``collect`` (source poses per second, scene loading and shard writing included) over a generated
benchmark of ``--scenes`` train scenes (``--style``) with ``--workers`` processes, with each worker's
resident memory after every scene (flat over a long run); and the dataset generation's seconds per scene.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from timing import median_seconds
from trajwp.data.clearance_refinement import refine_trajectory
from trajwp.data.collect import LOG_FILE, collect
from trajwp.data.dataset import DatasetConfig, generate_dataset
from trajwp.data.rollouts import free_travel_distances
from trajwp.geometry.tsdf import build_tsdf
from trajwp.sim.config import CameraConfig
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.render import PanoramaRenderer
from trajwp.world.procedural import generate_apartment


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=8, help="train scenes of the throughput run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=7, help="runs per micro-benchmark (the median is reported)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--style", choices=("cluttered", "clean"), default="cluttered", help="the scenes' style")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results: dict[str, object] = {}

    scene = generate_apartment(args.seed)
    pf = PathFinder(scene)
    rng = np.random.default_rng(args.seed)
    position = pf.random_navigable_point(rng)
    for resolution in (64, 128, 224):
        depth = PanoramaRenderer(scene, CameraConfig(resolution=resolution)).render(position, 0.3).depth
        seconds = median_seconds(lambda d=depth: build_tsdf(d, 90.0, 1.25, None, position[[0, 2]], 0.3), args.repeats)
        results[f"tsdf_{resolution}_ms"] = 1000 * seconds
    tsdf = build_tsdf(depth, 90.0, 1.25, None, position[[0, 2]], 0.3)
    raw = np.stack([np.full(13, 0.05), np.arange(13) * 0.25], axis=1)
    results["refine_12_step_ms"] = 1000 * median_seconds(lambda: refine_trajectory(raw, tsdf), args.repeats)
    angles = np.arange(120) * (2 * np.pi / 120)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    results["free_travel_120_ms"] = 1000 * median_seconds(
        lambda: free_travel_distances(pf, position[[0, 2]], directions), args.repeats
    )

    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        config = DatasetConfig(
            train_scenes=args.scenes, val_unseen_scenes=0, seed=args.seed, style=args.style, two_storey_share=0.0
        )
        started = time.perf_counter()
        generate_dataset(data, config, 2)
        results["generate_seconds_per_scene"] = (time.perf_counter() - started) / args.scenes
        start = time.perf_counter()
        stats = collect(data, "train", Path(tmp) / "shards", workers=args.workers)
        seconds = time.perf_counter() - start
        log = (Path(tmp) / "shards" / LOG_FILE).read_text().splitlines()
        timings = sorted((json.loads(line) for line in log), key=lambda e: e["scene"])
    results["collect_samples"] = stats["samples"]
    results["collect_seconds"] = seconds
    results["collect_samples_per_s"] = stats["samples"] / seconds
    results["worker_rss_mb_by_scene"] = [round(e["worker_rss_mb"] or 0) for e in timings]

    if args.json:
        print(json.dumps(results, indent=1))
        return
    for name in ("tsdf_64_ms", "tsdf_128_ms", "tsdf_224_ms", "refine_12_step_ms", "free_travel_120_ms"):
        print(f"{name:24s} {results[name]:8.2f}")
    print(
        f"collect: {stats['samples']} source poses in {seconds:.1f} s with {args.workers} workers = "
        f"{results['collect_samples_per_s']:.1f} per second"
    )
    print(f"worker resident memory after each scene (MB): {results['worker_rss_mb_by_scene']}")
    print(f"dataset generation ({args.style}, 2 workers): {results['generate_seconds_per_scene']:.2f} s per scene")


if __name__ == "__main__":
    main()
