"""The ConvexSet protocol: Box and Polytope answer the same questions the same way."""

import numpy as np
import pytest

from nerfreach.geometry import ConvexSet, Polytope
from nerfreach.reach import Box, LinearSystem, support_function


class Ball:
    """A Euclidean ball: a ConvexSet that is neither a Box nor a Polytope."""

    def __init__(self, center, radius):
        self.center, self.radius = np.asarray(center, dtype=float), float(radius)

    @property
    def dim(self):
        return self.center.size

    def support(self, directions):
        d = np.asarray(directions, dtype=float)
        return d @ self.center + self.radius * np.linalg.norm(d, axis=-1)

    def support_point(self, direction):
        d = np.asarray(direction, dtype=float)
        return self.center + self.radius * d / np.linalg.norm(d, axis=-1, keepdims=True)

    def contains(self, points, tol=1e-9):
        return np.linalg.norm(np.asarray(points) - self.center, axis=-1) <= self.radius + tol


def test_box_and_polytope_are_convex_sets_and_agree():
    lower, upper = np.array([-1.0, 0.5, 2.0]), np.array([0.5, 2.0, 2.5])
    box, polytope = Box(lower, upper), Polytope.box(lower, upper)
    assert isinstance(box, ConvexSet) and isinstance(polytope, ConvexSet)
    assert not isinstance(np.zeros(3), ConvexSet)
    assert box.dim == polytope.dim == 3
    generator = np.random.default_rng(0)
    directions = generator.normal(size=(50, 3))
    np.testing.assert_allclose(box.support(directions), polytope.support(directions))
    for d in directions:
        assert box.support(d) == pytest.approx(polytope.support(d))
        np.testing.assert_allclose(box.support_point(d), polytope.support_point(d))
    np.testing.assert_allclose(box.support_point(directions), polytope.support_point(directions))
    points = generator.uniform(-1.5, 3.0, size=(200, 3))
    np.testing.assert_array_equal(box.contains(points), polytope.contains(points))


def test_reach_accepts_any_convex_set_as_initial_set():
    """Double integrator from a ball: rho = rho_ball(Phi^T l) + the closed-form input term."""
    system = LinearSystem.double_integrator(1)
    ball = Ball([0.5, -1.0], 0.2)
    inputs = Box.symmetric([1.0])
    t = 0.7
    generator = np.random.default_rng(1)
    for direction in generator.normal(size=(5, 2)):
        transition = np.array([[1.0, t], [0.0, 1.0]])
        costate = transition.T @ direction
        # int_0^t |l_p r + l_v| dr for U = [-1, 1] (w(r) = B^T Phi(r)^T l = l_p r + l_v).
        r = np.linspace(0.0, t, 200001)
        integral = np.trapezoid(np.abs(direction[0] * r + direction[1]), r)
        expected = ball.support(costate) + integral
        assert support_function(system, ball, inputs, t, direction) == pytest.approx(
            expected, abs=1e-8
        )
