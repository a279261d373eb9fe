"""Tables 1 and 2 of the paper on a split of TWP shards: the node-centric baselines against the TWP,
and the TWP's encoders with and without TSDF guidance (both ends of the reverse process).

Writes ``table1.md``, ``table2.md``, ``guidance_steps.md``, ``sampling.md`` (DDPM against DDIM on the same
TWP, by reverse steps) and ``predictor_benchmark.json`` (every figure of every row), with
the paper's numbers beside ours for reference (theirs are R2R-CE val-unseen on MP3D; ours are the
embedded benchmark's, so only the comparisons within a table carry over).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from trajwp.atomic import write_bytes_atomic
from trajwp.data.low_obstacles import SUBSETS
from trajwp.errors import TrajwpError
from trajwp.eval.predictor_eval import evaluate_predictor
from trajwp.models.checkpoint import read_checkpoint_config

# REFERENCE.md: Table 1 (|Δ|, %Open, d_C, d_H) and Table 2 (%Open, d_C, d_H) of the paper.
PAPER_TABLE1 = {
    "ETPNav (CWP, depth)": (1.39, 84.05, 1.04, 2.01),
    "RecBERT (CWP, RGB-D)": (1.40, 79.86, 1.07, 2.00),
    "SmartWay (CWP, RGB-D)": (1.41, 87.26, 1.03, 1.96),
    "TWP": (1.47, 95.84, 0.54, 1.95),
}
PAPER_TABLE2 = {
    ("resnet50", False): (86.87, 1.05, 2.16),
    ("resnet50", True): (94.96, 0.64, 1.96),
    ("dinov3", False): (88.34, 0.87, 2.06),
    ("dinov3", True): (95.84, 0.54, 1.95),
}
COLUMNS = (
    ("mean_abs_delta", "mean abs Δ", 2),
    ("abs_mean_delta", "abs mean Δ", 2),
    ("open_waypoints", "%Open (waypoints)", 2),
    ("open_points", "%Open (all points)", 2),
    ("d_c", "d_C", 3),
    ("d_h", "d_H", 3),
    ("near_obstacle", "% points < ε (GT)", 2),
    ("turn_deg", "turn ° (GT)", 1),
    ("step_m", "step m (GT)", 3),
    ("reach", "reach", 2),
)
_GROUND_TRUTH = {
    "near_obstacle": "gt_near_obstacle",
    "turn_deg": "gt_turn_deg",
    "step_m": "gt_step_m",
}  # shown beside ours in brackets


def sampling_rows(diffusion_steps: int) -> list[tuple[str, int]]:
    """The sampling table's rows: the paper's DDPM with all its steps; DDIM (η = 0) with all, half and a
    third of them."""
    ddim = sorted({diffusion_steps, max(1, diffusion_steps // 2), max(1, diffusion_steps // 3)}, reverse=True)
    return [("ddpm", diffusion_steps), *(("ddim", n) for n in ddim)]


def _guidance(end: str, steps: int = 3) -> dict[str, Any]:
    return {"guidance": {"end": end, "steps": steps}}


def _markdown(rows: list[dict[str, Any]], first: str) -> str:
    header = [first, *[title for _, title, _ in COLUMNS], "paper"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        metrics = row["metrics"]
        cells = [row["name"]]
        for key, _, digits in COLUMNS:
            cell = f"{metrics[key]:.{digits}f}"
            if key in _GROUND_TRUTH:
                cell += f" ({metrics[_GROUND_TRUTH[key]]:.{digits}f})"
            cells.append(cell)
        paper = row.get("paper")
        cells.append(" / ".join(f"{v:g}" for v in paper) if paper else "")
        lines.append("| " + " | ".join(cells) + " |")
    seen = sorted({scene for row in rows for scene in row["metrics"].get("seen_scenes", [])})
    if seen:  # a held-out table that is not: said under it
        lines.append(f"\nScored on scenes the models trained on: {', '.join(seen)} (--exclude-scenes leaves them out).")
    return "\n".join(lines) + "\n"


def predictor_benchmark(
    shards: str | Path,
    out: str | Path,
    twp: str | Path,
    baselines: dict[str, tuple[str | Path, str | None]],
    encoders: dict[str, str | Path] | None = None,
    limit: int | None = None,
    progress=None,
    sweep: tuple[int, ...] = (1, 5, 10),
    reference_decoding: bool = False,
    subsets: bool = True,
    exclude_scenes: Sequence[str] = (),
) -> dict[str, Any]:
    """Build both tables.

    Args:
        shards: the evaluation shards (the embedded val_unseen split).
        out: where the tables go.
        twp: the TWP checkpoint of Table 1.
        baselines: row name -> (CWP checkpoint, the ``PAPER_TABLE1`` row it stands beside, or None).
        encoders: Table 2's rows: encoder name -> TWP checkpoint (default: {"cnn": twp}).
        limit: only the first ``limit`` graph-node samples.
        sweep: guided step counts of the guidance table (Figure 5's axis, at the predictor level;
            3 steps are in Tables 1 and 2).
        reference_decoding: add a Table 1 row per baseline scored with the reference evaluation's
            mirrored decoding, to show how much of the paper's CWP d_C the defect explains.
        subsets: Table 1's predictors (the CWPs and the guided TWP) on the low-obstacle nodes and on
            the rest as well (``table1_subsets.md``; the shards' scenes must be where they were
            collected).
        exclude_scenes: shard scenes left out of every table (scenes the models trained on).

    Raises:
        TrajwpError: a checkpoint of the wrong kind (a TWP given as a baseline, say), before any work.
    """
    out = Path(out)
    wanted = [("the TWP", twp, "twp")] + [(name, ckpt, "cwp") for name, (ckpt, _) in baselines.items()]
    wanted += [(f"encoder {name}", ckpt, "twp") for name, ckpt in (encoders or {}).items()]
    for role, ckpt, kind in wanted:
        found = read_checkpoint_config(ckpt)["model"]
        if found != kind:
            raise TrajwpError(f"{role}: {ckpt} is a {found!r} checkpoint, expected {kind!r}")
    # (table, row name, checkpoint, guided, config overrides, the paper's figures beside it, mirrored)
    jobs: list[tuple[str, str, Path, bool, dict[str, Any] | None, tuple[float, ...] | None, bool]] = []
    for name, (ckpt, paper_row) in baselines.items():
        paper = PAPER_TABLE1.get(paper_row) if paper_row else None
        jobs.append(("table1", name, Path(ckpt), False, None, paper, False))
        if reference_decoding:
            jobs.append(("table1", f"{name}, reference decoding (mirrored)", Path(ckpt), False, None, paper, True))
    jobs.append(("table1", "TWP without guidance", Path(twp), False, None, None, False))
    guided_twp = ("TWP (guidance on the last 3 steps)", Path(twp), True, _guidance("last"))
    jobs.append(("table1", *guided_twp, PAPER_TABLE1["TWP"], False))
    if subsets:  # the paper's Figure 4 case: the nodes where straight lines cross low geometry, and the rest
        for subset in SUBSETS:
            for name, (ckpt, _) in baselines.items():
                jobs.append((f"subset {subset}", name, Path(ckpt), False, None, None, False))
            jobs.append((f"subset {subset}", *guided_twp, None, False))
    jobs.append(("table1", "TWP (guidance on the first 3 steps)", Path(twp), True, _guidance("first"), None, False))
    for encoder, ckpt in (encoders or {"cnn": twp}).items():
        jobs.append(
            ("table2", f"{encoder}, no guidance", Path(ckpt), False, None, PAPER_TABLE2.get((encoder, False)), False)
        )
        guided_row = PAPER_TABLE2.get((encoder, True))
        jobs.append(("table2", f"{encoder}, guidance (last 3)", Path(ckpt), True, _guidance("last"), guided_row, False))
        jobs.append(("table2", f"{encoder}, guidance (first 3)", Path(ckpt), True, _guidance("first"), None, False))
    for end in ("last", "first"):
        for steps in sweep:
            jobs.append(
                ("guidance_steps", f"{end} {steps} of 10 steps", Path(twp), True, _guidance(end, steps), None, False)
            )
    in_metres = {"guidance": _guidance("last")["guidance"] | {"cost_in_cells": False}}
    jobs.append(("guidance_steps", "last 3 of 10 steps, J_safe in metres", Path(twp), True, in_metres, None, False))
    for sampler, steps in sampling_rows(int(read_checkpoint_config(twp)["config"]["diffusion_steps"])):
        overrides = {"sampler": sampler, "inference_steps": steps} | _guidance("last", min(3, steps))
        name = f"{sampler.upper()}, {steps} steps (last {min(3, steps)} guided)"
        jobs.append(("sampling", name, Path(twp), True, overrides, None, False))
    tables: dict[str, list[dict[str, Any]]] = {"table1": [], "table2": [], "guidance_steps": [], "sampling": []}
    tables |= {f"subset {subset}": [] for subset in SUBSETS} if subsets else {}
    for i, (table, name, ckpt, guided, overrides, paper, mirrored) in enumerate(jobs):
        subset = table.removeprefix("subset ") if table.startswith("subset ") else None
        metrics = evaluate_predictor(
            ckpt,
            shards,
            guidance=guided,
            overrides=overrides,
            limit=limit,
            reference_decoding=mirrored,
            subset=subset,
            exclude_scenes=exclude_scenes,
        )
        tables[table].append({"name": name, "checkpoint": str(ckpt), "metrics": metrics, "paper": paper})
        if progress:
            progress(i + 1, len(jobs))
    result = {"shards": str(shards), "limit": limit, "excluded_scenes": list(exclude_scenes), **tables}
    out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out / "table1.md", _markdown(tables["table1"], "predictor").encode())
    if subsets:
        split = [
            f"{subset} ({tables[f'subset {subset}'][0]['metrics']['nodes']} nodes)\n\n"
            + _markdown(tables[f"subset {subset}"], "predictor")
            for subset in SUBSETS
        ]
        write_bytes_atomic(out / "table1_subsets.md", "\n".join(split).encode())
    write_bytes_atomic(out / "table2.md", _markdown(tables["table2"], "encoder, guidance").encode())
    write_bytes_atomic(out / "guidance_steps.md", _markdown(tables["guidance_steps"], "guided steps").encode())
    write_bytes_atomic(out / "sampling.md", _markdown(tables["sampling"], "sampler").encode())
    write_bytes_atomic(out / "predictor_benchmark.json", json.dumps(result, indent=1).encode())
    return result
