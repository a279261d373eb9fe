"""``trajwp dataset generate``: the embedded R2R-CE-format benchmark."""

from __future__ import annotations

import argparse
import os

from trajwp.cli.common import add_output_arguments, emit, progress


def register(subparsers: argparse._SubParsersAction) -> None:
    dataset = subparsers.add_parser("dataset", help="the embedded benchmark: scenes and R2R-CE episode files")
    commands = dataset.add_subparsers(dest="dataset_command", metavar="COMMAND", required=True)
    gen = commands.add_parser(
        "generate",
        help="generate scenes and train / val_seen / val_unseen episodes in the R2R-CE schema",
        description="Writes DIR/{split}/{split}.json.gz and {split}_gt.json.gz, DIR/scenes/, DIR/dataset.json.",
    )
    gen.add_argument("--out", required=True, help="output folder")
    gen.add_argument("--train-scenes", type=int, default=60, help="train scenes (val_seen uses them too; default 60)")
    gen.add_argument("--val-unseen-scenes", type=int, default=10, help="held-out scenes (default 10)")
    gen.add_argument(
        "--episodes-per-scene", type=int, default=36, help="train / val_unseen episodes per scene (default 36)"
    )
    gen.add_argument("--val-seen-per-scene", type=int, default=6, help="val_seen episodes per train scene (default 6)")
    gen.add_argument("--seed", type=int, default=0, help="random seed: the same seed gives the same dataset")
    gen.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes (default: all cores)")
    add_output_arguments(gen)
    gen.set_defaults(func=cmd_generate)


def cmd_generate(args: argparse.Namespace) -> int:
    from trajwp.data.dataset import DatasetConfig, generate_dataset

    config = DatasetConfig(
        train_scenes=args.train_scenes,
        val_unseen_scenes=args.val_unseen_scenes,
        episodes_per_scene=args.episodes_per_scene,
        val_seen_per_scene=args.val_seen_per_scene,
        seed=args.seed,
    )
    bar = progress(total=config.train_scenes + config.val_unseen_scenes, desc="scenes", unit="scene")
    manifest = generate_dataset(
        args.out, config, workers=max(1, args.workers), progress=lambda n: bar.update(n - bar.n)
    )
    bar.close()
    counts = manifest["episodes"]
    emit(
        manifest,
        args.json,
        [
            f"wrote {args.out}: " + ", ".join(f"{split} {n} episodes" for split, n in counts.items()),
            f"{len(manifest['scenes']['train'])} train scenes, {len(manifest['scenes']['val_unseen'])} val_unseen scenes, "
            f"vocabulary {manifest['vocab_size']} words, {manifest['seconds']:.1f} s",
        ],
    )
    return 0
