"""``trajwp eval nav``: run an agent through a split and report the VLN-CE metrics."""

from __future__ import annotations

import argparse

from trajwp.cli import predictor_cmd
from trajwp.cli.common import add_output_arguments, emit, int_at_least, progress, resolution_value, seed_value
from trajwp.nav.actions import STOP_RULES


def register(subparsers: argparse._SubParsersAction) -> None:
    evaluate = subparsers.add_parser(
        "eval", help="evaluation: navigation metrics of an agent, waypoint-predictor metrics of a checkpoint"
    )
    commands = evaluate.add_subparsers(dest="eval_command", metavar="COMMAND", required=True)
    nav = commands.add_parser(
        "nav",
        help="run an agent through a split's episodes; RUN/episodes.jsonl (resumable) and the mean metrics",
        description="A rerun with the same --out skips the episodes RUN/episodes.jsonl already has; RUN/run.json records "
        "the agent, checkpoints, data and settings, and a rerun with different ones is refused (or --overwrite).",
    )
    nav.add_argument("--data", required=True, help="dataset folder holding SPLIT/SPLIT.json.gz")
    nav.add_argument("--split", required=True, help="train, val_seen, val_unseen, ...")
    nav.add_argument(
        "--agent",
        required=True,
        help="oracle, random, forward, or a navigator agent from --ckpt: twp, twp-no-ten, twp-no-guidance, cwp",
    )
    nav.add_argument(
        "--ckpt",
        default=None,
        help="navigator run folder of 'trajwp train ten' (navigator agents), 'shipped' (the agent's navigator "
        "that comes with trajwp) or 'shipped:NAME' (ten, ten_cwp, ...)",
    )
    nav.add_argument(
        "--guidance-steps",
        type=int_at_least(0),
        default=None,
        help="TWP guided denoising steps (default: the checkpoint's)",
    )
    nav.add_argument("--guidance-end", choices=("first", "last"), default=None, help="which end they are counted from")
    nav.add_argument(
        "--guidance-step", type=float, default=None, help="gradient step of a guided denoising step (the TWP's)"
    )
    nav.add_argument(
        "--guidance-substeps",
        type=int_at_least(1),
        default=None,
        help="gradient steps a guided denoising step is split into (the TWP's; issue 26's ten small steps: "
        "--guidance-step 5 --guidance-substeps 10)",
    )
    nav.add_argument(
        "--teacher",
        action="store_true",
        help="the navigator agent acts on its teacher's choices (privileged: the ceiling of its candidates)",
    )
    nav.add_argument(
        "--teacher-path-weight",
        type=float,
        default=0.0,
        metavar="W",
        help="with --teacher: it keeps to the reference path, each ghost's goal distance plus W x its distance "
        "from the path (0: the ghost nearest the goal, ETPNav's)",
    )
    nav.add_argument(
        "--teacher-errors",
        type=float,
        default=0.0,
        metavar="P",
        help="with --teacher: the share of decisions at which it takes another candidate, drawn uniformly "
        "(what a student erring that often at random reaches)",
    )
    nav.add_argument(
        "--oracle-stop",
        action="store_true",
        help="the navigator agent stops where its teacher stops, choosing as itself elsewhere (privileged: "
        "what knowing when to stop is worth)",
    )
    nav.add_argument(
        "--stop-threshold",
        type=float,
        default=None,
        metavar="P",
        help="the navigator stops exactly where its probability of STOP is at least P, else it takes its "
        "best ghost (default its run's: the largest logit)",
    )
    nav.add_argument(
        "--stop-rule",
        choices=STOP_RULES,
        default=None,
        help="where the navigator stops once it chooses STOP or reaches its cap: here, or best_visited: at "
        "the visited node where its probability of STOP was largest, walking back to it (DUET's rule; "
        "default its run's)",
    )
    nav.add_argument(
        "--max-decisions", type=int_at_least(1), default=None, help="the navigator's decision cap (default its run's)"
    )
    nav.add_argument("--episodes", type=int_at_least(1), default=None, help="only the first N episodes")
    nav.add_argument(
        "--spread",
        action="store_true",
        help="--episodes N spread evenly over the split (whose episodes come scene by scene)",
    )
    nav.add_argument("--workers", type=int_at_least(1), default=1, help="processes (default 1)")
    nav.add_argument(
        "--ray",
        action="store_true",
        help="run the episodes as Ray tasks (the 'ray' extra): a local cluster of --workers CPUs, or the "
        "cluster RAY_ADDRESS names",
    )
    nav.add_argument("--out", required=True, help="run folder")
    nav.add_argument(
        "--overwrite",
        action="store_true",
        help="remove the results already in --out and start again (instead of resuming, or refusing another run's)",
    )
    nav.add_argument(
        "--resolution", type=resolution_value, default=128, help="panorama image side in pixels (default 128)"
    )
    nav.add_argument("--seed", type=seed_value, default=0, help="seeds the agent")
    nav.add_argument(
        "--success-inclusive", action="store_true", help="success at <= 3 m (ETPNav) instead of VLN-CE's < 3 m"
    )
    nav.add_argument("--backend", choices=("embedded", "habitat"), default="embedded", help="simulator backend")
    nav.add_argument(
        "--scenes", default=None, help="where scene_id resolves (default: --data; for R2R-CE the folder holding mp3d/)"
    )
    add_output_arguments(nav)
    nav.set_defaults(func=cmd_nav)
    predictor_cmd.register_eval(commands)


def format_table(metrics: dict[str, float]) -> list[str]:
    from trajwp.sim.measures import METRIC_KEYS  # (here: the measures import numpy, --help need not)

    order = (*METRIC_KEYS, "episodes")
    widths = {k: max(11, len(k)) for k in order}
    header = "  ".join(f"{k:>{widths[k]}}" for k in order)
    values = "  ".join(
        f"{int(metrics[k]):>{widths[k]}d}" if k == "episodes" else f"{metrics[k]:>{widths[k]}.3f}" for k in order
    )
    return [header, values]


def cmd_nav(args: argparse.Namespace) -> int:
    from trajwp.eval.harness import EvalConfig, evaluate

    config = EvalConfig(
        agent=args.agent,
        resolution=args.resolution,
        success_inclusive=args.success_inclusive,
        backend=args.backend,
        seed=args.seed,
        checkpoint=args.ckpt,
        guidance_steps=args.guidance_steps,
        guidance_end=args.guidance_end,
        teacher=args.teacher,
        max_decisions=args.max_decisions,
        oracle_stop=args.oracle_stop,
        guidance_step=args.guidance_step,
        guidance_substeps=args.guidance_substeps,
        teacher_errors=args.teacher_errors,
        stop_threshold=args.stop_threshold,
        teacher_path_weight=args.teacher_path_weight,
        stop_rule=args.stop_rule,
    )
    bar = progress(desc=f"{args.agent} on {args.split}", unit="episode")

    def report(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    metrics = evaluate(
        args.data,
        args.split,
        args.out,
        config,
        episodes=args.episodes,
        workers=max(1, args.workers),
        scenes_dir=args.scenes,
        progress=report,
        overwrite=args.overwrite,
        use_ray=args.ray,
        spread=args.spread,
    )
    bar.close()
    emit(metrics, args.json, format_table(metrics))
    return 0
