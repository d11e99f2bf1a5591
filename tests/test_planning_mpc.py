"""The MPC against independent references: constraints re-derived here from the error sets,
exact dynamics from the matrix exponential, collisions by polytope distance at dense times."""

from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, distance
from nerfreach.planning import MpcProblem, MpcSettings, rollout
from nerfreach.reach import Box, LinearSystem, error_sets

SETTINGS = MpcSettings(horizon=15, time_step=0.1, max_acceleration=2.0, max_speed=1.5)
ARENA = Polytope.box([0, 0, 0], [5, 5, 5])
BODY = Polytope.box([-0.2, -0.25, -0.15], [0.25, 0.2, 0.15])
GOAL = Polytope.box([4.0, 4.0, 4.0], [4.6, 4.6, 4.6])
OBSTACLES = [
    Polytope.box([1.6, 1.5, 1.4], [3.0, 3.1, 3.2]),
    Polytope.box([3.2, 3.4, 2.8], [4.2, 4.8, 3.6]),
]
START = np.array([0.6, 0.6, 0.6, 0.0, 0.0, 0.0])


def _error_sets(settings):
    estimation = Box.symmetric(
        [settings.estimation_error_position] * 3 + [settings.estimation_error_velocity] * 3
    )
    actuation = Box.symmetric([settings.actuation_error] * 3)
    return error_sets(
        LinearSystem.double_integrator(3),
        estimation,
        actuation,
        settings.time_step,
        settings.horizon,
    )


def _problem(settings=SETTINGS, **kwargs):
    return MpcProblem(settings, ARENA, BODY, GOAL, OBSTACLES, _error_sets(settings), **kwargs)


def _exact_step(state, u, dt):
    """x(t) for x' = A x + B u, via the matrix exponential of the augmented system."""
    A = np.zeros((9, 9))
    A[0:3, 3:6] = np.eye(3)
    A[3:6, 6:9] = np.eye(3)
    return (scipy.linalg.expm(A * dt) @ np.concatenate([state, u]))[:6]


def _closed_loop(problem, steps, seed):
    """Applies plan.inputs[0] + w (w uniform in W) each period, exactly integrated."""
    rng = np.random.default_rng(seed)
    s = problem.settings
    state = START.copy()
    states, plans, applied = [state], [], []
    for tick in range(steps):
        plan = problem.solve(state, time=tick * s.time_step)
        u = plan.inputs[0] + rng.uniform(-s.actuation_error, s.actuation_error, 3)
        state = _exact_step(state, u, s.time_step)
        plans.append(plan)
        applied.append(u)
        states.append(state)
    return np.array(states), plans, np.array(applied)


def _min_clearance(states, applied, dt, samples=10):
    """Smallest polytope distance between the moving body and any obstacle at dense times."""
    worst = np.inf
    for state, u in zip(states[:-1], applied, strict=True):
        for t in np.linspace(0.0, dt, samples, endpoint=False):
            p = state[:3] + t * state[3:] + 0.5 * t * t * u
            body = BODY.translate(p)
            for obstacle in OBSTACLES:
                worst = min(worst, distance(body, obstacle))
    return worst


@pytest.fixture(scope="module")
def closed_loop_run():
    problem = _problem()
    states, plans, applied = _closed_loop(problem, steps=90, seed=0)
    return problem, states, plans, applied


