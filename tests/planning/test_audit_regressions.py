"""Regression tests for bugs found by independent audits of the planner."""

import numpy as np
import pytest

from nerfreach.campaigns.variants import no_tube_problem
from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning.paths.route import RouteSettings, plan_route


def _window_scene() -> tuple[Polytope, list[Polytope], Polytope]:
    """A C-space wall at x in [2.3, 2.7] with a 0.4 m square hole (y, z in [0.1, 0.5])."""
    free_arena = Polytope.box([0, -1, -1], [5, 1, 1])
    wall = [
        Polytope.box([2.3, -2, -2], [2.7, 0.1, 2]),
        Polytope.box([2.3, 0.5, -2], [2.7, 2, 2]),
        Polytope.box([2.3, 0.1, -2], [2.7, 0.5, 0.1]),
        Polytope.box([2.3, 0.1, 0.5], [2.7, 0.5, 2]),
    ]
    goal = Polytope.box([4.4, -0.1, -0.1], [4.6, 0.1, 0.1])
    return free_arena, wall, goal


def test_window_scene_has_a_route_at_the_default_resolution():
    free_arena, wall, goal = _window_scene()
    route = plan_route(free_arena, wall, np.array([0.5, 0, 0]), goal, RouteSettings())
    assert route.status == "found"


def test_grid_over_max_nodes_is_not_reported_as_no_route():
    free_arena, wall, goal = _window_scene()
    settings = RouteSettings(resolution=0.01)  # 19.3 M nodes > max_nodes = 3 M
    with pytest.raises(NerfreachError, match="^route_resolution: .* exceeds"):
        plan_route(free_arena, wall, np.array([0.5, 0, 0]), goal, settings)


def test_no_tube_rows_are_the_bare_cspace_obstacles_and_regions(mpc_scene, corridor_scene):
    """The no-tube ablation keeps no margin of its own: every obstacle row of segments
    0..N-2 is a bare C-space facet (no tube, no chord margin), every region row a bare region
    facet, the arena rows Ω ⊖ S, and the QP's tightening is a numerical tolerance only. (The
    last segment keeps the position hold's envelope, which the fallback needs.)"""
    scene = mpc_scene
    problem = no_tube_problem(scene.settings, scene.arena, scene.body, scene.goal, scene.obstacles)
    assert problem.settings.constraint_tightening <= 1e-5
    N = problem.settings.horizon
    plan = problem.solve(scene.start, 0.0)
    assert plan.success
    checked = 0
    for i, cspace in enumerate(problem.cspace_obstacles):
        norms = np.linalg.norm(cspace.A, axis=1)
        for k in range(N - 1):
            j = plan.separation.facets[k, i]
            if j >= 0:
                assert plan.separation.offsets[k, i] == pytest.approx(
                    cspace.b[j] / norms[j], abs=1e-12
                )
                checked += 1
    assert checked > 0
    A, limits = problem.arena_limits
    body_support = (A @ scene.body.vertices.T).max(axis=1)
    arena_b = np.array([scene.arena_upper] * 3 + [0.0] * 3)
    order = [
        np.flatnonzero(np.all(np.isclose(A, row), axis=1))[0]
        for row in np.vstack([np.eye(3), -np.eye(3)])
    ]
    np.testing.assert_allclose(
        limits[: N - 1][:, order], np.tile(arena_b - body_support[order], (N - 1, 1)), atol=1e-12
    )

    s = corridor_scene.settings
    problem = no_tube_problem(s, corridor_scene.arena, corridor_scene.body, corridor_scene.goal, [])
    problem.set_corridor(corridor_scene.corridor)
    rows = problem.region_rows
    for g, region in enumerate(corridor_scene.regions):
        norms = np.linalg.norm(region.A, axis=1)
        np.testing.assert_allclose(
            rows.limits[: N - 1, g, : len(region.b)],
            np.tile(region.b / norms, (N - 1, 1)),
            atol=1e-12,
        )


def test_the_global_guide_with_corridor_mode_is_refused_naming_the_field(tmp_path):
    """The guide's carrot and the corridor's pull apart (a three-wall slalom stalled with 14
    re-plans): the combination is refused in one line, in a scenario file and in code."""
    from nerfreach.planning import MpcSettings
    from nerfreach.scenarios import load_scenario
    from nerfreach.systems.mpc_controller import MpcController

    path = tmp_path / "guided.yaml"
    path.write_text(
        "name: t\narena: {lower: [0, 0, 0], upper: [4, 4, 4]}\nstart: {position: [1, 1, 1]}\n"
        "goal: {kind: point, position: [3, 3, 3]}\nmpc: {mode: corridor, global_guide: true}\n",
        encoding="utf-8",
    )
    with pytest.raises(NerfreachError, match=r": mpc\.global_guide: expected false") as caught:
        load_scenario(path)
    assert "\n" not in str(caught.value)
    arena = Polytope.box([0, 0, 0], [4, 4, 4])
    with pytest.raises(NerfreachError, match="^global_guide: expected False"):
        MpcController(MpcSettings(mode="corridor"), arena, global_guide=True)
    MpcController(MpcSettings(mode="facets"), arena, global_guide=True)  # the guide's mode


def test_the_goal_is_held_under_a_constant_push_within_w():
    """S2 with the actuation error at a constant corner of W, (+1, +1, +1) w_max, for 20 s.
    The terminal term over p_N + e with e free in E(t_N) was zero anywhere within the
    terminal tube of G: the robot stopped 3.6-4.8 cm outside G and stayed there. Now, from 10 s
    on, it stays inside G, at rest, within G's inscribed ball around the Chebyshev centre
    (an LP here) that the terminal term pulls the nominal plan's end to."""
    from scipy.optimize import linprog

    from nerfreach.planning import MpcProblem
    from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

    scene = resolve_scenario(load_scenario(scenario_path("s2"), seed=0))
    s = scene.mpc_settings()
    goal = scene.goal
    norms = np.linalg.norm(goal.A, axis=1)
    ball = linprog(
        [0, 0, 0, -1],
        A_ub=np.hstack([goal.A, norms[:, None]]),
        b_ub=goal.b,
        bounds=[(None, None)] * 4,
        method="highs",
    )
    centre, radius = ball.x[:3], ball.x[3]
    problem = MpcProblem(s, scene.arena, scene.body, goal, scene.obstacles)
    push = np.full(3, s.actuation_error)
    h = s.time_step
    state = scene.start_state.copy()
    distances = []
    for tick in range(200):
        plan = problem.solve(state, tick * h)
        p, v, a = state[:3], state[3:], plan.inputs[0] + push  # exact step under the push
        state = np.concatenate([p + h * v + 0.5 * h * h * a, v + h * a])
        distances.append(scene.goal_distance(state[:3]))
    assert max(distances[100:]) == 0.0, max(distances[100:])
    assert np.abs(state[3:]).max() < 1e-3
    assert np.linalg.norm(state[:3] - centre) < radius
    assert problem.fallback_count == 0
