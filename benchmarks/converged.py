"""Whether training runs have converged: each run's validation loss (``log.csv``) flat for ``--patience``
epochs, improving by no more than ``--tolerance`` of its best (relative). Prints every run's curve and
exits 0 when all have converged, 1 when any has not (``benchmarks/converge.sh`` loops on it).

    python benchmarks/converged.py RUN [RUN ...] [--column val_loss] [--patience 2] [--tolerance 0.005]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from trajwp.errors import TrajwpError
from trajwp.train.convergence import epochs_without_improvement, log_column


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="training run folders (each with log.csv)")
    parser.add_argument("--column", default="val_loss", help="the log column to watch (default val_loss)")
    parser.add_argument("--patience", type=int, default=2, help="flat epochs that count as converged (default 2)")
    parser.add_argument("--tolerance", type=float, default=0.005, help="relative improvement that counts (0.005)")
    args = parser.parse_args(argv)
    converged = True
    for run in args.runs:
        try:
            losses = log_column(run, args.column)
            flat = epochs_without_improvement(losses, args.tolerance)
        except TrajwpError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        done = flat >= args.patience
        converged &= done
        curve = " ".join(f"{v:.4f}" for v in losses)
        print(f"{run}: {len(losses)} epochs, {flat} flat, {'converged' if done else 'not converged'}: {curve}")
    return 0 if converged else 1


if __name__ == "__main__":
    sys.exit(main())