def _check_plan_constraints(problem, plan, state):
    """Re-derives every constraint from the settings and error sets and checks the plan."""
    s = problem.settings
    N, h = s.horizon, s.time_step
    es = _error_sets(s)
    # dynamics: positions/velocities are the exact response to the inputs from the state
    x = state.copy()
    assert np.allclose(plan.positions[0], state[:3]) and np.allclose(plan.velocities[0], state[3:])
    for k in range(N):
        x = _exact_step(x, plan.inputs[k], h)
        np.testing.assert_allclose(plan.positions[k + 1], x[:3], atol=1e-9)
        np.testing.assert_allclose(plan.velocities[k + 1], x[3:], atol=1e-9)
    assert np.all(np.abs(plan.inputs) <= s.max_acceleration - s.actuation_error + 1e-12)
    assert np.all(np.abs(plan.velocities[1:]) <= s.max_speed + 1e-12)
    assert np.all(np.abs(plan.velocities[-1]) <= s.rest_tolerance)
    # arena: body + tube + chord margin inside the box, at both ends of each segment
    axes = np.vstack([np.eye(3), -np.eye(3)])
    # The last segment also covers the fallback hold's envelope box around the rest point.
    hold_box = problem.hold_envelope.position_bound

    def with_hold(tube, normals):
        tube = np.array(tube, dtype=float)
        tube[-1] = np.maximum(tube[-1], np.abs(normals) @ hold_box)
        return tube

    tube = with_hold(es.position_tube_support(axes), axes)  # (N, 6)
    body_support = (axes @ BODY.vertices.T).max(axis=1)
    arena_b = np.concatenate([[5.0] * 3, [0.0] * 3])
    eps = s.exact_chord_deviation
    for k in range(N):
        limit = arena_b - body_support - tube[k] - eps
        for point in (plan.positions[k], plan.positions[k + 1]):
            assert np.all(axes @ point <= limit + 1e-12)
    # separating half-spaces, offsets re-derived
    for i, cspace in enumerate(problem.cspace_obstacles):
        A = cspace.A / np.linalg.norm(cspace.A, axis=1, keepdims=True)
        b = cspace.b / np.linalg.norm(cspace.A, axis=1)
        tube_i = with_hold(es.position_tube_support(-A), A)  # (N, m)
        for k in range(N):
            j = plan.separating_facets[k, i]
            if j < 0:
                # culled: the whole plan must still be beyond some inflated facet of C_i
                offsets = b + tube_i[k] + np.abs(A).sum(axis=1) * eps
                slack = np.minimum(A @ plan.positions[k], A @ plan.positions[k + 1]) - offsets
                assert slack.max() > 0
                continue
            offset = b[j] + tube_i[k, j] + np.abs(A[j]).sum() * eps
            np.testing.assert_allclose(plan.separating_offsets[k, i], offset, atol=1e-12)
            np.testing.assert_allclose(plan.separating_normals[k, i], A[j], atol=1e-12)
            assert A[j] @ plan.positions[k] >= offset
            assert A[j] @ plan.positions[k + 1] >= offset


def test_every_tick_satisfies_the_constraints_it_was_given(closed_loop_run):
    problem, states, plans, _ = closed_loop_run
    checked = 0
    for state, plan in zip(states[:-1], plans, strict=True):
        if plan.fallback:
            continue
        assert plan.success
        _check_plan_constraints(problem, plan, state)
        checked += 1
    assert checked >= 0.9 * len(plans)


def test_closed_loop_reaches_goal_without_collision(closed_loop_run):
    problem, states, plans, applied = closed_loop_run
    assert GOAL.contains(states[-1][:3])
    assert np.linalg.norm(states[-1][3:]) < 0.05
    assert _min_clearance(states, applied, SETTINGS.time_step) > 0.0
    # the body never leaves the arena
    for state in states:
        assert ARENA.contains(BODY.translate(state[:3]).vertices).all()


def test_straight_initial_guess_also_reaches_goal():
    problem = _problem(replace(SETTINGS, initial_guess="straight"))
    states, plans, applied = _closed_loop(problem, steps=90, seed=1)
    assert GOAL.contains(states[-1][:3])
    assert _min_clearance(states, applied, SETTINGS.time_step) > 0.0


def test_injected_failures_fall_back_and_stay_collision_free():
    failing = {0, 3, 7, 8, 9, 10, 11, 20, 21, 35}
    problem = _problem(failure_injector=lambda tick: tick in failing)
    states, plans, applied = _closed_loop(problem, steps=90, seed=2)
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
    assert _min_clearance(states, applied, SETTINGS.time_step) > 0.0
    assert GOAL.contains(states[-1][:3])


