"""``trajwp scene ...``: generate, render, geodesic, walk, topdown."""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from trajwp.atomic import ensure_folder, ensure_output_file
from trajwp.cli.common import (
    HEADING_HELP,
    add_output_arguments,
    add_scene_arguments,
    add_snap_argument,
    add_style_arguments,
    apartment_config,
    emit,
    finite_float,
    int_at_least,
    resolution_value,
    seed_value,
)
from trajwp.errors import NavigationError
from trajwp.sim.agent import Action, parse_action
from trajwp.sim.config import AgentConfig, CameraConfig
from trajwp.sim.semantics import CATEGORIES


def register(subparsers: argparse._SubParsersAction) -> None:
    scene = subparsers.add_parser("scene", help="procedural scenes and mesh files: generate, render, geodesics, maps")
    commands = scene.add_subparsers(dest="scene_command", metavar="COMMAND", required=True)

    gen = commands.add_parser(
        "generate", help="generate a procedural apartment or two-storey home: DIR/scene.glb + DIR/scene.json"
    )
    gen.add_argument("--seed", type=seed_value, default=0, help="random seed: the same seed gives the same apartment")
    gen.add_argument("--out", required=True, help="output folder")
    gen.add_argument(
        "--stairs",
        choices=("straight", "landing", "any"),
        default=None,
        help="a two-storey home joined by a straight flight, a switchback with a half landing, or either "
        "(default: a one-storey apartment)",
    )
    add_style_arguments(gen)
    add_output_arguments(gen)
    gen.set_defaults(func=cmd_generate)

    render = commands.add_parser(
        "render",
        help="render the 12-view RGB-D-semantic panorama at a pose into an .npz",
        epilog=HEADING_HELP,
    )
    add_scene_arguments(render)
    render.add_argument(
        "--position",
        nargs=3,
        type=finite_float(),
        required=True,
        metavar=("X", "Y", "Z"),
        help="world position, metres (y up)",
    )
    render.add_argument("--heading", type=finite_float(), default=0.0, help=HEADING_HELP)
    render.add_argument(
        "--resolution", type=resolution_value, default=128, help="square image side in pixels (default 128)"
    )
    render.add_argument(
        "--out",
        required=True,
        help="output .npz: rgb (12,N,N,3) uint8, depth (12,N,N) float32 metres, semantic (12,N,N) int32 object ids, category (12,N,N) uint8 ids into category_names",
    )
    add_snap_argument(render)
    add_output_arguments(render)
    render.set_defaults(func=cmd_render)

    geo = commands.add_parser("geodesic", help="geodesic distance and shortest path between two points")
    add_scene_arguments(geo)
    geo.add_argument("--from", dest="start", nargs=3, type=finite_float(), required=True, metavar=("X", "Y", "Z"))
    geo.add_argument("--to", dest="goal", nargs=3, type=finite_float(), required=True, metavar=("X", "Y", "Z"))
    add_snap_argument(geo)
    add_output_arguments(geo)
    geo.set_defaults(func=cmd_geodesic)

    walk = commands.add_parser(
        "walk",
        help="execute low-level actions from a pose and report where the agent ends",
        epilog=HEADING_HELP,
    )
    add_scene_arguments(walk)
    walk.add_argument("--position", nargs=3, type=finite_float(), required=True, metavar=("X", "Y", "Z"))
    walk.add_argument("--heading", type=finite_float(), default=0.0, help=HEADING_HELP)
    walk.add_argument(
        "--actions",
        nargs="+",
        required=True,
        help="actions by name or id: STOP (0), MOVE_FORWARD (1), TURN_LEFT (2), TURN_RIGHT (3)",
    )
    walk.add_argument("--no-sliding", action="store_true", help="stop at walls instead of sliding along them")
    add_snap_argument(walk)
    add_output_arguments(walk)
    walk.set_defaults(func=cmd_walk)

    top = commands.add_parser("topdown", help="a top-down PNG: navigable space, objects by category, room names")
    add_scene_arguments(top)
    top.add_argument("--out", required=True, help="output .png")
    top.add_argument(
        "--storey",
        type=int_at_least(0),
        default=None,
        help="of a multi-storey scene, draw only this storey (0 the lowest; default: all, seen from above)",
    )
    top.set_defaults(func=cmd_topdown)


def _simulator(args: argparse.Namespace, camera: CameraConfig | None = None, agent: AgentConfig | None = None):
    from trajwp.sim.embedded import EmbeddedSimulator

    return EmbeddedSimulator.from_path(
        args.scene,
        up=args.up,
        floor_height=args.floor_height,
        camera=camera or CameraConfig(),
        agent=agent or AgentConfig(),
    )


def _place(pathfinder, point: list[float], snap: bool, what: str) -> np.ndarray:
    p = np.asarray(point, dtype=np.float64)
    if pathfinder.is_navigable(p):
        return pathfinder.snap_point(p)  # at the height of the floor it stands on
    if not snap:
        raise NavigationError(
            f"{what} {[round(float(v), 3) for v in p]} is off the navigable space (pass --snap to move it to the "
            "nearest navigable point)"
        )
    return pathfinder.snap_point(p)


