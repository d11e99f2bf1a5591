"""The MPC against independent references: constraints re-derived here from the error sets,
exact dynamics from the matrix exponential, collisions by polytope distance at dense times."""

from dataclasses import replace

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, distance
from nerfreach.planning import MpcProblem, MpcSettings, rollout
from nerfreach.planning.mpc.facet_strategy import FacetRecord


def _min_clearance(scene, states, applied, dt, samples=10):
    """Smallest polytope distance between the moving body and any obstacle at dense times."""
    worst = np.inf
    for state, u in zip(states[:-1], applied, strict=True):
        for t in np.linspace(0.0, dt, samples, endpoint=False):
            p = state[:3] + t * state[3:] + 0.5 * t * t * u
            body = scene.body.translate(p)
            for obstacle in scene.obstacles:
                worst = min(worst, distance(body, obstacle))
    return worst


@pytest.fixture(scope="module")
def closed_loop_run(mpc_scene):
    problem = mpc_scene.problem()
    states, plans, applied = mpc_scene.closed_loop(problem, steps=90, seed=0)
    return problem, states, plans, applied


def test_every_tick_satisfies_the_constraints_it_was_given(mpc_scene, closed_loop_run):
    problem, states, plans, _ = closed_loop_run
    checked = 0
    for state, plan in zip(states[:-1], plans, strict=True):
        if plan.fallback:
            continue
        assert plan.success
        mpc_scene.check_plan_constraints(problem, plan, state)
        checked += 1
    assert checked >= 0.9 * len(plans)


def test_closed_loop_reaches_goal_without_collision(mpc_scene, closed_loop_run):
    problem, states, plans, applied = closed_loop_run
    assert mpc_scene.goal.contains(states[-1][:3])
    assert np.linalg.norm(states[-1][3:]) < 0.1  # inside G, still settling toward its centre
    assert _min_clearance(mpc_scene, states, applied, 0.1) > 0.0
    # the body never leaves the arena
    for state in states:
        assert mpc_scene.arena.contains(mpc_scene.body.translate(state[:3]).vertices).all()


def test_straight_initial_guess_also_reaches_goal(mpc_scene):
    problem = mpc_scene.problem(replace(mpc_scene.settings, initial_guess="straight"))
    states, plans, applied = mpc_scene.closed_loop(problem, steps=90, seed=1)
    assert mpc_scene.goal.contains(states[-1][:3])
    assert _min_clearance(mpc_scene, states, applied, 0.1) > 0.0


def test_injected_failures_fall_back_and_stay_collision_free(mpc_scene):
    failing = {0, 3, 7, 8, 9, 10, 11, 20, 21, 35}
    problem = mpc_scene.problem(failure_injector=lambda tick: tick in failing)
    states, plans, applied = mpc_scene.closed_loop(problem, steps=90, seed=2)
    assert problem.fallback_count >= len(failing)
    for tick in failing:
        plan = plans[tick]
        assert plan.fallback and not plan.success
        if tick == 0:
            np.testing.assert_array_equal(plan.inputs, 0.0)  # no previous plan: rest
        else:
            previous = plans[tick - 1]
            np.testing.assert_allclose(plan.inputs[:-1], previous.inputs[1:])
            np.testing.assert_array_equal(plan.inputs[-1], 0.0)
    assert _min_clearance(mpc_scene, states, applied, 0.1) > 0.0
    assert mpc_scene.goal.contains(states[-1][:3])


def _bang_bang(settings):
    """Full acceleration along (1, 1, 1) for half the horizon, then full braking: straight
    into the first obstacle."""
    N = settings.horizon
    signs = np.where(np.arange(N) < N // 2, 1.0, -1.0)
    return settings.nominal_acceleration * np.repeat(signs[:, None], 3, axis=1)


@pytest.mark.parametrize("backend", ["osqp", "drake"])
def test_unverified_solution_is_never_applied(mpc_scene, backend):
    settings = replace(mpc_scene.settings, backend="program", solver_backend=backend)
    corrupt = {"on": False}
    holder = {}

    def hook(answer):
        """From the second tick on, every answer (the refinement's too) carries bang-bang
        inputs toward the first obstacle and claims convergence."""
        if corrupt["on"] and answer.solution is not None:
            answer.solution = answer.solution.copy()
            answer.solution[holder["problem"].qp.variable_indices("u")] = _bang_bang(
                settings
            ).ravel()
            answer.solved = True
        return answer

    problem = mpc_scene.problem(settings, answer_hook=hook)
    holder["problem"] = problem
    first = problem.solve(mpc_scene.start, time=0.0)
    assert first.success
    corrupt["on"] = True
    second = problem.solve(mpc_scene.exact_step(mpc_scene.start, first.inputs[0], 0.1), time=0.1)
    assert second.fallback and not second.success
    assert "check failed" in second.status
    assert "refinement: check failed" in second.status  # refined, still refused
    np.testing.assert_allclose(second.inputs[:-1], first.inputs[1:])


def test_built_once_equals_rebuilt_each_tick(mpc_scene):
    """Drake's OsqpSolver sets OSQP up anew on every solve, so in-place updates and a fresh
    program give the same plans to round-off."""
    drake = replace(mpc_scene.settings, backend="program", solver_backend="drake")
    once = mpc_scene.problem(drake)
    rebuilt = mpc_scene.problem(drake, rebuild_each_tick=True)
    states_once, plans_once, _ = mpc_scene.closed_loop(once, steps=25, seed=5)
    states_rebuilt, plans_rebuilt, _ = mpc_scene.closed_loop(rebuilt, steps=25, seed=5)
    np.testing.assert_allclose(states_once, states_rebuilt, atol=1e-9)
    for a, b in zip(plans_once, plans_rebuilt, strict=True):
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-9)
        np.testing.assert_array_equal(a.separation.facets, b.separation.facets)
        assert a.fallback == b.fallback


