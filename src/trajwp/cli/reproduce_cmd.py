"""``trajwp reproduce``: dataset -> collection -> predictors -> navigators -> benchmarks -> report;
``trajwp report``: the HTML report of a reproduction or a demo folder."""

from __future__ import annotations

import argparse

from trajwp.cli.common import add_output_arguments, emit, int_at_least, named_runs, progress, seed_value


def register(subparsers: argparse._SubParsersAction) -> None:
    from trajwp.pipeline import PRESET_NAMES, STAGE_NAMES

    reproduce = subparsers.add_parser(
        "reproduce",
        help="one command from nothing to the paper's tables and the report (resumable stage by stage)",
        description=(
            "Stages: " + ", ".join(STAGE_NAMES) + ". A finished stage whose outputs still have the checksums in "
            "OUT/reproduce.json is skipped; an unfinished one resumes (episodes, shards and epochs are its units). "
            "Presets: tiny (CI, about 2 minutes), small (the shipped checkpoints' recipe, about 3 hours on 2 "
            "cores), paper (full size, about 2 days on 2 cores, estimated); their settings are in "
            "trajwp.pipeline.presets."
        ),
    )
    reproduce.add_argument("--preset", choices=PRESET_NAMES, default="small", help="the recipe (default small)")
    reproduce.add_argument("--out", required=True, help="reproduction folder")
    reproduce.add_argument("--seed", type=seed_value, default=0, help="every seed of the recipe (default 0)")
    reproduce.add_argument("--from", dest="start", choices=STAGE_NAMES, default=None, help="rerun from this stage")
    reproduce.add_argument("--workers", type=int_at_least(1), default=None, help="processes (default: the preset's)")
    reproduce.add_argument(
        "--device",
        choices=("cpu", "cuda"),
        default=None,
        help="where the navigators train (default: the preset's, cpu)",
    )
    add_output_arguments(reproduce)
    reproduce.set_defaults(func=cmd_reproduce)
    report = subparsers.add_parser(
        "report",
        help="one static HTML file: Tables 1-4 beside the paper's, Figures 3 and 5, episodes with a step slider",
    )
    report.add_argument("--run", required=True, help="a reproduction folder (reproduce.json) or a demo folder")
    report.add_argument("--out", default=None, help="the .html file (default RUN/report.html)")
    report.add_argument("--episodes", type=int_at_least(1), default=12, help="episodes shown (default 12)")
    add_output_arguments(report)
    report.set_defaults(func=cmd_report)
    ship = subparsers.add_parser(
        "ship",
        help="write a finished reproduction's models, tables and provenance as the checkpoints of --ckpt shipped",
        description=(
            "--run DIR ships a whole reproduction. --navigator AGENT=RUN (twp, twp-no-ten, cwp; each a 'trajwp train "
            "ten' run or its stages/NAME, trained on the set's own TWP, CWP and view encoder) with --nav-tables (the "
            "'trajwp benchmark nav' folder of exactly those navigators) replaces only the navigators and Tables 3-4."
        ),
    )
    source = ship.add_mutually_exclusive_group(required=True)
    source.add_argument("--run", help="a finished reproduction folder")
    source.add_argument(
        "--navigator",
        action="append",
        metavar="AGENT=RUN",
        help="a trained navigator to ship as AGENT's (repeat for each; with --nav-tables)",
    )
    ship.add_argument("--nav-tables", default=None, help="the 'trajwp benchmark nav' folder of the --navigator runs")
    ship.add_argument("--to", default=None, help="the folder to write (default: the package's own, src/trajwp/shipped)")
    ship.add_argument("--half", action="store_true", help="float16 weights (half the size; check the metrics)")
    add_output_arguments(ship)
    ship.set_defaults(func=cmd_ship)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from trajwp.pipeline.presets import PRESETS
    from trajwp.pipeline.reproduce import STAGES, reproduce

    preset = PRESETS[args.preset].with_seed(args.seed)
    if args.workers is not None:
        preset = replace(preset, workers=args.workers, ten_train=replace(preset.ten_train, workers=args.workers))
    if args.device is not None:
        preset = replace(preset, ten_train=replace(preset.ten_train, device=args.device))
    overall = progress(total=len(STAGES), desc=f"reproduce {preset.name}", unit="stage", position=0, leave=True)
    stage_bar = progress(total=None, position=1)

    def on_stage(index: int, stage, skipped: bool) -> None:
        overall.set_postfix_str(f"{stage.name}{' (done)' if skipped else ''}")
        overall.update(index - overall.n)

    def stage_progress(stage):
        stage_bar.reset(total=None)
        stage_bar.set_description(stage.name)

        def advance(done: int, total: int | None) -> None:
            if total is not None and stage_bar.total != total:
                stage_bar.reset(total=total)
            stage_bar.update(done - stage_bar.n)

        return advance

    record = reproduce(args.out, preset, args.start, stage_progress, on_stage)
    stage_bar.close()
    overall.update(len(STAGES) - overall.n)
    overall.close()
    lines = [f"wrote {args.out}/report.html and {args.out}/reproduce.json"]
    lines += [f"{name:>20}: {entry['seconds']:8.1f} s" for name, entry in record["stages"].items()]
    emit(record, args.json, lines)
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from trajwp.atomic import ensure_output_file
    from trajwp.report.html_report import write_report

    if args.out:
        ensure_output_file(args.out, suffixes=(".html",))
    out = write_report(args.run, args.out, args.episodes)
    emit({"report": str(out)}, args.json, [f"wrote {out}"])
    return 0


def cmd_ship(args: argparse.Namespace) -> int:
    from trajwp.errors import TrajwpError
    from trajwp.models.shipped import SHIPPED_DIR
    from trajwp.pipeline.ship import ship_navigators, ship_reproduction

    target = args.to or SHIPPED_DIR
    if args.navigator:
        if not args.nav_tables or args.half:
            raise TrajwpError(
                "ship --navigator: needs --nav-tables (the benchmark of those navigators), and not --half"
            )
        navigators = named_runs(args.navigator, "--navigator")
        provenance = ship_navigators(navigators, args.nav_tables, target)
        emit(provenance, args.json, [f"wrote {target}: the navigators of {', '.join(navigators)} and Tables 3-4"])
        return 0
    if args.nav_tables:
        raise TrajwpError("ship --nav-tables: goes with --navigator (a --run ships its own tables)")
    provenance = ship_reproduction(args.run, target, args.half)
    emit(provenance, args.json, [f"wrote {target}: preset {provenance['preset']}, seed {provenance['seed']}"])
    return 0
