"""The global guide (Iris regions + GCS path) and the MPC's target tracking."""

import dataclasses

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, cspace_obstacle
from nerfreach.planning.paths.guide import GlobalGuide, GuideSettings
from nerfreach.planning.paths.guide_tracker import GuideTracker
from nerfreach.runs import simulate
from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

LOWER, UPPER = np.zeros(3), np.full(3, 8.0)
BODY = Polytope.box([-0.2] * 3, [0.2] * 3)
# A wall across the box at x in [3.5, 4] with a slot at y > 6.5.
WALL = Polytope.box([3.5, -1.0, -1.0], [4.0, 6.5, 9.0])
CSPACE = [cspace_obstacle(WALL, BODY)]
START_POINT = np.array([1.0, 2.0, 4.0])
GOAL_POINT = np.array([7.0, 2.0, 4.0])


def _outside(points, obstacles, margin=0.0):
    """Per point: outside every obstacle by more than ``margin`` (some facet separates)."""
    points = np.atleast_2d(points)
    free = np.ones(len(points), dtype=bool)
    for obstacle in obstacles:
        A = obstacle.A / np.linalg.norm(obstacle.A, axis=1, keepdims=True)
        b = obstacle.b / np.linalg.norm(obstacle.A, axis=1)
        free &= np.max(points @ A.T - b, axis=1) > margin
    return free


@pytest.fixture(scope="module")
def guide():
    return GlobalGuide.build((LOWER, UPPER), CSPACE, START_POINT, GOAL_POINT)


def test_regions_are_collision_free_and_hold_start_and_goal(guide):
    assert guide.success, guide.status
    assert 2 <= guide.num_regions <= GuideSettings().max_regions
    assert any(region.PointInSet(START_POINT) for region in guide.regions)
    assert any(region.PointInSet(GOAL_POINT) for region in guide.regions)
    rng = np.random.default_rng(0)
    clearance = GuideSettings().clearance
    points = rng.uniform(LOWER, UPPER, (20000, 3))
    for region in guide.regions:
        samples = points[np.all(points @ region.A().T <= region.b(), axis=1)]
        assert len(samples) > 50
        assert _outside(samples, CSPACE, margin=clearance - 1e-6).all()
        assert np.all(samples >= LOWER + clearance - 1e-6)
        assert np.all(samples <= UPPER - clearance + 1e-6)


def test_path_connects_start_to_goal_through_free_space(guide):
    waypoints = guide.waypoints
    np.testing.assert_allclose(waypoints[0], START_POINT)
    np.testing.assert_allclose(waypoints[-1], GOAL_POINT)
    steps = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    assert steps.max() <= GuideSettings().waypoint_spacing + 1e-9
    assert _outside(waypoints, CSPACE).all()
    # every point of the polyline, not only the waypoints (dense along each segment)
    fractions = np.linspace(0.0, 1.0, 11)[:, None, None]
    dense = (waypoints[:-1] + fractions * (waypoints[1:] - waypoints[:-1])).reshape(-1, 3)
    assert _outside(dense, CSPACE).all()
    assert waypoints[:, 1].max() > 6.5  # through the slot
    assert guide.path_length == pytest.approx(steps.sum())
    assert guide.path_length > np.linalg.norm(GOAL_POINT - START_POINT)


def test_carrot_moves_forward_along_the_path(guide):
    lookahead = 1.0
    previous = -np.inf
    for point in guide.waypoints[::3]:
        carrot = guide.carrot(point + 0.05, lookahead)
        arc = guide.project(carrot)
        assert arc >= previous - 1e-9
        previous = arc
    np.testing.assert_allclose(guide.carrot(GOAL_POINT, lookahead), GOAL_POINT)
    np.testing.assert_allclose(guide.point_at(0.0), START_POINT)
    assert guide.project(guide.point_at(2.5)) == pytest.approx(2.5, abs=1e-6)
    # progress keeps the carrot from moving back
    far = guide.carrot(START_POINT, lookahead, progress=5.0)
    assert guide.project(far) == pytest.approx(6.0, abs=1e-6)


def test_no_path_is_a_result_not_an_exception():
    closed = [cspace_obstacle(Polytope.box([3.5, -1, -1], [4.0, 9, 9]), BODY)]
    settings = GuideSettings(max_regions=4, num_samples=500)
    blocked = GlobalGuide.build((LOWER, UPPER), closed, START_POINT, GOAL_POINT, settings)
    assert not blocked.success and "no path" in blocked.status
    assert len(blocked.waypoints) == 0 and blocked.path_length == 0.0
    inside = GlobalGuide.build((LOWER, UPPER), CSPACE, START_POINT, np.array([3.75, 2, 4]))
    assert not inside.success and "goal" in inside.status
    with pytest.raises(NerfreachError):
        inside.point_at(0.0)


def test_mpc_with_a_target_keeps_every_constraint(mpc_scene):
    """Closed loop toward targets (then the goal set): every verified plan satisfies every
    constraint, re-derived from the settings; the osqp and drake backends agree."""
    positions = {}
    for backend in ("osqp", "drake"):
        problem = mpc_scene.problem(
            dataclasses.replace(mpc_scene.settings, backend="program", solver_backend=backend),
            target_tracking=True,
        )
        rng = np.random.default_rng(0)
        state = mpc_scene.start.copy()
        trace = []
        for tick in range(36):
            target = np.array([4.5, 0.8, 0.8]) if tick < 24 else None
            plan = problem.solve(state, tick * 0.1, target=target)
            assert plan.success, plan.status
            mpc_scene.check_plan_constraints(problem, plan, state)
            state = mpc_scene.exact_step(state, plan.inputs[0] + rng.uniform(-0.05, 0.05, 3), 0.1)
            trace.append(state[:3])
        positions[backend] = np.array(trace)
        assert positions[backend][23, 0] > 3.4  # went toward the target (x), not the goal
    np.testing.assert_allclose(positions["osqp"], positions["drake"], atol=2e-2)