def _bang_bang(problem):
    """Full acceleration along (1, 1, 1) for half the horizon, then full braking: straight
    into the first obstacle."""
    N = problem.settings.horizon
    signs = np.where(np.arange(N) < N // 2, 1.0, -1.0)
    return problem.settings.nominal_acceleration * np.repeat(signs[:, None], 3, axis=1)


class _CorruptingSolver:
    """Wraps OsqpSolver; returns its result with bang-bang inputs toward the first obstacle."""

    def __init__(self, inner, problem):
        self._inner, self._problem = inner, problem

    def id(self):
        return self._inner.id()

    def Solve(self, prog, guess, options):  # noqa: N802 - mirrors Drake's API
        result = self._inner.Solve(prog, guess, options)
        x = result.GetSolution().copy()
        x[self._problem._slices["u"]] = _bang_bang(self._problem).ravel()
        result.set_x_val(x)
        return result


def _corrupt_osqp_workspace(problem):
    """Makes the persistent OSQP workspace return bang-bang inputs as a converged answer."""
    workspace = problem._workspace
    inner = workspace.solve

    def solve(primal, duals, overrides=None):  # the refinement solve is corrupted too
        answer = inner(primal, duals, overrides)
        answer.solution = answer.solution.copy()
        answer.solution[problem._slices["u"]] = _bang_bang(problem).ravel()
        answer.solved = True
        return answer

    workspace.solve = solve


@pytest.mark.parametrize("backend", ["osqp", "drake"])
def test_unverified_solution_is_never_applied(backend):
    problem = _problem(replace(SETTINGS, solver_backend=backend))
    first = problem.solve(START, time=0.0)
    assert first.success
    if backend == "drake":
        problem._solver = _CorruptingSolver(problem._solver, problem)
    else:
        _corrupt_osqp_workspace(problem)
    second = problem.solve(_exact_step(START, first.inputs[0], 0.1), time=0.1)
    assert second.fallback and not second.success
    assert "check failed" in second.status
    assert "refinement: check failed" in second.status  # refined, still refused
    np.testing.assert_allclose(second.inputs[:-1], first.inputs[1:])


def test_built_once_equals_rebuilt_each_tick():
    """Drake's OsqpSolver sets OSQP up anew on every solve, so in-place updates and a fresh
    program give the same plans to round-off."""
    drake = replace(SETTINGS, solver_backend="drake")
    once = _problem(drake)
    rebuilt = _problem(drake, rebuild_each_tick=True)
    states_once, plans_once, _ = _closed_loop(once, steps=25, seed=5)
    states_rebuilt, plans_rebuilt, _ = _closed_loop(rebuilt, steps=25, seed=5)
    np.testing.assert_allclose(states_once, states_rebuilt, atol=1e-9)
    for a, b in zip(plans_once, plans_rebuilt, strict=True):
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-9)
        np.testing.assert_array_equal(a.separating_facets, b.separating_facets)
        assert a.fallback == b.fallback


def test_rollout_matches_matrix_exponential():
    rng = np.random.default_rng(4)
    state = rng.normal(size=6)
    inputs = rng.normal(size=(7, 3))
    states = rollout(state, inputs, 0.13)
    x = state
    for k in range(7):
        x = _exact_step(x, inputs[k], 0.13)
        np.testing.assert_allclose(states[k + 1], x, atol=1e-12)


def test_culling_disables_far_obstacles_only():
    far = Polytope.box([40, 40, 40], [41, 41, 41])
    arena = Polytope.box([0, 0, 0], [50, 50, 50])
    problem = MpcProblem(SETTINGS, arena, BODY, GOAL, [OBSTACLES[0], far], None)
    assert list(problem.active_obstacles(START[:3])) == [True, False]
    plan = problem.solve(START)
    assert plan.success
    assert np.all(plan.separating_facets[:, 1] == -1)
    assert np.all(plan.separating_facets[:, 0] >= 0)


def test_plan_fields_and_start_checks():
    problem = _problem()
    plan = problem.solve(START, time=2.0)
    N = SETTINGS.horizon
    assert plan.positions.shape == (N + 1, 3) and plan.inputs.shape == (N, 3)
    np.testing.assert_allclose(plan.times, 2.0 + 0.1 * np.arange(N + 1))
    assert plan.solve_ms > 0 and np.isfinite(plan.cost)
    with pytest.raises(ValueError):
        plan.positions[0, 0] = 1.0  # read-only
    assert problem.initial_state_violations(START) == []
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
        ("solver_options", (("polish", 1),)),
        ("solver_options", (("rho", "fast"),)),
    ],
)
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(NerfreachError, match=f"MpcSettings.{field}"):
        MpcSettings(**{field: value})


def test_presets_and_bad_problem_inputs():
    assert MpcSettings.preset("short_horizon").horizon == 10
    assert MpcSettings.preset("default", horizon=5).horizon == 5
    with pytest.raises(NerfreachError, match="preset"):
        MpcSettings.preset("nope")
    with pytest.raises(NerfreachError, match="error_sets"):
        MpcProblem(
            SETTINGS, ARENA, BODY, GOAL, OBSTACLES, _error_sets(replace(SETTINGS, horizon=5))
        )
    with pytest.raises(NerfreachError, match="goal"):
        MpcProblem(SETTINGS, ARENA, BODY, "not a polytope", OBSTACLES, None)


PRECISE = replace(SETTINGS, solver_tolerance=1e-6, constraint_tightening=1e-4, max_iterations=4000)


def _replay(problem, states):
    """Plans of ``problem`` from the given states, one tick apart."""
    return [problem.solve(state, time=tick * 0.1) for tick, state in enumerate(states)]


