"""Superposition: translated templates equal templates computed from the absolute set."""

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import axis_directions
from nerfreach.reach import Box, LinearSystem, template_polytope, translated_templates

SYSTEM = LinearSystem.double_integrator(3)
RELATIVE = Box([-0.05, -0.02, 0.0, -0.1, 0.0, -0.05], [0.0, 0.03, 0.04, 0.1, 0.2, 0.0])
INPUTS = Box([-1.0, -2.0, -0.5], [2.0, 1.0, 0.5])


def test_translated_templates_equal_direct_templates_of_the_moved_set():
    times = [0.1, 0.35, 1.0]
    reach = translated_templates(SYSTEM, RELATIVE, INPUTS, times)
    generator = np.random.default_rng(2)
    D = axis_directions(3)
    for _ in range(3):
        state = generator.normal(size=6)
        absolute = Box(RELATIVE.lower + state, RELATIVE.upper + state)
        for t, polytope in zip(times, reach.all(state), strict=True):
            direct = template_polytope(SYSTEM, absolute, INPUTS, t, D)
            np.testing.assert_allclose(polytope.support(D), direct.support(D), atol=1e-12)
            np.testing.assert_allclose(reach.at(state, t).support(D), direct.support(D), atol=1e-12)


def test_translated_templates_contain_monte_carlo_end_points():
    reach = translated_templates(SYSTEM, RELATIVE, INPUTS, [0.5])
    state = np.array([1.0, -1.0, 0.5, 0.3, 0.0, -0.2])
    generator = np.random.default_rng(3)
    x = state + generator.uniform(RELATIVE.lower, RELATIVE.upper, size=(500, 6))
    steps, dt = 25, 0.02
    Phi, Gamma = SYSTEM.discretize(dt)
    for _ in range(steps):
        u = np.where(generator.random((500, 3)) < 0.5, INPUTS.lower, INPUTS.upper)
        x = x @ Phi.T + u @ Gamma.T
    assert np.all(reach.at(state, 0.5).contains(x[:, :3], tol=1e-9))


def test_unknown_time_and_bad_state_are_refused():
    reach = translated_templates(SYSTEM, RELATIVE, INPUTS, [0.5])
    with pytest.raises(NerfreachError, match="^time"):
        reach.at(np.zeros(6), 0.25)
    with pytest.raises(NerfreachError, match="^state"):
        reach.at(np.zeros(3), 0.5)
