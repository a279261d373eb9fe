"""Where the navigator stops: here, or at the visited node of its largest STOP probability (DUET's
``best_visited`` rule), and how it walks back, on a straight walk down the analytic box room."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tiny_configs import TINY_TWP
from trajwp.errors import TrajwpError
from trajwp.eval.collision_sites import collision_sites
from trajwp.eval.harness import EvalConfig
from trajwp.geometry import quaternion_from_heading
from trajwp.models.twp import TWP
from trajwp.nav.episode_runner import run_episode
from trajwp.nav.navigator import Navigator, NavigatorActingConfig, TENSlotPolicy
from trajwp.nav.policies import make_policy
from trajwp.sim.config import CameraConfig
from trajwp.sim.embedded import EmbeddedSimulator
from trajwp.sim.episodes import Episode, Goal, InstructionVocab

START = (0.0, 0.0, 2.0)  # heading 0 faces -z: the decisions are made at z = 2, 1, 0, -1 ...
INSTRUCTION = "walk down the room and stop"


class StraightAhead(Navigator):
    """One candidate at every decision: the next metre straight ahead (four 0.25 m points)."""

    def _propose(self, observation, f_env, depth, rgb):
        ahead = np.outer(np.arange(1, 5) * 0.25, [0.0, 1.0])
        return [(ahead, 0)]


def first_ghost(state) -> int:
    """The first slot after STOP that is a candidate: the ghost ahead."""
    return int(np.flatnonzero(np.asarray(state["candidate_mask"])[1:])[0]) + 1


class ScriptedStops(TENSlotPolicy):
    """A TEN slot policy that plays back, one per decision, STOP (0) or the ghost ahead (1) and its
    probability of STOP."""

    def __init__(self, choices: list[int], stop_probabilities: list[float]) -> None:
        super().__init__(ten=None)
        self.script = list(zip(choices, stop_probabilities, strict=True))

    def __call__(self, state, instruction, tokens) -> int:
        choice, self.stop_probability = self.script.pop(0)
        return first_ghost(state) if choice else 0


def walk(box_room, policy, stop_rule: str, max_decisions: int = 15, record: bool = False, start=START):
    """The episode's row, the navigator, and the agent's final floor position (x, z)."""
    sim = EmbeddedSimulator(box_room, camera=CameraConfig(resolution=16, threads=1))
    episode = Episode(1, 1, "box", start, tuple(quaternion_from_heading(0.0)), INSTRUCTION, goals=(Goal((0, 0, -2)),))
    navigator = StraightAhead(
        TWP(TINY_TWP).eval(),
        policy,
        NavigatorActingConfig(stop_rule=stop_rule, max_decisions=max_decisions, guidance=False),
        InstructionVocab.build([INSTRUCTION]),
        map_grid=5,
        record=record,
    )
    row = run_episode(sim, navigator, episode, None)
    return row, navigator, sim.get_state().position[[0, 2]]


def decided_at(navigator: Navigator) -> list[float]:
    return [round(d["position"][1], 2) for d in navigator.decision_log]


def test_here_stops_where_stop_is_chosen(box_room):
    _, navigator, final = walk(box_room, ScriptedStops([1, 1, 0], [0.6, 0.1, 0.3]), "here")
    assert decided_at(navigator) == [2.0, 1.0, 0.0]
    np.testing.assert_allclose(final, [0.0, 0.0], atol=0.02)


def test_best_visited_walks_back_along_the_executed_edges_to_the_likeliest_stop(box_room):
    row, navigator, final = walk(box_room, ScriptedStops([1, 1, 0], [0.6, 0.1, 0.3]), "best_visited")
    np.testing.assert_allclose(final, [START[0], START[2]], atol=0.02)
    assert navigator.stop_scores == pytest.approx(dict(zip(navigator.topo.visited, [0.6, 0.1, 0.3], strict=True)))
    last = navigator.decision_log[-1]
    assert last["chosen"] == 0 and last["walk_back"] == len(last["trajectory"])
    walked = np.asarray(last["trajectory"])  # back over z = 1 (the middle node) to z = 2, in 0.25 m steps
    np.testing.assert_allclose(walked[:, 0], 0.0, atol=1e-6)
    np.testing.assert_allclose(walked[:, 1], np.arange(0.25, 2.01, 0.25), atol=1e-3)
    assert math.isclose(row["path_length"], 4.0, abs_tol=0.05)  # 2 m out and 2 m back
    # the walk back pairs with its decision: its collisions (none here) count as walking back
    assert collision_sites([row])["unpaired"] == 0


def test_a_walk_back_retraces_the_positions_passed_not_the_trajectory_that_ran_into_the_wall(box_room):
    start = (0.0, 0.0, -1.8)  # the metre ahead ends 0.3 m beyond the wall at z = -2.5
    row, _, final = walk(box_room, ScriptedStops([1, 0], [0.6, 0.1]), "best_visited", start=start)
    out, back = [a for a in row["actions"] if isinstance(a, dict)]
    assert out.get("collided"), "the trajectory out must run into the wall"
    assert not back.get("collided") and collision_sites([row])["walk_back"] == 0
    np.testing.assert_allclose(final, [start[0], start[2]], atol=0.02)


def test_best_visited_stays_where_its_stop_is_the_likeliest(box_room):
    _, _, final = walk(box_room, ScriptedStops([1, 1, 0], [0.2, 0.1, 0.3]), "best_visited")
    np.testing.assert_allclose(final, [0.0, 0.0], atol=0.02)


@pytest.mark.parametrize(
    ("probabilities", "stops_at"),
    [([0.2, 0.1, 0.5], 0.0), ([0.6, 0.1, 0.3], 2.0)],
)
def test_at_the_cap_best_visited_scores_the_node_it_stands_on_and_records_no_state_past_the_cap(
    box_room, probabilities, stops_at
):
    policy = ScriptedStops([1, 1, 1], probabilities)  # the third choice, a ghost, is past the cap
    _, navigator, final = walk(box_room, policy, "best_visited", max_decisions=2, record=True)
    assert decided_at(navigator) == [2.0, 1.0, 0.0] and navigator.decision_log[-1]["chosen"] == 0
    assert len(navigator.records) == 2
    np.testing.assert_allclose(final, [0.0, stops_at], atol=0.02)


def test_here_at_the_cap_stops_without_a_decision_past_it(box_room):
    _, navigator, final = walk(box_room, ScriptedStops([1, 1], [0.6, 0.1]), "here", max_decisions=2)
    assert decided_at(navigator) == [2.0, 1.0]
    np.testing.assert_allclose(final, [0.0, 0.0], atol=0.02)


@pytest.mark.parametrize(("choices", "max_decisions"), [([1, 1, 0], 15), ([1, 1], 2)])
def test_a_policy_that_scores_no_stop_stops_where_it_is_with_no_decision_past_the_cap(box_room, choices, max_decisions):
    script = iter(choices)

    def no_scores(state, instruction, tokens) -> int:  # the teacher's, --oracle-stop's: no STOP probability
        return first_ghost(state) if next(script) else 0

    _, navigator, final = walk(box_room, no_scores, "best_visited", max_decisions=max_decisions)
    assert navigator.stop_scores == {} and len(navigator.decision_log) == len(choices)
    np.testing.assert_allclose(final, [0.0, 2.0 - sum(choices)], atol=0.02)


def test_ten_slot_policy_keeps_the_softmax_probability_of_stop():
    logits = torch.log(torch.tensor([[0.2, 0.5, 0.3]]))

    class FixedTEN:
        def __call__(self, batch):
            return {"logits": logits}

    policy = TENSlotPolicy(FixedTEN())
    state = {"slot_ids": np.zeros(3, np.int64)}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("trajwp.nav.navigator.collate_states", lambda *args: {})
        assert policy(state, INSTRUCTION, np.zeros(1, np.int64)) == 1
    assert policy.stop_probability == pytest.approx(0.2)


def test_an_unknown_stop_rule_or_one_for_an_agent_that_is_no_navigator_is_refused():
    with pytest.raises(TrajwpError, match="stop_rule"):
        NavigatorActingConfig(stop_rule="nearest")
    with pytest.raises(TrajwpError, match="stop_rule"):
        EvalConfig(agent="oracle", stop_rule="best_visited")
    with pytest.raises(TrajwpError, match="--stop-rule"):
        make_policy("oracle", stop_rule="best_visited")
