"""Speed of the navigator's decision step (medians of repeated runs after a warm-up; torch threads = --threads).

    python benchmarks/nav.py [--repeats 15] [--decisions 30] [--warmup 3] [--threads 2] [--resolution 128]
        [--ckpt RUN | shipped | shipped:NAME] [--json]

Figures, on a generated apartment at a pose with a map of a few decisions already built: rendering the
panorama, the local TSDF, the panorama encoder (F_env + spatial maps), the view encoder (a navigator
that reads one), the TWP head (prior, 5 seeds x 10
denoising steps, 3 guided), the map update (metric projection, topological update, the navigator
state), TEN's forward alone, and the whole decision (everything above, as the agent runs it): the median
of --decisions decisions after --warmup untimed ones (the first calls compile and allocate: 2.3 s for the
first against ~0.1 s after), over as many episodes from random starts as that takes (the navigator's
choice, except that it does not STOP while a ghost is left: see :func:`exploring_policy`). Untrained models
unless --ckpt names a navigator run, ``shipped`` (the shipped navigator, as ``eval nav --ckpt shipped``)
or ``shipped:NAME`` (speed does not depend on the weights).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace

import numpy as np
import torch

from timing import median_seconds
from trajwp.geometry.tsdf import build_tsdf
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.predictor_config import TWPConfig
from trajwp.models.ten import TEN
from trajwp.models.twp import TWP
from trajwp.nav.actions import DiscreteAction, TrajectoryAction
from trajwp.nav.nav_state import STOP_SLOT, build_state, collate_states
from trajwp.nav.navigator import Navigator, NavigatorActingConfig
from trajwp.sim.config import CameraConfig
from trajwp.sim.embedded import EmbeddedSimulator
from trajwp.sim.episodes import Episode, Goal, InstructionVocab
from trajwp.sim.observation import observe
from trajwp.world.procedural import generate_apartment


def exploring_policy(ten):
    """TEN's choice, but never STOP while a ghost is left: a timing run needs decisions, and a navigator
    (the untrained one at its first) may stop at once on the benchmark's episode. The cost is the same
    (TEN's forward, then an argmax)."""

    def choose(state, instruction, tokens) -> int:
        batch = collate_states([state], [instruction], [tokens])
        with torch.no_grad():
            logits = ten(batch)["logits"][0].clone()
        if bool(torch.isfinite(logits[1:]).any()):
            logits[STOP_SLOT] = float("-inf")
        return int(logits.argmax())

    return choose


def navigator_models(ckpt: str | None):
    """(TWP, TEN, vocabulary, acting settings, view encoder or None) of a navigator run, of ``shipped`` /
    ``shipped:NAME`` (resolved as ``eval nav --ckpt`` resolves them), or untrained ones (None)."""
    if ckpt:
        from trajwp.models.shipped import resolve_checkpoint
        from trajwp.nav.navigator_checkpoint import load_bundle

        bundle = load_bundle(resolve_checkpoint(ckpt, "twp"))  # "shipped": the navigator eval nav runs
        return bundle.twp, bundle.ten, bundle.vocab, bundle.agent_config, bundle.view_encoder
    twp = TWP(TWPConfig(nms_threshold=-1.0)).eval()
    vocab = InstructionVocab.build(["walk out of the bedroom and stop at the sofa"])
    text = TextConfig(vocab_size=len(vocab.word_list))
    ten = TEN(TENConfig(text=text, map_feature_dim=twp.encoder.map_channels)).eval()
    return twp, ten, vocab, NavigatorActingConfig(), None


def time_decisions(agent, sim, episode, rng, text: str, decisions: int, warmup: int) -> tuple[list[float], int]:
    """Seconds of ``decisions`` whole decisions (the calls of ``agent.act`` that decide, not those that
    follow a plan already made) after ``warmup`` untimed ones, over episodes from random starts until
    there are enough; and the number of episodes."""
    times: list[float] = []
    decided = episodes = 0
    while len(times) < decisions:
        start = sim.pathfinder.random_navigable_point(rng)
        sim.reset(start, float(rng.uniform(-np.pi, np.pi)))
        agent.reset(replace(episode, start_position=tuple(start)), sim)
        episodes += 1
        while not sim.done and len(times) < decisions:
            before = agent.decisions
            began = time.perf_counter()
            output = agent.act(observe(sim, text))
            seconds = time.perf_counter() - began
            if agent.decisions > before:
                decided += 1
                if decided > warmup:
                    times.append(seconds)
            match output:
                case TrajectoryAction(points=points):
                    sim.move_along(points)
                case DiscreteAction(action=action):
                    sim.step(action)
    return times, episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument(
        "--decisions", type=int, default=30, help="whole decisions timed, after the warm-up (default 30)"
    )
    parser.add_argument("--warmup", type=int, default=3, help="untimed decisions first (default 3)")
    parser.add_argument(
        "--ckpt", default=None, help="a navigator run, shipped or shipped:NAME (default: untrained models)"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if min(args.repeats, args.decisions) < 1 or args.warmup < 0:
        parser.error("--repeats and --decisions must be >= 1, --warmup >= 0")
    torch.set_num_threads(args.threads)
    twp, ten, vocab, acting, view_encoder = navigator_models(args.ckpt)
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
    agent = Navigator(
        twp, exploring_policy(ten), acting, vocab, map_grid=grid, map_grid_cell=cell, view_encoder=view_encoder
    )
    agent.reset(episode, sim)
    text = "walk out of the bedroom and stop at the sofa"
    for _ in range(3):  # a map of a few decisions
        output = agent.act(observe(sim, text))
        if isinstance(output, TrajectoryAction):
            sim.move_along(output.points)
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
        if view_encoder is not None:  # the navigator's view encoder, on the 12 views
            results["view_encoder_ms"] = 1000 * median_seconds(
                lambda: view_encoder.concept_probabilities(rgb[0], depth[0]), args.repeats
            )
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

    # The whole decision as the agent runs it (render included), after a warm-up.
    times, episodes = time_decisions(agent, sim, episode, rng, text, args.decisions, args.warmup)
    results["decision_step_ms"] = 1000 * statistics.median(times)
    results["decisions_timed"] = len(times)
    results["decisions_warmup"] = args.warmup
    results["episodes"] = episodes
    if args.json:
        print(json.dumps(results, indent=1))
        return
    for name, value in results.items():
        print(f"{name:24s} {value:9.2f}")


if __name__ == "__main__":
    main()
