"""Safe corridor along the route: regions free of every C-space obstacle (exact LPs),
consecutive regions overlapping, the route inside their union, honest statuses, re-planning.

References are independent of the corridor code: the overlap of two polytopes is the
Chebyshev ball of the stacked inequalities computed here with scipy's LP, and "the route
lies in the union" is checked on route points 2 mm apart.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning.paths.corridor import (
    Corridor,
    CorridorSettings,
    build_corridor,
    plan_corridor,
    should_replan,
)
from nerfreach.planning.paths.route import Route, RouteSettings, plan_route

BODY_HALF = 0.1


def cspace_box(lower, upper) -> Polytope:
    return Polytope.box(np.asarray(lower) - BODY_HALF, np.asarray(upper) + BODY_HALF)


def inscribed_radius(A: np.ndarray, b: np.ndarray) -> float:
    """Largest ball in {A x <= b} (LP); -inf when empty. <= 0: no interior."""
    norms = np.linalg.norm(A, axis=1)
    A, b = A / norms[:, None], b / norms
    result = linprog(
        [0, 0, 0, -1],
        A_ub=np.hstack([A, np.ones((len(A), 1))]),
        b_ub=b,
        bounds=[(None, None)] * 3 + [(None, 10.0)],
        method="highs",
    )
    return -np.inf if result.status == 2 else float(result.x[-1])


def route_samples(route: Route, spacing: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    arcs = np.linspace(0.0, route.length(), max(2, int(route.length() / spacing) + 1))
    return arcs, np.array([route.point_at(s) for s in arcs])


def slalom() -> tuple[Polytope, list[Polytope], np.ndarray, Polytope]:
    """Two walls with slots at alternating sides, between start and goal."""
    arena = Polytope.box([-0.4, -1.4, -0.9], [5.4, 1.4, 0.9])
    obstacles = [
        cspace_box([1.4, -1.5, -1.0], [1.6, 0.6, 1.0]),  # slot at y > 0.6
        cspace_box([3.4, -0.6, -1.0], [3.6, 1.5, 1.0]),  # slot at y < -0.6
        cspace_box([2.3, -0.2, -0.2], [2.7, 0.2, 0.2]),  # a block in between
    ]
    goal = Polytope.box([4.8, -0.2, -0.2], [5.2, 0.2, 0.2])
    return arena, obstacles, np.zeros(3), goal


def check_corridor(corridor: Corridor, arena: Polytope, obstacles: list[Polytope]) -> None:
    regions = corridor.regions
    assert regions
    for region in regions:
        # Unit rows, inside the free arena, no interior in common with any C_i.
        assert np.allclose(np.linalg.norm(region.A, axis=1), 1.0)
        assert np.all(arena.contains(region.vertices, tol=1e-7))
        for obstacle in obstacles:
            radius = inscribed_radius(
                np.vstack([region.A, obstacle.A]), np.concatenate([region.b, obstacle.b])
            )
            assert radius <= 1e-7, radius
    assert corridor.overlaps.shape == (len(regions) - 1,)
    for k, (first, second) in enumerate(zip(regions[:-1], regions[1:], strict=True)):
        radius = inscribed_radius(
            np.vstack([first.A, second.A]), np.concatenate([first.b, second.b])
        )
        assert radius > 1e-3, radius
        assert corridor.overlaps[k] == pytest.approx(radius, abs=1e-6)
    arcs, points = route_samples(corridor.route)
    inside = np.array([region.contains(points, tol=1e-7) for region in regions])  # (K, S)
    assert np.all(inside.any(axis=0)), arcs[~inside.any(axis=0)]
    # Region k holds the route between its seed and its exit arc.
    for k, (low, high) in enumerate(corridor.arcs):
        between = (arcs >= low + 1e-9) & (arcs <= high - 1e-9)
        assert np.all(inside[k, between])
        assert regions[k].contains(corridor.seeds[k], tol=1e-7)


def test_slalom_corridor_is_free_connected_and_covers_the_route():
    arena, obstacles, start, goal = slalom()
    corridor = plan_corridor(arena, obstacles, start, goal, RouteSettings(), CorridorSettings())
    assert corridor.ok, corridor.detail
    assert corridor.num_regions >= 3
    check_corridor(corridor, arena, obstacles)
    assert corridor.region_sequence_of(start) >= 0
    assert corridor.region_sequence_of(corridor.route.waypoints[-1]) == corridor.num_regions - 1
    assert corridor.region_sequence_of([1.5, -1.0, 0.0]) == -1  # inside the first wall
    assert corridor.progress(corridor.route.waypoints[-1]) == pytest.approx(corridor.route.length())


def test_random_clutter_corridor_is_free_of_every_obstacle(clutter_scene):
    scene = clutter_scene(11, 50)
    arena, start, goal, obstacles = scene.arena, scene.start, scene.goal, scene.obstacles
    # Small regions (boxes of half-side 0.6 m) make many of them.
    settings = CorridorSettings(region_radius=0.6)
    corridor = plan_corridor(arena, obstacles, start, goal, RouteSettings(), settings)
    assert corridor.ok, corridor.detail
    assert corridor.num_regions >= 4
    check_corridor(corridor, arena, obstacles)


def test_last_region_is_grown_around_the_route_end():
    """In an open arena the covering stops with a seed before the route's end; one more
    region around the end (a point of the goal set) gives the approach room: the end lies
    deeper in it than in the region before it, by the depth measured here."""
    arena = Polytope.box([-0.4, -0.4, -0.4], [6.4, 6.4, 6.4])
    goal = Polytope.box([5.0, 5.0, 5.0], [5.5, 5.5, 5.5])
    corridor = plan_corridor(arena, [], np.zeros(3), goal)
    assert corridor.ok, corridor.detail
    check_corridor(corridor, arena, [])
    end = corridor.route.waypoints[-1]
    np.testing.assert_allclose(corridor.seeds[-1], end)
    assert corridor.arcs[-1] == pytest.approx([corridor.route.length()] * 2)
    assert corridor.arcs[-2, 0] < corridor.route.length() - 0.1

    def depth(region: Polytope) -> float:
        return float(np.min(region.b - region.A @ end))

    assert depth(corridor.regions[-1]) > depth(corridor.regions[-2]) + 0.1
    # Within the region budget: with one region fewer than that corridor used, the covering
    # still completes and no final region is added beyond the budget.
    budget = CorridorSettings(max_regions=corridor.num_regions - 1)
    smaller = plan_corridor(arena, [], np.zeros(3), goal, corridor_settings=budget)
    assert smaller.ok and smaller.num_regions == corridor.num_regions - 1
    assert smaller.arcs[-1, 0] < smaller.route.length() - 0.1


def test_no_route_gives_an_empty_corridor_with_the_route_status():
    arena = Polytope.box([-0.4, -1.4, -1.4], [4.4, 1.4, 1.4])
    wall = cspace_box([1.9, -1.5, -1.5], [2.1, 1.5, 1.5])
    goal = Polytope.box([3.8, -0.2, -0.2], [4.2, 0.2, 0.2])
    corridor = plan_corridor(arena, [wall], np.zeros(3), goal)
    assert corridor.status == "no route"
    assert corridor.regions == ()
    assert not corridor.ok
    assert corridor.region_sequence_of(np.zeros(3)) == -1
    assert not should_replan(corridor, np.zeros(3), [0.0] * 50)
    assert should_replan(corridor, np.zeros(3), [], retry_without_corridor=True)


def test_region_budget_runs_out_honestly():
    arena, obstacles, start, goal = slalom()
    route = plan_route(arena, obstacles, start, goal)
    corridor = build_corridor(route, arena, obstacles, CorridorSettings(max_regions=1))
    assert corridor.status == "corridor incomplete"
    assert corridor.num_regions == 1
    assert 0.0 < corridor.covered_arc < route.length()
    assert "max_regions" in corridor.detail


def test_should_replan_outside_or_stalled():
    arena, obstacles, start, goal = slalom()
    corridor = plan_corridor(arena, obstacles, start, goal)
    assert corridor.ok
    inside = corridor.route.point_at(0.5)
    moving = list(np.linspace(0.0, 1.0, 40))
    assert not should_replan(corridor, inside, moving, window=30)
    stalled = [0.5] * 40
    assert should_replan(corridor, inside, stalled, window=30)
    assert not should_replan(corridor, inside, stalled[:10], window=30)  # too few ticks
    assert should_replan(corridor, np.array([1.5, -1.0, 0.0]), moving)  # in the wall
    end = corridor.route.waypoints[-1]
    at_goal = [corridor.route.length()] * 40
    assert not should_replan(corridor, end, at_goal)  # resting at the end


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_regions", 0),
        ("region_radius", 0.0),
        ("overlap_backoff", -1.0),
        ("iteration_limit", 0),
        ("min_progress", 0.0),
        ("min_overlap", 0.0),
    ],
)
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(NerfreachError, match=f"CorridorSettings.{field}"):
        CorridorSettings(**{field: value})


def test_a_one_point_route_gets_one_region_around_it():
    arena = Polytope.box([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])
    goal = Polytope.box([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2])
    block = cspace_box([0.4, -0.1, -0.1], [0.6, 0.1, 0.1])
    start = np.array([0.1, 0.0, 0.0])
    corridor = plan_corridor(arena, [block], start, goal)
    assert corridor.ok and corridor.num_regions == 1
    assert corridor.region_sequence_of(start) == 0
    region = corridor.regions[0]
    assert (
        inscribed_radius(np.vstack([region.A, block.A]), np.concatenate([region.b, block.b]))
        <= 1e-7
    )


@pytest.mark.parametrize("name", ["window", "bugtrap"])
def test_packaged_scene_corridor_with_the_quadrotor_body(name):
    from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

    scene = resolve_scenario(load_scenario(scenario_path(name)))
    obstacles = scene.cspace_obstacles()  # box ⊕ −quadrotor hull: many slanted facets
    corridor = plan_corridor(
        scene.free_arena,
        obstacles,
        scene.start_position,
        scene.goal,
        scene.route_settings,
        scene.corridor_settings,
    )
    assert corridor.ok, corridor.detail
    check_corridor(corridor, scene.free_arena, obstacles)


# ------------------------------------------------------------- the corridor MPC's carrot


def _corridor_problem(waypoints, settings=None):
    """A corridor-mode MpcProblem in an empty 12 m cube, with a hand-made corridor of one
    region around the given route (the carrot depends on the route only)."""
    from nerfreach.planning import MpcProblem, MpcSettings

    settings = settings or MpcSettings(mode="corridor")
    arena = Polytope.box([-1.0] * 3, [11.0] * 3)
    route = Route(status="found", waypoints=np.asarray(waypoints, dtype=float), build_ms=0.0)
    end = route.waypoints[-1]
    problem = MpcProblem(
        settings,
        arena=arena,
        body=Polytope.box([-BODY_HALF] * 3, [BODY_HALF] * 3),
        goal=Polytope.box(end - 0.2, end + 0.2),
        obstacles=[],
    )
    region = Polytope.box([-0.8] * 3, [10.8] * 3)
    corridor = Corridor(
        regions=(region,), route=route, status="ok", build_ms=0.0, arcs=[[0.0, route.length()]]
    )
    problem.set_corridor(corridor)
    return problem, route


def test_full_speed_reach_matches_an_lp_of_the_exact_discrete_dynamics():
    """The longest carrot distance against the farthest an axis can travel in the horizon
    from full speed to rest (exact zero-order-hold steps, |u| <= u_max - w_max, |v| <= v_max),
    by an LP; along a diagonal every axis does the same, so the reach is √3 times it."""
    from nerfreach.planning import MpcSettings
    from nerfreach.planning.mpc.carrot import (
        corridor_full_speed_reach as _corridor_full_speed_reach,
    )
    from nerfreach.planning.mpc.carrot import corridor_lookahead as _corridor_lookahead

    for max_speed in (2.0, 1.0):
        s = MpcSettings(mode="corridor", max_speed=max_speed)
        N, h, a, v = s.horizon, s.time_step, s.nominal_acceleration, s.max_speed
        # Variables: p_0..p_N, v_0..v_N, u_0..u_{N-1}.
        n = 2 * (N + 1) + N
        P, V, U = 0, N + 1, 2 * (N + 1)
        rows, rhs = [], []
        for k in range(N):
            row = np.zeros(n)
            row[[P + k + 1, P + k, V + k, U + k]] = [1.0, -1.0, -h, -0.5 * h * h]
            rows.append(row)
            rhs.append(0.0)
            row = np.zeros(n)
            row[[V + k + 1, V + k, U + k]] = [1.0, -1.0, -h]
            rows.append(row)
            rhs.append(0.0)
        for index, value in ((P, 0.0), (V, v), (V + N, 0.0)):
            row = np.zeros(n)
            row[index] = 1.0
            rows.append(row)
            rhs.append(value)
        bounds = [(None, None)] * (N + 1) + [(-v, v)] * (N + 1) + [(-a, a)] * N
        objective = np.zeros(n)
        objective[P + N] = -1.0
        answer = linprog(objective, A_eq=np.array(rows), b_eq=rhs, bounds=bounds, method="highs")
        assert answer.status == 0
        lp_reach = np.sqrt(3.0) * -answer.fun
        expected = max(lp_reach, _corridor_lookahead(s))
        assert _corridor_full_speed_reach(s) == pytest.approx(expected, rel=0.01)
    # The default settings: the full-speed reach is well beyond the rest-to-rest lookahead.
    default = MpcSettings(mode="corridor")
    assert _corridor_full_speed_reach(default) > 1.4 * _corridor_lookahead(default)


def test_carrot_goes_beyond_the_base_lookahead_only_where_the_route_is_straight():
    from nerfreach.planning.mpc.carrot import STRAIGHT_ROUTE_TOLERANCE
    from nerfreach.planning.mpc.carrot import (
        corridor_full_speed_reach as _corridor_full_speed_reach,
    )
    from nerfreach.planning.mpc.carrot import corridor_lookahead as _corridor_lookahead

    start = np.array([0.5, 0.5, 0.5])
    # A straight diagonal route of 17 m (waypoints on the line, as a grid route has).
    straight = start + np.linspace(0.0, 9.5, 8)[:, None] * np.ones(3)[None, :]
    problem, route = _corridor_problem(straight)
    base = _corridor_lookahead(problem.settings)
    longest = _corridor_full_speed_reach(problem.settings)
    carrot = problem.corridor_separation.carrot(start)
    assert carrot is not None
    assert route.project(carrot) == pytest.approx(longest, abs=1e-6)
    # An L-shaped route with its corner at the base lookahead minus 0.1 m: the chord to any
    # longer carrot passes the corner by more than the tolerance, so the carrot stays at the
    # base lookahead.
    corner = start + np.array([base - 0.1, 0.0, 0.0])
    bent = np.array([start, corner, corner + np.array([0.0, 6.0, 0.0])])
    problem, route = _corridor_problem(bent)
    carrot = problem.corridor_separation.carrot(start)
    assert carrot is not None
    assert route.project(carrot) == pytest.approx(base, abs=1e-6)
    # Independently: the first longer carrot's chord misses the corner by more than that.
    further = route.point_at(base + (longest - base) / 5)
    chord = further - start
    foot = start + np.clip((corner - start) @ chord / (chord @ chord), 0, 1) * chord
    assert np.linalg.norm(corner - foot) > STRAIGHT_ROUTE_TOLERANCE
    # Near the end of a fully covered route the goal set takes over (no carrot).
    assert (
        problem.corridor_separation.carrot(corner + np.array([0.0, 6.0 - 0.5 * base, 0.0])) is None
    )


def test_route_reference_starts_at_the_robot_and_joins_the_route():
    """Off the route (a cut corner), the assignment's reference starts at the measured
    position and lies on the route from half the horizon on."""
    start = np.array([0.5, 0.5, 0.5])
    waypoints = np.array([start, start + np.array([8.0, 0.0, 0.0])])
    problem, route = _corridor_problem(waypoints)
    N = problem.settings.horizon
    state = np.concatenate([start + np.array([0.5, 0.3, 0.0]), [1.0, 0.0, 0.0]])
    problem.corridor_separation.carrot(state[:3])
    reference = problem.corridor_separation.route_reference(state)
    assert reference.shape == (N + 1, 3)
    np.testing.assert_allclose(reference[0], state[:3])
    # The first step stays near the robot (0.3 m off the route, fading over N/2 steps).
    assert abs(reference[1, 1] - start[1]) == pytest.approx(0.3 * (1 - 2 / N), abs=1e-9)
    for point in reference[N // 2 :]:
        assert np.linalg.norm(route.point_at(route.project(point)) - point) < 1e-9
    # Progress along the route never goes backwards.
    assert np.all(np.diff(reference[1:, 0]) >= -1e-12)


def _gap_to_near_obstacles(region: Polytope, obstacles: list[Polytope]) -> float:
    """The smallest distance (exact GJK on the vertices) from ``region`` to the obstacles
    whose bounding boxes come within 1 cm of its own (the others are farther)."""
    from nerfreach.geometry.distance import gjk

    low, high = region.vertices.min(axis=0) - 0.01, region.vertices.max(axis=0) + 0.01
    gaps = [
        gjk(region.vertices, obstacle.vertices)[0]
        for obstacle in obstacles
        if np.all(obstacle.vertices.min(axis=0) <= high)
        and np.all(obstacle.vertices.max(axis=0) >= low)
    ]
    return min(gaps, default=np.inf)


def test_forest_regions_are_certified_clear_of_every_obstacle():
    """Forest seed 4 (quadrotor C-space pillars, 118 slanted facets each): Iris's tangent
    planes left regions overlapping pillars by up to 1.7e-7 m; every region now keeps a
    positive gap to every pillar (exact polytope distance, not the corridor's own test)."""
    from nerfreach.planning.safety.region_certificate import REGION_GAP
    from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

    scene = resolve_scenario(load_scenario(scenario_path("forest"), seed=4))
    obstacles = scene.cspace_obstacles()
    corridor = plan_corridor(
        scene.free_arena,
        obstacles,
        scene.start_position,
        scene.goal,
        scene.route_settings,
        scene.corridor_settings,
    )
    assert corridor.ok, corridor.detail
    gaps = [_gap_to_near_obstacles(region, obstacles) for region in corridor.regions]
    assert min(gaps) >= 0.5 * REGION_GAP, min(gaps)
    assert min(gaps) < 1e-3  # not vacuous: some region presses against a pillar


def test_certify_region_moves_only_the_facet_that_cuts_an_obstacle():
    """A box region whose face x <= 1 cuts 1e-7 m into an obstacle: that face moves in by
    1e-7 + gap, the other faces stay, and the exact distance becomes the gap."""
    from nerfreach.geometry.distance import gjk
    from nerfreach.planning.safety.region_certificate import certify_region

    region = Polytope.box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    cutting = Polytope.box([1.0 - 1e-7, 0.2, 0.2], [2.0, 0.8, 0.8])
    clear = Polytope.box([0.2, 0.2, 1.5], [0.8, 0.8, 2.0])  # 0.5 m beyond z <= 1
    A, b = certify_region(region.A, region.b, [cutting.vertices, clear.vertices], gap=1e-6)
    moved = np.flatnonzero(~np.isclose(b, region.b, rtol=0.0, atol=1e-15))
    assert len(moved) == 1 and np.allclose(A[moved[0]], [1.0, 0.0, 0.0])
    assert b[moved[0]] == pytest.approx(1.0 - 1e-7 - 1e-6, abs=1e-15)
    certified = Polytope.from_halfspaces(A, b)
    assert gjk(certified.vertices, cutting.vertices)[0] == pytest.approx(1e-6, rel=1e-6)
    assert gjk(region.vertices, cutting.vertices)[0] == 0.0