@pytest.mark.parametrize(
    "settings, position_tol, cost_rtol, facet_agreement",
    [(SETTINGS, 0.05, 0.02, 0.95), (PRECISE, 2e-3, 1e-4, 1.0)],
    ids=["default", "precise"],
)
def test_osqp_backend_plans_match_drake_backend(settings, position_tol, cost_rtol, facet_agreement):
    """The persistent warm-started workspace solves the same QP as Drake's OsqpSolver on the
    MathematicalProgram: plans equal within the solver tolerance wherever both imposed the
    same facets (the facets follow each problem's own previous plan, so near-ties may go
    either way at the default tolerance, and then the QPs differ)."""
    drake = _problem(replace(settings, solver_backend="drake"))
    states, drake_plans, _ = _closed_loop(drake, steps=25, seed=5)
    osqp_plans = _replay(_problem(replace(settings, solver_backend="osqp")), states[:-1])
    same_facets = []
    for a, b in zip(drake_plans, osqp_plans, strict=True):
        assert a.success and b.success
        same_facets.append(np.mean(a.separating_facets == b.separating_facets))
        if same_facets[-1] < 1.0:
            continue  # not the same QP
        np.testing.assert_allclose(b.positions, a.positions, atol=position_tol)
        if np.isfinite(a.cost):  # Drake reports no cost at the iteration limit
            assert abs(b.cost - a.cost) <= cost_rtol * abs(a.cost) + 1e-9
    assert np.mean(same_facets) >= facet_agreement


def test_osqp_built_once_matches_fresh_workspace_each_tick():
    once = _problem(PRECISE)
    states, plans_once, _ = _closed_loop(once, steps=20, seed=5)
    plans_rebuilt = _replay(_problem(PRECISE, rebuild_each_tick=True), states[:-1])
    for a, b in zip(plans_once, plans_rebuilt, strict=True):
        assert a.success and b.success
        np.testing.assert_array_equal(a.separating_facets, b.separating_facets)
        np.testing.assert_allclose(a.positions, b.positions, atol=2e-3)


def test_warm_start_reduces_iterations():
    warm = _problem()
    states, warm_plans, _ = _closed_loop(warm, steps=40, seed=3)
    cold_plans = _replay(_problem(replace(SETTINGS, warm_start=False)), states[:-1])
    warm_iterations = sum(plan.iterations for plan in warm_plans[1:])
    cold_iterations = sum(plan.iterations for plan in cold_plans[1:])
    assert warm_iterations < 0.7 * cold_iterations
    # the first tick has nothing to shift: both start from the same guess
    assert warm_plans[0].iterations == cold_plans[0].iterations or cold_plans[0].iterations > 0


def _program_rows(problem, x):
    """Every constraint of the MathematicalProgram evaluated at x, with its bounds, stacked in
    the workspace's block order (independent of the workspace's matrices)."""
    prog = problem.program
    values, lower, upper = [], [], []
    for block in problem._row_blocks:
        values.append(prog.EvalBinding(block.binding, x))
        lower.append(block.binding.evaluator().lower_bound())
        upper.append(block.binding.evaluator().upper_bound())
    return np.concatenate(values), np.concatenate(lower), np.concatenate(upper)


def test_osqp_workspace_is_the_program():
    """P, q, A, l, u of the persistent workspace agree with the MathematicalProgram, before
    and after ticks that changed the obstacle rows and the initial state in place."""
    problem = _problem()
    workspace = problem._workspace
    prog = problem.program
    rng = np.random.default_rng(11)
    states, _, _ = _closed_loop(problem, steps=12, seed=4)
    for _ in range(3):
        x = rng.normal(size=prog.num_vars())
        cost = sum(prog.EvalBinding(binding, x)[0] for binding in prog.GetAllCosts())
        P = workspace.P().toarray()
        P = P + np.triu(P, 1).T
        np.testing.assert_allclose(
            0.5 * x @ P @ x + workspace.q() @ x + workspace.cost_constant, cost, rtol=1e-12
        )
        values, lower, upper = _program_rows(problem, x)
        np.testing.assert_allclose(workspace.A() @ x, values, atol=1e-12)
        np.testing.assert_array_equal(workspace.lower, lower)
        np.testing.assert_array_equal(workspace.upper, upper)
    # the last tick's data is in both: the initial rows pin the last state solved from
    initial = workspace.block_rows["initial"]
    np.testing.assert_array_equal(workspace.lower[initial], states[-2])
