"""``trajwp viz ...``: pictures of episodes."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    viz = subparsers.add_parser("viz", help="pictures: episodes on the top-down map, TSDFs with trajectories")
    commands = viz.add_subparsers(dest="viz_command", metavar="COMMAND", required=True)
    episode = commands.add_parser("episode", help="an episode's reference and executed paths on the top-down map")
    episode.add_argument("--data", required=True, help="dataset folder")
    episode.add_argument("--split", required=True)
    episode.add_argument("--episode", type=int, required=True, help="episode id")
    episode.add_argument("--run", default=None, help="a run folder of 'trajwp eval nav': draws the agent's path")
    episode.add_argument("--scenes", default=None, help="where scene_id resolves (default: --data)")
    episode.add_argument("--out", required=True, help="output .png")
    episode.set_defaults(func=cmd_episode)
    tsdf = commands.add_parser(
        "tsdf", help="a training sample's local TSDF with its raw and adjusted trajectories (the appendix's figure)"
    )
    tsdf.add_argument("--shards", required=True, help="shard folder of 'trajwp collect'")
    tsdf.add_argument("--sample", type=int, required=True, help="sample index over the whole folder")
    tsdf.add_argument("--out", required=True, help="output .png")
    tsdf.set_defaults(func=cmd_tsdf)


def cmd_episode(args: argparse.Namespace) -> int:
    from trajwp.eval.harness import read_results
    from trajwp.sim.episodes import EpisodeError, read_split, resolve_scene
    from trajwp.sim.pathfinder import PathFinder
    from trajwp.sim.scene_io import load_scene
    from trajwp.viz.episode import draw_episode
    from trajwp.viz.topdown import save_figure

    split_file = Path(args.data) / args.split / f"{args.split}.json.gz"
    episodes = {e.episode_id: e for e in read_split(split_file).episodes}
    if args.episode not in episodes:
        raise EpisodeError(
            f"{split_file}: no episode {args.episode} (ids run {min(episodes, default=0)}..{max(episodes, default=0)})"
        )
    episode = episodes[args.episode]
    agent_path, label = None, "agent"
    if args.run:
        rows = read_results(Path(args.run) / "episodes.jsonl")
        if args.episode not in rows:
            raise EpisodeError(f"{args.run}: the run has no episode {args.episode}")
        agent_path = rows[args.episode]["path"]
        label = f"agent (SR {rows[args.episode]['sr']:.0f}, SPL {rows[args.episode]['spl']:.2f})"
    scene = load_scene(resolve_scene(episode.scene_id, Path(args.scenes or args.data), episode.episode_id))
    out = save_figure(draw_episode(scene, PathFinder(scene), episode, agent_path, label), args.out)
    print(f"wrote {out}")
    return 0


def cmd_tsdf(args: argparse.Namespace) -> int:
    from trajwp.data.shard_dataset import TWPShardDataset
    from trajwp.errors import TrajwpError
    from trajwp.viz.topdown import save_figure
    from trajwp.viz.tsdf import draw_tsdf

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
