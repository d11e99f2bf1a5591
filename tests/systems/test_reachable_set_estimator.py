"""ReachableSetEstimator: error sets and the robot's reachable set R(T), against closed forms."""

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.reach import Box, LinearSystem
from nerfreach.systems import ReachableSetEstimator

U_MAX, W_MAX, E_P, E_V = 2.0, 0.1, 0.02, 0.05
H, N = 0.1, 20


def _estimator(lookahead: float = 0.5) -> ReachableSetEstimator:
    return ReachableSetEstimator(
        system=LinearSystem.double_integrator(3),
        input_set=Box.symmetric([U_MAX] * 3),
        estimation_error=Box.symmetric([E_P] * 3 + [E_V] * 3),
        actuation_error=Box.symmetric([W_MAX] * 3),
        time_step=H,
        num_steps=N,
        lookahead=lookahead,
    )


def _half_width(t: float, bound: float) -> float:
    """Closed form: position half width of x ⊕ E0 propagated for t under the box ±bound."""
    return E_P + E_V * t + bound * t**2 / 2.0


def test_reachable_set_at_lookahead_is_the_closed_form_box():
    estimator = _estimator(0.5)
    context = estimator.CreateDefaultContext()
    state = np.array([1.0, 2.0, 3.0, 0.5, -1.0, 0.0])
    estimator.get_state_input_port().FixValue(context, state)
    reachable = estimator.get_reachable_set_output_port().Eval(context)
    T = 0.5
    center = state[:3] + T * state[3:]
    half = _half_width(T, U_MAX)
    np.testing.assert_allclose(reachable.vertices.min(axis=0), center - half, atol=1e-9)
    np.testing.assert_allclose(reachable.vertices.max(axis=0), center + half, atol=1e-9)
    # Support in a corner direction: d.(p + vT) + ||d||_1 * half.
    d = np.array([1.0, -1.0, 1.0]) / np.sqrt(3.0)
    np.testing.assert_allclose(reachable.support(d), d @ center + np.abs(d).sum() * half)


def test_reachable_set_contains_monte_carlo_trajectories():
    estimator = _estimator(0.5)
    context = estimator.CreateDefaultContext()
    state = np.array([0.0, 0.0, 0.0, 1.0, 0.2, -0.3])
    estimator.get_state_input_port().FixValue(context, state)
    reachable = estimator.get_reachable_set_output_port().Eval(context)
    rng = np.random.default_rng(1)
    samples, steps, T = 2000, 50, 0.5
    dt = T / steps
    p = state[:3] + rng.uniform(-E_P, E_P, (samples, 3))
    v = state[3:] + rng.uniform(-E_V, E_V, (samples, 3))
    for _ in range(steps):
        u = rng.choice([-U_MAX, U_MAX], size=(samples, 3)) * rng.uniform(0.5, 1.0, (samples, 1))
        p, v = p + v * dt + 0.5 * u * dt**2, v + u * dt
    assert np.all(reachable.contains(p, tol=1e-9))
    # Bang-bang extremes touch the boundary: the +x corner of the box is reached.
    p = state[:3] + E_P + (state[3:] + E_V) * T + 0.5 * U_MAX * T**2
    assert reachable.contains(p, tol=1e-9)
    assert not reachable.contains(p + 1e-3, tol=0.0)


def test_error_sets_are_computed_once_in_closed_form():
    estimator = _estimator()
    context = estimator.CreateDefaultContext()
    error_sets = estimator.get_error_sets_output_port().Eval(context)
    np.testing.assert_allclose(error_sets.times, H * np.arange(N + 1))
    half_widths = error_sets.position_box_half_widths()
    expected = np.array([_half_width(t, W_MAX) for t in error_sets.times])
    np.testing.assert_allclose(half_widths, np.repeat(expected[:, None], 3, axis=1), atol=1e-12)
    # Independent of the state (LTI): same object whatever the input.
    estimator.get_state_input_port().FixValue(context, np.ones(6))
    assert estimator.get_error_sets_output_port().Eval(context) is error_sets


def test_tube_lists_the_sets_up_to_the_lookahead():
    estimator = _estimator(0.45)
    np.testing.assert_allclose(estimator.tube_times, [0.1, 0.2, 0.3, 0.4, 0.45])
    context = estimator.CreateDefaultContext()
    state = np.zeros(6)
    estimator.get_state_input_port().FixValue(context, state)
    tube = estimator.get_reachable_tube_output_port().Eval(context)
    assert len(tube) == 5
    for t, polytope in zip(estimator.tube_times, tube, strict=True):
        np.testing.assert_allclose(polytope.vertices.max(axis=0), _half_width(t, U_MAX), atol=1e-9)


def test_lookahead_must_be_positive():
    with pytest.raises(NerfreachError, match="lookahead"):
        _estimator(0.0)


def test_off_centre_estimation_box_gives_the_true_state_box():
    """The estimate is x_hat = x + n, n in E0, so the true state lies in x_hat - E0."""
    E0 = Box([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    estimator = ReachableSetEstimator(
        system=LinearSystem.double_integrator(3),
        input_set=Box.symmetric([U_MAX] * 3),
        estimation_error=E0,
        actuation_error=Box.symmetric([W_MAX] * 3),
        time_step=H,
        num_steps=N,
        lookahead=0.3,
    )
    context = estimator.CreateDefaultContext()
    estimate = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    estimator.get_state_input_port().FixValue(context, estimate)
    reachable = estimator.get_reachable_set_output_port().Eval(context)
    rng = np.random.default_rng(3)
    truth = estimate - rng.uniform(E0.lower, E0.upper, (500, 6))
    T = 0.3
    inputs = rng.choice([-U_MAX, U_MAX], size=(500, 3))
    final = truth[:, :3] + truth[:, 3:] * T + 0.5 * inputs * T**2
    assert np.all(reachable.contains(final, tol=1e-9))
    # Along x the set spans [1 - 0.1, 1] + [-U T^2/2, U T^2/2], not [1, 1.1] + ...
    spread = 0.5 * U_MAX * T**2
    assert reachable.support(np.array([-1.0, 0.0, 0.0])) == pytest.approx(-(0.9 - spread))
    assert reachable.support(np.array([1.0, 0.0, 0.0])) == pytest.approx(1.0 + spread)
