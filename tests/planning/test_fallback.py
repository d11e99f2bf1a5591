"""The fallback beyond the last verified plan: a bounded position hold.

References: exact piecewise-constant simulation of the sampled hold (Monte Carlo and a
constant worst-case adversary) for the envelope; polytope distances at dense times for
collisions; the zero-input continuation (the old fallback) as the counterexample."""

from dataclasses import replace

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, distance
from nerfreach.planning import MpcProblem, MpcSettings
from nerfreach.planning.safety.hold import hold_envelope, hold_input
from nerfreach.planning.safety.hold_guarantee import check_settings_hold, hold_envelope_of
from nerfreach.reach import Box, LinearSystem, error_sets


def _step(state, u, w_pieces, dt):
    """Exact double-integrator step with input u plus an error piecewise constant on equal
    sub-intervals (``w_pieces`` (K, 3)); returns the state and dense positions."""
    p, v = state[:3].copy(), state[3:].copy()
    dense = [p.copy()]
    sub = dt / len(w_pieces)
    for w in w_pieces:
        a = u + w
        for t in np.linspace(sub / 4, sub, 4):
            dense.append(p + v * t + 0.5 * a * t * t)
        p, v = p + v * sub + 0.5 * a * sub * sub, v + a * sub
    return np.concatenate([p, v]), np.array(dense)


def _clearance(scene, positions, obstacles=None):
    """Smallest polytope distance between the body at ``positions`` and the obstacles (the
    scene's unless given)."""
    obstacles = scene.obstacles if obstacles is None else obstacles
    body = scene.body
    return min(distance(body.translate(p), obstacle) for p in positions for obstacle in obstacles)


def _simulate_hold_axis(envelope, r_p, r_v, w_max, d_p, d_v, h, ticks, rng, adversary):
    """One axis of the sampled hold from the corner (r_p, r_v); returns the largest |p|, |v|
    (dense) and |command| seen."""
    p, v = r_p, r_v
    kp, kd = envelope.stiffness, envelope.damping
    worst_p = worst_v = worst_u = 0.0
    for _ in range(ticks):
        if adversary:
            dp, dv, pieces = -d_p, -d_v, np.full(4, w_max)
        else:
            dp, dv = rng.uniform(-d_p, d_p), rng.uniform(-d_v, d_v)
            pieces = rng.uniform(-w_max, w_max, 4) * rng.choice([0.0, 1.0], p=[0.2, 0.8])
        u = -kp * (p + dp) - kd * (v + dv)
        worst_u = max(worst_u, abs(u))
        sub = h / len(pieces)
        for w in pieces:
            a = u + w
            for t in np.linspace(0, sub, 5):
                worst_p = max(worst_p, abs(p + v * t + 0.5 * a * t * t))
                worst_v = max(worst_v, abs(v + a * t))
            p, v = p + v * sub + 0.5 * a * sub * sub, v + a * sub
    return worst_p, worst_v, worst_u, abs(p)


@pytest.mark.parametrize("stiffness, damping", [(6.0, None), (4.0, 4.0), (2.0, 2.0)])
def test_hold_envelope_bounds_simulated_worst_cases(mpc_scene, stiffness, damping):
    s = replace(mpc_scene.settings, hold_stiffness=stiffness, hold_damping=damping)
    kp, kd = s.hold_gains
    r_p, r_v, w, d_p, d_v, h = 0.13, 0.11, 0.05, 0.01, 0.01, 0.1
    envelope = hold_envelope(
        kp, kd, h, [r_p] * 3, [r_v] * 3, w, d_p, d_v, max_input=s.nominal_acceleration
    )
    assert envelope.saturation_free and envelope.spectral_radius < 1
    rng = np.random.default_rng(0)
    observed = np.zeros(3)
    for _trial in range(20):
        worst = _simulate_hold_axis(envelope, r_p, r_v, w, d_p, d_v, h, 80, rng, False)
        observed = np.maximum(observed, worst[:3])
    adversarial = _simulate_hold_axis(envelope, r_p, r_v, w, d_p, d_v, h, 300, rng, True)
    observed = np.maximum(observed, adversarial[:3])
    bounds = [envelope.position_bound[0], envelope.speed_bound[0], envelope.input_bound[0]]
    assert np.all(observed <= np.array(bounds) + 1e-12)
    # Not vacuous: the constant worst case (outward start, w and the measurement error all
    # pushing out) comes close to the position bound, and settles at the steady-state bound.
    assert adversarial[0] >= 0.97 * envelope.position_bound[0]
    assert adversarial[3] <= envelope.steady_state_position_bound[0] + 1e-9
    assert adversarial[3] >= 0.9 * envelope.steady_state_position_bound[0]