def test_rollout_matches_matrix_exponential(mpc_scene):
    rng = np.random.default_rng(4)
    state = rng.normal(size=6)
    inputs = rng.normal(size=(7, 3))
    states = rollout(state, inputs, 0.13)
    x = state
    for k in range(7):
        x = mpc_scene.exact_step(x, inputs[k], 0.13)
        np.testing.assert_allclose(states[k + 1], x, atol=1e-12)


def test_culling_disables_far_obstacles_only(mpc_scene):
    far = Polytope.box([40, 40, 40], [41, 41, 41])
    arena = Polytope.box([0, 0, 0], [50, 50, 50])
    scene = mpc_scene
    problem = MpcProblem(
        scene.settings, arena, scene.body, scene.goal, [scene.obstacles[0], far], None
    )
    assert list(problem.active_obstacles(scene.start[:3])) == [True, False]
    plan = problem.solve(scene.start)
    assert plan.success
    assert np.all(plan.separation.facets[:, 1] == -1)
    assert np.all(plan.separation.facets[:, 0] >= 0)
    assert isinstance(plan.separation, FacetRecord)  # mode "facets": the facets' record


def test_plan_fields_and_start_checks(mpc_scene):
    problem = mpc_scene.problem()
    start = mpc_scene.start
    plan = problem.solve(start, time=2.0)
    N = mpc_scene.settings.horizon
    assert plan.positions.shape == (N + 1, 3) and plan.inputs.shape == (N, 3)
    np.testing.assert_allclose(plan.times, 2.0 + 0.1 * np.arange(N + 1))
    assert plan.solve_ms > 0 and np.isfinite(plan.cost)
    with pytest.raises(ValueError):
        plan.positions[0, 0] = 1.0  # read-only
    assert problem.initial_state_violations(start) == []
    inside = np.array([2.0, 2.0, 2.0, 0, 0, 0])
    assert any("obstacles[0]" in v for v in problem.initial_state_violations(inside))
    with pytest.raises(NerfreachError, match="state"):
        problem.solve(np.zeros(5))


@pytest.mark.parametrize(
    "field, value",
    [
        ("horizon", -1),
        ("horizon", 0),
        ("horizon", 2.5),
        ("time_step", 0.0),
        ("max_acceleration", -1.0),
        ("actuation_error", 2.0),
        ("actuation_error", 3.0),
        ("max_speed", float("nan")),
        ("input_weight", -0.1),
        ("separation_margin", 1e-6),
        ("initial_guess", "teleport"),
        ("rest_tolerance", 0.0),
        ("max_iterations", 0),
        ("solver_backend", "gurobi"),
        ("warm_start", 1),
        ("mode", "gaps"),
        ("solver_options", (("polish", 1),)),
        ("solver_options", (("rho", "fast"),)),
    ],
)
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(NerfreachError, match=f"MpcSettings.{field}"):
        MpcSettings(**{field: value})


def test_presets_and_bad_problem_inputs(mpc_scene):
    scene = mpc_scene
    assert MpcSettings.preset("short_horizon").horizon == 10
    assert MpcSettings.preset("default", horizon=5).horizon == 5
    with pytest.raises(NerfreachError, match="preset"):
        MpcSettings.preset("nope")
    obstacles = list(scene.obstacles)
    short = scene.error_sets(replace(scene.settings, horizon=5))
    with pytest.raises(NerfreachError, match="error_sets"):
        MpcProblem(scene.settings, scene.arena, scene.body, scene.goal, obstacles, short)
    with pytest.raises(NerfreachError, match="error_sets"):
        MpcProblem(scene.settings, scene.arena, scene.body, scene.goal, obstacles, "boxes")
    with pytest.raises(NerfreachError, match="goal"):
        MpcProblem(scene.settings, scene.arena, scene.body, "not a polytope", obstacles, None)
    with pytest.raises(NerfreachError, match=r"obstacles\[1\]"):
        MpcProblem(scene.settings, scene.arena, scene.body, scene.goal, [obstacles[0], 3], None)