def cmd_generate(args: argparse.Namespace) -> int:
    from trajwp.sim.scene_io import save_scene
    from trajwp.world.procedural import generate_apartment

    ensure_folder(args.out)
    start = time.perf_counter()
    if args.stairs:
        from trajwp.world.two_storey import generate_two_storey

        kind = None if args.stairs == "any" else args.stairs
        scene = generate_two_storey(args.seed, apartment_config(args), kind=kind)
    else:
        scene = generate_apartment(args.seed, apartment_config(args))
    out = save_scene(scene, args.out)
    result = {
        "scene": str(out),
        "seed": args.seed,
        "style": args.style,
        "rooms": [r.type for r in scene.rooms],
        "objects": len(scene.objects),
        "triangles": len(scene.faces),
        "storeys": int(scene.metadata.get("storeys", 1)),
        "seconds": round(time.perf_counter() - start, 3),
    }
    emit(
        result,
        args.json,
        [
            f"wrote {out / 'scene.glb'} and {out / 'scene.json'}: {result['storeys']} storey(s), {len(scene.rooms)} rooms "
            f"({', '.join(result['rooms'])}), {len(scene.objects)} objects, {len(scene.faces)} triangles"
        ],
    )
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from trajwp.atomic import write_bytes_atomic

    camera = CameraConfig(resolution=args.resolution)
    out = ensure_output_file(args.out, suffixes=(".npz",))
    sim = _simulator(args, camera)
    position = _place(sim.pathfinder, args.position, args.snap, "--position")
    sim.reset(position, math.radians(args.heading))
    pano = sim.render()
    import io

    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        rgb=pano.rgb,
        depth=pano.depth,
        semantic=pano.semantic,
        category=sim.scene.object_category_lut[pano.semantic].astype(np.uint8),
        category_names=np.array(CATEGORIES),
        headings=pano.headings,
        position=position,
    )
    write_bytes_atomic(out, buffer.getvalue())
    result = {
        "out": str(out),
        "position": position,
        "heading_deg": args.heading,
        "resolution": args.resolution,
        "views": int(pano.rgb.shape[0]),
    }
    emit(
        result,
        args.json,
        [
            f"wrote {out}: {pano.rgb.shape[0]} views at {args.resolution}x{args.resolution} from {np.round(position, 3).tolist()}"
        ],
    )
    return 0


def cmd_geodesic(args: argparse.Namespace) -> int:
    sim = _simulator(args)
    pf = sim.pathfinder
    start = _place(pf, args.start, args.snap, "--from")
    goal = _place(pf, args.goal, args.snap, "--to")
    distance = pf.geodesic_distance(start, goal)
    path = pf.shortest_path(start, goal) if math.isfinite(distance) else np.zeros((0, 3))
    result = {
        "geodesic_distance": distance,
        "euclidean_distance": float(np.linalg.norm(goal - start)),
        "path": path,
        "reachable": math.isfinite(distance),
    }
    lines = [
        f"geodesic distance: {distance:.3f} m"
        if math.isfinite(distance)
        else "unreachable: the points are on different islands"
    ]
    lines += [f"  [{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}]" for p in path]
    emit(result, args.json, lines)
    return 0


def cmd_walk(args: argparse.Namespace) -> int:
    actions = [parse_action(int(a) if a.isdigit() else a) for a in args.actions]
    sim = _simulator(args, agent=AgentConfig(allow_sliding=not args.no_sliding))
    sim.reset(_place(sim.pathfinder, args.position, args.snap, "--position"), math.radians(args.heading))
    collided = []
    for action in actions:
        collided.append(sim.step(action))
        if sim.done:
            break
    state = sim.get_state()
    result = {
        "position": state.position,
        "heading_deg": math.degrees(state.heading),
        "steps_taken": sim.steps_taken,
        "collisions": sim.collisions,
        "collided": collided,
        "called_stop": actions[: len(collided)][-1] == Action.STOP,
        "path": np.asarray(sim.path),
    }
    emit(
        result,
        args.json,
        [
            f"after {sim.steps_taken} actions: position {np.round(state.position, 3).tolist()}, heading {math.degrees(state.heading):.1f}°, {sim.collisions} collisions"
        ],
    )
    return 0


def cmd_topdown(args: argparse.Namespace) -> int:
    from trajwp.viz.topdown import draw_topdown, save_figure

    ensure_output_file(args.out, suffixes=(".png",))
    sim = _simulator(args)
    heights, title = None, str(args.scene)
    if args.storey is not None:
        if not hasattr(sim.pathfinder, "storey_band"):
            if args.storey > 0:
                raise NavigationError(f"{args.scene} has one storey; --storey {args.storey} does not exist")
        else:
            heights = sim.pathfinder.storey_band(args.storey)
            title += f", storey {args.storey}"
    out = save_figure(draw_topdown(sim.scene, sim.pathfinder, title=title, heights=heights), args.out)
    print(f"wrote {out}")
    return 0
