"""Template polytopes: contain Monte-Carlo end points; every facet touched by a Lemma-1 point."""

import numpy as np
import pytest

from nerfreach import geometry
from nerfreach.errors import NerfreachError
from nerfreach.reach import Box, LinearSystem, lemma1_contact, template_polytope

DOUBLE_INTEGRATOR = LinearSystem.double_integrator(3)
INITIAL = Box([-0.1, -0.1, -0.05, 0.5, -0.2, 0.0], [0.1, 0.05, 0.05, 0.7, 0.0, 0.1])
INPUTS = Box([-1.0, -0.5, -2.0], [1.0, 1.5, 0.5])


def test_position_template_contains_samples_and_touches_every_facet():
    D = geometry.axis_directions(3)
    t = 0.8
    template = template_polytope(DOUBLE_INTEGRATOR, INITIAL, INPUTS, t, D)
    assert template.dim == 3
    rng = np.random.default_rng(0)
    Phi, Gamma = DOUBLE_INTEGRATOR.discretize(t / 8)
    ends = []
    for _ in range(300):
        state = rng.uniform(INITIAL.lower, INITIAL.upper)
        for u in np.where(rng.random((8, 3)) < 0.5, INPUTS.lower, INPUTS.upper):
            state = Phi @ state + Gamma @ u
        ends.append(state[:3])
    assert np.all(template.contains(np.array(ends), tol=1e-9))
    lifted = np.hstack([D, np.zeros_like(D)])
    contacts = lemma1_contact(DOUBLE_INTEGRATOR, INITIAL, INPUTS, t, lifted).final_contacts[:, :3]
    # Each contact point lies in the template and on its own template face.
    assert np.all(template.contains(contacts, tol=1e-9))
    np.testing.assert_allclose(np.einsum("kn,kn->k", D, contacts), template.support(D), atol=1e-9)


def test_full_state_template_of_an_oscillator():
    system = LinearSystem(np.array([[0.0, 1.0], [-2.0, -0.3]]), np.array([[0.0], [1.0]]))
    initial = Box([-0.2, 0.0], [0.1, 0.3])
    inputs = Box([-1.0], [0.4])
    angles = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    D = np.column_stack([np.cos(angles), np.sin(angles)])
    template = template_polytope(system, initial, inputs, 1.5, D, positions_only=False)
    contacts = lemma1_contact(system, initial, inputs, 1.5, D).final_contacts
    np.testing.assert_allclose(template.support(D), np.einsum("kn,kn->k", D, contacts), atol=1e-9)


def test_template_rejects_bad_directions():
    with pytest.raises(NerfreachError, match="^directions"):
        template_polytope(DOUBLE_INTEGRATOR, INITIAL, INPUTS, 1.0, np.ones((4, 6)))
    with pytest.raises(NerfreachError, match="^directions"):
        template_polytope(
            DOUBLE_INTEGRATOR, INITIAL, INPUTS, 1.0, np.ones((4, 3)), positions_only=False
        )
    with pytest.raises(NerfreachError, match="^directions"):
        template_polytope(DOUBLE_INTEGRATOR, INITIAL, INPUTS, 1.0, np.zeros((4, 3)))
