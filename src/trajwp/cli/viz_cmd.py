"""``trajwp viz ...``: pictures of episodes."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.atomic import ensure_output_file
from trajwp.cli.common import add_guidance_arguments, guidance_overrides, int_at_least


def register(subparsers: argparse._SubParsersAction) -> None:
    viz = subparsers.add_parser("viz", help="pictures: episodes on the top-down map, TSDFs with trajectories")
    commands = viz.add_subparsers(dest="viz_command", metavar="COMMAND", required=True)
    episode = commands.add_parser(
        "episode",
        help="an episode's reference and executed paths on the top-down map; a navigator's decisions too",
    )
    episode.add_argument("--data", required=True, help="dataset folder")
    episode.add_argument("--split", required=True)
    episode.add_argument("--episode", type=int_at_least(0), required=True, help="episode id")
    episode.add_argument("--run", default=None, help="a run folder of 'trajwp eval nav': draws the agent's path")
    episode.add_argument("--scenes", default=None, help="where scene_id resolves (default: --data)")
    episode.add_argument("--out", required=True, help="output .png")
    episode.set_defaults(func=cmd_episode)
    tsdf = commands.add_parser(
        "tsdf", help="a training sample's local TSDF with its raw and adjusted trajectories (the appendix's figure)"
    )
    tsdf.add_argument("--shards", required=True, help="shard folder of 'trajwp collect'")
    tsdf.add_argument("--sample", type=int_at_least(0), required=True, help="sample index over the whole folder")
    tsdf.add_argument("--out", required=True, help="output .png")
    tsdf.set_defaults(func=cmd_tsdf)
    candidates = commands.add_parser(
        "candidates", help="Figure 3: a scene's candidates, node-centric vs trajectory waypoints (reachable yellow)"
    )
    candidates.add_argument("--shards", required=True, help="shards of the scene's split")
    candidates.add_argument("--scene", required=True, help="scene name, as in the shards (e.g. apt_0061)")
    candidates.add_argument("--twp", required=True, help="TWP run folder (or shipped, shipped:NAME)")
    candidates.add_argument("--cwp", default=None, help="CWP run folder (the node-centric panel)")
    candidates.add_argument(
        "--sources", type=int_at_least(1), default=12, help="graph-node sources to draw (default 12)"
    )
    candidates.add_argument("--no-guidance", action="store_true", help="the TWP without TSDF guidance")
    add_guidance_arguments(candidates)
    candidates.add_argument(
        "--subset",
        choices=("low-obstacles", "rest"),
        default=None,
        help="only the nodes whose straight lines to their waypoints cross geometry 0.2-1.25 m tall (or the rest)",
    )
    candidates.add_argument(
        "--node", type=int_at_least(0), default=None, help="only this node (among those drawn), close up"
    )
    candidates.add_argument("--out", required=True, help="output .png")
    candidates.set_defaults(func=cmd_candidates)


def cmd_episode(args: argparse.Namespace) -> int:
    from trajwp.eval.harness import read_results
    from trajwp.sim.config import AgentConfig
    from trajwp.sim.episodes import EpisodeError, read_split, resolve_scene
    from trajwp.sim.navigable_space import build_pathfinder
    from trajwp.sim.scene_io import load_episode_scene
    from trajwp.viz.episode import draw_episode
    from trajwp.viz.topdown import save_figure

    ensure_output_file(args.out, suffixes=(".png",))
    split_file = Path(args.data) / args.split / f"{args.split}.json.gz"
    episodes = {e.episode_id: e for e in read_split(split_file).episodes}
    if args.episode not in episodes:
        raise EpisodeError(
            f"{split_file}: no episode {args.episode} (ids run {min(episodes, default=0)}..{max(episodes, default=0)})"
        )
    episode = episodes[args.episode]
    agent_path, label, decisions = None, "agent", None
    if args.run:
        if not (Path(args.run) / "episodes.jsonl").is_file():
            raise EpisodeError(f"--run {args.run}: not a run folder of 'trajwp eval nav' (no episodes.jsonl)")
        results = Path(args.run) / "episodes.jsonl"
        rows = read_results(results, repair=False)  # a picture of the run changes nothing in it
        if args.episode not in rows:
            raise EpisodeError(f"{args.run}: the run has no episode {args.episode}")
        agent_path, decisions, sr, spl = drawable_row(rows[args.episode], f"{results}: episode {args.episode}")
        label = f"agent (SR {sr:.0f}, SPL {spl:.2f})"
    scene = load_episode_scene(resolve_scene(episode.scene_id, Path(args.scenes or args.data), episode.episode_id))
    pathfinder = build_pathfinder(scene, AgentConfig())
    out = save_figure(draw_episode(scene, pathfinder, episode, agent_path, label, decisions), args.out)
    print(f"wrote {out}")
    return 0


def _points(value: Any, width: int, where: str, least: int = 0) -> np.ndarray:
    """``value`` as (N, width) finite numbers, N >= ``least``: a list of points, or one point.

    Raises:
        EpisodeError: anything else, naming ``where``.
    """
    from trajwp.sim.episodes import EpisodeError

    try:
        points = np.asarray(value, dtype=np.float64) if isinstance(value, list) else None
    except (TypeError, ValueError):  # ragged or not numbers
        points = None
    if points is not None and points.ndim == 1 and points.size in (0, width):
        points = points.reshape(-1, width)  # one point, or none
    if points is None or points.ndim != 2 or points.shape[1] != width or len(points) < least:
        axes = "[x, y, z]" if width == 3 else "[x, z]"
        raise EpisodeError(f"{where} must be a list of {axes} points, got {value!r:.80}")
    if not np.all(np.isfinite(points)):
        raise EpisodeError(f"{where} must hold finite numbers, got {value!r:.80}")
    return points


def drawable_row(row: dict[str, Any], where: str) -> tuple[np.ndarray, list[dict[str, Any]] | None, float, float]:
    """An ``episodes.jsonl`` row's agent path (K, 3), decisions (a navigator's, or None), SR and SPL, every
    field :func:`~trajwp.viz.episode.draw_episode` reads checked.

    Raises:
        EpisodeError: a missing field or one of the wrong type or shape, named (``where`` and the field).
    """
    from trajwp.sim.episodes import EpisodeError

    path = _points(row.get("path"), 3, f"{where}: field 'path'")
    scores = []
    for name in ("sr", "spl"):
        value = row.get(name)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise EpisodeError(f"{where}: field {name!r} must be a finite number, got {value!r:.80}")
        scores.append(float(value))
    decisions = row.get("decisions")
    if decisions is not None:
        if not isinstance(decisions, list):
            raise EpisodeError(f"{where}: field 'decisions' must be a list, got {decisions!r:.80}")
        for number, decision in enumerate(decisions):
            at = f"{where}: decisions[{number}]"
            if not isinstance(decision, dict):
                raise EpisodeError(f"{at} must be a mapping, got {decision!r:.80}")
            candidates, ghosts = decision.get("candidates"), decision.get("ghosts")
            for name, value in (("candidates", candidates), ("ghosts", ghosts)):
                if not isinstance(value, list):
                    raise EpisodeError(f"{at}.{name} must be a list, got {value!r:.80}")
            for index, candidate in enumerate(candidates):
                _points(candidate, 2, f"{at}.candidates[{index}]", least=1)
            for index, ghost in enumerate(ghosts):
                _points(ghost, 2, f"{at}.ghosts[{index}]", least=1)
            _points(decision.get("position"), 2, f"{at}.position", least=1)
            if decision.get("trajectory"):
                _points(decision["trajectory"], 2, f"{at}.trajectory")
    return path, decisions, scores[0], scores[1]


def cmd_tsdf(args: argparse.Namespace) -> int:
    from trajwp.data.shard_dataset import TWPShardDataset
    from trajwp.errors import TrajwpError
    from trajwp.viz.topdown import save_figure
    from trajwp.viz.tsdf_figure import draw_tsdf

    ensure_output_file(args.out, suffixes=(".png",))
    dataset = TWPShardDataset(args.shards)
    if not 0 <= args.sample < len(dataset):
        raise TrajwpError(f"{args.shards}: sample {args.sample} out of range (it holds {len(dataset)} samples)")
    shard, local = dataset.locate(args.sample)
    sample = dataset.readers[shard].sample(local)
    kind = "graph node" if int(sample["kind"]) == 0 else "demonstration"
    title = f"{dataset.readers[shard].path.name} sample {local} ({kind}): TSDF, raw and adjusted trajectories"
    cfg = dataset.config["tsdf"]
    save_figure(draw_tsdf(sample, cfg["size"], cfg["truncation"], title), Path(args.out))
    print(f"wrote {args.out}")
    return 0


def cmd_candidates(args: argparse.Namespace) -> int:
    from trajwp.models.shipped import resolve_checkpoint
    from trajwp.viz.candidates import candidates_figure
    from trajwp.viz.topdown import save_figure

    ensure_output_file(args.out, suffixes=(".png",))
    twp, cwp = resolve_checkpoint(args.twp), resolve_checkpoint(args.cwp)
    figure = candidates_figure(
        args.shards,
        args.scene,
        twp,
        cwp,
        args.sources,
        not args.no_guidance,
        args.subset,
        args.node,
        guidance_overrides(args) or None,
    )
    save_figure(figure, Path(args.out))
    print(f"wrote {args.out}")
    return 0
