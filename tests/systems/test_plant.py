"""The double-integrator plant factory and the seeded actuation-error source."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from nerfreach.errors import NerfreachError
from nerfreach.systems import BoxNoiseSource, make_double_integrator_plant


def test_plant_matrices_are_the_double_integrator():
    plant = make_double_integrator_plant(3)
    A = np.asarray(plant.A())
    B = np.asarray(plant.B())
    expected_A = np.zeros((6, 6))
    expected_A[:3, 3:] = np.eye(3)
    expected_B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    np.testing.assert_array_equal(A, expected_A)
    np.testing.assert_array_equal(B, expected_B)
    np.testing.assert_array_equal(np.asarray(plant.C()), np.eye(6))
    np.testing.assert_array_equal(np.asarray(plant.D()), np.zeros((6, 3)))


def test_plant_with_actuation_error_applies_u_plus_w():
    plant = make_double_integrator_plant(3, with_actuation_error=True)
    context = plant.CreateDefaultContext()
    state = np.array([1.0, 2.0, 3.0, -0.5, 0.25, 0.75])
    context.SetContinuousState(state)
    u = np.array([0.3, -1.0, 2.0])
    w = np.array([0.05, 0.1, -0.02])
    plant.get_input_port().FixValue(context, np.concatenate([u, w]))
    derivatives = plant.EvalTimeDerivatives(context).CopyToVector()
    np.testing.assert_allclose(derivatives, np.concatenate([state[3:], u + w]))
    np.testing.assert_allclose(plant.get_output_port().Eval(context), state)


def test_plant_simulation_matches_closed_form():
    plant = make_double_integrator_plant(3)
    simulator = Simulator(plant)
    context = simulator.get_mutable_context()
    p0, v0, u = np.array([0.0, 1.0, -1.0]), np.array([0.5, 0.0, -0.2]), np.array([1.0, -2.0, 0.5])
    context.SetContinuousState(np.concatenate([p0, v0]))
    plant.get_input_port().FixValue(context, u)
    simulator.AdvanceTo(1.5)
    t = 1.5
    expected = np.concatenate([p0 + v0 * t + 0.5 * u * t**2, v0 + u * t])
    np.testing.assert_allclose(
        context.get_continuous_state_vector().CopyToVector(), expected, atol=1e-9
    )


def test_plant_rejects_bad_dimension():
    with pytest.raises(NerfreachError, match="dimension"):
        make_double_integrator_plant(0)


def _logged_errors(source: BoxNoiseSource, duration: float) -> tuple[np.ndarray, np.ndarray]:
    builder = DiagramBuilder()
    builder.AddSystem(source)
    log = LogVectorOutput(source.get_noise_output_port(), builder, 0.05)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    found = log.FindLog(simulator.get_context())
    return np.asarray(found.sample_times()), np.asarray(found.data()).T


def test_box_noise_is_inside_the_box_held_and_seeded():
    half_widths = [0.1, 0.2, 0.05]
    source = BoxNoiseSource(half_widths, period=0.1, seed=3)
    times, values = _logged_errors(source, 1.0)
    assert np.all(np.abs(values) <= np.asarray(half_widths) + 1e-15)
    # Held over each period: mid-period samples (t = 0.1 k + 0.05) carry tick k's draw, and
    # the sample at the next tick's time (published before that tick's update) still does.
    for k in range(9):
        middle = np.flatnonzero(np.isclose(times, 0.1 * k + 0.05))[0]
        np.testing.assert_array_equal(values[middle], source.draw(k))
        np.testing.assert_array_equal(values[middle + 1], source.draw(k))
    # Redrawn each period, and reproducible.
    assert not np.allclose(source.draw(0), source.draw(1))
    _, again = _logged_errors(BoxNoiseSource(half_widths, period=0.1, seed=3), 1.0)
    np.testing.assert_array_equal(values, again)
    _, other = _logged_errors(BoxNoiseSource(half_widths, period=0.1, seed=4), 1.0)
    assert not np.allclose(values, other)


def test_box_noise_draws_are_uniform_in_the_box():
    source = BoxNoiseSource([0.1, 0.1, 0.1], period=0.1, seed=0)
    draws = np.array([source.draw(tick) for tick in range(4000)])
    assert np.all(np.abs(draws) <= 0.1)
    # Uniform on [-0.1, 0.1]: mean 0, variance 0.1^2 / 3 (4000 draws: a few standard errors).
    np.testing.assert_allclose(draws.mean(axis=0), 0.0, atol=0.005)
    np.testing.assert_allclose(draws.var(axis=0), 0.01 / 3.0, rtol=0.08)


def test_box_noise_rejects_bad_arguments():
    with pytest.raises(NerfreachError, match="half_widths"):
        BoxNoiseSource([-0.1, 0.1, 0.1], period=0.1)
    with pytest.raises(NerfreachError, match="period"):
        BoxNoiseSource([0.1, 0.1, 0.1], period=0.0)


def test_box_noise_port_is_named_for_its_use():
    source = BoxNoiseSource([0.1] * 6, period=0.1, port_name="estimation_error")
    assert source.get_noise_output_port().get_name() == "estimation_error"
    assert source.get_noise_output_port().size() == 6
    assert BoxNoiseSource([0.1], period=0.1).get_noise_output_port().get_name() == "noise"
