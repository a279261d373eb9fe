"""Speed of the navigator's decision step (medians of repeated runs; torch threads = --threads).

    python benchmarks/nav.py [--repeats 15] [--threads 2] [--resolution 128] [--ckpt RUN] [--json]

Figures, on a generated apartment at a pose with a map of a few decisions already built: rendering the
panorama, the local TSDF, the panorama encoder (F_env + spatial maps), the TWP head (prior, 5 seeds x 10
denoising steps, 3 guided), the map update (metric projection, topological update, the navigator
state), TEN's forward alone, and the whole decision (everything above, as the agent runs it). Untrained
models unless --ckpt names a navigator run (speed does not depend on the weights).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from timing import median_seconds
from trajwp.geometry.tsdf import build_tsdf
from trajwp.models.config import TWPConfig
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.ten import TEN
from trajwp.models.twp import TWP
from trajwp.nav.nav_state import build_state, collate_states
from trajwp.nav.navigator_agent import NavigatorAgent, NavigatorAgentConfig, navigator_policy
from trajwp.sim.config import CameraConfig
from trajwp.sim.embedded import EmbeddedSimulator
from trajwp.sim.episodes import Episode, Goal
from trajwp.sim.observation import observe
from trajwp.sim.procedural import generate_apartment


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--ckpt", default=None, help="a navigator run (default: untrained models)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.ckpt:
        from trajwp.nav.navigator_checkpoint import load_bundle

        bundle = load_bundle(args.ckpt)
        twp, ten = bundle.twp, bundle.ten
    else:
        twp = TWP(TWPConfig(nms_threshold=-1.0)).eval()
        ten = TEN(TENConfig(text=TextConfig(vocab_size=100), map_feature_dim=twp.encoder.map_channels)).eval()
    sim = EmbeddedSimulator(generate_apartment(seed=1), camera=CameraConfig(resolution=args.resolution))
    rng = np.random.default_rng(0)
    start, goal = sim.pathfinder.random_navigable_point(rng), sim.pathfinder.random_navigable_point(rng)
    episode = Episode(
        1,
        1,
        "apt",
        tuple(start),
        (0.0, 0.0, 0.0, 1.0),
        "walk out of the bedroom and stop at the sofa",
        (2, 3, 4, 5, 6, 7),
        (Goal(tuple(goal)),),
    )
    sim.reset(start, 0.0)
    grid, cell = ten.config.metric_grid, ten.config.metric_cell
    agent = NavigatorAgent(twp, navigator_policy(ten), NavigatorAgentConfig(), map_grid=grid, map_grid_cell=cell)
    agent.reset(episode, sim)
    text = "walk out of the bedroom and stop at the sofa"
    for _ in range(3):  # a map of a few decisions
        output = agent.act(observe(sim, text))
        if isinstance(output, np.ndarray):
            sim.move_along(output)
    obs = observe(sim, text)
    state = sim.get_state()
    xz, heading = state.position[[0, 2]], state.heading
    camera = sim.camera
    results: dict[str, float] = {}
    results["render_ms"] = 1000 * median_seconds(sim.render, args.repeats)
    results["tsdf_ms"] = 1000 * median_seconds(
        lambda: build_tsdf(obs["depth"], camera.hfov_deg, camera.height), args.repeats
    )
    rgb, depth = torch.from_numpy(obs["rgb"])[None], torch.from_numpy(obs["depth"])[None]
    with torch.no_grad():
        results["encoder_ms"] = 1000 * median_seconds(lambda: twp.encoder.forward_spatial(rgb, depth), args.repeats)
        f_env, spatial = twp.encoder.forward_spatial(rgb, depth)
    tsdf = torch.from_numpy(build_tsdf(obs["depth"], camera.hfov_deg, camera.height).values)[None]
    results["twp_head_ms"] = 1000 * median_seconds(lambda: twp.candidates(f_env, tsdf), args.repeats)

    def map_update() -> None:
        agent.metric.add_panorama(spatial[0].numpy(), obs["depth"], xz, heading)
        build_state(agent.topo, agent.metric, xz, heading, ten.config.metric_grid, ten.config.metric_cell, 12)

    results["map_update_ms"] = 1000 * median_seconds(map_update, args.repeats)
    nav_state = build_state(agent.topo, agent.metric, xz, heading, ten.config.metric_grid, ten.config.metric_cell, 12)
    batch = collate_states([nav_state], [text], [np.array([2, 3, 4, 5, 6, 7])])
    with torch.no_grad():
        results["ten_forward_ms"] = 1000 * median_seconds(lambda: ten(batch), args.repeats)
    results["nodes_in_map"] = len(nav_state["node_kind"])

    # The whole decision as the agent runs it (render included), over a fresh episode's decisions.
    agent.reset(episode, sim)
    sim.reset(start, 0.0)
    times = []
    while not sim.done and len(times) < 15:
        began = time.perf_counter()
        output = agent.act(observe(sim, text))
        times.append(time.perf_counter() - began)
        if isinstance(output, np.ndarray):
            sim.move_along(output)
        else:
            sim.step(int(output))
    results["decision_step_ms"] = 1000 * statistics.median(times)
    results["decisions_timed"] = len(times)
    if args.json:
        print(json.dumps(results, indent=1))
        return
    for name, value in results.items():
        print(f"{name:24s} {value:9.2f}")


if __name__ == "__main__":
    main()
