"""The navigation policy interface and the baselines that calibrate the metrics.

A navigation policy drives the agent (the simulated body) through an episode: it is reset with the
episode (and the simulator, which only privileged policies such as the oracle may query) and then acts
on observations, returning a :data:`trajwp.nav.actions.NavAction`: a low-level action
(:class:`~trajwp.nav.actions.DiscreteAction`: 0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT) or a
trajectory to execute (:class:`~trajwp.nav.actions.TrajectoryAction`: (K, 3) world points or (K, 2)
floor points (x, z), each point one low-level step; see ``Simulator.move_along``).

The command line names them with ``--agent`` (``oracle``, ``random``, ``forward`` and the navigators of
:data:`NAVIGATOR_POLICIES`); ``summary.json`` keeps that name as its ``"agent"``.

Observation dict: ``rgb`` (12, N, N, 3) uint8, ``depth`` (12, N, N) float32 metres, ``instruction``
(text), ``instruction_tokens`` (200,) int, ``pose`` [x, y, z, heading] (metres, radians).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from trajwp.errors import TrajwpError
from trajwp.nav.actions import STOP, DiscreteAction, NavAction
from trajwp.sim.agent import Action
from trajwp.sim.episodes import Episode
from trajwp.sim.oracle import ShortestPathFollower
from trajwp.sim.protocol import Simulator


@runtime_checkable
class NavPolicy(Protocol):
    """What the episode runner runs."""

    def reset(self, episode: Episode, simulator: Simulator) -> None: ...

    def act(self, observation: dict[str, Any]) -> NavAction: ...


class OraclePolicy:
    """Follows the shortest path to the goal (privileged: it reads the goal and the navigable space)."""

    def __init__(self, seed: int = 0) -> None:
        self._follower: ShortestPathFollower | None = None
        self._sim: Simulator | None = None

    def reset(self, episode: Episode, simulator: Simulator) -> None:
        self._sim = simulator
        self._follower = ShortestPathFollower(simulator.pathfinder, episode.goal_position, simulator.agent_config)  # type: ignore[arg-type]

    def act(self, observation: dict[str, Any]) -> NavAction:
        assert self._follower is not None and self._sim is not None
        return DiscreteAction(self._follower.next_action(self._sim.get_state()))


class RandomPolicy:
    """Samples actions with VLN-CE's random-agent probabilities (STOP 0.02, FORWARD 0.68, LEFT 0.15,
    RIGHT 0.15)."""

    PROBABILITIES = (0.02, 0.68, 0.15, 0.15)

    def __init__(self, seed: int = 0) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self, episode: Episode, simulator: Simulator) -> None:
        self._rng = np.random.default_rng([int(self._rng.integers(2**31)), episode.episode_id])

    def act(self, observation: dict[str, Any]) -> NavAction:
        return DiscreteAction(self._rng.choice(4, p=self.PROBABILITIES))


class ForwardPolicy:
    """VLN-CE's hand-crafted baseline: turn to a random heading, walk ``forward_steps`` forward, STOP.

    Args:
        forward_steps: forward steps before stopping (VLN-CE: the train split's mean, 37 on R2R-CE).
    """

    def __init__(self, seed: int = 0, forward_steps: int = 37) -> None:
        self._rng = np.random.default_rng(seed)
        self.forward_steps = forward_steps
        self._plan: list[DiscreteAction] = []

    def reset(self, episode: Episode, simulator: Simulator) -> None:
        turns = int(self._rng.integers(24))
        self._plan = (
            [DiscreteAction(Action.TURN_LEFT)] * turns
            + [DiscreteAction(Action.MOVE_FORWARD)] * self.forward_steps
            + [STOP]
        )

    def act(self, observation: dict[str, Any]) -> NavAction:
        return self._plan.pop(0) if self._plan else STOP


POLICIES: dict[str, type] = {"oracle": OraclePolicy, "random": RandomPolicy, "forward": ForwardPolicy}

# The navigators (§5.3, Table 4), each from a navigator run (``--ckpt``): how it proposes and acts.
NAVIGATOR_POLICIES: dict[str, dict[str, Any]] = {
    "twp": {"candidates": "twp", "guidance": True},
    "twp-no-ten": {"candidates": "twp", "guidance": True},
    "twp-no-guidance": {"candidates": "twp", "guidance": False},
    "cwp": {"candidates": "cwp", "guidance": False},
}
POLICY_NAMES = (*POLICIES, *NAVIGATOR_POLICIES)


def teacher_choice(state: dict[str, Any], instruction: str, tokens: Any) -> int:
    """The slot policy that takes the teacher's label of each state (``--teacher``)."""
    return int(state["target"])


def erring_teacher_choice(errors: float, seed: int):
    """The slot policy of ``--teacher --teacher-errors P``: at each decision, with probability ``errors``
    (a seeded draw), another of the state's candidates (STOP or a ghost) drawn uniformly instead of the
    teacher's label; the label where it is the only candidate."""
    rng = np.random.default_rng(seed)

    def choose(state: dict[str, Any], instruction: str, tokens: Any) -> int:
        label = int(state["target"])
        others = np.flatnonzero(np.asarray(state["candidate_mask"]))
        others = others[others != label]
        if rng.random() < errors and len(others):
            return int(rng.choice(others))
        return label

    return choose


def oracle_stop_choice(ten: Any):
    """The slot policy of ``--oracle-stop``: STOP where the teacher stops (within its radius of the goal),
    and elsewhere TEN's best ghost, its STOP never taken. It separates choosing where to go from
    knowing when to stop."""
    from trajwp.nav.nav_state import STOP_SLOT
    from trajwp.nav.navigator import navigator_logits

    def choose(state: dict[str, Any], instruction: str, tokens: Any) -> int:
        if int(state["target"]) == STOP_SLOT:
            return STOP_SLOT
        logits = navigator_logits(ten, state, instruction, tokens)
        logits[STOP_SLOT] = float("-inf")
        return int(logits.argmax())  # (no ghost at all: every logit -inf, slot 0, STOP)

    return choose


_BUNDLES: dict[tuple, Any] = {}


GUIDANCE_OVERRIDES = ("guidance_steps", "guidance_end", "guidance_step", "guidance_substeps")


def _navigator_bundle(name: str, checkpoint: str, guidance: dict[str, Any], given: dict[str, Any]):
    """The bundle of a navigator, loaded once per process and kept; ``guidance`` holds a value for each of
    the :data:`GUIDANCE_OVERRIDES` fields of its acting config and ``given`` one for ``max_decisions``,
    ``stop_threshold`` and ``stop_rule``: each overrides the run's own setting when not None (where the
    run's is None too, the TWP's guidance applies)."""
    from trajwp.nav.navigator_checkpoint import load_bundle

    key = (name, str(checkpoint), tuple(guidance.items()), tuple(given.items()))
    if key not in _BUNDLES:
        bundle = load_bundle(checkpoint)
        overrides = {field_name: value for field_name, value in (guidance | given).items() if value is not None}
        acting = replace(bundle.agent_config, **NAVIGATOR_POLICIES[name], **overrides)
        ten = bundle.ten.config
        if name == "twp-no-ten" and (ten.trajectory_embedding or ten.trajectory_to_cell):
            raise TrajwpError(
                f"--ckpt {checkpoint}: agent 'twp-no-ten' needs a navigator trained without the trajectory embedding "
                "(trajectory_embedding: false, trajectory_to_cell: false)"
            )
        if name == "cwp" and bundle.cwp is None:
            raise TrajwpError(f"--ckpt {checkpoint}: agent 'cwp' needs a navigator run that names a CWP checkpoint")
        _BUNDLES.clear()  # one navigator per process at a time
        _BUNDLES[key] = replace(bundle, agent_config=acting)
    return _BUNDLES[key]


def make_policy(
    name: str,
    seed: int = 0,
    checkpoint: str | None = None,
    guidance_steps: int | None = None,
    guidance_end: str | None = None,
    teacher: bool = False,
    max_decisions: int | None = None,
    oracle_stop: bool = False,
    guidance_step: float | None = None,
    guidance_substeps: int | None = None,
    teacher_errors: float = 0.0,
    stop_threshold: float | None = None,
    teacher_path_weight: float = 0.0,
    stop_rule: str | None = None,
    **kwargs: Any,
) -> NavPolicy:
    """A navigation policy by its ``--agent`` name: one of :data:`POLICIES`, or a navigator of
    :data:`NAVIGATOR_POLICIES` loaded from the navigator run ``checkpoint``, acting as the run says (with
    the guidance (its guided steps, their end, gradient step and substeps) and the decision cap
    overridden when given; with ``teacher``, choosing as its teacher does, or erring at ``teacher_errors`` of its
    decisions: :func:`erring_teacher_choice`, keeping to the reference path by ``teacher_path_weight``
    (:class:`trajwp.nav.teacher.Teacher`); with ``oracle_stop``, stopping as its teacher does:
    :func:`oracle_stop_choice`; ``stop_threshold`` and ``stop_rule`` override its run's, see
    :class:`trajwp.nav.navigator.NavigatorActingConfig`)."""
    if name in NAVIGATOR_POLICIES:
        if checkpoint is None:
            raise TrajwpError(f"agent {name!r} needs --ckpt: a navigator run folder of 'trajwp train ten'")
        guided = (guidance_steps, guidance_end, guidance_step, guidance_substeps)
        guidance = dict(zip(GUIDANCE_OVERRIDES, guided, strict=True))
        given = {"max_decisions": max_decisions, "stop_threshold": stop_threshold, "stop_rule": stop_rule}
        bundle = _navigator_bundle(name, checkpoint, guidance, given)
        if teacher:
            choice = erring_teacher_choice(teacher_errors, seed) if teacher_errors > 0 else teacher_choice
            return bundle.navigator(
                choice, teacher_radius=bundle.teacher_radius, seed=seed, teacher_path_weight=teacher_path_weight
            )
        if oracle_stop:
            return bundle.navigator(oracle_stop_choice(bundle.ten), teacher_radius=bundle.teacher_radius, seed=seed)
        return bundle.navigator(seed=seed)
    flags = (
        ("--teacher", teacher),
        ("--oracle-stop", oracle_stop),
        ("--stop-threshold", stop_threshold),
        ("--stop-rule", stop_rule),
    )
    for flag, used in flags:
        if used:
            raise TrajwpError(
                f"{flag}: agent {name!r} is not a navigator (choose from {', '.join(NAVIGATOR_POLICIES)})"
            )
    if name not in POLICIES:
        raise TrajwpError(f"unknown agent {name!r} (choose from: {', '.join(POLICY_NAMES)})")
    return POLICIES[name](seed=seed, **kwargs)
