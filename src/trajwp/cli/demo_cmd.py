"""``trajwp demo``: the shipped agent (TWP + TEN) beside the ``cwp`` baseline on a few held-out
episodes, their metrics side by side and ``report.html``; ``--oracle``: one scene, a panorama and the
shortest-path agent walking to a goal, drawn from above (no weights needed)."""

from __future__ import annotations

import argparse
import html
import json
import math

import numpy as np

from trajwp.atomic import ensure_folder, write_bytes_atomic
from trajwp.cli.common import (
    add_output_arguments,
    emit,
    finite_float,
    int_at_least,
    progress,
    resolution_value,
    seed_value,
)
from trajwp.errors import TrajwpError

ORACLE_GOAL_TRIES = 200  # --oracle: random goals tried for one at least --min-distance from the start
ORACLE_MIN_DISTANCE = 8.0  # --oracle without --min-distance: goals this far end the search
DEMO_AGENTS = {"TWP + TEN (twp)": "twp", "CWP + TEN (cwp)": "cwp"}
DEMO_METRICS = (  # (key, shown as, scale)
    ("sr", "SR", 100),
    ("spl", "SPL", 100),
    ("ne", "NE (m)", 1),
    ("osr", "OSR", 100),
    ("ndtw", "nDTW", 100),
    ("path_length", "path (m)", 1),
    ("cr", "CR", 1),
    ("collisions_per_move", "coll./move", 1),
    ("collisions_per_metre", "coll./m", 1),
)


def register(subparsers: argparse._SubParsersAction) -> None:
    demo = subparsers.add_parser(
        "demo",
        help="the shipped agent and the cwp baseline on a few val_unseen episodes, side by side, and a report",
        description="Generates the first val_unseen scenes of the default benchmark (the shipped models' "
        "held-out scenes), runs the shipped TWP + TEN agent and the cwp baseline on their first episodes, "
        "prints the metrics side by side and writes OUT/report.html. --oracle walks the shortest-path agent "
        "through one generated apartment instead.",
    )
    demo.add_argument(
        "--seed", type=seed_value, default=None, help="benchmark seed (default: the shipped models' benchmark's, 0)"
    )
    demo.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    demo.add_argument("--episodes", type=int_at_least(1), default=8, help="episodes per agent (default 8)")
    demo.add_argument("--scenes", type=int_at_least(1), default=1, help="val_unseen scenes generated (default 1)")
    demo.add_argument("--workers", type=int_at_least(1), default=2, help="processes (default 2)")
    demo.add_argument("--resolution", type=resolution_value, default=128, help="panorama image side in pixels")
    demo.add_argument("--oracle", action="store_true", help="the shortest-path agent in one apartment instead")
    demo.add_argument(
        "--min-distance",
        type=finite_float(0.0),
        default=None,
        help="--oracle: least geodesic start-goal distance, m, refused where the apartment has none that far "
        f"(default: the farthest goal found, up to {ORACLE_MIN_DISTANCE:g} m)",
    )
    add_output_arguments(demo)
    demo.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    return _oracle_demo(args) if args.oracle else _agent_demo(args)


