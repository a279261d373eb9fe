"""``trajwp demo``: a scene, a panorama, the shortest-path agent walking to a goal, a top-down picture."""

from __future__ import annotations

import argparse
import math

import numpy as np

from trajwp.atomic import ensure_folder
from trajwp.cli.common import add_output_arguments, emit, finite_float, progress, resolution_value, seed_value


def register(subparsers: argparse._SubParsersAction) -> None:
    demo = subparsers.add_parser("demo", help="generate a scene, render a panorama, walk the oracle to a goal, draw it")
    demo.add_argument("--seed", type=seed_value, default=0, help="random seed for the scene, start and goal")
    demo.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    demo.add_argument("--resolution", type=resolution_value, default=128, help="panorama image side in pixels")
    demo.add_argument(
        "--min-distance", type=finite_float(0.0), default=8.0, help="least geodesic start-goal distance, metres"
    )
    add_output_arguments(demo)
    demo.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from PIL import Image

    from trajwp.sim.config import CameraConfig
    from trajwp.sim.embedded import EmbeddedSimulator
    from trajwp.sim.oracle import ShortestPathFollower
    from trajwp.sim.procedural import generate_apartment
    from trajwp.sim.scene_io import save_scene
    from trajwp.viz.topdown import draw_topdown, panorama_strip, save_figure

    out = ensure_folder(args.out)
    scene = generate_apartment(args.seed)
    save_scene(scene, out / "scene")
    sim = EmbeddedSimulator(scene, camera=CameraConfig(resolution=args.resolution))
    pf = sim.pathfinder
    rng = np.random.default_rng(args.seed)
    start, goal, distance = pf.random_navigable_point(rng), None, 0.0
    for _ in range(200):
        candidate = pf.random_navigable_point(rng)
        d = pf.geodesic_distance(start, candidate)
        if math.isfinite(d) and d > distance:
            goal, distance = candidate, d
        if distance >= args.min_distance:
            break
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
    title = f"seed {args.seed}: oracle from start to goal ({room.type if room else 'goal'}), geodesic {distance:.2f} m"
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