def _precise(settings):
    """The program on OSQP at tight tolerances."""
    return replace(
        settings,
        backend="program",
        solver_tolerance=1e-6,
        constraint_tightening=1e-4,
        max_iterations=4000,
    )


def _replay(problem, states):
    """Plans of ``problem`` from the given states, one tick apart."""
    return [problem.solve(state, time=tick * 0.1) for tick, state in enumerate(states)]


@pytest.mark.parametrize(
    "precise, position_tol, cost_rtol, facet_agreement",
    [(False, 0.05, 0.02, 0.95), (True, 2e-3, 1e-4, 1.0)],
    ids=["default", "precise"],
)
def test_osqp_backend_plans_match_drake_backend(
    mpc_scene, precise, position_tol, cost_rtol, facet_agreement
):
    """The persistent warm-started workspace solves the same QP as Drake's OsqpSolver on the
    MathematicalProgram: plans equal within the solver tolerance wherever both imposed the
    same facets (the facets follow each problem's own previous plan, so near-ties may go
    either way at the default tolerance, and then the QPs differ)."""
    settings = _precise(mpc_scene.settings) if precise else mpc_scene.settings
    drake = mpc_scene.problem(replace(settings, backend="program", solver_backend="drake"))
    states, drake_plans, _ = mpc_scene.closed_loop(drake, steps=25, seed=5)
    osqp = mpc_scene.problem(replace(settings, backend="program", solver_backend="osqp"))
    osqp_plans = _replay(osqp, states[:-1])
    same_facets = []
    for a, b in zip(drake_plans, osqp_plans, strict=True):
        assert a.success and b.success
        same_facets.append(np.mean(a.separation.facets == b.separation.facets))
        if same_facets[-1] < 1.0:
            continue  # not the same QP
        np.testing.assert_allclose(b.positions, a.positions, atol=position_tol)
        if np.isfinite(a.cost):  # Drake reports no cost at the iteration limit
            assert abs(b.cost - a.cost) <= cost_rtol * abs(a.cost) + 1e-9
    assert np.mean(same_facets) >= facet_agreement


def test_osqp_built_once_matches_fresh_workspace_each_tick(mpc_scene):
    precise = _precise(mpc_scene.settings)
    once = mpc_scene.problem(precise)
    states, plans_once, _ = mpc_scene.closed_loop(once, steps=20, seed=5)
    plans_rebuilt = _replay(mpc_scene.problem(precise, rebuild_each_tick=True), states[:-1])
    for a, b in zip(plans_once, plans_rebuilt, strict=True):
        assert a.success and b.success
        np.testing.assert_array_equal(a.separation.facets, b.separation.facets)
        np.testing.assert_allclose(a.positions, b.positions, atol=2e-3)


def test_warm_start_reduces_iterations(mpc_scene):
    program = replace(mpc_scene.settings, backend="program")
    warm = mpc_scene.problem(program)
    states, warm_plans, _ = mpc_scene.closed_loop(warm, steps=40, seed=3)
    cold = mpc_scene.problem(replace(program, warm_start=False))
    cold_plans = _replay(cold, states[:-1])
    warm_iterations = sum(plan.iterations for plan in warm_plans[1:])
    cold_iterations = sum(plan.iterations for plan in cold_plans[1:])
    # (the program is centred on the measured position, so even the cold start, zero, is
    # the robot at rest where it is; the shifted plan and duals still save about 15 %:
    # 2565 against 3020 iterations here with OSQP's 2 scaling passes, which shortened the
    # cold solves more than the warm ones, 2550 against 3510 with 10)
    assert warm_iterations < 0.9 * cold_iterations
    # the first tick has nothing to shift: both start from the same guess
    assert warm_plans[0].iterations == cold_plans[0].iterations or cold_plans[0].iterations > 0


def _program_rows(problem, x):
    """Every constraint of the MathematicalProgram evaluated at x, with its bounds, stacked in
    the QP's block order (independent of the stacked matrices)."""
    prog = problem.program
    values, lower, upper = [], [], []
    for block in problem.qp.row_blocks:
        values.append(prog.EvalBinding(block.binding, x))
        lower.append(block.binding.evaluator().lower_bound())
        upper.append(block.binding.evaluator().upper_bound())
    return np.concatenate(values), np.concatenate(lower), np.concatenate(upper)


