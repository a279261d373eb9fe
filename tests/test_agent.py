"""The agent: VLN-CE actions, collisions with and without sliding, limits, trajectories, teleport."""

import math

import numpy as np
import pytest

from trajwp.errors import NavigationError
from trajwp.geometry import heading_direction
from trajwp.sim.agent import Action, Agent, AgentState, parse_action
from trajwp.sim.config import AgentConfig
from trajwp.sim.pathfinder import PathFinder


@pytest.fixture(scope="module")
def box_pathfinder(box_room):
    return PathFinder(box_room)


def test_forward_moves_a_quarter_metre_along_the_heading(box_pathfinder):
    agent = Agent(box_pathfinder)
    agent.reset([0.0, 0.0, 0.0], math.radians(30.0))
    collided = agent.step(Action.MOVE_FORWARD)
    assert not collided and not agent.previous_step_collided
    moved = agent.state.position[[0, 2]]
    np.testing.assert_allclose(moved, 0.25 * heading_direction(math.radians(30.0)), atol=1e-9)
    assert agent.steps_taken == 1 and agent.path_length == pytest.approx(0.25)


@pytest.mark.parametrize("turn", [Action.TURN_LEFT, Action.TURN_RIGHT])
def test_twenty_four_turns_come_back_to_the_start_heading(box_pathfinder, turn):
    agent = Agent(box_pathfinder)
    agent.reset([0.0, 0.0, 0.0], 0.4)
    headings = []
    for _ in range(24):
        agent.step(turn)
        headings.append(agent.state.heading)
    assert math.cos(agent.state.heading - 0.4) == pytest.approx(1.0, abs=1e-12)
    sign = 1 if turn == Action.TURN_LEFT else -1
    assert math.remainder(headings[0] - 0.4, 2 * math.pi) == pytest.approx(sign * math.radians(15.0))
    np.testing.assert_array_equal(agent.state.position, [0.0, 0.0, 0.0])


def test_sliding_along_a_wall(box_pathfinder):
    # Facing 45° between -z and +x... here between +x (the wall at x = 2) and -z, near the wall.
    agent = Agent(box_pathfinder)
    start = np.array([1.7, 0.0, 0.0])
    heading = math.radians(-45.0)  # direction (sin45, -cos45): towards +x and -z
    agent.reset(start, heading)
    for _ in range(4):
        agent.step(Action.MOVE_FORWARD)
    end = agent.state.position
    assert agent.collisions >= 1 and agent.previous_step_collided
    assert end[0] < 2.0 - AgentConfig().radius  # never through the wall
    assert start[2] - end[2] > 0.5  # slid along it, towards -z
    assert box_pathfinder.is_navigable(end)


def test_without_sliding_the_agent_stops_at_the_wall(box_pathfinder):
    agent = Agent(box_pathfinder, AgentConfig(allow_sliding=False))
    agent.reset([1.7, 0.0, 0.0], math.radians(-45.0))
    for _ in range(4):
        agent.step(Action.MOVE_FORWARD)
    first_blocked = agent.state.position.copy()
    agent.step(Action.MOVE_FORWARD)
    np.testing.assert_allclose(agent.state.position, first_blocked)
    assert agent.previous_step_collided


def test_stop_and_the_step_limit_end_the_episode(box_pathfinder):
    agent = Agent(box_pathfinder, AgentConfig(max_steps=5))
    agent.reset([0.0, 0.0, 0.0], 0.0)
    for _ in range(5):
        agent.step(Action.TURN_LEFT)
    assert agent.done and not agent.called_stop
    with pytest.raises(NavigationError, match="5-step limit"):
        agent.step(Action.TURN_LEFT)
    agent.reset([0.0, 0.0, 0.0], 0.0)
    agent.step("stop")
    assert agent.done and agent.called_stop and agent.steps_taken == 1
    with pytest.raises(NavigationError, match="STOP was called"):
        agent.step(1)


def test_default_step_limit_is_500():
    assert AgentConfig().max_steps == 500


@pytest.mark.parametrize("bad", [7, "JUMP", None, -1])
def test_unknown_actions_are_rejected(bad):
    with pytest.raises(NavigationError, match="unknown action"):
        parse_action(bad)


def test_action_ids_match_r2r_ce():
    assert [parse_action(i) for i in range(4)] == [
        Action.STOP,
        Action.MOVE_FORWARD,
        Action.TURN_LEFT,
        Action.TURN_RIGHT,
    ]
    assert parse_action("turn_right") == Action.TURN_RIGHT


def test_move_along_executes_a_trajectory_and_reports_collisions(box_pathfinder):
    agent = Agent(box_pathfinder)
    agent.reset([0.0, 0.0, 0.0], 0.0)
    free = [[0.0, -0.25 * k] for k in range(1, 5)]
    result = agent.move_along(free)
    assert not result.collided and result.steps == 4 and result.reached
    np.testing.assert_allclose(result.position[[0, 2]], [0.0, -1.0], atol=1e-9)
    assert result.heading == pytest.approx(0.0)  # faced -z along the trajectory
    # Straight into the wall at x = 2: the agent ends inside the room, and the collision is reported.
    through_wall = [[0.5 * k, -1.0] for k in range(1, 7)]
    result = agent.move_along(through_wall)
    assert result.collided and result.collisions >= 1
    # each segment's flag in order: the first three points lie inside, the ones at and past the wall collide
    assert result.flags == (False, False, False, True, True, True) and sum(result.flags) == result.collisions
    assert result.position[0] < 2.0 - AgentConfig().radius
    assert agent.steps_taken == 10


def test_move_along_stops_at_the_step_limit(box_pathfinder):
    agent = Agent(box_pathfinder, AgentConfig(max_steps=3))
    agent.reset([0.0, 0.0, 0.0], 0.0)
    result = agent.move_along(np.array([[0.0, 0.0, -0.25 * k] for k in range(1, 6)]))
    assert result.steps == 3 and not result.reached and agent.done


def test_move_along_rejects_bad_points(box_pathfinder):
    agent = Agent(box_pathfinder)
    agent.reset([0.0, 0.0, 0.0], 0.0)
    with pytest.raises(NavigationError, match="finite points"):
        agent.move_along([[0.0, float("nan")]])


def test_teleport_keeps_counters_and_rejects_positions_off_the_navigable_space(box_pathfinder):
    agent = Agent(box_pathfinder)
    agent.reset([0.0, 0.0, 0.0], 0.0)
    agent.step(Action.MOVE_FORWARD)
    agent.set_state(AgentState(np.array([1.0, 0.0, 1.0]), 1.0))
    assert agent.steps_taken == 1
    np.testing.assert_allclose(agent.get_state().position, [1.0, 0.0, 1.0])
    with pytest.raises(NavigationError, match="off the navigable space"):
        agent.set_state(AgentState(np.array([9.0, 0.0, 9.0]), 0.0))
    agent.set_state(AgentState(np.array([9.0, 0.0, 9.0]), 0.0), snap=True)
    assert box_pathfinder.is_navigable(agent.state.position)
    state = agent.get_state()
    state.position[0] = 123.0  # get_state returns a copy
    assert agent.state.position[0] != 123.0
