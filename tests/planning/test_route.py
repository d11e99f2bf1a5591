"""Route search in C-space: exact clearance of the polyline, narrow passages, honest statuses.

Every check is against an independent reference: the clearance of a route segment from a
C-space obstacle is decided by an LP (is there t in [0, 1] with A (p + t d) <= b + r?), not
by the planner's own Cyrus–Beck clipping.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning.paths.obstacle_set import ObstacleSet, segment_hits
from nerfreach.planning.paths.route import Route, RouteSettings, plan_route

BODY_HALF = 0.1  # a 0.2 m box body: C_i = O_i grown by 0.1 m per axis


def cspace_box(lower, upper) -> Polytope:
    return Polytope.box(np.asarray(lower) - BODY_HALF, np.asarray(upper) + BODY_HALF)


def segment_meets(A: np.ndarray, b: np.ndarray, p: np.ndarray, q: np.ndarray) -> bool:
    """LP reference: does the closed segment [p, q] meet {x : A x <= b}?"""
    d = q - p
    result = linprog(
        [0.0], A_ub=(A @ d)[:, None], b_ub=b - A @ p, bounds=[(0.0, 1.0)], method="highs"
    )
    return result.status == 0


def assert_route_clear(route: Route, obstacles, clearance: float) -> None:
    """Every segment misses every C_i; the inner segments keep the clearance r as well
    (the first and the last join the start and the goal point to the grid and must only
    miss the C_i themselves)."""
    points = route.waypoints
    for index, (p, q) in enumerate(zip(points[:-1], points[1:], strict=True)):
        inner = 0 < index < len(points) - 2
        margin = clearance if inner else 0.0
        for obstacle in obstacles:
            assert not segment_meets(obstacle.A, obstacle.b + margin, p, q), (index, p, q)


def wall_with_window(gap: float) -> tuple[Polytope, list[Polytope], np.ndarray, Polytope]:
    """A wall across the arena at x = 2 with a square window; C-space gap ``gap`` (m)."""
    arena = Polytope.box([-0.4, -1.4, -1.4], [4.4, 1.4, 1.4])  # Ω ⊖ S for a 0.2 m body
    hole = (gap + 2 * BODY_HALF) / 2.0  # the window's half side in the world
    thickness = (1.9, 2.1)
    parts = [
        ((thickness[0], -1.5, -1.5), (thickness[1], -hole, 1.5)),
        ((thickness[0], hole, -1.5), (thickness[1], 1.5, 1.5)),
        ((thickness[0], -hole, -1.5), (thickness[1], hole, -hole)),
        ((thickness[0], -hole, hole), (thickness[1], hole, 1.5)),
    ]
    obstacles = [cspace_box(lower, upper) for lower, upper in parts]
    goal = Polytope.box([3.8, -0.2, -0.2], [4.2, 0.2, 0.2])
    return arena, obstacles, np.array([0.0, 0.0, 0.0]), goal


def test_route_through_a_window_0p27_m_wider_than_the_body():
    arena, obstacles, start, goal = wall_with_window(0.27)
    # The window is not on the grid's axis: shift it off the grid by a third of a cell.
    shift = np.array([0.0, 0.033, -0.041])
    obstacles = [obstacle.translate(shift) for obstacle in obstacles]
    settings = RouteSettings(resolution=0.1, clearance=0.02)
    route = plan_route(arena, obstacles, start, goal, settings)
    assert route.found, route.detail
    assert np.allclose(route.waypoints[0], start)
    assert goal.contains(route.waypoints[-1])
    assert_route_clear(route, obstacles, settings.clearance)
    # It crosses the wall's plane inside the window.
    points = route.waypoints
    crossing = np.flatnonzero((points[:-1, 0] < 2.0) & (points[1:, 0] >= 2.0))
    assert len(crossing) == 1
    p, q = points[crossing[0]], points[crossing[0] + 1]
    at_wall = p + (2.0 - p[0]) / (q[0] - p[0]) * (q - p)
    assert np.all(np.abs(at_wall[1:] - shift[1:]) < 0.135)


def test_a_sealed_wall_gives_no_route():
    arena = Polytope.box([-0.4, -1.4, -1.4], [4.4, 1.4, 1.4])
    wall = cspace_box([1.9, -1.5, -1.5], [2.1, 1.5, 1.5])
    goal = Polytope.box([3.8, -0.2, -0.2], [4.2, 0.2, 0.2])
    route = plan_route(arena, [wall], np.zeros(3), goal, RouteSettings(resolution=0.2))
    assert route.status == "no route"
    assert not route.found
    assert route.waypoints.shape == (0, 3)
    assert route.length() == 0.0


def test_a_gap_narrower_than_the_clearance_is_no_route():
    # C-space gap 0.03 m with clearance 0.02 m on both sides: the route cannot keep r.
    arena, obstacles, start, goal = wall_with_window(0.03)
    route = plan_route(arena, obstacles, start, goal, RouteSettings(resolution=0.1))
    assert route.status == "no route"


def test_start_and_goal_blocked():
    arena = Polytope.box([-1.0, -1.0, -1.0], [3.0, 1.0, 1.0])
    block = cspace_box([-0.3, -0.3, -0.3], [0.3, 0.3, 0.3])
    goal = Polytope.box([2.0, -0.2, -0.2], [2.4, 0.2, 0.2])
    assert plan_route(arena, [block], np.zeros(3), goal).status == "start blocked"
    outside = np.array([5.0, 0.0, 0.0])
    assert plan_route(arena, [], outside, goal).status == "start blocked"
    cover = cspace_box([1.7, -0.5, -0.5], [2.7, 0.5, 0.5])  # swallows the whole goal set
    assert plan_route(arena, [cover], np.zeros(3), goal).status == "goal blocked"


def test_goal_centre_blocked_route_ends_in_a_free_part_of_the_goal():
    arena = Polytope.box([-1.0, -1.0, -1.0], [4.0, 1.0, 1.0])
    goal = Polytope.box([2.0, -0.6, -0.6], [3.0, 0.6, 0.6])
    post = cspace_box([2.4, -0.15, -1.1], [2.6, 0.15, 1.1])  # through the goal's centre
    route = plan_route(arena, [post], np.zeros(3), goal, RouteSettings(resolution=0.1))
    assert route.found, route.detail
    assert goal.contains(route.waypoints[-1])
    assert not post.contains(route.waypoints[-1])
    assert_route_clear(route, [post], 0.02)


def test_straight_line_when_nothing_is_in_the_way():
    arena = Polytope.box([-1.0, -1.0, -1.0], [4.0, 1.0, 1.0])
    goal = Polytope.box([3.0, -0.2, -0.2], [3.4, 0.2, 0.2])
    far = cspace_box([1.0, 0.6, 0.6], [1.2, 0.8, 0.8])
    route = plan_route(arena, [far], np.zeros(3), goal)
    assert route.found
    assert np.allclose(route.waypoints, [[0, 0, 0], goal.center()])
    assert route.length() == pytest.approx(3.2)
    assert route.project([1.0, 0.5, 0.0]) == pytest.approx(1.0)
    assert np.allclose(route.point_at(1.6), [1.6, 0, 0])
    # An array of arc lengths gives the points one by one (clamped at both ends).
    arcs = np.array([-0.5, 0.0, 1.6, 3.2, 4.0])
    expected = [[0, 0, 0], [0, 0, 0], [1.6, 0, 0], [3.2, 0, 0], [3.2, 0, 0]]
    assert route.point_at(arcs).shape == (5, 3)
    assert np.allclose(route.point_at(arcs), expected)


def test_random_clutter_route_is_clear(clutter_scene):
    scene = clutter_scene(4, 60)
    arena, start, goal, obstacles = scene.arena, scene.start, scene.goal, scene.obstacles
    settings = RouteSettings(resolution=0.1)
    route = plan_route(arena, obstacles, start, goal, settings)
    assert route.found, route.detail
    assert goal.contains(route.waypoints[-1])
    assert np.all(arena.contains(route.waypoints))
    assert_route_clear(route, obstacles, settings.clearance)


def test_segment_hits_agrees_with_an_lp():
    rng = np.random.default_rng(7)
    polytopes = [
        Polytope.from_points(rng.normal(size=(12, 3)) * 0.4 + rng.uniform(-1, 1, 3))
        for _ in range(6)
    ]
    stacked = ObstacleSet(polytopes, inflation=0.05)
    hits = 0
    for _ in range(300):
        p, q = rng.uniform(-2, 2, (2, 3))
        expected = any(segment_meets(P.A, P.b + 0.05, p, q) for P in polytopes)
        assert segment_hits(stacked, p, q) == expected
        hits += expected
    assert 30 < hits < 270  # both outcomes are exercised


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("resolution", 0.0),
        ("resolution", -0.1),
        ("clearance", -0.01),
        ("heuristic_weight", 0.5),
        ("refinements", -1),
        ("preferred_clearance", 0.0),
    ],
)
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(NerfreachError, match=f"RouteSettings.{field}"):
        RouteSettings(**{field: value})


def test_bad_status_is_refused():
    with pytest.raises(NerfreachError, match="Route.status"):
        Route(status="maybe", waypoints=np.zeros((0, 3)), build_ms=0.0)


def test_a_coarse_grid_refines_to_find_a_narrow_window():
    arena, obstacles, start, goal = wall_with_window(0.27)
    obstacles = [obstacle.translate([0.0, 0.033, -0.041]) for obstacle in obstacles]
    coarse = plan_route(arena, obstacles, start, goal, RouteSettings(resolution=0.2, refinements=0))
    assert coarse.status == "no route"
    refined = plan_route(
        arena, obstacles, start, goal, RouteSettings(resolution=0.2, refinements=1)
    )
    assert refined.found and refined.resolution == pytest.approx(0.1)
    assert_route_clear(refined, obstacles, 0.02)


def test_start_inside_the_goal_is_a_one_point_route():
    arena = Polytope.box([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])
    goal = Polytope.box([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2])
    route = plan_route(arena, [], np.array([0.1, 0.0, 0.0]), goal)
    assert route.found and route.waypoints.shape == (1, 3) and route.length() == 0.0


def test_a_slot_wider_than_twice_clearance_plus_spacing_is_always_found():
    # RouteSettings.resolution's promise: w / 2 > r + h suffices, wherever the slot lies.
    settings = RouteSettings(resolution=0.1, clearance=0.02, refinements=0)
    width = 2 * (settings.clearance + settings.resolution) + 0.005
    arena = Polytope.box([-0.5, -1.0, -0.3], [3.5, 1.0, 0.3])
    goal = Polytope.box([3.0, -0.1, -0.1], [3.2, 0.1, 0.1])
    rng = np.random.default_rng(3)
    for centre in rng.uniform(-0.3, 0.3, 6):
        walls = [  # C-space boxes, full height, leaving the slot |y - centre| < width / 2
            Polytope.box([1.4, -1.1, -0.4], [1.6, centre - width / 2, 0.4]),
            Polytope.box([1.4, centre + width / 2, -0.4], [1.6, 1.1, 0.4]),
        ]
        route = plan_route(arena, walls, np.zeros(3), goal, settings)
        assert route.found, (centre, route.detail)
        assert_route_clear(route, walls, settings.clearance)
