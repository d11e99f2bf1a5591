"""The adversarial error sources in the navigation diagram, against brute force."""

import dataclasses
import itertools

import numpy as np
import pytest

from nerfreach.runs import run_navigation
from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path
from nerfreach.systems import AdversarialActuationError, AdversarialEstimationError


def _adversarial_s2(scale: float, seed: int = 0):
    scenario = load_scenario(scenario_path("s2"), seed=seed)
    dynamics = dataclasses.replace(scenario.dynamics, errors="adversarial", error_scale=scale)
    return resolve_scenario(dataclasses.replace(scenario, dynamics=dynamics))


def _box_bounds(resolved):
    """S2's body and obstacles are boxes, so its C-space obstacles are boxes."""
    boxes = [(c.vertices.min(axis=0), c.vertices.max(axis=0)) for c in resolved.cspace_obstacles()]
    return np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])


def _corners(half_widths):
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=len(half_widths))))
    return signs * np.asarray(half_widths, dtype=float)


def _nearest_box_point(point, lower, upper):
    """Closed form: the nearest point of the nearest box (the robot is outside all)."""
    clipped = np.clip(point, lower, upper)
    index = int(np.argmin(np.linalg.norm(clipped - point, axis=1)))
    return clipped[index]


@pytest.mark.parametrize("scale", [1.0, 2.0])
def test_adversarial_run_applies_the_worst_corner_of_w_every_tick(scale):
    resolved = _adversarial_s2(scale)
    result = run_navigation(resolved, duration_s=2.0)
    trajectory = result.trajectory
    assert isinstance(result.navigation.actuation_error, AdversarialActuationError)
    # What the plant applied is what the trajectory records: the exact steps close.
    assert result.metrics.max_integration_gap_m < 1e-9
    lower, upper = _box_bounds(resolved)
    half = np.full(3, resolved.dynamics.actuation_error * scale)
    ticks = trajectory.times < trajectory.times[-1] - 1e-9
    assert ticks.sum() >= 19
    for position, applied in zip(
        trajectory.positions[ticks], trajectory.actuation_errors[ticks], strict=True
    ):
        toward = _nearest_box_point(position, lower, upper) - position
        best = np.max(_corners(half) @ toward)  # brute force over the 8 corners
        assert applied @ toward == pytest.approx(best, rel=1e-9, abs=1e-12)
        assert np.allclose(np.abs(applied), half)


def test_adversarial_measurement_is_the_worst_corner_of_e0():
    resolved = _adversarial_s2(4.0)
    source = AdversarialEstimationError(
        resolved.cspace_obstacles(), np.array([0.04, 0.04, 0.04, 0.04, 0.04, 0.04])
    )
    context = source.CreateDefaultContext()
    lower, upper = _box_bounds(resolved)
    rng = np.random.default_rng(0)
    for _ in range(20):
        state = np.concatenate([rng.uniform(0.0, 8.0, 3), rng.normal(0.0, 1.0, 3)])
        if np.any(np.all((state[:3] >= lower) & (state[:3] <= upper), axis=1)):
            continue
        source.get_state_input_port().FixValue(context, state)
        error = source.get_noise_output_port().Eval(context)
        toward = _nearest_box_point(state[:3], lower, upper) - state[:3]
        stacked = np.concatenate([toward, toward])
        # The measured state moved away from the obstacle, and the approach speed hidden.
        assert error @ stacked == pytest.approx(np.min(_corners(np.full(6, 0.04)) @ stacked))
