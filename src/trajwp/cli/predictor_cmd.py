"""``trajwp eval predictor`` and ``trajwp benchmark predictor``: the waypoint-predictor metrics and the
paper's Tables 1 and 2."""

from __future__ import annotations

import argparse

from trajwp.atomic import ensure_folder
from trajwp.cli.common import (
    add_guidance_arguments,
    add_output_arguments,
    emit,
    guidance_overrides,
    int_at_least,
    named_runs,
    progress,
    resolution_value,
    seed_value,
)

_ORDER = (
    "mean_abs_delta",
    "abs_mean_delta",
    "open_waypoints",
    "open_points",
    "d_c",
    "d_h",
    "near_obstacle",
    "gt_near_obstacle",
    "turn_deg",
    "gt_turn_deg",
    "step_m",
    "gt_step_m",
    "reach",
    "nodes",
)


def register_eval(commands: argparse._SubParsersAction) -> None:
    predictor = commands.add_parser(
        "predictor",
        help="waypoint-predictor metrics of a checkpoint on shards: |Δ|, %%Open, d_C, d_H, points near obstacles",
    )
    predictor.add_argument("--shards", required=True, help="evaluation shards (e.g. val_unseen)")
    predictor.add_argument(
        "--ckpt", required=True, help="run folder of 'trajwp train twp', 'shipped' or 'shipped:NAME' (large/twp)"
    )
    predictor.add_argument("--no-guidance", action="store_true", help="TWP without the TSDF guidance")
    add_guidance_arguments(predictor)
    predictor.add_argument(
        "--sampler", choices=("ddpm", "ddim"), default=None, help="reverse process (default: the checkpoint's, DDPM)"
    )
    predictor.add_argument(
        "--inference-steps", type=int_at_least(1), default=None, help="reverse steps (fewer than trained: ddim only)"
    )
    predictor.add_argument(
        "--end-at-seed",
        action="store_true",
        help="TWP: turn and scale each trajectory about the agent so that it ends on its seed's bin point",
    )
    predictor.add_argument("--limit", type=int_at_least(1), default=None, help="only the first N graph-node samples")
    add_exclude_scenes(predictor)
    predictor.add_argument("--seed", type=seed_value, default=0, help="seeds the diffusion noise")
    predictor.add_argument(
        "--subset",
        choices=("low-obstacles", "rest"),
        default=None,
        help="only the nodes whose straight lines to their waypoints cross geometry 0.2-1.25 m tall within 1 m, "
        "or only the others",
    )
    predictor.add_argument(
        "--reference-decoding",
        action="store_true",
        help="score d_C / d_H with the reference CWP evaluation's mirrored decoding (its known defect)",
    )
    add_output_arguments(predictor)
    predictor.set_defaults(func=cmd_eval_predictor)


def add_exclude_scenes(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--exclude-scenes",
        type=lambda text: [name for name in text.split(",") if name],
        default=[],
        metavar="NAMES",
        help="comma-separated shard scenes to leave out (apt_0063,...): scenes the models were trained on",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    benchmark = subparsers.add_parser("benchmark", help="the paper's tables on the embedded benchmark")
    commands = benchmark.add_subparsers(dest="benchmark_command", metavar="COMMAND", required=True)
    table = commands.add_parser(
        "predictor",
        help="Table 1 (CWP baselines vs TWP) and Table 2 (encoder x guidance) as Markdown and JSON",
    )
    table.add_argument("--shards", required=True, help="evaluation shards (the embedded val_unseen split)")
    table.add_argument("--twp", required=True, help="TWP run folder (or shipped:NAME, as --cwp-*)")
    table.add_argument("--cwp-depth", default=None, help="depth-only CWP run folder (ETPNav's predictor)")
    table.add_argument("--cwp-rgbd", default=None, help="RGB-D CWP run folder (RecBERT / SmartWay's)")
    table.add_argument(
        "--encoder", action="append", default=[], metavar="NAME=RUN", help="a Table 2 row: TWP run with that encoder"
    )
    table.add_argument("--out", required=True, help="folder for table1.md, table2.md, predictor_benchmark.json")
    table.add_argument("--limit", type=int_at_least(1), default=None, help="only the first N graph-node samples")
    add_exclude_scenes(table)
    table.add_argument(
        "--reference-decoding",
        action="store_true",
        help="add a Table 1 row per CWP scored with the reference evaluation's mirrored decoding",
    )
    table.add_argument(
        "--no-subsets",
        action="store_true",
        help="skip table1_subsets.md (Table 1 on the low-obstacle nodes and the rest; reads the shards' scenes)",
    )
    add_output_arguments(table)
    table.set_defaults(func=cmd_benchmark)
    nav = commands.add_parser(
        "nav",
        help="Table 3 (val_seen / val_unseen), Table 4 (ablation) and Figure 5 (guided steps) of navigator agents",
        description="Every evaluation is a resumable run folder under OUT/runs/; a rerun skips what is done.",
    )
    nav.add_argument("--data", required=True, help="dataset folder")
    nav.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="NAME=RUN",
        required=True,
        help="an agent and its navigator run: twp=RUN (the full agent), twp-no-ten=RUN, twp-no-guidance=RUN, cwp=RUN",
    )
    nav.add_argument("--out", required=True, help="folder for table3.md, table4.md, figure5.png, nav_benchmark.json")
    nav.add_argument(
        "--episodes", type=int_at_least(1), default=None, help="N episodes of each split, spread evenly over it"
    )
    nav.add_argument("--workers", type=int_at_least(1), default=1, help="processes (default 1)")
    nav.add_argument("--resolution", type=resolution_value, default=128, help="panorama side in pixels (default 128)")
    nav.add_argument(
        "--sweep",
        type=int_at_least(0),
        nargs="*",
        default=[0, 1, 3, 5, 10],
        help="Figure 5's guided steps (none: no figure)",
    )
    nav.add_argument(
        "--sweep-episodes",
        type=int_at_least(1),
        default=None,
        help="N val_unseen episodes, spread, of Figure 5's runs (default: --episodes)",
    )
    add_output_arguments(nav)
    nav.set_defaults(func=cmd_benchmark_nav)