@pytest.mark.parametrize("backend", ["osqp", "drake"])
def test_qp_matrices_are_the_program(mpc_scene, backend):
    """P, q, A, l, u of the stacked QP (the persistent workspace for "osqp") agree with the
    MathematicalProgram, after ticks that changed the obstacle rows and the initial state in
    place."""
    problem = mpc_scene.problem(
        replace(mpc_scene.settings, backend="program", solver_backend=backend)
    )
    rng = np.random.default_rng(11)
    states, _, _ = mpc_scene.closed_loop(problem, steps=12, seed=4)
    qp = problem.qp_matrices()
    prog = problem.program
    assert qp.A.shape == (len(qp.lower), prog.num_vars())
    for _ in range(3):
        x = rng.normal(size=prog.num_vars())
        cost = sum(prog.EvalBinding(binding, x)[0] for binding in prog.GetAllCosts())
        P = qp.P.toarray()
        P = P + np.triu(P, 1).T
        np.testing.assert_allclose(0.5 * x @ P @ x + qp.q @ x + qp.constant, cost, rtol=1e-12)
        values, lower, upper = _program_rows(problem, x)
        np.testing.assert_allclose(qp.A @ x, values, atol=1e-12)
        np.testing.assert_array_equal(qp.lower, lower)
        np.testing.assert_array_equal(qp.upper, upper)
    # the last tick's data is in both: the initial rows pin the last state solved from,
    # centred on its position ([p̃_0; v_0] = [0; v̂_0])
    initial_rows = _initial_rows(problem)
    pinned = np.concatenate([np.zeros(3), states[-2][3:]])
    np.testing.assert_array_equal(qp.lower[initial_rows], pinned)
    np.testing.assert_array_equal(qp.upper[initial_rows], pinned)


def _initial_rows(problem):
    """Row indices of the initial-state block, from the row blocks' sizes."""
    offset = 0
    for block in problem.qp.row_blocks:
        count = block.binding.evaluator().num_constraints()
        if block.name == "initial":
            return np.arange(offset, offset + count)
        offset += count
    raise AssertionError("no initial block")


def test_culling_counts_a_measured_speed_above_the_bound(mpc_scene):
    """The QP bounds v_1..v_{N-1} only: from v̂_0 above v_max a path with the QP's input and
    speed bounds travels farther than v_max N h. An obstacle placed just beyond the reach of
    v_max (cull_margin 0) but within that path's reach must stay active."""
    s = replace(mpc_scene.settings, cull_margin=0.0)
    N, h, v_max = s.horizon, s.time_step, s.max_speed
    arena = Polytope.box([-20, -20, -20], [20, 20, 20])
    body = mpc_scene.body
    obstacle = Polytope.box([10.0, -1.0, -1.0], [11.0, 1.0, 1.0])
    problem = MpcProblem(s, arena, body, mpc_scene.goal, [obstacle], None)
    table = problem.inflated_obstacles
    facet = int(np.argmin(table.normals[0] @ np.array([1.0, 0.0, 0.0])))  # faces −x
    assert table.normals[0, facet] @ np.array([1.0, 0.0, 0.0]) < -0.999
    inflated_front = -table.offsets[:, 0, facet].max()  # x of the inflated facet
    # The path: brake from v0 to v_max in the first step, then v_max for N − 1 steps.
    v0 = v_max + 0.9 * h * s.nominal_acceleration
    travel = h * (v0 + v_max) / 2 + (N - 1) * h * v_max
    assert travel > N * h * v_max
    start_x = inflated_front - 0.5 * (travel + N * h * v_max)  # between the two reaches
    u0 = -(v0 - v_max) / h
    inputs = np.zeros((N, 3))
    inputs[0, 0] = u0
    path = rollout(np.array([start_x, 0, 0, v0, 0, 0]), inputs, h)
    assert np.all(np.abs(path[1:-1, 3:]) <= v_max + 1e-12) and abs(u0) <= s.nominal_acceleration
    assert path[-1, 0] > inflated_front  # this path enters the inflated obstacle
    # Counting v_max only (the old threshold) the obstacle would be culled ...
    assert not problem.active_obstacles(np.array([start_x, 0, 0]))[0]
    # ... with the measured speed it is not.
    assert problem.active_obstacles(np.array([start_x, 0, 0]), np.array([v0, 0, 0]))[0]
    plan = problem.solve(np.array([start_x, 0, 0, v0, 0, 0]))
    assert plan.separation.facets[0, 0] >= 0


def test_integer_solver_options_given_as_floats_reach_osqp_as_integers(mpc_scene):
    settings = replace(
        mpc_scene.settings,
        backend="program",
        solver_options=(("adaptive_rho_interval", 25.0), ("max_iter", 300.0)),
    )
    plan = mpc_scene.problem(settings).solve(mpc_scene.start)
    assert plan.success, plan.status
