"""The navigator: observe -> propose (TWP or CWP) -> map -> choose (TEN or the teacher) -> execute.

At every decision the navigator encodes the panorama once with the TWP's panorama encoder (F_env for the
node embeddings, the spatial feature maps for the metric map) and, with ``view_features``, reads what
each view holds (the concepts of :mod:`trajwp.sim.view_labels`, as the view encoder's probabilities or,
for the diagnosis only, the semantic render's labels) into the node embeddings beside F_env. It
proposes candidates, adds the current node and the candidates to the topological map and the panorama
to the metric map, builds the navigator state and lets its slot policy pick a slot:

- STOP ends the episode;
- a ghost proposed at the current node: its own truncated trajectory is executed with ``move_along``
  (every point one low-level step: planning = control);
- an older ghost: the agent first walks back along the executed edges of the graph (the positions it
  passed, the simulator's ``path``) to the ghost's front node, then executes the ghost's trajectory
  from there.

With node-centric candidates (``candidates = "cwp"``) the straight line to the waypoint is the
candidate's trajectory for the map and the navigator, and ETPNav's rotate-then-forward controller
(:class:`trajwp.nav.controllers.RotateThenForward`) drives there. After ``max_decisions`` decisions the
navigator stops (ETPNav's 15).

A decision's moves are queued as a plan (:class:`trajwp.nav.controllers.PlanExecutor`); each call of
``act`` returns the plan's next :data:`trajwp.nav.actions.NavAction`, and decides anew when the plan is
done.

The slot policy is a callable ``(state, instruction, tokens) -> slot`` (the navigator state, the
instruction's text and its tokens in the navigator's vocabulary); the default reads TEN's fused logits.
Training passes the teacher or a DAgger mixture and sets ``record`` to keep every state with its teacher
label.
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
from trajwp.nav.actions import STOP, STOP_RULES, NavAction
from trajwp.nav.controllers import DriveTo, FollowPoints, PlanExecutor
from trajwp.nav.metric_map import MetricMap
from trajwp.nav.nav_state import STOP_SLOT, build_state, collate_states
from trajwp.nav.teacher import Teacher
from trajwp.nav.topo_map import TopologicalMap
from trajwp.sim.config import STOREY_SPACING
from trajwp.sim.episodes import Episode, EpisodeError, InstructionVocab
from trajwp.sim.protocol import Simulator
from trajwp.sim.view_labels import CONCEPTS, mentioned_concepts, near_view_labels, object_concepts, view_labels

CANDIDATE_SOURCES = ("twp", "cwp")
VIEW_FEATURES = ("none", "encoder", "labels")
SlotPolicy = Callable[[dict[str, Any], str, np.ndarray], int]  # (state, instruction, tokens) -> slot


@dataclass(frozen=True)
class NavigatorActingConfig:
    """How the navigator proposes, maps and acts (a navigator run's ``config.json`` ``"agent"`` section).

    Attributes:
        candidates: "twp" (trajectory candidates, executed as they are) or "cwp" (node-centric waypoints,
            rotate-then-forward).
        guidance: the TWP's TSDF guidance at inference.
        guidance_steps, guidance_end: override the TWP's guided steps (None: its config's).
        guidance_step, guidance_substeps: override the gradient step of a guided denoising step and the
            gradient steps it is split into (None: the TWP's; issue 26's ten small steps: 5.0 and 10).
        max_decisions: decisions before the navigator stops (ETPNav's 15).
        merge_radius: the topological map's merge radius, metres (ETPNav's 0.5).
        map_extent, map_cell: the world feature map's side and cell, metres.
        tsdf: the local TSDF for the guidance.
        view_features: what each view holds, beside F_env in the node features: "none", "encoder" (the
            view encoder's concept probabilities) or "labels" (the semantic render's concepts, read from
            the scene: privileged, an upper bound for the diagnosis, never a shipped agent).
        instruction_match: with view features, add each view's concepts that the instruction names
            (:func:`trajwp.sim.view_labels.mentioned_concepts`, times the view's concepts): what a joint
            text-image embedding such as CLIP's gives a navigator from the start.
        near_radius: with view_features "labels", add a second block of concepts after the first: what
            each view sees within this many metres along the floor (the landmark the agent stands
            beside, the room it is in: :func:`trajwp.sim.view_labels.near_view_labels`), matched to the
            instruction like the first where ``instruction_match``. Privileged, for the diagnosis of
            STOP (None: no block).
        stop_threshold: STOP exactly where TEN's probability of it (the softmax of its fused logits over
            the state's candidates) is at least this, else the best ghost (None: the largest logit, STOP
            included). Above the largest logit's implicit threshold it trades stops at the goal for fewer
            early ones; below it, the other way.
        stop_rule: where the navigator stops once TEN chooses STOP or the decision cap is reached: "here",
            or "best_visited" (DUET's rule): it walks along the executed edges to the visited
            node where TEN's probability of STOP was largest (:class:`TENSlotPolicy`), the node it
            stands on included (scored at the cap too, one decision past it), and stops there. A policy
            that scores no STOP (the teacher, ``--oracle-stop``) stops where it is under either rule.
    """

    candidates: str = "twp"
    guidance: bool = True
    guidance_steps: int | None = None
    guidance_end: str | None = None
    guidance_step: float | None = None
    guidance_substeps: int | None = None
    max_decisions: int = 15
    merge_radius: float = 0.5
    map_extent: float = 40.0
    map_cell: float = 0.25
    tsdf: TSDFConfig = field(default_factory=TSDFConfig)
    view_features: str = "none"
    instruction_match: bool = False
    near_radius: float | None = None
    stop_threshold: float | None = None
    stop_rule: str = "here"

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require(self.stop_rule in STOP_RULES, owner, "stop_rule", self.stop_rule, f"one of {STOP_RULES}")
        require(
            self.candidates in CANDIDATE_SOURCES, owner, "candidates", self.candidates, f"one of {CANDIDATE_SOURCES}"
        )
        require(
            self.guidance_substeps is None or self.guidance_substeps >= 1,
            owner,
            "guidance_substeps",
            self.guidance_substeps,
            ">= 1 or None",
        )
        require(self.max_decisions >= 1, owner, "max_decisions", self.max_decisions, ">= 1")
        require(self.merge_radius > 0, owner, "merge_radius", self.merge_radius, "> 0 metres")
        require(
            self.view_features in VIEW_FEATURES, owner, "view_features", self.view_features, f"one of {VIEW_FEATURES}"
        )
        require(
            not self.instruction_match or self.view_features != "none",
            owner,
            "instruction_match",
            self.instruction_match,
            "only with view_features",
        )
        require(
            self.near_radius is None or (self.view_features == "labels" and self.near_radius > 0),
            owner,
            "near_radius",
            self.near_radius,
            "None, or > 0 metres with view_features 'labels' (no view encoder is trained for it)",
        )
        require(
            self.stop_threshold is None or 0 < self.stop_threshold < 1,
            owner,
            "stop_threshold",
            self.stop_threshold,
            "in (0, 1) or None",
        )

    @property
    def concept_blocks(self) -> int:
        """Blocks of len(CONCEPTS) columns the view features hold before any instruction match: what each
        view holds, then (with ``near_radius``) what it holds within reach; 0 without view features."""
        if self.view_features == "none":
            return 0
        return 2 if self.near_radius is not None else 1

    @property
    def semantic_width(self) -> int:
        """Node-feature columns the view features add after F_env (0 without them): the concept blocks,
        then, with ``instruction_match``, each of them times the instruction's concepts."""
        return len(CONCEPTS) * self.concept_blocks * (2 if self.instruction_match else 1)

    def near_columns(self, env_width: int) -> list[slice]:
        """The node-feature columns of the near block and of its instruction match, after ``env_width``
        F_env columns (the layout of :attr:`semantic_width`); none without ``near_radius``."""
        if self.near_radius is None:
            return []
        width = len(CONCEPTS)
        columns = [slice(env_width + width, env_width + 2 * width)]
        if self.instruction_match:
            matched = env_width + width * self.concept_blocks
            columns.append(slice(matched + width, matched + 2 * width))
        return columns


def rematched_node_features(
    node_features: np.ndarray, mentioned: np.ndarray, config: NavigatorActingConfig
) -> np.ndarray:
    """A state's node features (N, H + semantic_width) as another instruction would have made them, given
    the concepts it names (``mentioned``, (len(CONCEPTS),) from
    :func:`trajwp.sim.view_labels.mentioned_concepts`): with ``instruction_match``, the matched half of
    the view features (the last ``concept_blocks`` x len(CONCEPTS) columns: the views' concepts that the
    instruction names) is recomputed from the concept blocks before it; otherwise the features are the
    same (nothing else in them reads the instruction). Returns a new array, or ``node_features`` itself."""
    if not config.instruction_match:
        return node_features
    width = len(CONCEPTS) * config.concept_blocks
    features = np.array(node_features, copy=True)
    concepts = features[:, -2 * width : -width].astype(np.float32)
    features[:, -width:] = concepts * np.tile(mentioned, config.concept_blocks)
    return features


def navigator_logits(ten, state: dict[str, Any], instruction: str, tokens: np.ndarray) -> torch.Tensor:
    """TEN's fused logits (N,) over one state's slots (STOP at 0, -inf where a slot is no candidate)."""
    with torch.no_grad():
        return ten(collate_states([state], [instruction], [tokens]))["logits"][0]


def thresholded_choice(logits: torch.Tensor, stop_threshold: float | None) -> int:
    """The slot chosen from ``logits`` (N,): with ``stop_threshold``, STOP (slot 0) exactly where its
    softmax probability is at least the threshold, else the best ghost (STOP without one); without it,
    the largest logit."""
    if stop_threshold is None:
        return int(logits.argmax())
    if torch.softmax(logits, dim=0)[STOP_SLOT] >= stop_threshold:
        return STOP_SLOT
    ghosts = logits.clone()
    ghosts[STOP_SLOT] = float("-inf")
    return int(ghosts.argmax()) if torch.isfinite(ghosts).any() else STOP_SLOT


class TENSlotPolicy:
    """The slot policy that picks the slot of TEN's largest fused logit, or with ``stop_threshold``, STOP
    by its probability (:func:`thresholded_choice`).

    ``stop_probability`` is the softmax probability of STOP at the last state it chose in: DUET's and
    ETPNav's node stop score, which the ``best_visited`` stop rule compares across the visited nodes.
    """

    def __init__(self, ten, stop_threshold: float | None = None) -> None:
        self.ten, self.stop_threshold = ten, stop_threshold
        self.stop_probability: float | None = None

    def __call__(self, state: dict[str, Any], instruction: str, tokens: np.ndarray) -> int:
        logits = navigator_logits(self.ten, state, instruction, tokens)
        self.stop_probability = float(torch.softmax(logits, dim=0)[STOP_SLOT])
        return thresholded_choice(logits, self.stop_threshold)


class Navigator:
    """A :class:`trajwp.nav.policies.NavPolicy` over a TWP (features and candidates), a slot policy and,
    for node-centric candidates, a CWP.

    Args:
        twp: the predictor whose panorama encoder gives the navigator's features.
        policy: the slot policy, which picks a slot of a state; see :class:`TENSlotPolicy`.
        config: acting settings.
        vocab: the navigator's own vocabulary: each instruction's text is tokenised with it (an episode
            file's ``instruction_tokens`` index that file's vocabulary, not the navigator's).
        cwp: the node-centric predictor (``config.candidates == "cwp"``).
        map_grid, map_grid_cell, max_points: the navigator's metric grid and trajectory length.
        record: keep every state (with the teacher's label when ``teacher_radius`` is set) in ``records``.
        teacher_radius: the teacher's STOP radius, metres; with it, a teacher labels every state
            (``target``, and each slot's geodesic ``goal_distance``: :meth:`Teacher.goal_distances`).
        seed: the diffusion noise.
        view_encoder: the :class:`trajwp.models.view_encoder.ViewEncoder` (``view_features = "encoder"``).
        teacher_path_weight: the teacher's weight of the distance from the episode's reference path
            (:class:`trajwp.nav.teacher.Teacher`; 0: ETPNav's teacher).
    """

    def __init__(
        self,
        twp: TWP,
        policy: SlotPolicy,
        config: NavigatorActingConfig | None = None,
        vocab: InstructionVocab | None = None,
        cwp=None,
        map_grid: int = 11,
        map_grid_cell: float = 0.5,
        max_points: int = 12,
        record: bool = False,
        teacher_radius: float | None = None,
        seed: int = 0,
        view_encoder=None,
        teacher_path_weight: float = 0.0,
    ) -> None:
        self.config = cfg = config or NavigatorActingConfig()
        if cfg.candidates == "cwp" and cwp is None:
            raise TrajwpError("the cwp agent needs a CWP checkpoint (the node-centric waypoints)")
        if cfg.view_features == "encoder" and view_encoder is None:
            raise TrajwpError("view_features 'encoder' needs a view encoder (trajwp train encoder)")
        self.view_encoder = view_encoder
        self.twp, self.cwp, self.policy = twp, cwp, policy
        if vocab is None:
            raise TrajwpError("the navigator needs its vocabulary (a navigator run's vocab.json)")
        self.vocab = vocab
        self.map_grid, self.map_grid_cell, self.max_points = map_grid, map_grid_cell, max_points
        self.record, self.teacher_radius, self.teacher_path_weight = record, teacher_radius, teacher_path_weight
        self.generator = torch.Generator().manual_seed(seed)
        self.records: list[dict[str, Any]] = []
        self.teacher: Teacher | None = None
        # the TWP's guidance with this navigator's overrides, passed per call: a shared TWP stays as it is
        overrides = {
            "steps": cfg.guidance_steps,
            "end": cfg.guidance_end,
            "step": cfg.guidance_step,
            "substeps": cfg.guidance_substeps,
        }
        self.guidance = replace(twp.config.guidance, **{k: v for k, v in overrides.items() if v is not None})

    # -- episode --------------------------------------------------------------------------------

    def reset(self, episode: Episode, simulator: Simulator) -> None:
        if not episode.instruction_text.strip():
            raise EpisodeError(f"episode {episode.episode_id}: the instruction is empty")
        self.episode = episode
        self.instruction = episode.instruction_text
        self.tokens = np.asarray(self.vocab.encode(episode.instruction_text), np.int64)
        # the instruction's concepts, once per concept block (the match multiplies every block by them)
        self._mentioned = (
            np.tile(mentioned_concepts(episode.instruction_text), self.config.concept_blocks)
            if self.config.instruction_match
            else None
        )
        self.camera = simulator.camera
        state = simulator.get_state()
        self.topo = TopologicalMap(self.config.merge_radius)
        self._start_height = float(state.position[1])
        self._maps: dict[int, MetricMap] = {}
        self.decisions = 0
        self.stop_scores: dict[int, float] = {}  # visited node id -> TEN's probability of STOP there
        self._stopping = False  # walking to the visited node it stops at (stop_rule "best_visited")
        self._plan = PlanExecutor()
        self._simulator = simulator  # its path: the positions the agent passed, the edges' executed paths
        self._path_start = 0  # the index in simulator.path of the position of the last decision
        self._position = state.position.copy()
        self.records = []
        self.decision_log: list[dict[str, Any]] = []
        if self.teacher_radius is not None:
            route = np.asarray(episode.reference_path) if self.teacher_path_weight else None
            self.teacher = Teacher(
                simulator.pathfinder, episode.goal_position, self.teacher_radius, route, self.teacher_path_weight
            )
        if self.config.view_features == "labels":
            scene = getattr(simulator, "scene", None)
            if scene is None or not scene.objects:
                raise TrajwpError(
                    "view_features 'labels' reads the scene's semantics: it needs the embedded backend and a "
                    "scene with objects"
                )
            self._concepts = object_concepts(scene)

    @property
    def metric(self) -> MetricMap:
        """The metric map of the storey the agent is on (one per storey, each centred where the agent
        first reached it; storeys are about 3 m apart, as MP3D's and the two-storey homes')."""
        storey = round((float(self._position[1]) - self._start_height) / STOREY_SPACING)
        if storey not in self._maps:
            self._maps[storey] = MetricMap(
                self._position[[0, 2]], self.twp.encoder.map_channels, self.config.map_extent, self.config.map_cell
            )
        return self._maps[storey]

    def act(self, observation: dict[str, Any]) -> NavAction:
        """The plan's next action; a new decision when the plan is done (again while a decision's plan
        yields nothing: its waypoint already reached)."""
        pose = np.asarray(observation["pose"], np.float64)
        self._position = pose[:3]
        xz, heading = pose[[0, 2]], float(pose[3])
        collided = bool(observation.get("collided", False))
        while True:
            action = self._plan.next_action(xz, heading, collided)
            if action is not None:
                return action
            if self._decide(observation, xz, heading):
                return STOP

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

    def view_node_features(
        self, observation: dict[str, Any], f_env: torch.Tensor, depth: np.ndarray, rgb: torch.Tensor
    ) -> torch.Tensor:
        """(12, H + semantic_width) float32: each view's F_env, then what it holds (``view_features``);
        ``rgb`` (1, 12, S, S, 3) and ``depth`` (12, S, S) m as :meth:`_encode` gave them."""
        kind = self.config.view_features
        if kind == "none":
            return f_env[0]
        if kind == "labels":
            rendered = np.asarray(observation["semantic"])
            semantic = view_labels(rendered, self._concepts)
            if self.config.near_radius is not None:
                near = near_view_labels(rendered, depth, self._concepts, self.config.near_radius, self.camera.hfov_deg)
                semantic = np.concatenate([semantic, near], axis=1)
        else:
            with torch.no_grad():
                semantic = self.view_encoder.concept_probabilities(rgb[0], torch.from_numpy(depth)).numpy()
        semantic = semantic.astype(np.float32)
        if self.config.instruction_match:
            semantic = np.concatenate([semantic, semantic * self._mentioned], axis=1)
        return torch.cat([f_env[0], torch.from_numpy(semantic)], dim=1)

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
        candidates = self.twp.candidates(
            f_env, tsdf, cfg.tsdf.size, cfg.guidance, self.generator, guidance_config=self.guidance
        )[0]
        return [(c.points, c.direction_bin) for c in candidates if len(c.points)]

    def _decide(self, observation: dict[str, Any], xz: np.ndarray, heading: float) -> bool:
        """One decision: True for STOP, else the chosen ghost's moves are queued on the plan."""
        if self._stopping:
            return True
        self.decisions += 1
        capped = self.decisions > self.config.max_decisions
        if capped and not self._stops_at_best():
            return True
        f_env, spatial, depth, rgb = self._encode(observation)
        views = self.view_node_features(observation, f_env, depth, rgb)
        self.metric.add_panorama(spatial[0].numpy(), depth, xz, heading, self.camera.hfov_deg)
        passed = self._simulator.path[self._path_start :]
        self._path_start += len(passed) - 1
        executed = np.asarray(passed, np.float64)[:, [0, 2]]
        self.topo.add_visited(xz, views.mean(dim=0).numpy(), executed, height=float(self._position[1]))
        candidates_world = []
        for points, direction_bin in self._propose(observation, f_env, depth, rgb):
            world = egocentric_to_world(points, xz, heading)
            view = int(view_of_direction(torch.tensor(direction_bin)))
            self.topo.add_candidate(world, views[view].numpy(), self.metric.sample(world)[0])
            candidates_world.append(world.round(3).tolist())
        state = build_state(self.topo, self.metric, xz, heading, self.map_grid, self.map_grid_cell, self.max_points)
        if self.teacher is not None:
            distances = self.teacher.goal_distances(state, self.topo, self._position)
            state["target"] = self.teacher.choose_from(state, self.teacher.choice_costs(state, self.topo, distances))
            state["goal_distance"] = distances.astype(np.float32)
        slot = int(self.policy(state, self.instruction, self.tokens))
        if isinstance(self.policy, TENSlotPolicy):
            self.stop_scores[self.topo.current] = self.policy.stop_probability
        if capped:  # the decision past the cap only scores the node it stands on: it stops
            slot = STOP_SLOT
        elif self.record:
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
            return self._stop()
        ghost_id = int(state["slot_ids"][slot])
        route, front = self.topo.route_to_ghost(ghost_id)
        back = [self.topo.edge_path(a, b) for a, b in itertools.pairwise(route)]
        back_points = np.vstack(back) if back else np.zeros((0, 2))
        trajectory = self.topo.ghosts[ghost_id].trajectories[front]
        self.topo.remove_ghost(ghost_id)
        self.decision_log[-1]["trajectory"] = np.vstack([back_points, trajectory]).round(3).tolist()
        self.decision_log[-1]["walk_back"] = len(back_points)  # its first points retrace executed edges
        if self.config.candidates == "cwp":
            self._plan.extend([FollowPoints(back_points)] if len(back_points) else [])
            self._plan.extend([DriveTo(trajectory[-1])])
        else:
            self._plan.extend([FollowPoints(np.vstack([back_points, trajectory]))])
        return False

    def _stops_at_best(self) -> bool:
        """Whether the ``best_visited`` rule applies: it is the rule, and the policy scores STOP."""
        return self.config.stop_rule == "best_visited" and isinstance(self.policy, TENSlotPolicy)

    def _stop(self) -> bool:
        """STOP is chosen: True to stop where the agent stands. Under the ``best_visited`` rule, where
        another visited node has a larger STOP score than this one, the walk there along the executed
        edges is queued instead (the decision's ``trajectory``, all of it ``walk_back``) and the agent
        stops on arrival."""
        here = self.topo.current
        if not self._stops_at_best() or here not in self.stop_scores:
            return True
        best = max(self.stop_scores, key=self.stop_scores.__getitem__)
        if self.stop_scores[best] <= self.stop_scores[here]:
            return True
        route = self.topo.route_between_visited(here, best)
        walk = np.vstack([self.topo.edge_path(a, b) for a, b in itertools.pairwise(route)])
        self.decision_log[-1] |= {"trajectory": walk.round(3).tolist(), "walk_back": len(walk)}
        self._plan.extend([FollowPoints(walk)])
        self._stopping = True
        return False