def test_tracking_workspace_is_the_program(mpc_scene):
    """After tracking ticks (and a switch back), the workspace's P, q and constant equal the
    MathematicalProgram's costs."""
    program = dataclasses.replace(mpc_scene.settings, backend="program")
    problem = mpc_scene.problem(program, target_tracking=True)
    rng = np.random.default_rng(2)
    state = mpc_scene.start.copy()
    for tick, target in enumerate([np.array([3.0, 1.0, 0.5])] * 3 + [None, np.array([1, 2, 3.0])]):
        plan = problem.solve(state, tick * 0.1, target=target)
        state = np.concatenate([plan.positions[1], plan.velocities[1]])
        prog = problem.program
        qp = problem.qp_matrices()
        for _ in range(2):
            x = rng.normal(size=prog.num_vars())
            cost = sum(prog.EvalBinding(binding, x)[0] for binding in prog.GetAllCosts())
            P = qp.P.toarray()
            P = P + np.triu(P, 1).T
            np.testing.assert_allclose(0.5 * x @ P @ x + qp.q @ x + qp.constant, cost, rtol=1e-12)


def test_tracking_off_by_default_and_unchanged_without_target(mpc_scene):
    start = mpc_scene.start
    with pytest.raises(NerfreachError, match="target_tracking"):
        mpc_scene.problem().solve(start, 0.0, target=np.ones(3))
    with pytest.raises(NerfreachError, match="target"):
        mpc_scene.problem(target_tracking=True).solve(start, 0.0, target=np.ones(2))
    plain, tracking = mpc_scene.problem(), mpc_scene.problem(target_tracking=True)
    state_plain = state_tracking = start.copy()
    for tick in range(5):
        a = plain.solve(state_plain, tick * 0.1)
        b = tracking.solve(state_tracking, tick * 0.1)
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-6)
        state_plain = np.concatenate([a.positions[1], a.velocities[1]])
        state_tracking = np.concatenate([b.positions[1], b.velocities[1]])


def _straight_guide(length: float = 10.0) -> GlobalGuide:
    """A guide whose path runs along x from the origin (a hand-made path, no Iris)."""
    waypoints = np.array([[0.0, 0.0, 0.0], [0.5 * length, 0.0, 0.0], [length, 0.0, 0.0]])
    return GlobalGuide(
        success=True, status="test", regions=(), waypoints=waypoints, coverage=1.0, build_s=0.0
    )


def test_guide_tracker_carrot_and_progress_on_a_straight_path():
    tracker = GuideTracker(_straight_guide(10.0), lookahead=1.5)
    # Closed form on a straight path: the projection of (x, y, z) is x; the carrot x + 1.5.
    target, progress = tracker.target(np.array([2.0, 0.7, -0.3]), 0.0)
    assert progress == pytest.approx(2.0)
    np.testing.assert_allclose(target, [3.5, 0.0, 0.0])
    # The progress only moves forward: back at x = 1 the carrot stays ahead of x = 2.
    target, progress = tracker.target(np.array([1.0, 0.0, 0.0]), progress)
    assert progress == pytest.approx(2.0)
    np.testing.assert_allclose(target, [3.5, 0.0, 0.0])
    # Within the lookahead of the path's end: no target (the goal set takes over).
    target, progress = tracker.target(np.array([8.6, 0.0, 0.0]), progress)
    assert target is None and progress == pytest.approx(8.6)
    # A failed guide never gives a target and leaves the progress alone.
    failed = GlobalGuide(
        success=False, status="no", regions=(), waypoints=np.zeros((0, 3)), coverage=0.0, build_s=0
    )
    assert GuideTracker(failed, 1.0).target(np.ones(3), 0.25) == (None, 0.25)


def test_guide_tracker_default_lookahead_is_the_plans_reach(mpc_scene):
    settings = mpc_scene.settings
    T = settings.horizon * settings.time_step
    a = settings.max_acceleration - settings.actuation_error
    expected = np.sqrt(3.0) * min(settings.max_speed * T, a * T * T / 4.0)
    assert GuideTracker.default_lookahead(settings) == pytest.approx(expected)
    with pytest.raises(NerfreachError, match="lookahead"):
        GuideTracker(_straight_guide(), lookahead=-1.0)


@pytest.mark.slow
def test_wall_scenario_guided_reaches_goal_collision_free(tmp_path):
    """One full run of the guided wall mission."""
    scenario = load_scenario(scenario_path("wall"))
    assert scenario.mpc.global_guide is False
    guided = dataclasses.replace(scenario, mpc=dataclasses.replace(scenario.mpc, global_guide=True))
    metrics = simulate(guided, tmp_path / "guided", figures=False, duration_s=20.0).to_dict()
    assert metrics["goal_reached"] and metrics["collisions"] == 0
    assert metrics["guide_regions"] >= 2 and metrics["guide_path_length_m"] > 6.0
    resolved = resolve_scenario(scenario)
    assert resolved.goal_distance(resolved.start_position) > 5.0


def test_wall_scenario_plain_mpc_stalls_behind_the_wall(tmp_path):
    """A short run: without a guide the facets MPC stops behind the wall, collision-free."""
    scenario = load_scenario(scenario_path("wall"))
    plain = simulate(scenario, tmp_path / "plain", figures=False, duration_s=6.0).to_dict()
    assert not plain["goal_reached"] and plain["final_goal_distance_m"] > 3.0
    assert plain["collisions"] == 0
    assert "guide_regions" not in plain
