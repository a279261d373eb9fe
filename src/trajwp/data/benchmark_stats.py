"""Statistics of a benchmark split beside Matterport3D's and R2R-CE's (``trajwp dataset stats``).

Graph figures follow the conventions of ``anchors/mp3d_graph_stats.json`` (computed from the public
connectivity files of the Matterport3D simulator): degree over every node, edge lengths horizontal
(x, z here; x, y in MP3D's z-up frame), nearest-neighbour spacing horizontal among nodes within 1 m in
height. Episode figures follow ``anchors/r2rce_stats.json`` (the public R2R-CE v1-3 files): words by
whitespace and by MatterSim's tokenizer (``re.split(r"(\\W+)")``, lower case, punctuation dropped), the
vocabulary of the latter, reference-path length as the 3-D polyline of its nodes.
"""

from __future__ import annotations

import json
import re
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from trajwp.data.connectivity import ConnectivityGraph
from trajwp.errors import TrajwpError
from trajwp.geometry.polyline import polyline_length
from trajwp.sim.episodes import Episode

_MATTERSIM_SPLIT = re.compile(r"(\W+)")
SAME_FLOOR_DY = 1.0  # metres: nodes this close in height count as one floor for the spacing

# (label, path in our statistics, path in the anchor's split, ± tolerance as a fraction or None)
GRAPH_ROWS: tuple[tuple[str, str, str, float | None], ...] = (
    ("nodes per scan (median)", "included_nodes_per_scan.median", "included_nodes_per_scan.median", None),
    ("mean degree", "degree.mean", "degree.mean", 0.2),
    ("edge length, median (m)", "edge_len_horizontal_m.median", "edge_len_horizontal_m.median", 0.2),
    ("edge length, mean (m)", "edge_len_horizontal_m.mean", "edge_len_horizontal_m.mean", None),
    ("edges > 3 m (share)", "frac_edges_h_gt_3m", "frac_edges_h_gt_3m", None),
    ("edges < 1 m (share)", "frac_edges_h_lt_1m", "frac_edges_h_lt_1m", None),
    (
        "nn spacing, median (m)",
        "nn_spacing_horizontal_samefloor_m.median",
        "nn_spacing_horizontal_samefloor_m.median",
        0.2,
    ),
)
EPISODE_ROWS: tuple[tuple[str, str, str, float | None], ...] = (
    ("geodesic distance, mean (m)", "geodesic_distance_m.mean", "geodesic_distance_m.mean", 0.15),
    ("geodesic distance, median (m)", "geodesic_distance_m.median", "geodesic_distance_m.median", 0.15),
    ("reference path, mean (m)", "reference_path_len_m.mean", "reference_path_len_m.mean", 0.15),
    ("reference path, median (m)", "reference_path_len_m.median", "reference_path_len_m.median", 0.15),
    ("reference path nodes, mean", "reference_path_nodes.mean", "reference_path_nodes.mean", None),
    ("words per instruction, mean", "words_alnum_tokens.mean", "words_alnum_tokens.mean", None),
    ("vocabulary (words)", "vocab_lowercase_alnum", "vocab_lowercase_alnum", None),
    (
        "episodes changing floor (|dy| > 1 m)",
        "frac_episodes_abs_dy_start_goal_gt_1m",
        "frac_episodes_abs_dy_start_goal_gt_1m",
        None,
    ),
)
WORDS_TARGET = (20.0, 35.0)
VOCAB_TARGET = 500


def load_anchor(name: str) -> dict[str, Any]:
    """An anchor file shipped with the package: ``mp3d_graph_stats`` or ``r2rce_stats``."""
    return json.loads(resources.files("trajwp.data").joinpath("anchors", f"{name}.json").read_text())


