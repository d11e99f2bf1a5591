"""CorridorPlanner: route and corridor at initialization, re-plans held in the Context."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from scipy.optimize import linprog

from nerfreach.geometry import Polytope, cspace_obstacle
from nerfreach.planning.paths.corridor import CorridorSettings
from nerfreach.planning.paths.route import RouteSettings
from nerfreach.systems import CorridorPlanner

ARENA = Polytope.box([0.0] * 3, [8.0] * 3)
BODY = Polytope.box([-0.2] * 3, [0.2] * 3)
# A full-height wall across the arena at x in [3.5, 4] with a slot at y > 6.5.
WALL = Polytope.box([3.5, -1.0, -1.0], [4.0, 6.5, 9.0])
GOAL = Polytope.box([6.8, 1.8, 3.8], [7.2, 2.2, 4.2])
START = np.array([1.0, 2.0, 4.0, 0.0, 0.0, 0.0])
CSPACE = [cspace_obstacle(WALL, BODY)]


def _interior_overlap(first: Polytope, second: Polytope) -> float:
    """The largest t with a point t deep inside both (exact LP on the unit-row forms); at
    most 0 when the interiors are disjoint."""
    rows, limits = [], []
    for polytope in (first, second):
        A = np.asarray(polytope.A, dtype=float)
        norms = np.linalg.norm(A, axis=1, keepdims=True)
        rows.append(np.hstack([A / norms, np.ones((len(A), 1))]))
        limits.append(np.asarray(polytope.b, dtype=float) / norms[:, 0])
    answer = linprog(
        [0, 0, 0, -1],
        A_ub=np.vstack(rows),
        b_ub=np.concatenate(limits),
        bounds=[(None, None)] * 3 + [(None, 1.0)],
    )
    return -answer.fun if answer.status == 0 else -np.inf


def _segment_depth(start, end, obstacle: Polytope) -> float:
    """The deepest any point of the segment lies inside ``obstacle`` (exact LP); <= 0: clear."""
    A = np.asarray(obstacle.A, dtype=float)
    norms = np.linalg.norm(A, axis=1)
    A, b = A / norms[:, None], np.asarray(obstacle.b, dtype=float) / norms
    direction = np.asarray(end, float) - np.asarray(start, float)
    # variables (λ, t): A (start + λ d) + t <= b, 0 <= λ <= 1; maximize t.
    answer = linprog(
        [0, -1],
        A_ub=np.column_stack([A @ direction, np.ones(len(A))]),
        b_ub=b - A @ np.asarray(start, float),
        bounds=[(0.0, 1.0), (None, 1.0)],
    )
    return -answer.fun if answer.status == 0 else -np.inf


def _planner_simulator(state=START):
    planner = CorridorPlanner(
        ARENA,
        RouteSettings(resolution=0.2),
        CorridorSettings(),
        check_period=0.1,
        min_replan_interval=0.5,
    )
    simulator = Simulator(planner)
    context = simulator.get_mutable_context()
    planner.get_state_input_port().FixValue(context, state)
    planner.get_body_input_port().FixValue(context, BODY)
    planner.get_goal_input_port().FixValue(context, GOAL)
    planner.get_obstacles_input_port().FixValue(context, [WALL])
    return simulator, planner


@pytest.fixture(scope="module")
def initialized():
    simulator, planner = _planner_simulator()
    simulator.Initialize()
    return simulator, planner


def test_route_and_corridor_go_through_the_slot_clear_of_the_wall(initialized):
    simulator, planner = initialized
    context = simulator.get_context()
    route = planner.get_route_output_port().Eval(context)
    corridor = planner.get_corridor_output_port().Eval(context)
    assert route.found and corridor.ok, (route.status, corridor.status)
    assert corridor.route is route
    waypoints = np.asarray(route.waypoints)
    np.testing.assert_allclose(waypoints[0], START[:3], atol=1e-9)
    assert GOAL.contains(waypoints[-1], tol=1e-9)
    assert waypoints[:, 1].max() > 6.5  # through the slot
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
        assert _segment_depth(a, b, CSPACE[0]) <= 1e-9
    regions = corridor.regions
    assert len(regions) >= 2
    free_lower, free_upper = np.full(3, 0.2), np.full(3, 7.8)  # Ω ⊖ S
    for index, region in enumerate(regions):
        assert _interior_overlap(region, CSPACE[0]) <= 1e-7, index
        assert np.all(region.vertices >= free_lower - 1e-7)
        assert np.all(region.vertices <= free_upper + 1e-7)
        if index:
            assert _interior_overlap(regions[index - 1], region) > 0.0
    # The route lies in the union of the regions (dense samples of every segment).
    fractions = np.linspace(0.0, 1.0, 41)[:, None, None]
    dense = (waypoints[:-1] + fractions * (waypoints[1:] - waypoints[:-1])).reshape(-1, 3)
    inside = np.zeros(len(dense), dtype=bool)
    for region in regions:
        inside |= region.contains(dense, tol=1e-7)
    assert inside.all()
    planner_state = planner.get_planner_state(context)
    assert planner_state.replans == 0 and len(planner_state.events) == 1
    event = planner_state.events[0]
    assert event.status == "ok" and event.regions == len(regions) and event.kept
    assert event.route_ms > 0.0 and event.corridor_ms > 0.0


def test_leaving_the_corridor_replans_from_where_the_robot_is():
    simulator, planner = _planner_simulator()
    simulator.Initialize()
    context = simulator.get_mutable_context()
    first = planner.get_corridor_output_port().Eval(context)
    simulator.AdvanceTo(0.3)
    assert planner.get_planner_state(context).replans == 0  # inside, too early to stall
    # Moved beyond the wall, outside every region of the first corridor.
    moved = np.array([5.5, 1.0, 1.0, 0.0, 0.0, 0.0])
    assert first.region_sequence_of(moved[:3]) == -1
    planner.get_state_input_port().FixValue(context, moved)
    simulator.AdvanceTo(0.65)
    planner_state = planner.get_planner_state(context)
    assert planner_state.replans == 1
    assert planner_state.events[1].time == pytest.approx(0.5)  # after min_replan_interval
    corridor = planner.get_corridor_output_port().Eval(context)
    assert corridor is not first and corridor.ok
    np.testing.assert_allclose(corridor.route.waypoints[0], moved[:3], atol=1e-9)
    assert corridor.region_sequence_of(moved[:3]) >= 0
    # A new initialization starts over from its own state.
    simulator.get_mutable_context().SetTime(0.0)
    planner.get_state_input_port().FixValue(context, START)
    simulator.Initialize()
    assert planner.get_planner_state(simulator.get_context()).replans == 0


def test_no_route_is_a_status_with_an_empty_corridor():
    closed = Polytope.box([3.5, -1.0, -1.0], [4.0, 9.0, 9.0])
    simulator, planner = _planner_simulator()
    planner.get_obstacles_input_port().FixValue(simulator.get_mutable_context(), [closed])
    simulator.Initialize()
    simulator.AdvanceTo(0.25)
    corridor = planner.get_corridor_output_port().Eval(simulator.get_context())
    assert corridor.status == "no route" and corridor.regions == ()
    assert len(planner.get_route_output_port().Eval(simulator.get_context()).waypoints) == 0
    assert planner.get_planner_state(simulator.get_context()).replans == 0
