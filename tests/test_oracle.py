"""The shortest-path follower reaches every navigable goal it is given."""

import math

import numpy as np
import pytest

from trajwp.sim.agent import Action
from trajwp.sim.embedded import EmbeddedSimulator
from trajwp.sim.oracle import ShortestPathFollower


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_oracle_reaches_every_goal(apartments, seed):
    sim = EmbeddedSimulator(apartments[seed])
    pf = sim.pathfinder
    rng = np.random.default_rng(100 + seed)
    for _ in range(6):
        start, goal = pf.random_navigable_point(rng), pf.random_navigable_point(rng)
        distance = pf.geodesic_distance(start, goal)
        sim.reset(start, float(rng.uniform(-math.pi, math.pi)))
        follower = ShortestPathFollower(pf, goal, sim.agent_config)
        while not sim.done:
            sim.step(follower.next_action(sim.get_state()))
        assert sim.agent.called_stop, "the oracle ran out of steps"
        assert pf.geodesic_distance(sim.get_state().position, goal) < follower.stop_distance
        # It walks close to the shortest path: within the heading quantisation's detour.
        assert sim.agent.path_length <= 1.1 * distance + 0.5


def test_oracle_stops_at_the_goal_and_turns_towards_it(box_room):
    sim = EmbeddedSimulator(box_room)
    follower = ShortestPathFollower(sim.pathfinder, [0.0, 0.0, 0.1])
    sim.reset([0.0, 0.0, 0.0], 0.0)
    assert follower.next_action(sim.get_state()) == Action.STOP
    goal_left = ShortestPathFollower(sim.pathfinder, [-1.5, 0.0, 0.0])  # facing -z, -x is to the left
    assert goal_left.next_action(sim.get_state()) == Action.TURN_LEFT
    goal_ahead = ShortestPathFollower(sim.pathfinder, [0.0, 0.0, -1.5])
    assert goal_ahead.next_action(sim.get_state()) == Action.MOVE_FORWARD
