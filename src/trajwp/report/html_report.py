"""``trajwp report``: one static HTML file of a reproduction (or of ``make demo``).

The page needs no network: the pictures are embedded as data URIs, the one script is inline. It holds
the tables the benchmarks wrote (Tables 1-4, each with the paper's rows), Figures 3 and 5, and a
browsable list of episodes: per episode the instruction, the top-down map (navigable space and
furniture) with the reference path, the executed path and, at every decision, the candidates (end
points reachable by executing their path yellow, unreachable blue), the ghosts and the chosen
trajectory, with a step slider. The map is an SVG in world metres over the navigable space's picture.

The page marks itself ``<body data-ready="1">`` once its script has set up every slider, counts script
errors in ``data-errors``, and opens ``#episode-ID`` (at decision ``step``, as ``#episode-ID:step``)
from the address, which is how the browser test drives it.
"""

from __future__ import annotations

import base64
import html
import io
import json
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import TrajwpError
from trajwp.report.reproduction_record import RECORD_FILE, read_record

logger = logging.getLogger(__name__)

REPORT_TABLES = (
    ("predictor/table1.md", "Table 1: waypoint predictors (val_unseen)"),
    ("predictor/table2.md", "Table 2: encoders and guidance"),
    ("predictor/sampling.md", "Sampling: DDPM against DDIM"),
    ("predictor/guidance_steps.md", "Guided denoising steps (predictor level)"),
    ("nav/table3.md", "Table 3: navigation, val_seen and val_unseen"),
    ("nav/table4.md", "Table 4: ablation (val_unseen)"),
)
REPORT_FIGURES = (
    ("predictor/figure3.png", "Figure 3: candidates, node-centric (left) against trajectory waypoints (right)"),
    ("nav/figure5.png", "Figure 5: TSDF-guided steps against SR and CR"),
)


@dataclass(frozen=True)
class EpisodeRun:
    """An evaluation whose episodes the report shows.

    Attributes:
        label: the agent's name on the page.
        folder: the ``trajwp eval nav`` run folder (``episodes.jsonl``).
    """

    label: str
    folder: Path


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode()


def _png(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


def _inline(text: str) -> str:
    escaped = html.escape(text)
    escaped = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", escaped)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", escaped)