def describe(values: np.ndarray | list[float]) -> dict[str, float]:
    """n, mean, std, min, percentiles and max of a sample (NaN figures for an empty one)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {
            "n": 0,
            **{k: float("nan") for k in ("mean", "std", "min", "p10", "p25", "median", "p75", "p90", "max")},
        }
    p10, p25, p50, p75, p90 = np.percentile(v, [10, 25, 50, 75, 90])
    return {
        "n": int(v.size),
        "mean": float(v.mean()),
        "std": float(v.std()),
        "min": float(v.min()),
        "p10": float(p10),
        "p25": float(p25),
        "median": float(p50),
        "p75": float(p75),
        "p90": float(p90),
        "max": float(v.max()),
    }


def graph_statistics(graphs: list[ConnectivityGraph]) -> dict[str, Any]:
    """The MP3D anchor's graph figures over ``graphs`` (one per scene)."""
    nodes, edges, degrees, lengths, spacing = [], [], [], [], []
    for graph in graphs:
        positions = np.asarray(graph.positions, dtype=np.float64)
        nodes.append(len(positions))
        edges.append(len(graph.edges))
        degree = np.zeros(len(positions), np.int64)
        for a, b, _ in graph.edges:
            degree[a] += 1
            degree[b] += 1
            lengths.append(float(np.hypot(*(positions[a] - positions[b])[[0, 2]])))
        degrees.extend(degree.tolist())
        spacing.extend(_same_floor_spacing(positions))
    lengths_arr = np.asarray(lengths)
    share = lambda mask: float(mask.mean()) if lengths_arr.size else float("nan")  # noqa: E731
    return {
        "n_scans": len(graphs),
        "included_nodes_per_scan": describe(nodes),
        "edges_per_scan": describe(edges),
        "degree": describe(degrees),
        "edge_len_horizontal_m": describe(lengths_arr),
        "frac_edges_h_gt_3m": share(lengths_arr > 3.0),
        "frac_edges_h_gt_2m": share(lengths_arr > 2.0),
        "frac_edges_h_lt_1m": share(lengths_arr < 1.0),
        "nn_spacing_horizontal_samefloor_m": describe(spacing),
    }


def _same_floor_spacing(positions: np.ndarray) -> list[float]:
    """Per node, the horizontal distance to the nearest other node within ``SAME_FLOOR_DY`` in height."""
    if len(positions) < 2:
        return []
    tree = cKDTree(positions[:, [0, 2]])
    k = min(len(positions), 16)
    distances, indices = tree.query(positions[:, [0, 2]], k=k)
    out = []
    for i in range(len(positions)):
        same = [
            d
            for d, j in zip(distances[i], indices[i], strict=True)
            if j != i and abs(positions[j, 1] - positions[i, 1]) < SAME_FLOOR_DY
        ]
        if same:
            out.append(float(min(same)))
    return out


def mattersim_words(text: str) -> list[str]:
    """Words as MatterSim's R2R tokenizer splits them, lower case, punctuation dropped."""
    return [t.lower() for t in _MATTERSIM_SPLIT.split(text.strip()) if t.strip() and not _MATTERSIM_SPLIT.fullmatch(t)]


def episode_statistics(episodes: list[Episode]) -> dict[str, Any]:
    """The R2R-CE anchor's episode figures over ``episodes``."""
    words = [mattersim_words(e.instruction_text) for e in episodes]
    with_goal = [e for e in episodes if e.goals]
    return {
        "n_episodes": len(episodes),
        "n_trajectories": len({(e.scene_id, e.trajectory_id) for e in episodes}),
        "words_whitespace": describe([len(e.instruction_text.split()) for e in episodes]),
        "words_alnum_tokens": describe([len(w) for w in words]),
        "vocab_lowercase_alnum": len({t for w in words for t in w}),
        "reference_path_nodes": describe([len(e.reference_path) for e in with_goal]),
        "reference_path_len_m": describe([polyline_length(np.asarray(e.reference_path)) for e in with_goal]),
        "geodesic_distance_m": describe([e.geodesic_distance for e in with_goal if e.geodesic_distance is not None]),
        "frac_episodes_abs_dy_start_goal_gt_1m": (
            float(np.mean([abs(e.start_position[1] - e.goals[0].position[1]) > 1.0 for e in with_goal]))
            if with_goal
            else float("nan")
        ),
    }


def _lookup(stats: dict[str, Any], path: str) -> float:
    value: Any = stats
    for key in path.split("."):
        value = value[key]
    return float(value)


def comparison_rows(
    ours: dict[str, Any], anchor: dict[str, Any], rows: tuple[tuple[str, str, str, float | None], ...]
) -> list[dict[str, Any]]:
    """One row per statistic: ours, the anchor's, their ratio and whether it is within the tolerance."""
    out = []
    for label, our_path, anchor_path, tolerance in rows:
        mine, theirs = _lookup(ours, our_path), _lookup(anchor, anchor_path)
        ratio = mine / theirs if theirs else float("nan")
        within = None if tolerance is None else bool(abs(ratio - 1.0) <= tolerance)
        out.append(
            {
                "statistic": label,
                "ours": mine,
                "reference": theirs,
                "ratio": ratio,
                "tolerance": tolerance,
                "within": within,
            }
        )
    return out