def test_steady_state_bound_is_about_w_over_kp_for_a_critically_damped_hold():
    for kp in (2.0, 6.0):
        envelope = hold_envelope(kp, 2 * np.sqrt(kp), 0.1, [0.1] * 3, [0.1] * 3, 0.05)
        assert envelope.steady_state_position_bound[0] == pytest.approx(0.05 / kp, rel=0.1)
        assert envelope.position_bound[0] > 0.1  # the start's transient dominates early


def test_hold_law_and_settings_checks(mpc_scene):
    SETTINGS = mpc_scene.settings
    np.testing.assert_allclose(
        hold_input(np.array([1.0, 0, 0, 0, 0.5, 0]), np.zeros(3), 4.0, 2.0, 1.5),
        [-1.5, -1.0, 0.0],
    )
    with pytest.raises(NerfreachError, match="hold_stiffness"):
        replace(SETTINGS, hold_stiffness=0.0)
    with pytest.raises(NerfreachError, match="hold_stiffness"):
        replace(SETTINGS, hold_stiffness=400.0)  # sampled loop unstable at h = 0.1
    with pytest.raises(NerfreachError, match="hold_damping"):
        replace(SETTINGS, hold_damping=-1.0)


def _run(scene, problem, ticks, fail_from, seed, error=None):
    """Closed loop: solves from tick ``fail_from`` on all fail (injected); the plant gets
    the plan's first input plus an actuation error in W (random, or ``error(tick)``)."""
    rng = np.random.default_rng(seed)
    s = problem.settings
    state = scene.start.copy()
    states, plans, dense = [state], [], []
    for tick in range(ticks):
        plan = problem.solve(state, time=tick * s.time_step)
        if error is None:
            pieces = rng.uniform(-s.actuation_error, s.actuation_error, (3, 3))
        else:
            pieces = np.repeat(error(tick)[None], 3, axis=0)
        state, positions = _step(state, plan.inputs[0], pieces, s.time_step)
        plans.append(plan)
        states.append(state)
        dense.append(positions)
    return np.array(states), plans, dense


def test_all_solves_failing_after_tick_k_stay_collision_free_and_near_the_hold_point(mpc_scene):
    SETTINGS, ARENA, BODY = mpc_scene.settings, mpc_scene.arena, mpc_scene.body
    GOAL, OBSTACLES = mpc_scene.goal, list(mpc_scene.obstacles)
    k, ticks = 12, 12 + 5 * SETTINGS.horizon  # five horizons after the last verified plan
    for seed in range(3):
        problem = MpcProblem(
            SETTINGS, ARENA, BODY, GOAL, OBSTACLES, None, failure_injector=lambda tick: tick >= k
        )
        envelope = problem.hold_envelope
        assert envelope.saturation_free
        states, plans, dense = _run(mpc_scene, problem, ticks, k, seed)
        verified = plans[k - 1]
        assert verified.success and all(plan.fallback for plan in plans[k:])
        assert np.linalg.norm(states[k][3:]) > 0.3  # the failures start mid-flight
        assert problem.last_verified_plan is verified
        end = k - 1 + SETTINGS.horizon  # first tick past the verified plan's end
        for tick in range(k, ticks):
            plan = plans[tick]
            assert np.all(np.abs(plan.inputs[0]) <= SETTINGS.nominal_acceleration + 1e-12)
            if tick < end:
                assert plan.hold_point is None
                np.testing.assert_allclose(plan.inputs[0], verified.inputs[tick - k + 1])
            else:
                np.testing.assert_array_equal(plan.hold_point, verified.positions[-1])
                assert "position hold" in plan.status
                deviation = np.abs(dense[tick] - verified.positions[-1]).max()
                assert deviation <= envelope.position_bound.max()
        # The error tube and then the hold keep the robot clear the whole time.
        assert _clearance(mpc_scene, np.vstack(dense)) > 0.0
        for position in np.vstack(dense):
            assert ARENA.contains(BODY.translate(position).vertices).all()
        # After a few horizons of holding, the deviation is down near the steady state.
        late = np.abs(np.vstack(dense[-SETTINGS.horizon :]) - verified.positions[-1]).max()
        assert late <= envelope.steady_state_position_bound.max() + 0.01


