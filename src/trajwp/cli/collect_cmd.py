"""``trajwp collect``: the TWP training shards of a split (Algorithm 1, stitching, demonstrations)."""

from __future__ import annotations

import argparse
import os

from trajwp.cli.common import (
    add_output_arguments,
    emit,
    int_at_least,
    progress,
    read_config_file,
    resolution_value,
    seed_value,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    collect = subparsers.add_parser(
        "collect",
        help="TWP training shards of a split: TSDF-refined, stitched trajectories per source pose",
        description=(
            "For every scene of the split: per connectivity node, a panorama, its local TSDF and the "
            "Algorithm 1 trajectories to its neighbours, stitched to the horizon; plus shortest-path "
            "demonstrations from random poses. Writes OUT/<scene>.zarr.zip, OUT/index.json, OUT/stats.json; "
            "a rerun resumes, re-collecting shards that are missing or fail their checksum."
        ),
    )
    collect.add_argument("--data", required=True, help="dataset folder (trajwp dataset generate)")
    collect.add_argument("--split", required=True, help="split whose scenes to collect (train, val_unseen, ...)")
    collect.add_argument("--out", required=True, help="shard folder")
    collect.add_argument(
        "--scenes",
        default=None,
        help="folder the episodes' scene_id resolves in (default: --data; R2R-CE: holds mp3d/)",
    )
    collect.add_argument(
        "--workers", type=int_at_least(1), default=os.cpu_count() or 1, help="processes (default: all cores)"
    )
    collect.add_argument("--ray", action="store_true", help="run the scenes as Ray tasks (the 'ray' extra)")
    collect.add_argument(
        "--preset",
        choices=("default", "large"),
        default="default",
        help="default (8 demonstration sources per scene) or large (110: the paper's data scale with "
        "'dataset generate --preset large')",
    )
    collect.add_argument(
        "--config",
        default=None,
        help="YAML or JSON file of CollectConfig fields, e.g. 'refinement: {iterations: 30, length_slack: 0.2}'",
    )
    collect.add_argument("--seed", type=seed_value, default=None, help="random seed of headings and demonstrations (0)")
    collect.add_argument(
        "--resolution", type=resolution_value, default=None, help="panorama image side in pixels (128)"
    )
    collect.add_argument(
        "--demo-sources", type=int_at_least(0), default=None, help="shortest-path demonstration sources per scene (8)"
    )
    add_output_arguments(collect)
    collect.set_defaults(func=cmd_collect)


def cmd_collect(args: argparse.Namespace) -> int:
    from trajwp.config_fields import config_in_file
    from trajwp.data.collect import collect
    from trajwp.data.twp_samples import COLLECT_PRESETS, CollectConfig

    overrides = COLLECT_PRESETS[args.preset] | (read_config_file(args.config) if args.config else {})
    for key, value in (("seed", args.seed), ("resolution", args.resolution)):
        if value is not None:
            overrides[key] = value
    if args.demo_sources is not None:
        demonstrations = overrides.get("demonstrations", {})
        if isinstance(demonstrations, dict):  # anything else is refused by the config's type check
            overrides["demonstrations"] = demonstrations | {"sources_per_scene": args.demo_sources}
    with config_in_file(args.config):
        config = CollectConfig.from_json(overrides)
    bar = progress(total=None, desc="scenes", unit="scene")

    def advance(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    stats = collect(args.data, args.split, args.out, config, max(1, args.workers), args.ray, advance, args.scenes)
    bar.close()
    emit(
        stats,
        args.json,
        [
            f"wrote {args.out}: {stats['shards']} shards, {stats['samples']} samples, {stats['trajectories']} trajectories",
            f"min clearance raw {stats['mean_min_clearance_raw']:.3f} m -> adjusted {stats['mean_min_clearance_adjusted']:.3f} m, "
            f"length ratio mean {stats['mean_length_ratio']:.3f} (max {stats['max_length_ratio']:.3f})",
            f"rollouts: {stats['rollouts']}",
        ],
    )
    return 0