def _overrides(args: argparse.Namespace) -> dict | None:
    overrides = guidance_overrides(args)
    if args.sampler:
        overrides["sampler"] = args.sampler
    if args.inference_steps is not None:
        overrides["inference_steps"] = args.inference_steps
    if args.end_at_seed:
        overrides["end_at_seed"] = True
    return overrides or None


def cmd_eval_predictor(args: argparse.Namespace) -> int:
    from trajwp.eval.predictor_eval import evaluate_predictor

    result = evaluate_predictor(
        args.ckpt,
        args.shards,
        not args.no_guidance,
        _overrides(args),
        args.limit,
        seed=args.seed,
        reference_decoding=args.reference_decoding,
        subset=args.subset,
        exclude_scenes=args.exclude_scenes,
    )
    header = "  ".join(f"{k:>15}" for k in _ORDER)
    values = "  ".join(f"{result[k]:>15.3f}" for k in _ORDER)
    lines = [header, values]
    if result["seen_scenes"]:
        seen = result["seen_scenes"]
        lines.append(
            f"warning: {len(seen)} of these scenes are scenes the model trained on ({', '.join(seen)}); "
            f"--exclude-scenes {','.join(seen)} scores the others"
        )
    emit(result, args.json, lines)
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    from trajwp.eval.predictor_benchmark import predictor_benchmark
    from trajwp.models.shipped import resolve_checkpoint

    ensure_folder(args.out)
    baselines = {}
    if args.cwp_depth:
        baselines["CWP depth-only (ETPNav)"] = (resolve_checkpoint(args.cwp_depth), "ETPNav (CWP, depth)")
    if args.cwp_rgbd:
        baselines["CWP RGB-D (RecBERT / SmartWay)"] = (resolve_checkpoint(args.cwp_rgbd), "SmartWay (CWP, RGB-D)")
    encoders = {name: resolve_checkpoint(run) for name, run in named_runs(args.encoder, "--encoder").items()}
    bar = progress(total=None, desc="evaluations", unit="run")

    def advance(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    result = predictor_benchmark(
        args.shards,
        args.out,
        resolve_checkpoint(args.twp),
        baselines,
        encoders or None,
        args.limit,
        advance,
        reference_decoding=args.reference_decoding,
        subsets=not args.no_subsets,
        exclude_scenes=args.exclude_scenes,
    )
    bar.close()
    from pathlib import Path

    lines = [(Path(args.out) / "table1.md").read_text(), (Path(args.out) / "table2.md").read_text()]
    emit(result, args.json, lines)
    return 0


def cmd_benchmark_nav(args: argparse.Namespace) -> int:
    from trajwp.eval.nav_benchmark import nav_benchmark
    from trajwp.nav.policies import NAVIGATOR_POLICIES

    ensure_folder(args.out)
    agents = named_runs(args.agent, "--agent", tuple(NAVIGATOR_POLICIES))
    bar = progress(total=None, desc="benchmark nav", unit="run")

    def advance(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    result = nav_benchmark(
        args.data,
        args.out,
        agents,
        args.episodes,
        max(1, args.workers),
        args.resolution,
        tuple(args.sweep),
        advance,
        sweep_episodes=args.sweep_episodes,
    )
    bar.close()
    lines = [
        f"wrote {args.out}/table3.md, table4.md, nav_benchmark.json" + (", figure5.png" if "twp" in agents else "")
    ]
    for name, run in result["runs"].items():
        m = run["metrics"]
        low, high = (run["intervals_95"] or {}).get("sr", (float("nan"), float("nan")))
        lines.append(
            f"{name:>40}: SR {100 * m['sr']:.1f} [{100 * low:.1f}, {100 * high:.1f}]  SPL {100 * m['spl']:.1f}  "
            f"NE {m['ne']:.2f}  CR {m['cr']:.3f}  coll./move {m['collisions_per_move']:.3f}"
        )
    emit(result, args.json, lines)
    return 0