def test_hold_keeps_a_robot_resting_at_a_wall_clear_where_zero_input_would_collide(mpc_scene):
    """The goal lies behind a wall: the robot comes to rest at the wall's inflated boundary.
    Then every solve fails and the actuation error pushes toward the wall at full strength."""
    SETTINGS, ARENA, BODY = mpc_scene.settings, mpc_scene.arena, mpc_scene.body
    wall = Polytope.box([3.0, 0.0, 0.0], [3.4, 5.0, 5.0])
    goal = Polytope.box([4.0, 2.0, 2.0], [4.6, 2.6, 2.6])
    settled = 45
    problem = MpcProblem(
        SETTINGS,
        ARENA,
        BODY,
        goal,
        [wall],
        None,
        failure_injector=lambda tick: tick >= settled,
    )
    s = SETTINGS
    push = np.array([s.actuation_error, 0.0, 0.0])  # toward the wall (+x)
    ticks = settled + 5 * s.horizon
    states, plans, dense = _run(
        mpc_scene,
        problem,
        ticks,
        settled,
        0,
        error=lambda tick: push if tick >= settled else np.zeros(3),
    )
    verified = plans[settled - 1]
    assert verified.success
    assert (
        _clearance(mpc_scene, [verified.positions[-1]], [wall]) < 0.2
    )  # at rest close to the wall
    # With the hold: clear of the wall for five horizons of adversarial error.
    assert _clearance(mpc_scene, np.vstack(dense), [wall]) > 0.0
    # The old fallback (zero input once the plan ran out) from the same state drifts in.
    end = settled - 1 + s.horizon
    state = states[end]
    positions = []
    for _ in range(ticks - end):
        state, dense_zero = _step(state, np.zeros(3), push[None], s.time_step)
        positions.append(dense_zero)
    assert _clearance(mpc_scene, np.vstack(positions), [wall]) <= 0.0


def _hold_axis_worst_drift(settings, r_p, r_v, ticks=200):
    """The exact sampled hold law with its clip, one axis, from the outward corner
    (r_p, r_v), with the actuation error and the measurement error pushing outward: the
    largest |p| reached (dense in time)."""
    kp, kd = settings.hold_gains
    w, h = settings.actuation_error, settings.time_step
    d_p, d_v = settings.estimation_error_position, settings.estimation_error_velocity
    limit = settings.nominal_acceleration
    p, v, worst = r_p, r_v, abs(r_p)
    for _ in range(ticks):
        u = float(np.clip(-kp * (p - d_p) - kd * (v - d_v), -limit, limit))
        a = u + w * np.sign(v if v != 0 else p)
        for t in np.linspace(0, h, 11)[1:]:
            worst = max(worst, abs(p + v * t + 0.5 * a * t * t))
        p, v = p + v * h + 0.5 * a * h * h, v + a * h
    return worst


