"""Tables 3 and 4 and Figure 5 of the paper on the embedded benchmark.

- ``table3.md``: the full agent (and every other agent given) on val_seen and val_unseen: NE, OSR, SR,
  SPL, plus nDTW and CR, with the paper's R2R-CE rows (ETPNav, BEVBert, ours) for reference;
- ``table4.md``: the ablation on val_unseen: full, w/o TEN (``twp-no-ten``), w/o TSDF
  (``twp-no-guidance``), w/o TWP (``cwp``), with SR's 95 % bootstrap interval (its order is only
  read where the intervals allow), CR and, beside it, the collisions per move and per metre (CR
  divides by actions, turns included, so it does not compare a rotate-then-forward agent with one
  that moves along trajectories);
- ``figure5.png``: the full agent's SR and CR against the number of guided denoising steps (0, 1, 3, 5,
  10), counted from either end of the reverse process (on ``sweep_episodes`` episodes, which may be
  fewer than the tables');
- ``nav_benchmark.json``: every figure of every run, and each run's 95 % intervals.

Each evaluation is an ordinary ``trajwp eval nav`` run folder under ``OUT/runs/``, so a killed benchmark
resumes episode by episode. The paper's numbers are MP3D's: only the comparisons within a table carry
over to the embedded benchmark.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from trajwp.atomic import write_bytes_atomic
from trajwp.eval.harness import EvalConfig, evaluate

# REFERENCE.md / the paper: Table 3 (NE, OSR, SR, SPL; val_seen then val_unseen) and Table 4 (NE, OSR,
# SR, SPL, CR on val_unseen).
PAPER_TABLE3 = {
    "ETPNav": {"val_seen": (3.95, 72.0, 66.0, 59.0), "val_unseen": (4.71, 65.0, 57.0, 49.0)},
    "BEVBert": {"val_seen": (3.77, 73.0, 68.0, 60.0), "val_unseen": (4.57, 67.0, 59.0, 50.0)},
    "TWP + TEN": {"val_seen": (3.75, 74.6, 68.8, 60.2), "val_unseen": (4.57, 68.1, 60.3, 51.4)},
}
PAPER_TABLE4 = {
    "twp": ("full (TWP + TEN)", (4.54, 68.1, 60.3, 51.4, 0.004)),
    "twp-no-ten": ("w/o TEN", (4.68, 66.8, 59.3, 50.3, 0.004)),
    "twp-no-guidance": ("w/o TSDF", (4.67, 67.1, 59.2, 50.7, 0.05)),
    "cwp": ("w/o TWP", (4.75, 65.2, 58.7, 49.1, 0.12)),
}
FIGURE5_STEPS = (0, 1, 3, 5, 10)
PERCENT = ("osr", "sr", "spl", "ndtw")
RATES = ("cr", "collisions_per_move", "collisions_per_metre")  # printed with three decimals
HEADERS = {"collisions_per_move": "coll. / move", "collisions_per_metre": "coll. / m", "sr_95": "SR 95 %"}


def _cell(metrics: dict[str, float], key: str) -> str:
    value = metrics.get(key, float("nan"))
    return f"{100 * value:.1f}" if key in PERCENT else f"{value:.3f}" if key in RATES else f"{value:.2f}"


def _interval_cell(intervals: dict[str, list[float]] | None, key: str = "sr") -> str:
    """A percentage's 95 % interval as ``[lo, hi]`` (empty where the run has none)."""
    if not intervals or key not in intervals:
        return ""
    low, high = intervals[key]
    return f"[{100 * low:.1f}, {100 * high:.1f}]"


