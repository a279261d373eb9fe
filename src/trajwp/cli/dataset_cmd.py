"""``trajwp dataset generate``: the embedded R2R-CE-format benchmark."""

from __future__ import annotations

import argparse
import os

from trajwp.atomic import ensure_folder
from trajwp.cli.common import (
    add_output_arguments,
    add_style_arguments,
    emit,
    finite_float,
    int_at_least,
    progress,
    seed_value,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    dataset = subparsers.add_parser("dataset", help="the embedded benchmark: scenes and R2R-CE episode files")
    commands = dataset.add_subparsers(dest="dataset_command", metavar="COMMAND", required=True)
    gen = commands.add_parser(
        "generate",
        help="generate scenes and train / val_seen / val_unseen episodes in the R2R-CE schema",
        description="Writes DIR/{split}/{split}.json.gz and {split}_gt.json.gz, DIR/scenes/, DIR/dataset.json.",
    )
    gen.add_argument("--out", required=True, help="output folder")
    gen.add_argument(
        "--preset",
        choices=("default", "large"),
        default="default",
        help="size: default (60 train scenes) or large (300: with 'collect --preset large', ~120k TWP pairs)",
    )
    gen.add_argument(
        "--train-scenes", type=int_at_least(1), default=None, help="train scenes (val_seen uses them too; default 60)"
    )
    gen.add_argument("--val-unseen-scenes", type=int_at_least(1), default=10, help="held-out scenes (default 10)")
    gen.add_argument(
        "--episodes-per-scene",
        type=int_at_least(1),
        default=36,
        help="train / val_unseen episodes per scene (default 36)",
    )
    gen.add_argument(
        "--val-seen-per-scene", type=int_at_least(0), default=6, help="val_seen episodes per train scene (default 6)"
    )
    gen.add_argument("--seed", type=seed_value, default=0, help="random seed: the same seed gives the same dataset")
    gen.add_argument(
        "--workers", type=int_at_least(1), default=os.cpu_count() or 1, help="processes (default: all cores)"
    )
    gen.add_argument(
        "--two-storey-share",
        type=finite_float(0.0, 1.0),
        default=None,
        help="share of scenes that are two-storey homes with stairs (default: 0.6 for the cluttered style, "
        "which gives 10%% of episodes changing floor as R2R-CE's 8-14%%; 0 for clean)",
    )
    add_style_arguments(gen)
    add_output_arguments(gen)
    gen.set_defaults(func=cmd_generate)
    stats = commands.add_parser(
        "stats",
        help="graph, episode and language statistics of a split beside Matterport3D's and R2R-CE's",
        description="Prints the split's connectivity-graph figures beside the real MP3D graphs' and its "
        "episodes' lengths and language beside R2R-CE v1-3's, with the calibration targets.",
    )
    stats.add_argument("--data", required=True, help="dataset folder (trajwp dataset generate)")
    stats.add_argument("--split", default="val_unseen", help="split (default val_unseen)")
    add_output_arguments(stats)
    stats.set_defaults(func=cmd_stats)
    swap = commands.add_parser(
        "swap-instructions",
        help="a split whose episodes carry the instructions of other paths of their scene (the words ablation)",
        description="Writes OUT/{split}/{split}.json.gz and its _gt file: every episode keeps its start, goal "
        "and path and takes the instruction of an episode of another path in its scene. Evaluate it with "
        "'trajwp eval nav --data OUT --scenes DATA ...' (the scenes stay in DATA).",
    )
    swap.add_argument("--data", required=True, help="dataset folder")
    swap.add_argument("--split", default="val_unseen", help="split (default val_unseen)")
    swap.add_argument("--out", required=True, help="output folder (not --data)")
    swap.add_argument("--seed", type=seed_value, default=0, help="the order paths give their instructions in")
    add_output_arguments(swap)
    swap.set_defaults(func=cmd_swap_instructions)
    merge = commands.add_parser(
        "merge",
        help="more training data: other datasets' train and val_seen splits added to a benchmark's",
        description="Writes OUT, a dataset with DATA's three splits and the train and val_seen episodes and "
        "scenes of every MORE dataset (generated with other seeds: other homes), numbered after DATA's. "
        "val_unseen stays DATA's; DATA's episodes keep their ids and token ids.",
    )
    merge.add_argument("data", help="the benchmark's dataset folder (its val_unseen is the merge's)")
    merge.add_argument("more", nargs="+", help="dataset folders of other seeds whose train data is added")
    merge.add_argument("--out", required=True, help="output folder (none of the datasets merged)")
    add_output_arguments(merge)
    merge.set_defaults(func=cmd_merge)
    check = commands.add_parser(
        "check",
        help="compare the episodes' recorded geodesics (Habitat's, for R2R-CE) with the embedded backend's",
        description="For every episode, the embedded geodesic between its start and goal (a layered space on "
        "multi-storey scans) beside info.geodesic_distance and the _gt follower path's length: the share "
        "within 2 %% and the worst episodes. For R2R-CE: --data R2R_VLNCE_v1-3_preprocessed --scenes DIR "
        "with DIR/mp3d/<scan>/<scan>.glb.",
    )
    check.add_argument("--data", required=True, help="dataset folder holding SPLIT/SPLIT.json.gz")
    check.add_argument("--split", default="val_unseen", help="split (default val_unseen)")
    check.add_argument("--scenes", default=None, help="folder the episodes' scene_id resolves in (default: --data)")
    check.add_argument("--episodes", type=int_at_least(1), default=None, help="only the first N episodes")
    add_output_arguments(check)
    check.set_defaults(func=cmd_check)


def cmd_generate(args: argparse.Namespace) -> int:
    from trajwp.data.dataset import DATASET_PRESETS, DatasetConfig, generate_dataset

    preset = DATASET_PRESETS[args.preset]
    config = DatasetConfig(
        train_scenes=args.train_scenes or preset.get("train_scenes", DatasetConfig.train_scenes),
        val_unseen_scenes=args.val_unseen_scenes,
        episodes_per_scene=args.episodes_per_scene,
        val_seen_per_scene=args.val_seen_per_scene,
        seed=args.seed,
        style=args.style,
        clutter_density=args.clutter_density,
        two_storey_share=args.two_storey_share,
    )  # validated (counts bounded) before the folder is made
    ensure_folder(args.out)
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


def cmd_stats(args: argparse.Namespace) -> int:
    from trajwp.data.benchmark_stats import dataset_statistics, format_rows

    result = dataset_statistics(args.data, args.split)
    language = result["language_targets"]
    lines = [f"{args.data} {args.split} (style {result['style']})"]
    lines += format_rows("connectivity graph vs MP3D", result["graph_vs_mp3d"])
    lines += format_rows("episodes vs R2R-CE v1-3", result["episodes_vs_r2rce"])
    lines.append(
        f"language: {language['words_mean']:.1f} words per instruction (target 20-35: "
        f"{'ok' if language['words_within'] else 'MISSED'}), vocabulary {language['vocabulary']} "
        f"(target >= 500: {'ok' if language['vocabulary_within'] else 'MISSED'})"
    )
    emit(result, args.json, lines)
    return 0


def cmd_swap_instructions(args: argparse.Namespace) -> int:
    from pathlib import Path

    from trajwp.data.instruction_swap import swap_instructions
    from trajwp.errors import TrajwpError
    from trajwp.sim.episodes import read_split, write_ground_truth, write_split

    source = Path(args.data) / args.split / f"{args.split}.json.gz"
    out = Path(args.out)
    if out.resolve() == Path(args.data).resolve():
        raise TrajwpError(f"--out {out}: the swapped split would overwrite --data's own; give another folder")
    loaded = read_split(source)
    swapped, kept = swap_instructions(loaded.episodes, args.seed)
    target = ensure_folder(out / args.split)
    write_split(target / f"{args.split}.json.gz", swapped, loaded.vocab)
    write_ground_truth(target / f"{args.split}_gt.json.gz", loaded.ground_truth)
    result = {"episodes": len(swapped), "kept_their_own": kept, "out": str(target)}
    lines = [
        f"wrote {target}: {len(swapped)} episodes, {len(swapped) - kept} with another path's instruction "
        f"({kept} in scenes of one path kept theirs); evaluate with --data {out} --scenes {args.data}"
    ]
    emit(result, args.json, lines)
    return 0


def cmd_merge(args: argparse.Namespace) -> int:
    from trajwp.data.dataset_merge import merge_datasets

    manifest = merge_datasets(args.out, [args.data, *args.more])
    counts = manifest["episodes"]
    lines = [
        f"wrote {args.out}: " + ", ".join(f"{split} {n} episodes" for split, n in counts.items()),
        f"{len(manifest['scenes']['train'])} train scenes from {len(manifest['merged_from'])} datasets, "
        f"vocabulary {manifest['vocab_size']} words",
    ]
    emit(manifest, args.json, lines)
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from trajwp.eval.dataset_check import TOLERANCE, check_episodes

    bar = progress(total=None, desc="episodes", unit="episode")

    def advance(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    result = check_episodes(args.data, args.split, args.scenes, args.episodes, progress=advance)
    bar.close()
    share = lambda v: "n/a" if v is None else f"{100 * v:.1f} %"  # noqa: E731
    lines = [
        f"{args.data} {args.split}: {result['episodes']} episodes",
        f"embedded geodesic within {100 * TOLERANCE:.0f} % of info.geodesic_distance: {share(result['within'])}",
        f"_gt follower path within {100 * TOLERANCE:.0f} % of the embedded geodesic: {share(result['follower_within'])}",
        f"start or goal off the navigable space, or unreachable: {result['off_navigable']}",
        "worst episodes (id, scene, recorded m, embedded m, relative error):",
    ]
    for row in result["worst"][:5]:
        error = "n/a" if row["relative_error"] is None else f"{100 * row['relative_error']:.1f} %"
        lines.append(
            f"  {row['episode_id']} {row['scene_id']} {row['recorded'] or float('nan'):.3f} "
            f"{row['embedded'] or float('inf'):.3f} {error}" + (f" ({row['problem']})" if row["problem"] else "")
        )
    emit({k: v for k, v in result.items() if k != "rows"}, args.json, lines)
    return 0