def test_settings_whose_hold_saturates_are_refused(mpc_scene):
    """Issue example: the hold's unclipped command would reach 8.23 against a clip of 0.7, so
    its envelope is no bound: the clipped law from E(t_N)'s corner drifts well past it."""
    fields = dict(
        max_acceleration=1.0,
        actuation_error=0.3,
        estimation_error_position=0.05,
        estimation_error_velocity=0.05,
    )
    settings = MpcSettings(**fields)  # pure data: the settings alone accept the fields
    with pytest.raises(NerfreachError, match=r"MpcSettings: .*saturate.*max_acceleration=1.0"):
        check_settings_hold(settings)
    with pytest.raises(NerfreachError, match="saturate with the settings' error boxes"):
        MpcProblem(settings, mpc_scene.arena, mpc_scene.body, mpc_scene.goal, [], None)
    # The reason, by simulation: the envelope is no bound.
    envelope = hold_envelope_of(settings, settings.default_error_sets())
    assert not envelope.saturation_free
    axes = np.vstack([np.eye(3), -np.eye(3)])
    N = settings.horizon
    es = settings.default_error_sets()
    r_p = float(es.position_support(axes)[N, 0])
    r_v = float(es.support(np.hstack([np.zeros((6, 3)), axes]))[N, 0]) + settings.rest_tolerance
    assert _hold_axis_worst_drift(settings, r_p, r_v) > envelope.position_bound[0] + 0.1


def test_error_sets_whose_hold_saturates_or_exceed_w_are_refused(mpc_scene):
    s = mpc_scene.settings
    scene = mpc_scene
    large = error_sets(
        LinearSystem.double_integrator(3),
        Box.symmetric([0.05] * 3 + [0.3] * 3),
        Box.symmetric([s.actuation_error] * 3),
        s.time_step,
        s.horizon,
    )
    args = (scene.arena, scene.body, scene.goal, list(scene.obstacles))
    with pytest.raises(NerfreachError, match="saturate with the error sets passed in"):
        MpcProblem(s, *args, large)
    wide_w = error_sets(
        LinearSystem.double_integrator(3),
        Box.symmetric([0.01] * 6),
        Box.symmetric([2 * s.actuation_error] * 3),
        s.time_step,
        s.horizon,
    )
    with pytest.raises(NerfreachError, match="error_sets: the actuation error box W"):
        MpcProblem(s, *args, wide_w)


def test_hold_envelope_takes_every_error_from_the_error_sets(mpc_scene):
    """Error sets with a larger E0 than the settings' boxes: the hold's per-tick measurement
    error is theirs too. The constant worst case (simulated) exceeds an envelope built with
    the settings' smaller measurement error, and stays inside the problem's."""
    s = mpc_scene.settings
    d = 0.03
    sets = error_sets(
        LinearSystem.double_integrator(3),
        Box.symmetric([d] * 6),
        Box.symmetric([s.actuation_error] * 3),
        s.time_step,
        s.horizon,
    )
    scene = mpc_scene
    problem = MpcProblem(s, scene.arena, scene.body, scene.goal, list(scene.obstacles), sets)
    envelope = problem.hold_envelope
    kp, kd = s.hold_gains
    r_p, r_v = 0.13, 0.11
    rng = np.random.default_rng(0)
    theirs = hold_envelope(kp, kd, s.time_step, [r_p] * 3, [r_v] * 3, s.actuation_error, d, d)
    settings_only = hold_envelope(
        kp,
        kd,
        s.time_step,
        [r_p] * 3,
        [r_v] * 3,
        s.actuation_error,
        s.estimation_error_position,
        s.estimation_error_velocity,
    )
    adversarial = _simulate_hold_axis(
        theirs, r_p, r_v, s.actuation_error, d, d, s.time_step, 400, rng, True
    )
    assert adversarial[3] > settings_only.steady_state_position_bound[0]
    assert adversarial[3] <= envelope.steady_state_position_bound[0] + 1e-12
    np.testing.assert_allclose(
        envelope.steady_state_position_bound, theirs.steady_state_position_bound, rtol=1e-3
    )


def test_guarantee_starts_at_the_first_verified_plan_and_safe_fallbacks_are_counted(mpc_scene):
    failing = {0, 1, 2, 5, 6}
    problem = mpc_scene.problem(failure_injector=lambda tick: tick in failing)
    assert problem.guarantee_from_tick is None
    states, plans, _ = _run(mpc_scene, problem, 10, 0, 0)
    assert [plan.fallback for plan in plans[:4]] == [True, True, True, False]
    assert all("no verified plan" in plan.status for plan in plans[:3])
    assert problem.guarantee_from_tick == 3
    assert problem.fallback_count == 5 and problem.safe_fallback_count == 2
    problem.reset()
    assert problem.guarantee_from_tick is None
