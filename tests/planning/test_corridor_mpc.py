"""The corridor MPC (mode "corridor") against independent references: region rows re-derived
from the error sets, continuous-time positions with worst-case and sampled errors inside the
assigned region, collisions by polytope distance at dense times."""

from dataclasses import replace

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, distance
from nerfreach.planning import MpcProblem, MpcSettings
from nerfreach.planning.paths.corridor import Corridor
from nerfreach.planning.paths.route import Route


def _program(settings):
    """The settings on the uncondensed program (the tests of its OSQP workspace)."""
    return replace(settings, backend="program")


@pytest.fixture(scope="module")
def corridor_run(corridor_scene):
    problem = corridor_scene.problem()
    states, plans, applied = corridor_scene.closed_loop(problem, steps=110, seed=0)
    return problem, states, plans, applied


def _error_offsets(settings, times, direction, rng, samples):
    """Position errors e(t) at ``times`` of the error dynamics (x̃0 in E0, w(t) in W):
    the worst case along ``direction`` (corners and inputs with the direction's signs, which
    maximize ``direction · e(t)`` for every t: the impulse responses are nonnegative), then
    random ones (x̃0 uniform, w piecewise constant on 10 pieces per period)."""
    d_p, d_v, w = (
        settings.estimation_error_position,
        settings.estimation_error_velocity,
        settings.actuation_error,
    )
    sign = np.sign(direction)
    t = times[:, None]
    worst = d_p * sign + d_v * sign * t + 0.5 * w * sign * t * t
    out = [worst]
    end = times.max()
    for _ in range(samples):
        p0 = rng.uniform(-d_p, d_p, 3)
        v0 = rng.uniform(-d_v, d_v, 3)
        pieces = rng.uniform(-w, w, (int(np.ceil(end / 0.01)) + 1, 3))
        # exact double integral of a piecewise-constant input on a 0.01 s grid
        grid = np.arange(len(pieces)) * 0.01
        e = np.empty((len(times), 3))
        for n, tau in enumerate(times):
            count = int(np.floor(tau / 0.01))
            starts = grid[:count]
            weights = (tau - starts) * 0.01 - 0.5 * 0.01 * 0.01  # ∫ over each full piece
            partial = tau - count * 0.01
            e[n] = p0 + v0 * tau + weights @ pieces[:count] + 0.5 * partial**2 * pieces[count]
        out.append(e)
    return out


def test_corridor_plans_keep_continuous_positions_inside_their_regions(
    corridor_scene, corridor_run
):
    """Every verified plan, on every segment, at dense times, with worst-case and sampled
    errors from E0 and W: the true position lies in the (unshrunk) assigned region."""
    problem, _, plans, _ = corridor_run
    s = problem.settings
    h, N = s.time_step, s.horizon
    rng = np.random.default_rng(3)
    regions = corridor_scene.regions
    closest = np.inf
    checked = 0
    for plan in plans:
        if plan.fallback:
            continue
        checked += 1
        sigma = plan.separation.region_indices
        assert np.all(np.diff(sigma) >= 0) and sigma.min() >= 0
        for k in range(0, N, 3 if checked % 4 else 1):
            taus = np.linspace(0.0, h, 9)
            state = np.concatenate([plan.positions[k], plan.velocities[k]])
            u = plan.inputs[k]
            nominal = state[:3] + taus[:, None] * state[3:] + 0.5 * taus[:, None] ** 2 * u
            region = regions[sigma[k]]
            A, b = region.A, region.b
            for j in range(len(b)):
                for e in _error_offsets(s, k * h + taus, A[j], rng, samples=1 if j else 2):
                    values = (nominal + e) @ A[j]
                    assert np.all(values <= b[j] + 1e-12), (k, j)
                    closest = min(closest, float((b[j] - values).min()))
    assert checked >= 0.9 * len(plans)
    # Not vacuous: the plans press against the regions' walls at the L's corner.
    assert closest < 0.03