def _agent_demo(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from trajwp.data.dataset import DatasetConfig, generate_dataset, generated_with
    from trajwp.eval.harness import EvalConfig, evaluate
    from trajwp.models.shipped import PROVENANCE_FILE, shipped_dir, shipped_folder
    from trajwp.report.html_report import write_report

    out = ensure_folder(args.out)
    shipped_folder("ten")  # a clear error before any work where nothing is shipped
    shipped = shipped_dir()
    provenance = json.loads((shipped / PROVENANCE_FILE).read_text())
    trained_on = DatasetConfig(**provenance["stages"]["dataset"]["settings"])  # the shipped models' benchmark
    config = replace(
        trained_on,
        seed=trained_on.seed if args.seed is None else args.seed,
        val_unseen_scenes=min(args.scenes, trained_on.val_unseen_scenes),
    )
    if not generated_with(out / "data", config, held_out_only=True):
        generate_dataset(out / "data", config, workers=args.workers, held_out_only=True)
    results = {}
    for label, agent in DEMO_AGENTS.items():
        bar = progress(desc=label, unit="episode")

        def report(done: int, total: int, bar=bar) -> None:
            bar.total = total
            bar.update(done - bar.n)

        results[label] = evaluate(
            out / "data",
            "val_unseen",
            out / agent,
            EvalConfig(agent=agent, resolution=args.resolution, checkpoint="shipped"),
            episodes=args.episodes,
            workers=args.workers,
            progress=report,
            overwrite=True,
        )
        bar.close()
    side_by_side = [(name, [scale * m[key] for m in results.values()]) for key, name, scale in DEMO_METRICS]
    rows = [f"{'':>10}" + "".join(f"{label:>20}" for label in results)]
    rows += [f"{name:>10}" + "".join(f"{v:>20.2f}" for v in values) for name, values in side_by_side]
    table = "<table><thead><tr><th></th>" + "".join(f"<th>{html.escape(k)}</th>" for k in results) + "</tr></thead>"
    table += "".join(
        f"<tr><td>{name}</td>" + "".join(f"<td>{v:.2f}</td>" for v in values) + "</tr>" for name, values in side_by_side
    )
    episodes = int(next(iter(results.values()))["episodes"])
    navigators = provenance.get("stages", {}).get("ten", {}).get("commit")  # ship --navigator records its own
    commits = (
        provenance.get("commit")
        if navigators in (None, provenance.get("commit"))
        else (f"{provenance.get('commit')}, the navigators {navigators}")
    )
    demo = {
        "title": f"trajwp demo: the shipped agent on {episodes} val_unseen episodes",
        "intro": f"The shipped checkpoints (preset {provenance['preset']}, seed {provenance['seed']}, commit "
        f"{commits}) on the first {episodes} episodes of the default benchmark's first "
        f"{args.scenes} val_unseen scene(s). The tables are the shipped models' own, measured by the "
        "reproduction they came from; the paper's rows are Matterport3D's.",
        "summary_html": f"<h2>This demo's episodes</h2>{table}</table>",
        "tables": str(shipped / "tables"),
        "data": "data",
        "split": "val_unseen",
        "runs": {label: agent for label, agent in DEMO_AGENTS.items()},
    }
    write_bytes_atomic(out / "demo.json", json.dumps(demo, indent=1).encode())
    report_file = write_report(out, out / "report.html", episodes=args.episodes)
    emit(
        {"metrics": results, "report": str(report_file)},
        args.json,
        [f"the shipped agent and the cwp baseline on {episodes} val_unseen episodes:", *rows, f"wrote {report_file}"],
    )
    return 0


def _oracle_demo(args: argparse.Namespace) -> int:
    seed = 0 if args.seed is None else args.seed
    from PIL import Image

    from trajwp.sim.config import CameraConfig
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.oracle import ShortestPathFollower
    from trajwp.sim.scene_io import save_scene
    from trajwp.viz.topdown import draw_topdown, panorama_strip, save_figure
    from trajwp.world.procedural import generate_apartment

    scene = generate_apartment(seed)
    sim = EmbeddedSimulator(scene, camera=CameraConfig(resolution=args.resolution))
    pf = sim.pathfinder
    rng = np.random.default_rng(seed)
    start, goal, distance = pf.random_navigable_point(rng), None, 0.0
    for _ in range(ORACLE_GOAL_TRIES):
        candidate = pf.random_navigable_point(rng)
        d = pf.geodesic_distance(start, candidate)
        if math.isfinite(d) and d > distance:
            goal, distance = candidate, d
        if distance >= (ORACLE_MIN_DISTANCE if args.min_distance is None else args.min_distance):
            break
    if goal is None:
        raise TrajwpError(f"--oracle: no goal reachable from the start in seed {seed}'s apartment; try another --seed")
    if args.min_distance is not None and distance < args.min_distance:
        raise TrajwpError(
            f"--min-distance {args.min_distance:g}: no goal that far from the start in seed {seed}'s apartment "
            f"(the farthest of {ORACLE_GOAL_TRIES} tries is {distance:.2f} m); ask for less or another --seed"
        )
    out = ensure_folder(args.out)
    save_scene(scene, out / "scene")
    heading = float(rng.uniform(-math.pi, math.pi))
    sim.reset(start, heading)
    Image.fromarray(panorama_strip(sim.render())).save(out / "panorama.png")
    follower = ShortestPathFollower(pf, goal, sim.agent_config)
    bar = progress(total=sim.agent_config.max_steps, desc="oracle", unit="step")
    while not sim.done:
        sim.step(follower.next_action(sim.get_state()))
        bar.update(1)
    bar.close()
    final = sim.get_state().position
    final_distance = pf.geodesic_distance(final, goal)
    length = sim.agent.path_length
    reference = pf.shortest_path(start, goal)
    room = scene.room_at(goal[0], goal[2])
    title = f"seed {seed}: oracle from start to goal ({room.type if room else 'goal'}), geodesic {distance:.2f} m"
    fig = draw_topdown(
        scene,
        pf,
        paths={"shortest path": reference, "agent": np.asarray(sim.path)},
        start=start,
        goal=goal,
        goal_radius=3.0,
        title=title,
    )
    save_figure(fig, out / "topdown.png")
    result = {
        "scene": str(out / "scene"),
        "start": start,
        "goal": goal,
        "geodesic_distance": distance,
        "steps_taken": sim.steps_taken,
        "collisions": sim.collisions,
        "path_length": length,
        "final_distance_to_goal": final_distance,
        "spl": (distance / max(distance, length)) if final_distance < 3.0 else 0.0,
        "panorama": str(out / "panorama.png"),
        "topdown": str(out / "topdown.png"),
    }
    emit(
        result,
        args.json,
        [
            f"scene: {out / 'scene'} ({len(scene.rooms)} rooms, {len(scene.objects)} objects)",
            f"oracle: {sim.steps_taken} steps, {sim.collisions} collisions, path {length:.2f} m for a geodesic of {distance:.2f} m, ends {final_distance:.2f} m from the goal",
            f"pictures: {out / 'panorama.png'}, {out / 'topdown.png'}",
        ],
    )
    return 0
