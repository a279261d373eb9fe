"""The navigating agent: observe -> propose (TWP or CWP) -> map -> choose (TEN or the teacher) -> execute.

At every decision the agent encodes the panorama once with the TWP's panorama encoder (F_env for the
node embeddings, the spatial feature maps for the metric map), proposes candidates, adds the current
node and the candidates to the topological map and the panorama to the metric map, builds the
navigator state and lets its policy pick a slot:

- STOP ends the episode;
- a ghost proposed at the current node: its own truncated trajectory is executed with ``move_along``
  (every point one low-level step: planning = control);
- an older ghost: the agent first walks back along the executed edges of the graph to the ghost's
  front node, then executes the ghost's trajectory from there.

With node-centric candidates (``candidates = "cwp"``) the straight line to the waypoint is the
candidate's trajectory for the map and the navigator, and ETPNav's rotate-then-forward controller
(:class:`trajwp.nav.controllers.RotateThenForward`) drives there. After ``max_decisions`` decisions the
agent stops (ETPNav's 15).

The policy is a callable ``(state, agent) -> slot``; the default reads TEN's fused logits. Training
passes the teacher or a DAgger mixture and sets ``record`` to keep every state with its teacher label.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch

from trajwp.errors import TrajwpError, require, require_finite_fields
from trajwp.geometry.polar import egocentric_to_world, polar_bin_of
from trajwp.geometry.polyline import straight_line_path
from trajwp.geometry.tsdf import TSDFConfig, build_tsdf
from trajwp.models.twp import TWP, view_of_direction
from trajwp.nav.controllers import RotateThenForward
from trajwp.nav.metric_map import WorldFeatureMap
from trajwp.nav.nav_state import STOP_SLOT, build_state, collate_states
from trajwp.nav.teacher import Teacher
from trajwp.nav.topo_map import TopologicalMap
from trajwp.sim.agent import Action
from trajwp.sim.episodes import Episode, EpisodeError, InstructionVocab
from trajwp.sim.protocol import Simulator

CANDIDATE_SOURCES = ("twp", "cwp")
STOREY_SPACING = 3.0  # metres between storeys: the metric map is kept per storey
Policy = Callable[[dict[str, Any], "NavigatorAgent"], int]


@dataclass(frozen=True)
class NavigatorAgentConfig:
    """How the agent proposes, maps and acts.

    Attributes:
        candidates: "twp" (trajectory candidates, executed as they are) or "cwp" (node-centric waypoints,
            rotate-then-forward).
        guidance: the TWP's TSDF guidance at inference.
        guidance_steps, guidance_end: override the TWP's guided steps (None: its config's).
        max_decisions: decisions before the agent stops (ETPNav's 15).
        merge_radius: the topological map's merge radius, metres (ETPNav's 0.5).
        map_extent, map_cell: the world feature map's side and cell, metres.
        tsdf: the local TSDF for the guidance.
    """

    candidates: str = "twp"
    guidance: bool = True
    guidance_steps: int | None = None
    guidance_end: str | None = None
    max_decisions: int = 15
    merge_radius: float = 0.5
    map_extent: float = 40.0
    map_cell: float = 0.25
    tsdf: TSDFConfig = field(default_factory=TSDFConfig)

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require(
            self.candidates in CANDIDATE_SOURCES, owner, "candidates", self.candidates, f"one of {CANDIDATE_SOURCES}"
        )
        require(self.max_decisions >= 1, owner, "max_decisions", self.max_decisions, ">= 1")
        require(self.merge_radius > 0, owner, "merge_radius", self.merge_radius, "> 0 metres")


def navigator_policy(ten) -> Policy:
    """The policy that picks the slot of TEN's largest fused logit."""

    def choose(state: dict[str, Any], agent: NavigatorAgent) -> int:
        batch = collate_states([state], [agent.instruction], [agent.tokens])
        with torch.no_grad():
            return int(ten(batch)["logits"][0].argmax())

    return choose