def test_corridor_rows_are_the_shrunk_regions(corridor_scene, corridor_run):
    """Both ends of each segment lie in the assigned region shrunk by the tube (the last
    segment also by the hold's envelope) and the chord margin, re-derived here; σ switches
    only where the segment's ends lie in both regions."""
    problem, _, plans, _ = corridor_run
    s = problem.settings
    es = corridor_scene.error_sets(s)
    hold_box = problem.hold_envelope.position_bound
    eps = s.exact_chord_deviation
    switches = 0
    for plan in plans:
        if plan.fallback:
            continue
        for k, r in enumerate(plan.separation.region_indices):
            A, b = corridor_scene.regions[r].A, corridor_scene.regions[r].b
            tube = np.asarray(es.position_tube_support(A))[k]
            if k == s.horizon - 1:
                tube = np.maximum(tube, np.abs(A) @ hold_box)
            limit = b - tube - np.abs(A).sum(axis=1) * eps
            for point in (plan.positions[k], plan.positions[k + 1]):
                assert np.all(A @ point <= limit)
            if k and plan.separation.region_indices[k - 1] != r:
                # the switch point p_k lies in both regions
                switches += 1
                previous = corridor_scene.regions[plan.separation.region_indices[k - 1]]
                assert previous.contains(plan.positions[k])
                assert corridor_scene.regions[r].contains(plan.positions[k])
    assert switches >= 1


def test_corridor_mode_reaches_the_goal_around_the_corner_without_collision(
    corridor_scene, corridor_run
):
    problem, states, plans, applied = corridor_run
    assert corridor_scene.goal.contains(states[-1][:3])
    assert problem.fallback_count <= 2
    assert plans[-1].separation.region_indices[0] == 1  # in the second region at the end
    worst = np.inf
    for state, u in zip(states[:-1], applied, strict=True):
        for t in np.linspace(0.0, 0.1, 5, endpoint=False):
            p = state[:3] + t * state[3:] + 0.5 * t * t * u
            worst = min(
                worst, distance(corridor_scene.body.translate(p), corridor_scene.obstacles[0])
            )
    assert worst > 0.0


def test_without_regions_corridor_mode_verifies_the_facets_strategys_plans(mpc_scene):
    """No corridor yet, or one without regions (no route): corridor mode imposes the facets
    strategy's rows, so its plans are verified (a stop before the obstacles, not an
    unverified hold), they are the facets mode's plans (the same QP, to the solver's
    tolerance), every plan passes the facets mode's re-derived constraints, and the status
    names the missing corridor."""
    facets = mpc_scene.problem()
    problem = mpc_scene.problem(replace(mpc_scene.settings, mode="corridor"))
    none = Corridor((), Route("no route", np.zeros((0, 3)), 0.0), "no route", 0.0)
    s = problem.settings
    state = mpc_scene.start.copy()
    for tick in range(30):
        if tick == 10:
            problem.set_corridor(none)
        plan = problem.solve(state, tick * s.time_step)
        expected = facets.solve(state, tick * s.time_step)
        assert plan.success and not plan.fallback, plan.status
        reason = "no corridor set" if tick < 10 else "no corridor (no route)"
        assert reason in plan.status
        np.testing.assert_allclose(plan.positions, expected.positions, atol=0.01)
        mpc_scene.check_plan_constraints(facets, plan, state)
        state = mpc_scene.exact_step(state, plan.inputs[0], s.time_step)
    assert problem.initial_state_violations(state) == []
    assert problem.fallback_count == 0
    with pytest.raises(NerfreachError, match="set_corridor"):
        facets.set_corridor(none)


def test_rows_per_step_do_not_grow_with_the_obstacles(corridor_scene):
    rng = np.random.default_rng(0)
    clutter = [
        Polytope.box(c - 0.05, c + 0.05)
        for c in rng.uniform([0.0, 2.2, 0.0], [4.0, 6.0, 3.0], (300, 3))
    ]
    few = corridor_scene.problem(_program(corridor_scene.settings))
    many = corridor_scene.problem(
        _program(corridor_scene.settings), obstacles=list(corridor_scene.obstacles) + clutter
    )
    for problem in (few, many):
        problem.solve(corridor_scene.start, 0.0)
    assert few.qp.num_separation_rows == many.qp.num_separation_rows == 6
    assert few.qp_matrices().A.shape == many.qp_matrices().A.shape


