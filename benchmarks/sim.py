"""Speed of the embedded simulator (median of repeated runs, on this machine's cores).

    python benchmarks/sim.py [--repeats 7] [--json]

Figures: a 12-view RGB-D-semantic panorama at 64², 128², 224² and 256² (with the ratio to embreex alone
casting the same rays single-threaded, the floor any renderer on it has); one agent step without
rendering; a one-to-all geodesic (fast marching) on a 15 x 10 m apartment; a shortest-path query;
scene generation plus the navigable space.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from timing import median_seconds
from trajwp.sim.agent import Action
from trajwp.sim.config import CameraConfig
from trajwp.sim.embedded import EmbeddedSimulator
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.render import PanoramaRenderer
from trajwp.world.procedural import ApartmentConfig, generate_apartment


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="runs per figure (the median is reported)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results: dict[str, float] = {}

    # A full-size 15 x 10 m apartment for the geodesic and the renders.
    big = ApartmentConfig(min_rooms=6, max_rooms=6, max_footprint=(15.0, 10.0), room_area=(40.0, 40.0))
    scene = generate_apartment(args.seed, big)
    extent = scene.bounds[1] - scene.bounds[0]
    sim = EmbeddedSimulator(scene)
    pf = sim.pathfinder
    rng = np.random.default_rng(args.seed)
    position = pf.random_navigable_point(rng)

    for resolution in (64, 128, 224, 256):
        renderer = PanoramaRenderer(scene, CameraConfig(resolution=resolution), raycaster=sim.renderer.raycaster)
        seconds = median_seconds(lambda r=renderer: r.render(position, 0.3), args.repeats)
        directions = renderer.view_rays(0.3)
        origins = np.ascontiguousarray(
            np.broadcast_to(position.astype(np.float32) + np.float32([0, 1.25, 0]), directions.shape), np.float32
        )
        embree = renderer.raycaster._scene  # the bare Embree scene, one thread
        raw = median_seconds(lambda o=origins, d=directions, e=embree: e.run(o, d, output=1), args.repeats)
        results[f"panorama_{resolution}_ms"] = 1e3 * seconds
        results[f"embreex_alone_{resolution}_ms"] = 1e3 * raw
        results[f"panorama_{resolution}_vs_embreex"] = seconds / raw

    def walk() -> None:
        sim.reset(position, 0.0)
        for action in (Action.MOVE_FORWARD, Action.TURN_LEFT) * 50:
            sim.step(action)

    results["step_us"] = 1e6 * median_seconds(walk, args.repeats) / 100

    goals = [pf.random_navigable_point(rng) for _ in range(args.repeats + 1)]

    def one_to_all() -> None:
        pf._fields.clear()
        pf.distance_field(goals[0])

    results["geodesic_one_to_all_ms"] = 1e3 * median_seconds(one_to_all, args.repeats)
    results["geodesic_scene_m"] = [round(float(extent[0]), 2), round(float(extent[2]), 2)]  # type: ignore[assignment]
    results["navigable_cells"] = int(pf.navigable.sum())
    pf.distance_field(goals[1])
    results["shortest_path_ms"] = 1e3 * median_seconds(lambda: pf.shortest_path(position, goals[1]), args.repeats)

    seeds = iter(range(10_000))
    for style in ("clean", "cluttered"):
        preset = ApartmentConfig.preset(style)
        results[f"generate_plus_navigable_{style}_ms"] = 1e3 * median_seconds(
            lambda p=preset: PathFinder(generate_apartment(next(seeds), p)), args.repeats
        )
        results[f"generate_only_{style}_ms"] = 1e3 * median_seconds(
            lambda p=preset: generate_apartment(next(seeds), p), args.repeats
        )

    if args.json:
        print(json.dumps(results, indent=1))
        return
    width = max(len(k) for k in results)
    for key, value in results.items():
        shown = f"{value:.2f}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {shown}")


if __name__ == "__main__":
    main()