def table3_markdown(results: dict[str, dict[str, dict[str, float]]]) -> str:
    """Rows: our agents (metrics per split) then the paper's; columns NE / OSR / SR / SPL (+ nDTW, CR)."""
    keys = ("ne", "osr", "sr", "spl", "ndtw", "cr")
    header = ["method"] + [f"{split} {k.upper()}" for split in ("val_seen", "val_unseen") for k in keys]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, splits in results.items():
        cells = [name]
        for split in ("val_seen", "val_unseen"):
            cells += [_cell(splits[split], k) if split in splits else "" for k in keys]
        lines.append("| " + " | ".join(cells) + " |")
    for name, splits in PAPER_TABLE3.items():
        cells = [f"paper: {name} (R2R-CE)"]
        for split in ("val_seen", "val_unseen"):
            cells += [f"{v:g}" for v in splits[split]] + ["", ""]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table4_markdown(
    results: dict[str, dict[str, float]], intervals: dict[str, dict[str, list[float]]] | None = None
) -> str:
    """The ablation rows on val_unseen with SR's 95 % interval (``intervals``: agent -> the run's
    ``intervals_95``) and the paper's figures beside them."""
    keys = ("ne", "osr", "sr", "sr_95", "spl", "cr", "collisions_per_move", "collisions_per_metre")
    header = ["method", *[HEADERS.get(k, k.upper()) for k in keys], "paper NE / OSR / SR / SPL / CR"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for agent, metrics in results.items():
        title, paper = PAPER_TABLE4.get(agent, (agent, None))
        cells = [f"{title} (`{agent}`)"]
        cells += [_interval_cell((intervals or {}).get(agent)) if k == "sr_95" else _cell(metrics, k) for k in keys]
        cells.append(" / ".join(f"{v:g}" for v in paper) if paper else "")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figure5(sweep: dict[str, dict[int, dict[str, float]]], path: Path) -> Path:
    """SR (left axis) and CR (right axis) against the guided steps, one line per end of the process."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, sr_axis = plt.subplots(figsize=(6, 4))
    cr_axis = sr_axis.twinx()
    for end, style in (("first", "-"), ("last", "--")):
        if end not in sweep:
            continue
        steps = sorted(sweep[end])
        sr_axis.plot(
            steps, [100 * sweep[end][s]["sr"] for s in steps], "o" + style, color="tab:blue", label=f"SR ({end})"
        )
        cr_axis.plot(steps, [sweep[end][s]["cr"] for s in steps], "s" + style, color="tab:red", label=f"CR ({end})")
    sr_axis.set_xlabel("guided denoising steps (of 10)")
    sr_axis.set_ylabel("SR (%)", color="tab:blue")
    cr_axis.set_ylabel("CR (collisions per action)", color="tab:red")
    handles = sr_axis.get_legend_handles_labels()[0] + cr_axis.get_legend_handles_labels()[0]
    sr_axis.legend(handles, [h.get_label() for h in handles], loc="best", fontsize=8)
    sr_axis.set_title("Figure 5: TSDF-guided steps vs navigation (val_unseen)")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def nav_benchmark(
    data: str | Path,
    out: str | Path,
    agents: dict[str, str],
    episodes: int | None = None,
    workers: int = 1,
    resolution: int = 128,
    sweep: tuple[int, ...] = FIGURE5_STEPS,
    progress=None,
    sweep_episodes: int | None = None,
) -> dict[str, Any]:
    """Run every evaluation of the three artefacts and write them.

    Args:
        agents: agent name (``twp``, ``twp-no-ten``, ``twp-no-guidance``, ``cwp``) -> navigator run folder;
            ``twp`` is the full agent of Table 3 and Figure 5.
        episodes: N episodes of each split, spread evenly over it (None: all).
        sweep: Figure 5's guided-step counts (empty: no figure).
        sweep_episodes: N val_unseen episodes, spread, of Figure 5's runs (None: ``episodes``).
    """
    from trajwp.eval.harness import SUMMARY_FILE

    out = Path(out)
    jobs: list[tuple[str, str, str, int | None, str | None]] = []  # (run name, agent, split, steps, end)
    for agent in agents:
        splits = ("val_seen", "val_unseen") if agent == "twp" else ("val_unseen",)
        jobs += [(f"{agent}_{split}", agent, split, None, None) for split in splits]
    if "twp" in agents:
        for end in ("first", "last"):  # no guidance at all (0 steps) is the same run for both ends
            jobs += [
                (f"twp_val_unseen_guided_{end}_{n}", "twp", "val_unseen", n, end)
                for n in sweep
                if n > 0 or end == "first"
            ]
    runs: dict[str, dict[str, Any]] = {}
    for i, (name, agent, split, steps, end) in enumerate(jobs):
        config = EvalConfig(
            agent=agent, resolution=resolution, checkpoint=str(agents[agent]), guidance_steps=steps, guidance_end=end
        )
        count = episodes if end is None or sweep_episodes is None else sweep_episodes
        metrics = evaluate(data, split, out / "runs" / name, config, episodes=count, workers=workers, spread=True)
        intervals = json.loads((out / "runs" / name / SUMMARY_FILE).read_text()).get("intervals_95")
        runs[name] = {
            "agent": agent,
            "split": split,
            "guidance_steps": steps,
            "guidance_end": end,
            "episodes": count,
            "metrics": metrics,
            "intervals_95": intervals,
        }
        if progress:
            progress(i + 1, len(jobs))
    table3 = {
        agent: {r["split"]: r["metrics"] for r in runs.values() if r["agent"] == agent and r["guidance_steps"] is None}
        for agent in agents
    }
    table4 = {agent: runs[f"{agent}_val_unseen"]["metrics"] for agent in PAPER_TABLE4 if agent in agents}
    figure = {
        end: {
            r["guidance_steps"]: r["metrics"]
            for r in runs.values()
            if r["guidance_end"] == end or (r["guidance_steps"] == 0 and r["guidance_end"] is not None)
        }
        for end in ("first", "last")
    }
    out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out / "table3.md", table3_markdown(table3).encode())
    table4_intervals = {agent: runs[f"{agent}_val_unseen"]["intervals_95"] for agent in table4}
    write_bytes_atomic(out / "table4.md", table4_markdown(table4, table4_intervals).encode())
    if "twp" in agents and sweep:
        figure5(figure, out / "figure5.png")
    result = {
        "data": str(data),
        "episodes": episodes,
        "sweep_episodes": sweep_episodes if sweep_episodes is not None else episodes,
        "episodes_spread": True,
        "agents": {k: str(v) for k, v in agents.items()},
        "runs": runs,
        "paper": {"table3": PAPER_TABLE3, "table4": {k: v[1] for k, v in PAPER_TABLE4.items()}},
    }
    write_bytes_atomic(out / "nav_benchmark.json", json.dumps(result, indent=1).encode())
    return result