def test_region_assignment_switches_only_inside_both_regions(corridor_scene):
    """σ from a hand-made reference path: non-decreasing, and a segment moves to the next
    region only when both its ends lie in that region shrunk for the segment (brute force)."""
    problem = corridor_scene.problem()
    rows = problem.region_rows
    N = problem.settings.horizon
    s = problem.settings
    es = corridor_scene.error_sets(s)
    hold_box = problem.hold_envelope.position_bound
    eps = s.exact_chord_deviation

    def inside(region, k, point):
        A, b = corridor_scene.regions[region].A, corridor_scene.regions[region].b
        tube = np.asarray(es.position_tube_support(A))[k]
        if k == N - 1:
            tube = np.maximum(tube, np.abs(A) @ hold_box)
        return bool(np.all(A @ point <= b - tube - np.abs(A).sum(axis=1) * eps))

    t = np.linspace(0.0, 1.0, N + 1)[:, None]
    reference = np.array([3.5, 1.0, 1.0]) + t * np.array([1.5, 3.0, 0.0])
    sigma = rows.assign(reference, None)
    assert np.all(np.diff(sigma) >= 0)
    assert sigma[0] == 0 and sigma[-1] == 1
    for k in range(N):
        expected_next = inside(1, k, reference[k]) and inside(1, k, reference[k + 1])
        if k and sigma[k] != sigma[k - 1]:
            assert expected_next
        if sigma[k] == 0:
            # staying is only allowed while the next region does not hold the segment
            assert not expected_next
    with pytest.raises(NerfreachError, match=r"corridor.regions\[0\]"):
        MpcProblem(
            MpcSettings(mode="corridor"),
            corridor_scene.arena,
            corridor_scene.body,
            corridor_scene.goal,
            [],
        ).set_corridor(type("Fake", (), {"regions": ("box",), "status": "ok"})())


def test_dropped_region_rows_hold_on_every_reachable_path():
    """``reachable_rows`` drops only rows that hold all over the reachable boxes: every row
    it drops holds (tightened) at all 8 corners of segment k's box ``p_0 ± (k+1) h v`` (a
    linear function's minimum over a box is at a corner) and along random speed-bounded
    paths; the rows kept include every row that some corner violates."""
    from nerfreach.planning.mpc.constraints import TickRows
    from nerfreach.planning.mpc.region_rows import reachable_rows

    rng = np.random.default_rng(3)
    N, R, h, v, tight = 6, 5, 0.1, 2.0, 0.01
    normals = rng.normal(size=(N, R, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    position = rng.uniform(-1, 1, 3)
    offsets = normals @ position - rng.uniform(-0.2, 1.5, (N, R))
    keys = np.arange(N * R).reshape(N, R)
    keys[:, -1] = -1  # a padding row stays inactive
    rows = TickRows(normals, offsets, keys)
    live = reachable_rows(rows, position, v, h, tight)
    assert not live[:, -1].any()
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3, indexing="ij")).reshape(3, -1).T
    paths = np.cumsum(rng.uniform(-v, v, (200, N, 3)) * h, axis=1) + position  # p_1..p_N
    paths = np.concatenate([np.broadcast_to(position, (200, 1, 3)), paths], axis=1)
    for k in range(N):
        box = position + corners * (k + 1) * h * v
        for r in range(R - 1):
            lowest = float((box @ normals[k, r]).min())
            violated = lowest < offsets[k, r] + tight
            assert live[k, r] == violated
            if not live[k, r]:
                ends = paths[:, k : k + 2] @ normals[k, r]
                assert np.all(ends >= offsets[k, r] + tight)
    assert 0 < live[:, :-1].sum() < N * (R - 1)  # the case drops some rows and keeps some