class NavigatorAgent:
    """A :class:`trajwp.nav.agents.NavAgent` over a TWP (features and candidates), a policy and, for
    node-centric candidates, a CWP.

    Args:
        twp: the predictor whose panorama encoder gives the navigator's features.
        policy: picks a slot of a state; see :func:`navigator_policy`.
        config: acting settings.
        vocab: the navigator's own vocabulary: each instruction's text is tokenised with it (an episode
            file's ``instruction_tokens`` index that file's vocabulary, not the navigator's).
        cwp: the node-centric predictor (``config.candidates == "cwp"``).
        map_grid, map_grid_cell, max_points: the navigator's metric grid and trajectory length.
        record: keep every state (with the teacher's label when ``teacher`` is set) in ``records``.
        teacher_radius: the teacher's STOP radius, metres; a teacher is made at reset when recording.
        seed: the diffusion noise.
    """

    def __init__(
        self,
        twp: TWP,
        policy: Policy,
        config: NavigatorAgentConfig | None = None,
        vocab: InstructionVocab | None = None,
        cwp=None,
        map_grid: int = 11,
        map_grid_cell: float = 0.5,
        max_points: int = 12,
        record: bool = False,
        teacher_radius: float | None = None,
        seed: int = 0,
    ) -> None:
        self.config = cfg = config or NavigatorAgentConfig()
        if cfg.candidates == "cwp" and cwp is None:
            raise TrajwpError("the cwp agent needs a CWP checkpoint (the node-centric waypoints)")
        self.twp, self.cwp, self.policy = twp, cwp, policy
        if vocab is None:
            raise TrajwpError("the navigator agent needs its vocabulary (a navigator run's vocab.json)")
        self.vocab = vocab
        self.map_grid, self.map_grid_cell, self.max_points = map_grid, map_grid_cell, max_points
        self.record, self.teacher_radius = record, teacher_radius
        self.generator = torch.Generator().manual_seed(seed)
        self.records: list[dict[str, Any]] = []
        self.teacher: Teacher | None = None
        if cfg.guidance_steps is not None or cfg.guidance_end is not None:
            guidance = replace(
                twp.config.guidance,
                steps=twp.config.guidance.steps if cfg.guidance_steps is None else cfg.guidance_steps,
                end=twp.config.guidance.end if cfg.guidance_end is None else cfg.guidance_end,
            )
            twp.config = replace(twp.config, guidance=guidance)

    # -- episode --------------------------------------------------------------------------------

    def reset(self, episode: Episode, simulator: Simulator) -> None:
        if not episode.instruction_text.strip():
            raise EpisodeError(f"episode {episode.episode_id}: the instruction is empty")
        self.episode = episode
        self.instruction = episode.instruction_text
        self.tokens = np.asarray(self.vocab.encode(episode.instruction_text), np.int64)
        self.camera = simulator.camera
        state = simulator.get_state()
        self.topo = TopologicalMap(self.config.merge_radius)
        self._start_height = float(state.position[1])
        self._maps: dict[int, WorldFeatureMap] = {}
        self.decisions = 0
        self._plan: list[tuple[str, np.ndarray]] = []
        self._controller: RotateThenForward | None = None
        self._last_path: np.ndarray | None = None
        self._position = state.position.copy()
        self.records = []
        self.decision_log: list[dict[str, Any]] = []
        if self.record and self.teacher_radius is not None:
            self.teacher = Teacher(simulator.pathfinder, episode.goal_position, self.teacher_radius)

    @property
    def metric(self) -> WorldFeatureMap:
        """The metric map of the storey the agent is on (one per storey, each centred where the agent
        first reached it; storeys are about 3 m apart, as MP3D's and the two-storey homes')."""
        storey = round((float(self._position[1]) - self._start_height) / STOREY_SPACING)
        if storey not in self._maps:
            self._maps[storey] = WorldFeatureMap(
                self._position[[0, 2]], self.twp.encoder.map_channels, self.config.map_extent, self.config.map_cell
            )
        return self._maps[storey]

    def act(self, observation: dict[str, Any]):
        pose = np.asarray(observation["pose"], np.float64)
        self._position = pose[:3]
        xz, heading = pose[[0, 2]], float(pose[3])
        while True:
            if self._controller is not None:
                action = self._controller.next_action(xz, heading, bool(observation.get("collided", False)))
                if action is not None:
                    return action
                self._controller = None
            if not self._plan:
                return self._decide(observation, xz, heading)
            kind, value = self._plan.pop(0)
            if kind == "points":
                return value
            self._controller = RotateThenForward(value)

    # -- one decision ---------------------------------------------------------------------------

    def _encode(self, observation: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor, np.ndarray, torch.Tensor]:
        """F_env (1, 12, H), the spatial maps (1, 12, C, h, w), the depth (12, S, S) m and the RGB (1, 12,
        S, S, 3) tensor (for the CWP)."""
        depth = np.asarray(observation["depth"], np.float32)
        rgb = torch.from_numpy(np.ascontiguousarray(observation["rgb"]))[None]
        with torch.no_grad():
            f_env, spatial = self.twp.encoder.forward_spatial(
                rgb if self.twp.encoder.rgb is not None else None, torch.from_numpy(depth)[None]
            )
        return f_env, spatial, depth, rgb

    def _propose(
        self, observation: dict[str, Any], f_env: torch.Tensor, depth: np.ndarray, rgb: torch.Tensor
    ) -> list[tuple[np.ndarray, int]]:
        """Candidates as (egocentric points (k, 2), direction bin) at the observation's pose."""
        cfg = self.config
        if cfg.candidates == "cwp":
            uses_rgb = self.cwp.config.encoder.rgb != "none"
            waypoints = self.cwp.predict_waypoints(rgb if uses_rgb else None, torch.from_numpy(depth)[None])[0]
            return [(straight_line_path(w), int(polar_bin_of(w)[0])) for w in waypoints]
        tsdf = None
        if cfg.guidance:
            local = build_tsdf(depth, self.camera.hfov_deg, self.camera.height, cfg.tsdf)
            tsdf = torch.from_numpy(local.values)[None]
        candidates = self.twp.candidates(f_env, tsdf, cfg.tsdf.size, cfg.guidance, self.generator)[0]
        return [(c.points, c.direction_bin) for c in candidates if len(c.points)]

    def _decide(self, observation: dict[str, Any], xz: np.ndarray, heading: float):
        self.decisions += 1
        if self.decisions > self.config.max_decisions:
            return int(Action.STOP)
        f_env, spatial, depth, rgb = self._encode(observation)
        self.metric.add_panorama(spatial[0].numpy(), depth, xz, heading, self.camera.hfov_deg)
        self.topo.add_visited(xz, f_env[0].mean(dim=0).numpy(), self._last_path, height=float(self._position[1]))
        candidates_world = []
        for points, direction_bin in self._propose(observation, f_env, depth, rgb):
            world = egocentric_to_world(points, xz, heading)
            view = int(view_of_direction(torch.tensor(direction_bin)))
            self.topo.add_candidate(world, f_env[0, view].numpy(), self.metric.sample(world)[0])
            candidates_world.append(world.round(3).tolist())
        state = build_state(self.topo, self.metric, xz, heading, self.map_grid, self.map_grid_cell, self.max_points)
        if self.teacher is not None:
            state["target"] = self.teacher.choose(state, self.topo, self._position)
        slot = int(self.policy(state, self))
        if self.record:
            self.records.append(state)
        self.decision_log.append(
            {
                "position": xz.round(3).tolist(),
                "candidates": candidates_world,
                "ghosts": [g.position.round(3).tolist() for g in self.topo.ghosts.values()],
                "chosen": int(slot),
            }
        )
        if slot == STOP_SLOT:
            return int(Action.STOP)
        ghost_id = int(state["slot_ids"][slot])
        route, front = self.topo.route_to_ghost(ghost_id)
        back = [self.topo.edge_path(a, b) for a, b in itertools.pairwise(route)]
        back_points = np.vstack(back) if back else np.zeros((0, 2))
        trajectory = self.topo.ghosts[ghost_id].trajectories[front]
        self.topo.remove_ghost(ghost_id)
        self._last_path = np.vstack([xz[None], back_points, trajectory])
        self.decision_log[-1]["trajectory"] = self._last_path[1:].round(3).tolist()
        if self.config.candidates == "cwp":
            if len(back_points):
                self._plan.append(("points", back_points))
            self._plan.append(("waypoint", trajectory[-1]))
            return self.act(observation)
        return np.vstack([back_points, trajectory])
