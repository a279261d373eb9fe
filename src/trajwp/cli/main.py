"""``trajwp``: the command line.

Every command runs inside one funnel (:func:`main`): a user's mistake (a :class:`TrajwpError`, a file
the user cannot read or write, too little memory for the requested size) prints one line and exits 2;
anything else is a bug in trajwp and prints one "internal error, please report" line and exits 1. The
traceback, and the internal detail behind a user error, are logged under ``-vv``.
"""

from __future__ import annotations

import argparse
import logging
import sys
import traceback
import typing

from trajwp import __version__
from trajwp.errors import TrajwpError

logger = logging.getLogger(__name__)


class CommandParser(argparse.ArgumentParser):
    """argparse with the funnel's one-line errors: "trajwp: error: <command>: <what>" and exit 2."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"trajwp: error: {self.prog}: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    from trajwp.cli import (
        collect_cmd,
        dataset_cmd,
        demo_cmd,
        eval_cmd,
        predictor_cmd,
        reproduce_cmd,
        scene_cmd,
        train_cmd,
        viz_cmd,
    )

    parser = CommandParser(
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
    reproduce_cmd.register(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING if args.verbose == 0 else logging.INFO if args.verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except TrajwpError as exc:
        return _fail(f"trajwp: error: {exc}", 2, args.verbose)
    except OSError as exc:  # the file system refused: a path the user gave cannot be read or written
        return _fail(f"trajwp: error: {describe_os_error(exc)}", 2, args.verbose)
    except MemoryError:
        return _fail(f"trajwp: error: {OUT_OF_MEMORY}", 2, args.verbose)
    except KeyboardInterrupt:
        print("trajwp: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if is_allocation_failure(exc):  # torch's allocators raise RuntimeError, not MemoryError
            return _fail(f"trajwp: error: {OUT_OF_MEMORY} ({_first_line(str(exc))})", 2, args.verbose)
        message = (
            f"trajwp: internal error ({type(exc).__name__}: {exc}); please report it on trajwp's issue tracker "
            "with the command line" + ("" if args.verbose >= 2 else " and the traceback that -vv prints")
        )
        return _fail(message, 1, args.verbose)


OUT_OF_MEMORY = "out of memory (try a smaller --resolution, batch or --workers)"
_ALLOCATION_FAILURES = ("can't allocate memory", "out of memory", "not enough memory")


def is_allocation_failure(exc: BaseException) -> bool:
    """Whether ``exc`` is an allocator's refusal (torch's CPU and CUDA allocators raise RuntimeError)."""
    return isinstance(exc, RuntimeError) and any(text in str(exc).lower() for text in _ALLOCATION_FAILURES)


def _first_line(text: str) -> str:
    """The allocator's own words, without its ``[enforce fail at ...]`` prefix."""
    line = text.strip().splitlines()[0] if text.strip() else ""
    return line.split("] ", 1)[-1] if line.startswith("[enforce fail") else line


def describe_os_error(exc: OSError) -> str:
    """An ``OSError`` in the user's words: the path(s) and what the system said."""
    reason = exc.strerror or str(exc)
    if exc.filename is None:
        return reason
    paths = f"{exc.filename}" + (f" -> {exc.filename2}" if exc.filename2 else "")
    return f"{paths}: {reason}"


def _fail(message: str, code: int, verbose: int) -> int:
    """Print the one-line ``message``; the traceback (and a user error's internal cause) under -vv."""
    if verbose >= 2:
        traceback.print_exc(file=sys.stderr)
    print(" ".join(part.strip() for part in message.splitlines() if part.strip()), file=sys.stderr)  # one line
    return code


if __name__ == "__main__":
    sys.exit(main())