def test_repeated_rows_dropped_only_where_the_other_row_implies_them():
    """``drop_repeated_rows``: brute force over random points. A row ``(r, k−1, s=1)`` and
    ``(r, k, s=0)`` constrain the same ``p_k``; where their normals are equal exactly one of
    the two (the weaker) is made inactive, every other row is untouched, and the points that
    satisfy the kept rows are exactly those that satisfy all rows."""
    from nerfreach.planning.qp.separation_block import drop_repeated_rows

    rng = np.random.default_rng(5)
    R, N = 4, 6
    normals = rng.normal(size=(R, N, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    repeat = rng.uniform(size=(R, N)) < 0.6
    repeat[:, 0] = False
    for k in range(1, N):
        normals[repeat[:, k], k] = normals[repeat[:, k], k - 1]
    lower = rng.uniform(-1.6, -0.4, (R, N, 2))
    lower[rng.uniform(size=(R, N, 2)) < 0.15] = -np.inf
    lower[0, 1, 0] = lower[0, 0, 1]  # a tie
    repeat[0, 1] = True
    normals[0, 1] = normals[0, 0]
    coefficients = np.broadcast_to(normals[:, :, None, :], (R, N, 2, 3)).ravel()
    kept = drop_repeated_rows(coefficients, lower.ravel(), R, N).reshape(R, N, 2)
    for r in range(R):
        for k in range(N):
            for s in range(2):
                pair = (s == 1 and k + 1 < N and repeat[r, k + 1]) or (s == 0 and repeat[r, k])
                if not pair:
                    assert kept[r, k, s] == lower[r, k, s]
        for k in range(1, N):
            if repeat[r, k]:
                end, start = kept[r, k - 1, 1], kept[r, k, 0]
                assert np.isneginf(end) or np.isneginf(start)
                assert max(end, start) == max(lower[r, k - 1, 1], lower[r, k, 0])
    assert np.isneginf(kept[0, 0, 1]) and kept[0, 1, 0] == lower[0, 1, 0]  # tie: the end goes
    points = rng.uniform(-1.0, 1.0, (4000, N + 1, 3))
    ends = np.stack([points[:, :-1], points[:, 1:]], axis=3)  # (S, N, 3, 2)
    heights = np.einsum("rkd,nkds->nrks", normals, ends)
    every = np.all(heights >= lower, axis=(1, 2, 3))
    reduced = np.all(heights >= kept, axis=(1, 2, 3))
    np.testing.assert_array_equal(every, reduced)
    assert 0 < every.sum() < len(points)
    for r, k in zip(*np.nonzero(repeat), strict=True):  # each pair on its own point p_k
        pair = np.s_[:, r, [k - 1, k], [1, 0]]
        np.testing.assert_array_equal(
            np.all(heights[pair] >= lower[r, [k - 1, k], [1, 0]], axis=1),
            np.all(heights[pair] >= kept[r, [k - 1, k], [1, 0]], axis=1),
        )


def test_corridor_plans_satisfy_rows_dropped_from_the_qp(corridor_scene, corridor_run):
    """Every verified plan meets every row of its regions at both ends of every segment (the
    QP dropped the repeated and unreachable ones; the plan must still meet them all)."""
    problem, _, plans, _ = corridor_run
    rows = problem.region_rows
    checked = 0
    for plan in plans:
        if plan.fallback:
            continue
        for k, region in enumerate(plan.separation.region_indices):
            for p in (plan.positions[k], plan.positions[k + 1]):
                assert rows.inside(int(region), k, p)
                checked += 1
    assert checked > 0


def test_a_non_final_solve_stops_at_its_share_of_the_iterations(corridor_scene):
    """``final=False`` caps OSQP at ``NON_FINAL_ITERATION_FRACTION`` of max_iterations, and
    an answer stopped there counts as an iteration limit (never as solved)."""
    from nerfreach.planning.qp.program import NON_FINAL_ITERATION_FRACTION

    settings = replace(_program(corridor_scene.settings), max_iterations=20, warm_start=False)
    problem = corridor_scene.problem(settings)
    problem.solve(corridor_scene.start, 0.0)  # writes a tick into the program
    qp = problem.qp
    guess = np.zeros(qp.num_vars)
    cap = int(NON_FINAL_ITERATION_FRACTION * 20)
    capped = qp.solve(guess, None, final=False)
    full = qp.solve(guess, None)
    assert capped.iterations <= cap < full.iterations <= 20
    assert capped.iteration_limit and not capped.solved


def test_reset_rho_gives_the_solve_of_a_fresh_workspace(corridor_scene):
    """A workspace whose rho the adaptive rule moved, solved again with ``reset_rho``, takes
    the same iterations to the same answer as a fresh workspace from the same warm start;
    without the reset its answer differs."""
    from nerfreach.planning.qp.osqp_workspace import OsqpWorkspace, osqp_options
    from nerfreach.planning.qp.separation_block import separation_pattern

    problem = corridor_scene.problem(_program(corridor_scene.settings))
    problem.solve(corridor_scene.start, 0.0)
    qp = problem.qp
    prog = problem.program
    R, N = qp.num_separation_rows, problem.settings.horizon
    pattern = separation_pattern(R, N)
    binding = next(b for b in qp.row_blocks if b.name == "separation").binding
    matrix = binding.evaluator().get_sparse_A().tocsc()
    values = np.asarray(matrix[pattern[0], pattern[1]]).ravel()
    options = {**osqp_options(problem.settings), "adaptive_rho_interval": 5, "rho": 0.1}

    def workspace():
        ws = OsqpWorkspace(prog, list(qp.row_blocks), pattern, options)
        ws.set_separation_coefficients(values)
        return ws

    first = workspace()
    cold = first.solve(None, None)
    assert cold.solved
    guess = cold.solution + 0.05
    again = workspace()
    again.solve(None, None)
    fresh = workspace().solve(guess, None)
    reset = first.solve(guess, None, reset_rho=True)
    kept = again.solve(guess, None)
    assert reset.iterations == fresh.iterations
    np.testing.assert_allclose(reset.solution, fresh.solution, atol=1e-12)
    assert np.abs(kept.solution - fresh.solution).max() > 1e-9  # rho had moved


def test_an_assignment_beyond_reach_is_refused_only_when_no_checked_plan_exists(
    corridor_scene,
):
    """Random states and assignments σ: whenever the program refuses a tick's rows without
    solving ("infeasible (not solved)"), an exact LP finds no inputs |u| <= u_max − w_max
    whose rollout keeps |v_k| <= v_max (k >= 1) and meets every untightened region row at
    both ends of every segment, i.e. no plan that the exact check could accept."""
    from scipy.optimize import linprog

    from nerfreach.planning.mpc.rollout import _rollout_matrix

    problem = corridor_scene.problem(_program(corridor_scene.settings))
    s = problem.settings
    N, h = s.horizon, s.time_step
    rows_of = problem.region_rows
    qp = problem.qp
    transfer = _rollout_matrix(N, h).reshape(N + 1, 6, 6 + 3 * N)
    rng = np.random.default_rng(11)
    refused = solved = 0
    for _ in range(60):
        state = np.concatenate(
            [rng.uniform([0.5, 0.5, 0.5], [5.5, 1.5, 2.5]), rng.uniform(-2, 2, 3)]
        )
        switch = int(rng.integers(0, N + 1))
        sigma = np.where(np.arange(N) < switch, 0, 1)
        rows = rows_of.tick_rows(sigma)
        qp.set_tick(rows.coefficients(), rows.lower_bounds(s.constraint_tightening), state)
        answer = qp.solve(np.zeros(qp.num_vars), None)
        if not answer.status.startswith("infeasible (not solved)"):
            solved += 1
            continue
        refused += 1
        assert answer.iterations == 0 and answer.solution is None
        x0, Bu = transfer[:, :, :6] @ state, transfer[:, :, 6:]  # states = x0 + Bu u
        A_ub, b_ub = [], []
        for k in range(1, N + 1):  # speeds
            A_ub += [Bu[k, 3:], -Bu[k, 3:]]
            b_ub += [s.max_speed - x0[k, 3:], s.max_speed + x0[k, 3:]]
        for k in range(N):
            for r in np.flatnonzero(rows.active[k]):
                for j in (k, k + 1):  # a^T p_j >= offset
                    A_ub.append(-(rows.normals[k, r] @ Bu[j, :3])[None, :])
                    b_ub.append(np.atleast_1d(rows.normals[k, r] @ x0[j, :3] - rows.offsets[k, r]))
        result = linprog(
            np.zeros(3 * N),
            A_ub=np.vstack(A_ub),
            b_ub=np.concatenate(b_ub),
            bounds=[(-s.nominal_acceleration, s.nominal_acceleration)] * (3 * N),
            method="highs",
        )
        assert result.status == 2, "refused a tick that has a plan the check accepts"
    assert refused > 0 and solved > 0


def test_regions_beyond_the_arena_never_give_a_plan_outside_it(corridor_scene):
    """The corridor QP leaves the arena rows out (implied for regions inside Ω ⊖ S). With a
    region that reaches past the arena and a goal at the wall, the QP proposes plans that
    leave the arena, the exact check refuses them, and every plan returned still meets every
    arena row (untightened, both tubes), verified or fallback."""
    from nerfreach.planning.paths.corridor import Corridor
    from nerfreach.planning.paths.route import Route

    s = corridor_scene.settings
    goal = Polytope.box([5.3, 0.6, 0.6], [5.9, 1.4, 1.4])  # against the wall x = 6
    wide = (Polytope.box([0.3, 0.3, 0.3], [7.0, 1.7, 2.7]),)
    route = Route("found", np.array([[1.0, 1.0, 1.0], [5.6, 1.0, 1.0]]), 0.0)
    corridor = Corridor(
        wide, route, "ok", 0.0, seeds=np.array([[1.0, 1.0, 1.0]]), arcs=np.array([[0.0, 4.6]])
    )
    problem = MpcProblem(
        _program(s),
        corridor_scene.arena,
        corridor_scene.body,
        goal,
        [],
        corridor_scene.error_sets(s),
    )
    problem.set_corridor(corridor)
    assert not problem.qp.arena_in_qp
    A, limits = problem.arena_limits
    rng = np.random.default_rng(2)
    state = corridor_scene.start.copy()
    verified, refused = 0, 0
    for tick in range(60):
        plan = problem.solve(state, tick * s.time_step)
        assert np.all(plan.positions @ A.T <= limits + 1e-12)
        verified += not plan.fallback
        refused += "check failed: arena" in plan.status  # the QP's plan left the arena
        u = plan.inputs[0] + rng.uniform(-s.actuation_error, s.actuation_error, 3)
        state = corridor_scene.exact_step(state, u, s.time_step)
    assert verified > 0 and refused > 0


def test_a_new_corridor_never_inherits_the_old_corridors_region_indices(corridor_scene):
    """A re-plan to a one-region corridor while the plan is in the old corridor's second
    region; the first tick after it fails (injected), the next one's answers all fail the
    check (so every assignment is built, the shifted previous σ too). The fallback's σ
    refers to the old corridor: it must not be reused as σ of the new one (index 1 of a
    one-region corridor), and once the solves work again the plans keep to the new region."""
    from nerfreach.planning.paths.corridor import Corridor
    from nerfreach.planning.paths.route import Route

    failing: set[int] = set()
    corrupt = {"on": False}

    def hook(answer):
        if corrupt["on"]:
            answer.solved, answer.iteration_limit = False, False
        return answer

    problem = corridor_scene.problem(
        failure_injector=lambda tick: tick in failing, answer_hook=hook
    )
    s = problem.settings
    state = corridor_scene.start.copy()
    tick = 0
    while tick < 80:
        plan = problem.solve(state, tick * s.time_step)
        state = corridor_scene.exact_step(state, plan.inputs[0], s.time_step)
        tick += 1
        if not plan.fallback and plan.separation.region_indices[0] == 1:
            break
    assert plan.separation.region_indices[0] == 1, "the run never reached the second region"
    region = corridor_scene.regions[1]
    route = Route("found", np.array([state[:3], [5.0, 5.0, 1.0]]), 0.0)
    arcs = np.array([[0.0, route.length()]])
    problem.set_corridor(
        Corridor((region,), route, "ok", 0.0, seeds=route.waypoints[:1], arcs=arcs)
    )
    failing.add(tick)
    for step in range(12):
        corrupt["on"] = step == 1
        plan = problem.solve(state, tick * s.time_step)
        assert plan.fallback == (step < 2)
        if not plan.fallback:
            np.testing.assert_array_equal(plan.separation.region_indices, 0)
        state = corridor_scene.exact_step(state, plan.inputs[0], s.time_step)
        tick += 1
    assert problem.fallback_count >= 2
