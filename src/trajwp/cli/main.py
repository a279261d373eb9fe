"""``trajwp``: the command line. A user's mistake prints one line and exits 2, without a traceback."""

from __future__ import annotations

import argparse
import logging
import sys

from trajwp import __version__
from trajwp.errors import TrajwpError


def build_parser() -> argparse.ArgumentParser:
    from trajwp.cli import collect_cmd, dataset_cmd, demo_cmd, eval_cmd, predictor_cmd, scene_cmd, train_cmd, viz_cmd

    parser = argparse.ArgumentParser(
        prog="trajwp",
        description="Trajectory Waypoint for VLN-CE: the embedded simulator, the R2R-CE-format benchmark, TWP data, evaluation.",
    )
    parser.add_argument("--version", action="version", version=f"trajwp {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="log more (-v info, -vv debug)")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    demo_cmd.register(commands)
    scene_cmd.register(commands)
    dataset_cmd.register(commands)
    collect_cmd.register(commands)
    train_cmd.register(commands)
    eval_cmd.register(commands)
    predictor_cmd.register(commands)
    viz_cmd.register(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING if args.verbose == 0 else logging.INFO if args.verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except TrajwpError as exc:
        print(f"trajwp: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("trajwp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
