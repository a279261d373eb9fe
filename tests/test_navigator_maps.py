"""The navigator's maps, controllers and teacher: known answers and invariants."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from conftest import BOX_ROOM, build_scene
from trajwp.errors import TrajwpError
from trajwp.geometry.polar import egocentric_to_world
from trajwp.nav.actions import DiscreteAction, TrajectoryAction
from trajwp.nav.controllers import DriveTo, FollowPoints, PlanExecutor, RotateThenForward
from trajwp.nav.metric_map import MetricMap, egocentric_grid, grid_crossings
from trajwp.nav.nav_state import KIND_CURRENT, KIND_GHOST, build_state, node_steps
from trajwp.nav.teacher import Teacher, teacher_forcing_probability
from trajwp.nav.topo_map import TopologicalMap
from trajwp.sim.agent import Action, Agent
from trajwp.sim.pathfinder import PathFinder
from trajwp.train.navigator_train_config import NavigatorTrainConfig


def _line(end: np.ndarray, start: np.ndarray | None = None, steps: int = 4) -> np.ndarray:
    start = np.zeros(2) if start is None else start
    return start + (end - start) * (np.arange(1, steps + 1) / steps)[:, None]


def test_two_candidates_0_4_m_apart_merge_into_one_ghost_at_their_mean():
    topo = TopologicalMap()
    topo.add_visited(np.zeros(2), np.zeros(3))
    kind_a, ghost = topo.add_candidate(_line(np.array([2.0, 0.0])), np.array([1.0, 0.0, 0.0]))
    kind_b, merged = topo.add_candidate(_line(np.array([2.0, 0.4])), np.array([0.0, 1.0, 0.0]))
    assert (kind_a, kind_b) == ("ghost", "merged") and merged == ghost
    assert len(topo.ghosts) == 1
    node = topo.ghosts[ghost]
    np.testing.assert_allclose(node.position, [2.0, 0.2])
    np.testing.assert_allclose(node.embedding, [0.5, 0.5, 0.0])
    assert node.fronts == [topo.current] and node.count == 2
    np.testing.assert_allclose(node.trajectories[topo.current][-1], [2.0, 0.4])  # the latest trajectory


def test_candidates_farther_than_the_merge_radius_stay_apart():
    topo = TopologicalMap()
    topo.add_visited(np.zeros(2), np.zeros(2))
    topo.add_candidate(_line(np.array([2.0, 0.0])), np.zeros(2))
    kind, _ = topo.add_candidate(_line(np.array([2.0, 0.6])), np.zeros(2))
    assert kind == "ghost" and len(topo.ghosts) == 2


def test_a_candidate_0_3_m_from_a_visited_node_becomes_an_edge_to_it():
    topo = TopologicalMap()
    first = topo.add_visited(np.zeros(2), np.zeros(2))
    second = topo.add_visited(np.array([3.0, 0.0]), np.zeros(2), path=_line(np.array([3.0, 0.0])))
    kind, node = topo.add_candidate(_line(np.array([0.3, 0.0]), np.array([3.0, 0.0])), np.zeros(2))
    assert (kind, node) == ("edge", first) and not topo.ghosts
    assert topo.graph.has_edge(second, first)


def test_nodes_one_storey_apart_do_not_merge():
    topo = TopologicalMap()
    downstairs = topo.add_visited(np.zeros(2), np.zeros(2), height=0.0)
    topo.add_visited(np.array([3.0, 0.0]), np.zeros(2), path=_line(np.array([3.0, 0.0])), height=2.9)
    # Upstairs, right above the first node and above a ghost proposed downstairs: neither is reached.
    kind, node = topo.add_candidate(_line(np.array([0.2, 0.0]), np.array([3.0, 0.0])), np.zeros(2))
    assert kind == "ghost" and node != downstairs and topo.ghosts[node].height == 2.9
    topo.current = downstairs
    kind_low, low = topo.add_candidate(_line(np.array([0.0, 2.0])), np.zeros(2))
    topo.current = max(topo.visited)
    kind_high, high = topo.add_candidate(_line(np.array([0.0, 2.1]), np.array([3.0, 0.0])), np.zeros(2))
    assert (kind_low, kind_high) == ("ghost", "ghost") and low != high


def test_graph_distances_routes_and_edge_paths():
    topo = TopologicalMap()
    a = topo.add_visited(np.zeros(2), np.zeros(2))
    b = topo.add_visited(np.array([2.0, 0.0]), np.zeros(2), path=_line(np.array([2.0, 0.0]), steps=8))
    c = topo.add_visited(np.array([2.0, 3.0]), np.zeros(2), path=_line(np.array([2.0, 3.0]), np.array([2.0, 0.0])))
    _, ghost = topo.add_candidate(_line(np.array([2.0, 5.0]), np.array([2.0, 3.0])), np.zeros(2))
    _, back_ghost = topo.add_candidate(_line(np.array([-2.0, 0.0]), np.array([2.0, 3.0])), np.zeros(2))
    matrix = topo.distance_matrix([a, b, c, ghost])
    np.testing.assert_allclose(matrix[0, :3], [0.0, 2.0, 5.0])
    np.testing.assert_allclose(matrix, matrix.T)
    assert matrix[0, 3] == pytest.approx(7.0)
    route, front = topo.route_to_ghost(ghost)
    assert route == [c] and front == c
    # a ghost seen only from a: walk back c -> b -> a along the executed paths, reversed
    topo.ghosts[back_ghost].fronts = [a]
    route, front = topo.route_to_ghost(back_ghost)
    assert route == [c, b, a] and front == a
    back = np.vstack([topo.edge_path(u, v) for u, v in itertools.pairwise(route)])
    np.testing.assert_allclose(back[-1], [0.0, 0.0], atol=1e-9)
    assert np.all(np.linalg.norm(np.diff(back, axis=0), axis=1) <= 0.25 + 1e-9)


def test_metric_map_projects_a_wall_where_the_depth_puts_it_and_averages_features():
    origin = np.zeros(2)
    metric = MetricMap(origin, channels=2, extent=10.0, cell=0.25, samples=8)
    views, size = 12, 16
    depth = np.zeros((views, size, size), np.float32)
    depth[0] = 2.0  # view 0 (straight ahead) sees a wall 2 m away along its optical axis
    spatial = np.zeros((views, 2, 2, 2), np.float32)
    spatial[0, 0] = 3.0
    spatial[0, 1] = 5.0
    added = metric.add_panorama(spatial, depth, origin, heading=0.0)
    assert added == 8 * 8
    # heading 0 faces -z: the wall is at z = -2 (forward 2 m), spanning x in [-2, 2]
    ahead = egocentric_to_world(np.array([[0.0, 2.0]]), origin, 0.0)
    features, counts = metric.sample(ahead)
    assert counts[0] > 0
    np.testing.assert_allclose(features[0], [3.0, 5.0], rtol=1e-5)
    behind = egocentric_to_world(np.array([[0.0, -2.0]]), origin, 0.0)
    assert metric.sample(behind)[1][0] == 0


def test_grid_layout_and_crossings():
    grid = egocentric_grid(3, 1.0)
    np.testing.assert_allclose(grid[0], [-1.0, -1.0])  # row 0 behind, column 0 to the left
    np.testing.assert_allclose(grid[5], [1.0, 0.0])  # row 1, column 2: to the right
    crossing = grid_crossings([None, np.array([[0.0, 0.1], [0.0, 1.2], [0.9, 1.2]])], 3, 1.0)
    assert crossing[:, 0].sum() == 0
    assert crossing[4, 1] == 1 and crossing[7, 1] == 1 and crossing[8, 1] == 1


def test_build_state_slots_and_masks():
    topo = TopologicalMap()
    topo.add_visited(np.zeros(2), np.ones(4))
    metric = MetricMap(np.zeros(2), channels=3, extent=10.0)
    topo.add_candidate(_line(np.array([0.0, -2.0])), np.zeros(4), np.ones((4, 3)))
    state = build_state(topo, metric, np.zeros(2), 0.0, 9, 0.5, 12)
    assert state["node_kind"].tolist() == [0, KIND_CURRENT, KIND_GHOST]
    assert state["candidate_mask"].tolist() == [True, False, True]
    np.testing.assert_allclose(state["node_position"][2], [0.0, 2.0, 2.0], atol=1e-6)  # -z is forward
    assert state["traj_mask"][2].sum() == 4 and not state["traj_mask"][1].any()
    assert state["bev_crossing"][:, 2].sum() == 4  # every point of the 2 m trajectory lies inside the 4.5 m grid


def test_node_steps_are_the_decisions_that_made_each_node():
    topo = TopologicalMap()
    metric = MetricMap(np.zeros(2), channels=3, extent=10.0)
    topo.add_visited(np.zeros(2), np.ones(4))  # decision 0
    topo.add_candidate(_line(np.array([0.0, -2.0])), np.zeros(4), np.ones((4, 3)))  # ghost of decision 0
    topo.add_candidate(_line(np.array([2.0, 0.0])), np.zeros(4), np.ones((4, 3)))  # ghost of decision 0
    topo.add_visited(np.array([0.0, -2.0]), np.ones(4), path=_line(np.array([0.0, -2.0])))  # decision 1
    topo.add_visited(np.array([0.0, -4.0]), np.ones(4), path=_line(np.array([0.0, -4.0]), np.array([0.0, -2.0])))
    topo.add_candidate(_line(np.array([0.0, -6.0]), np.array([0.0, -4.0])), np.zeros(4), np.ones((4, 3)))
    state = build_state(topo, metric, np.array([0.0, -4.0]), 0.0, 9, 0.5, 12)
    # slots: STOP, visited 0 / 1 / 2 (current), then the ghosts of decisions 0, 0 and 2
    assert state["node_kind"].tolist() == [0, 1, 1, KIND_CURRENT, KIND_GHOST, KIND_GHOST, KIND_GHOST]
    assert node_steps(state["slot_ids"], state["node_kind"]).tolist() == [0, 0, 1, 2, 0, 0, 2]


def test_rotate_then_forward_turns_to_face_then_walks_floor_d_over_step(box_room):
    agent = Agent(PathFinder(box_room))
    agent.reset([0.0, 0.0, 0.0], heading=0.0)
    waypoint = np.array([1.0, 0.0])  # 90° to the right of -z facing, 1 m away
    controller = RotateThenForward(waypoint)
    actions = []
    while (action := controller.next_action(agent.state.position[[0, 2]], agent.state.heading, False)) is not None:
        actions.append(action)
        agent.step(action)
    assert actions == [int(Action.TURN_RIGHT)] * 6 + [int(Action.MOVE_FORWARD)] * 4
    np.testing.assert_allclose(agent.state.position[[0, 2]], waypoint, atol=1e-6)


def test_rotate_then_forward_gives_up_after_its_tryouts(box_room):
    agent = Agent(PathFinder(box_room))
    agent.reset([1.7, 0.0, 0.0], heading=-math.pi / 2)  # facing +x, the wall 0.3 m ahead
    controller = RotateThenForward(np.array([4.0, 0.0]), max_tryouts=1)
    steps = 0
    while (
        action := controller.next_action(
            agent.state.position[[0, 2]], agent.state.heading, agent.previous_step_collided
        )
    ) is not None:
        agent.step(action)
        steps += 1
        assert steps < 60
    assert controller.finished and agent.collisions >= 1


def test_a_plan_follows_its_points_then_drives_to_its_waypoint_then_ends(box_room):
    agent = Agent(PathFinder(box_room))
    agent.reset([0.0, 0.0, 0.0], heading=0.0)
    plan = PlanExecutor()
    back = np.array([[0.0, -0.25], [0.0, -0.5]])
    plan.extend([FollowPoints(back), DriveTo(np.array([0.5, -0.5])), DriveTo(np.array([0.5, -0.5]))])
    first = plan.next_action(agent.state.position[[0, 2]], agent.state.heading, False)
    assert isinstance(first, TrajectoryAction)
    np.testing.assert_array_equal(first.points, back)
    assert first.execute(agent) == [False, False]
    actions = []
    while (action := plan.next_action(agent.state.position[[0, 2]], agent.state.heading, False)) is not None:
        assert isinstance(action, DiscreteAction)
        actions.append(action.to_json())
        action.execute(agent)
    # the first waypoint: six 15° turns right and two steps; the second, already reached, adds nothing
    assert actions == [int(Action.TURN_RIGHT)] * 6 + [int(Action.MOVE_FORWARD)] * 2
    np.testing.assert_allclose(agent.state.position[[0, 2]], [0.5, -0.5], atol=1e-6)


def test_teacher_stops_near_the_goal_and_otherwise_picks_the_geodesically_closest_ghost():
    x0, z0, x1, z1 = BOX_ROOM
    partition = ("wall", (x0, 0.0, -0.05, 1.0, 3.0, 0.05))  # from the west wall to x = 1: pass it at the east
    scene = build_scene([BOX_ROOM], [(x0, z0), (x1, z0), (x1, z1), (x0, z1)], extra=[partition])
    pathfinder = PathFinder(scene)
    goal = np.array([-1.5, 0.0, 1.0])
    teacher = Teacher(pathfinder, goal)
    topo = TopologicalMap()
    start = np.array([1.5, -2.0])
    topo.add_visited(start, np.zeros(2))
    _, across_the_wall = topo.add_candidate(_line(np.array([-1.5, -0.6]), start), np.zeros(2))  # 1.6 m, not by foot
    _, round_the_end = topo.add_candidate(_line(np.array([1.5, 1.5]), start), np.zeros(2))
    state = build_state(topo, MetricMap(np.zeros(2), 1), start, 0.0, 3, 0.5, 12)
    slot = teacher.choose(state, topo, np.array([1.5, 0.0, -2.0]))
    ghosts = {int(n): teacher.distance_to_goal(topo.ghosts[int(n)].position, 0.0) for n in state["slot_ids"][2:]}
    assert state["slot_ids"][slot] == min(ghosts, key=ghosts.get) == round_the_end
    assert ghosts[across_the_wall] > ghosts[round_the_end] + 1.0
    assert teacher.choose(state, topo, np.array([-1.0, 0.0, 1.5])) == 0  # within 1.5 m of the goal: STOP
    # every slot's distance: STOP's the agent's own, the visited node's none (not a candidate)
    distances = teacher.goal_distances(state, topo, np.array([1.5, 0.0, -2.0]))
    assert distances.shape == (len(state["node_kind"]),)
    assert distances[0] == pytest.approx(teacher.distance_to_goal(start, 0.0))
    assert distances[1] == np.inf
    assert [distances[s] for s in (2, 3)] == pytest.approx([ghosts[int(n)] for n in state["slot_ids"][2:]])
    assert teacher.choose_from(state, distances) == slot


def test_a_teacher_with_a_path_weight_keeps_to_the_described_route():
    x0, z0, x1, z1 = BOX_ROOM
    pathfinder = PathFinder(build_scene([BOX_ROOM], [(x0, z0), (x1, z0), (x1, z1), (x0, z1)]))
    goal = np.array([0.0, 0.0, 1.5])
    route = np.array([[1.5, 0.0, -2.0], [1.5, 0.0, 1.5], [0.0, 0.0, 1.5]])  # north along the east wall, then west
    topo = TopologicalMap()
    start = np.array([1.5, -2.0])
    topo.add_visited(start, np.zeros(2))
    _, diagonal = topo.add_candidate(_line(np.array([0.5, 0.0]), start), np.zeros(2))  # nearer the goal, off the route
    _, along = topo.add_candidate(_line(np.array([1.5, 0.0]), start), np.zeros(2))  # on the route
    state = build_state(topo, MetricMap(np.zeros(2), 1), start, 0.0, 3, 0.5, 12)
    agent = np.array([1.5, 0.0, -2.0])
    plain = Teacher(pathfinder, goal)
    kept = Teacher(pathfinder, goal, reference_path=route, path_weight=2.0)
    assert state["slot_ids"][plain.choose(state, topo, agent)] == diagonal
    assert state["slot_ids"][kept.choose(state, topo, agent)] == along
    distances = kept.goal_distances(state, topo, agent)
    costs = kept.choice_costs(state, topo, distances)
    slots = {int(n): s for s, n in enumerate(state["slot_ids"])}
    assert costs[slots[diagonal]] == pytest.approx(distances[slots[diagonal]] + 2.0 * 1.0)  # 1 m west of the route
    assert costs[slots[along]] == pytest.approx(distances[slots[along]])
    assert costs[0] == distances[0] and kept.off_route(np.array([0.75, 0.0, 3.0])) == pytest.approx(1.5)
    assert plain.choice_costs(state, topo, distances) is distances  # w = 0: ETPNav's teacher
    with pytest.raises(TrajwpError, match="reference_path"):
        Teacher(pathfinder, goal, path_weight=1.0)
    with pytest.raises(TrajwpError, match="path_weight"):
        Teacher(pathfinder, goal, reference_path=route, path_weight=-1.0)


def test_teacher_forcing_probability_decays_as_etpnav():
    assert teacher_forcing_probability(0) == pytest.approx(0.75)
    assert teacher_forcing_probability(2999) == pytest.approx(0.75)
    assert teacher_forcing_probability(3000) == pytest.approx(0.75**2)
    assert teacher_forcing_probability(0, base=0.5) == 0.5 and teacher_forcing_probability(6000, base=0.5) == 0.125
    assert teacher_forcing_probability(0, base=0.0) == 0.0  # train.teacher_base 0: the student's choices alone


@pytest.mark.parametrize("base", [-0.1, 1.0, float("nan")])
def test_a_teacher_base_outside_0_1_is_refused(base):
    with pytest.raises(TrajwpError, match="teacher_base"):
        NavigatorTrainConfig(teacher_base=base)