def read_manifest(path: Path) -> dict[str, Any]:
    """A dataset's ``dataset.json``, the fields the statistics read checked: ``scenes`` a mapping of split
    to a list of scene paths, ``config`` (optional) a mapping whose ``style`` is a string.

    Raises:
        TrajwpError: the file cannot be read, is not JSON, or has a field of the wrong type (named).
    """
    try:
        manifest = json.loads(path.read_text())
    except ValueError as exc:  # UnicodeDecodeError included
        raise TrajwpError(f"{path}: not a dataset manifest (not JSON: {exc})") from exc
    if not isinstance(manifest, dict):
        raise TrajwpError(f"{path}: not a dataset manifest (a {type(manifest).__name__}, not a mapping of fields)")
    scenes = manifest.get("scenes", {})
    if not isinstance(scenes, dict):
        raise TrajwpError(f"{path}: field 'scenes' must be a mapping of split to scene paths, got {scenes!r:.80}")
    for split, paths in scenes.items():
        if not isinstance(paths, list) or not all(isinstance(p, str) for p in paths):
            raise TrajwpError(f"{path}: field 'scenes.{split}' must be a list of scene paths, got {paths!r:.80}")
    config = manifest.get("config", {})
    if not isinstance(config, dict) or not isinstance(config.get("style", "clean"), str):
        raise TrajwpError(f"{path}: field 'config' must be a mapping with a string 'style', got {config!r:.80}")
    return manifest | {"scenes": scenes, "config": config}


def dataset_statistics(data: str | Path, split: str) -> dict[str, Any]:
    """Graph and episode statistics of ``split`` of a generated dataset, beside MP3D's and R2R-CE's.

    Raises:
        TrajwpError: no ``dataset.json`` (not a generated dataset), a split it does not have, or one of no
            episodes.
    """
    from trajwp.sim.episodes import read_split

    root = Path(data)
    manifest_file = root / "dataset.json"
    if not manifest_file.is_file():
        raise TrajwpError(f"{manifest_file}: missing (is {root} a folder written by `trajwp dataset generate`?)")
    manifest = read_manifest(manifest_file)
    scenes = manifest["scenes"].get(split)
    if scenes is None:
        raise TrajwpError(f"{manifest_file}: no split '{split}' (has {sorted(manifest['scenes'])})")
    graphs = [ConnectivityGraph.load(root / Path(s).parent / "connectivity.json") for s in scenes]
    episodes = read_split(root / split / f"{split}.json.gz").episodes
    if not episodes:  # every statistic would be the mean of nothing (NaN)
        raise TrajwpError(f"{root / split / f'{split}.json.gz'}: split {split!r} has no episodes, so no statistics")
    graph = graph_statistics(graphs)
    episode = episode_statistics(episodes)
    mp3d = load_anchor("mp3d_graph_stats")["splits"]
    mp3d_split = mp3d.get(split, mp3d["all"])
    r2rce = load_anchor("r2rce_stats")["splits"]
    r2rce_split = r2rce.get(f"R2R_VLNCE_v1-3_preprocessed/{split}", r2rce["R2R_VLNCE_v1-3_preprocessed/val_unseen"])
    words = episode["words_alnum_tokens"]["mean"]
    return {
        "data": str(root),
        "split": split,
        "style": manifest["config"].get("style", "clean"),
        "graph": graph,
        "episodes": episode,
        "graph_vs_mp3d": comparison_rows(graph, mp3d_split, GRAPH_ROWS),
        "episodes_vs_r2rce": comparison_rows(episode, r2rce_split, EPISODE_ROWS),
        "language_targets": {
            "words_mean": words,
            "words_within": bool(WORDS_TARGET[0] <= words <= WORDS_TARGET[1]),
            "vocabulary": episode["vocab_lowercase_alnum"],
            "vocabulary_within": bool(episode["vocab_lowercase_alnum"] >= VOCAB_TARGET),
        },
    }


def format_rows(title: str, rows: list[dict[str, Any]]) -> list[str]:
    """A plain-text table of :func:`comparison_rows`."""
    lines = [title, f"  {'statistic':34s} {'ours':>9s} {'reference':>10s} {'ratio':>7s}  target"]
    for row in rows:
        target = (
            "-" if row["tolerance"] is None else f"±{row['tolerance']:.0%} " + ("ok" if row["within"] else "MISSED")
        )
        lines.append(
            f"  {row['statistic']:34s} {row['ours']:9.3f} {row['reference']:10.3f} {row['ratio']:7.2f}  {target}"
        )
    return lines