def markdown_table_html(markdown: str) -> str:
    """The Markdown the benchmarks write (pipe tables and paragraphs) as HTML."""
    out: list[str] = []
    rows: list[list[str]] = []

    def flush() -> None:
        if not rows:
            return
        head, *body = rows
        out.append("<table><thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head) + "</tr></thead><tbody>")
        out.extend("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>" for row in body)
        out.append("</tbody></table>")
        rows.clear()

    for line in markdown.splitlines():
        stripped = line.strip()
        if stripped.startswith("|"):
            cells = [c.strip() for c in stripped.strip("|").split("|")]
            if not all(re.fullmatch(r":?-{3,}:?", c) for c in cells):
                rows.append(cells)
            continue
        flush()
        if stripped.startswith("#"):
            out.append(f"<h4>{_inline(stripped.lstrip('#').strip())}</h4>")
        elif stripped:
            out.append(f"<p>{_inline(stripped)}</p>")
    flush()
    return "\n".join(out)


def _points(xz: Any) -> str:
    return " ".join(f"{x:.3f},{z:.3f}" for x, z in np.asarray(xz, dtype=np.float64).reshape(-1, 2))


def _path_xz(path: Any) -> np.ndarray:
    return np.asarray(path, dtype=np.float64).reshape(-1, 3)[:, [0, 2]]


def _decision_indices(path_xz: np.ndarray, decisions: list[dict]) -> list[int]:
    """For each decision, the index of the path point it was taken at (the path in order)."""
    indices, start = [], 0
    for decision in decisions:
        distances = np.linalg.norm(path_xz[start:] - np.asarray(decision["position"], dtype=np.float64), axis=1)
        start += int(np.argmin(distances))
        indices.append(start)
    return indices


def episode_svg(scene, pathfinder, episode, rows: dict[str, dict[str, Any]]) -> str:
    """The SVG map of one episode, one ``data-step`` group per decision of its first run's agent.

    Args:
        rows: run label -> the episode's ``episodes.jsonl`` row; the first run's decisions drive the slider.
    """
    from trajwp.viz.candidates import path_is_reachable
    from trajwp.viz.topdown import SKIPPED_CATEGORIES, navigability_image, object_outline

    x0, x1, z0, z1 = pathfinder.extent
    width, height = x1 - x0, z1 - z0
    background = _data_uri(_png((navigability_image(pathfinder) * 255).round().astype(np.uint8)))
    parts = [
        f'<svg class="map" viewBox="{x0:.3f} {z0:.3f} {width:.3f} {height:.3f}" '
        f'preserveAspectRatio="xMidYMid meet" xmlns="http://www.w3.org/2000/svg">',
        f'<image href="{background}" x="{x0:.3f}" y="{z0:.3f}" width="{width:.3f}" height="{height:.3f}" '
        'preserveAspectRatio="none" style="image-rendering:pixelated"/>',
    ]
    for obj in scene.objects.values():
        if obj.category in SKIPPED_CATEGORIES:
            continue
        colour = "#" + "".join(f"{int(c):02x}" for c in obj.rgb[:3])
        parts.append(
            f'<polygon class="object" points="{_points(object_outline(scene, obj.id))}" fill="{colour}">'
            f"<title>{html.escape(obj.category)}</title></polygon>"
        )
    parts.append(f'<polyline class="reference" points="{_points(_path_xz(episode.reference_path))}"/>')
    goal = np.asarray(episode.goal_position, dtype=np.float64)
    radius = episode.goals[0].radius if episode.goals else 3.0
    parts.append(f'<circle class="goal-radius" cx="{goal[0]:.3f}" cy="{goal[2]:.3f}" r="{radius:.3f}"/>')
    labels = list(rows)
    for label in labels[1:]:  # the other agents' whole paths
        parts.append(f'<polyline class="other" points="{_points(_path_xz(rows[label]["path"]))}"/>')
    main = rows[labels[0]]
    path = _path_xz(main["path"])
    decisions = main.get("decisions") or []
    indices = _decision_indices(path, decisions)
    steps = len(decisions)
    for k in range(steps + 1):  # the executed path up to decision k (k = steps: the whole path)
        end = indices[k] + 1 if k < steps else len(path)
        parts.append(f'<polyline class="executed" data-step="{k}" points="{_points(path[: max(end, 1)])}"/>')
    for k, decision in enumerate(decisions):
        origin = np.asarray(decision["position"], dtype=np.float64)
        group = [f'<g class="decision" data-step="{k}">']
        for candidate in decision["candidates"]:
            points = np.asarray(candidate, dtype=np.float64).reshape(-1, 2)
            if not len(points):
                continue
            executed = np.vstack([origin[None], points])
            kind = "reachable" if path_is_reachable(pathfinder, executed) else "unreachable"
            group.append(f'<polyline class="candidate" points="{_points(executed)}"/>')
            group.append(f'<circle class="{kind}" cx="{points[-1, 0]:.3f}" cy="{points[-1, 1]:.3f}" r="0.12"/>')
        for ghost in decision["ghosts"]:
            group.append(f'<circle class="ghost" cx="{ghost[0]:.3f}" cy="{ghost[1]:.3f}" r="0.18"/>')
        if decision.get("trajectory"):
            chosen = np.vstack([origin[None], np.asarray(decision["trajectory"], dtype=np.float64).reshape(-1, 2)])
            group.append(f'<polyline class="chosen" points="{_points(chosen)}"/>')
        group.append(
            f'<rect class="here" x="{origin[0] - 0.12:.3f}" y="{origin[1] - 0.12:.3f}" width="0.24" height="0.24"/>'
        )
        parts.append("".join(group) + "</g>")
    start = np.asarray(episode.start_position, dtype=np.float64)
    parts.append(
        f'<circle class="start" cx="{start[0]:.3f}" cy="{start[2]:.3f}" r="0.25"><title>start</title></circle>'
    )
    parts.append(f'<polygon class="goal" points="{_points(_star(goal[[0, 2]]))}"><title>goal</title></polygon>')
    parts.append("</svg>")
    return "".join(parts)


def _star(centre: np.ndarray, outer: float = 0.45, inner: float = 0.18) -> np.ndarray:
    """(10, 2) corners of a five-pointed star around ``centre`` (metres)."""
    angles = np.pi / 2 + np.arange(10) * np.pi / 5
    radii = np.where(np.arange(10) % 2 == 0, outer, inner)
    return centre + np.stack([radii * np.cos(angles), -radii * np.sin(angles)], axis=1)


def _metrics_line(row: dict[str, Any]) -> str:
    return (
        f"SR {row['sr']:.0f} · SPL {row['spl']:.2f} · NE {row['ne']:.2f} m · nDTW {row['ndtw']:.2f} · "
        f"{row['steps']} steps, {row['collisions']} collisions"
    )


def _episodes_html(data: Path, split: str, runs: list[EpisodeRun], limit: int) -> tuple[str, int]:
    from trajwp.eval.harness import read_results
    from trajwp.sim.config import AgentConfig
    from trajwp.sim.episodes import read_split, resolve_scene
    from trajwp.sim.navigable_space import build_pathfinder
    from trajwp.sim.scene_io import load_episode_scene

    results = {}
    for run in runs:
        file = run.folder / "episodes.jsonl"
        if not file.is_file():
            raise TrajwpError(f"{run.folder}: not a run folder of 'trajwp eval nav' (no episodes.jsonl)")
        results[run.label] = read_results(file, repair=False)  # a report changes nothing in the runs it shows
    episodes = {e.episode_id: e for e in read_split(data / split / f"{split}.json.gz").episodes}
    first = runs[0].label
    chosen = sorted(i for i in results[first] if i in episodes)[:limit]
    loaded: dict[str, tuple[Any, Any]] = {}
    index_items, sections = [], []
    for episode_id in chosen:
        episode = episodes[episode_id]
        if episode.scene_id not in loaded:
            scene = load_episode_scene(resolve_scene(episode.scene_id, data, episode_id))
            loaded.clear()  # one scene in memory at a time
            loaded[episode.scene_id] = (scene, build_pathfinder(scene, AgentConfig()))
        scene, pathfinder = loaded[episode.scene_id]
        rows = {label: results[label][episode_id] for label in results if episode_id in results[label]}
        svg = episode_svg(scene, pathfinder, episode, rows)
        main = rows[first]
        steps = len(main.get("decisions") or [])
        anchor = f"episode-{episode_id}"
        outcome = "success" if main["sr"] >= 0.5 else "failure"
        index_items.append(
            f'<li><a href="#{anchor}" class="{outcome}">{episode_id}</a> '
            f"<span>{html.escape(episode.instruction_text[:70])}…</span></li>"
        )
        metrics = "".join(f"<li><b>{html.escape(label)}</b>: {_metrics_line(row)}</li>" for label, row in rows.items())
        sections.append(
            f'<details class="episode" id="{anchor}" data-steps="{steps}"{" open" if not sections else ""}>'
            f"<summary>episode {episode_id} ({html.escape(Path(episode.scene_id).parent.name or episode.scene_id)}) · "
            f"{html.escape(first)} {outcome}</summary>"
            f'<p class="instruction">{html.escape(episode.instruction_text)}</p><ul class="metrics">{metrics}</ul>'
            f'<div class="controls"><input type="range" min="0" max="{steps}" value="{steps}" '
            f'aria-label="decision"/> <span class="step-label"></span></div>{svg}</details>'
        )
    listing = f'<ol class="episode-index">{"".join(index_items)}</ol>' + "".join(sections)
    return listing, len(chosen)


_STYLE = """
body{font-family:system-ui,sans-serif;margin:0 auto;max-width:1200px;padding:1em 2em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1em;font-size:13px}
th,td{border:1px solid #bbb;padding:3px 7px;text-align:left}th{background:#eee}
img.figure{max-width:100%;border:1px solid #ddd}
.episode-index{columns:3;font-size:12px}.episode-index a.success{color:#0a0}.episode-index a.failure{color:#c00}
details.episode{border:1px solid #ccc;margin:.6em 0;padding:.4em .8em}summary{cursor:pointer;font-weight:600}
svg.map{width:100%;max-height:640px;background:#fff}
svg .object{stroke:#000;stroke-width:.02;opacity:.8}
svg polyline{fill:none;vector-effect:non-scaling-stroke;stroke-linejoin:round}
svg .reference{stroke:#1f77b4;stroke-width:3}svg .executed{stroke:#d62728;stroke-width:3}
svg .other{stroke:#2ca02c;stroke-width:2;stroke-dasharray:6 3}
svg .candidate{stroke:#555;stroke-width:1}svg .chosen{stroke:#ff7f0e;stroke-width:4}
svg .reachable{fill:gold;stroke:#000;stroke-width:.02}svg .unreachable{fill:#1f77b4;stroke:#000;stroke-width:.02}
svg .ghost{fill:none;stroke:magenta;stroke-width:.04}svg .here{fill:#000}
svg .start{fill:#fff;stroke:#2ca02c;stroke-width:.12}svg .goal{fill:#d62728;stroke:#000;stroke-width:.05}
svg .goal-radius{fill:none;stroke:#d62728;stroke-width:.04;stroke-dasharray:.2 .1}
.legend span{margin-right:1em}.instruction{font-style:italic}
"""

_SCRIPT = """
(function () {
  var errors = 0;
  window.addEventListener('error', function () { errors += 1; document.body.dataset.errors = String(errors); });
  function show(episode, k) {
    var steps = Number(episode.dataset.steps);
    episode.querySelectorAll('[data-step]').forEach(function (el) {
      var s = Number(el.dataset.step);
      el.style.display = (s === k) ? '' : 'none';
    });
    episode.querySelector('input[type=range]').value = String(k);
    episode.querySelector('.step-label').textContent =
      k < steps ? 'decision ' + (k + 1) + ' of ' + steps : 'whole episode (' + steps + ' decisions)';
  }
  document.querySelectorAll('details.episode').forEach(function (episode) {
    var slider = episode.querySelector('input[type=range]');
    slider.addEventListener('input', function () { show(episode, Number(slider.value)); });
    show(episode, Number(slider.value));
  });
  function openFromAddress() {
    var match = /^#(episode-\\d+)(?::(\\d+))?$/.exec(window.location.hash);
    if (!match) { return; }
    var episode = document.getElementById(match[1]);
    if (!episode) { return; }
    episode.open = true;
    if (match[2] !== undefined) {
      show(episode, Math.min(Number(match[2]), Number(episode.dataset.steps)));
    }
    episode.scrollIntoView();
  }
  window.addEventListener('hashchange', openFromAddress);
  openFromAddress();
  document.body.dataset.ready = '1';
})();
"""

_LEGEND = (
    '<p class="legend"><span style="color:#2ca02c">◯ start</span><span style="color:#d62728">★ goal</span>'
    '<span style="color:#1f77b4">━ reference path</span>'
    '<span style="color:#d62728">━ executed path</span><span style="color:#2ca02c">┅ other agent</span>'
    '<span style="color:#ff7f0e">━ chosen trajectory</span><span>● candidate reachable (yellow) / '
    'unreachable (blue)</span><span style="color:magenta">○ ghost</span></p>'
)


def build_report(
    title: str,
    intro: str,
    tables: Path | None,
    data: Path,
    split: str,
    runs: list[EpisodeRun],
    episodes: int = 12,
    summary: str = "",
) -> str:
    """The page's HTML.

    Args:
        tables: the folder holding ``predictor/`` and ``nav/`` as the benchmarks wrote them (None: none).
        data, split: the dataset the runs evaluated.
        runs: the evaluations whose episodes are shown; the first one's decisions drive the sliders.
        summary: HTML placed before the tables (e.g. the demo's metrics side by side).
    """
    body = [f"<h1>{html.escape(title)}</h1>", f"<p>{intro}</p>", summary]
    if tables is not None:
        body.append("<h2>Tables</h2>")
        for name, caption in REPORT_TABLES:
            if (tables / name).is_file():
                body.append(f'<section class="table" data-table="{name}"><h3>{html.escape(caption)}</h3>')
                body.append(markdown_table_html((tables / name).read_text()) + "</section>")
        body.append("<h2>Figures</h2>")
        for name, caption in REPORT_FIGURES:
            if (tables / name).is_file():
                uri = _data_uri((tables / name).read_bytes())
                body.append(f'<figure><img class="figure" alt="{html.escape(caption)}" src="{uri}"/>')
                body.append(f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    listing, shown = _episodes_html(data, split, runs, episodes)
    body.append(f"<h2>Episodes ({shown} of {split})</h2>{_LEGEND}{listing}")
    return (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"/>'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>"
        f"<body>{''.join(body)}<script>{_SCRIPT}</script></body></html>"
    )


def write_report(root: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, episodes: int = 12) -> Path:
    """The report of a reproduction folder (``reproduce.json``) or a demo folder (``demo.json``).

    Raises:
        TrajwpError: ``root`` is neither, or misses what the report reads (named).
    """
    root = Path(root)
    out = Path(out) if out else root / "report.html"
    if (root / RECORD_FILE).is_file():
        record = read_record(root)
        assert record is not None
        runs = [
            EpisodeRun("TWP + TEN (twp)", root / "tables" / "nav" / "runs" / "twp_val_unseen"),
            EpisodeRun("CWP + TEN (cwp)", root / "tables" / "nav" / "runs" / "cwp_val_unseen"),
        ]
        title = f"trajwp reproduction: preset {record.get('preset')}, seed {record.get('seed')}"
        intro = (
            f"Commit {html.escape(str(record.get('commit')))}. Every number was measured on the embedded "
            "benchmark; the paper's rows are Matterport3D's (R2R-CE), so only comparisons within a table carry over."
        )
        page = build_report(title, intro, root / "tables", root / "data", "val_unseen", runs, episodes)
    elif (root / "demo.json").is_file():
        demo = json.loads((root / "demo.json").read_text())
        runs = [EpisodeRun(label, root / folder) for label, folder in demo["runs"].items()]
        tables = Path(demo["tables"]) if demo.get("tables") else None
        page = build_report(
            demo["title"],
            html.escape(demo["intro"]),
            tables,
            root / demo["data"],
            demo["split"],
            runs,
            episodes,
            demo.get("summary_html", ""),
        )
    else:
        raise TrajwpError(f"--run {root}: not a reproduction (no reproduce.json) nor a demo folder (no demo.json)")
    write_bytes_atomic(out, page.encode())
    logger.info("wrote %s (%.1f MB)", out, out.stat().st_size / 2**20)
    return out


__all__ = ["EpisodeRun", "build_report", "episode_svg", "markdown_table_html", "write_report"]
