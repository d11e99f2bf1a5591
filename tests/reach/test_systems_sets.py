"""Systems, boxes and the batched matrix exponential, against direct references."""

import itertools

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nerfreach.errors import NerfreachError
from nerfreach.reach import Box, LinearSystem, TimeVaryingSystem
from nerfreach.reach.support import batch_expm

finite = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)


def test_double_integrator_matrices_and_transition():
    system = LinearSystem.double_integrator(3)
    assert system.state_dim == 6 and system.input_dim == 3
    assert system.n == 6 and system.m == 3
    np.testing.assert_array_equal(system.A[:3, 3:], np.eye(3))
    np.testing.assert_array_equal(system.B[3:], np.eye(3))
    assert system.is_nilpotent and system.double_integrator_dim == 3
    for t in (0.0, 0.3, 2.0):
        np.testing.assert_allclose(
            system.transition(t), scipy.linalg.expm(system.A * t), atol=1e-14
        )
        expected = np.block([[np.eye(3), t * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
        np.testing.assert_allclose(system.transition(t), expected)


@pytest.mark.parametrize(
    "A, B",
    [
        (np.array([[0.0, 1.0], [-2.0, -0.3]]), np.array([[0.0], [1.0]])),
        (LinearSystem.double_integrator(2).A, LinearSystem.double_integrator(2).B),
    ],
)
def test_discretize_matches_augmented_expm(A, B):
    system = LinearSystem(A, B)
    n, m = B.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n], augmented[:n, n:] = A, B
    reference = scipy.linalg.expm(augmented * 0.37)
    Phi, Gamma = system.discretize(0.37)
    np.testing.assert_allclose(Phi, reference[:n, :n], atol=1e-13)
    np.testing.assert_allclose(Gamma, reference[:n, n:], atol=1e-13)


def test_general_system_is_not_double_integrator():
    system = LinearSystem(np.array([[0.0, 1.0], [-1.0, 0.0]]), np.array([[0.0], [1.0]]))
    assert not system.is_nilpotent and system.double_integrator_dim is None


@pytest.mark.parametrize(
    "A, B, name",
    [
        (np.zeros((2, 3)), np.zeros((2, 1)), "A"),
        (np.eye(2), np.zeros((3, 1)), "B"),
        (np.array([[0.0, np.nan], [0.0, 0.0]]), np.zeros((2, 1)), "A"),
        (np.eye(2), np.array([[np.inf], [0.0]]), "B"),
        (np.eye(2), np.zeros(2), "B"),
        ("abc", np.zeros((2, 1)), "A"),
    ],
)
def test_linear_system_rejects_bad_matrices(A, B, name):
    with pytest.raises(NerfreachError, match=f"^{name}:"):
        LinearSystem(A, B)


def test_double_integrator_rejects_bad_dim():
    with pytest.raises(NerfreachError, match="dim"):
        LinearSystem.double_integrator(0)


def test_time_varying_system_dims_and_errors():
    system = TimeVaryingSystem(A=lambda t: np.eye(2) * t, B=lambda t: np.ones((2, 1)))
    assert (system.state_dim, system.input_dim, system.n, system.m) == (2, 1, 2, 1)
    A, B = system.matrices(2.0)
    np.testing.assert_array_equal(A, 2 * np.eye(2))
    with pytest.raises(NerfreachError, match="^A:"):
        TimeVaryingSystem(A=np.eye(2), B=lambda t: np.ones((2, 1)))
    with pytest.raises(NerfreachError, match=r"^B\(0\):"):
        TimeVaryingSystem(A=lambda t: np.eye(2), B=lambda t: np.ones((3, 1)))
    with pytest.raises(NerfreachError, match=r"^A\(0\):"):
        TimeVaryingSystem(A=lambda t: np.full((2, 2), np.nan), B=lambda t: np.ones((2, 1)))


@st.composite
def boxes(draw, dim=None):
    n = dim or draw(st.integers(1, 4))
    a = draw(arrays(np.float64, n, elements=finite))
    b = draw(arrays(np.float64, n, elements=finite))
    return Box(np.minimum(a, b), np.maximum(a, b))


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_box_support_matches_brute_force_over_corners(data):
    box = data.draw(boxes())
    directions = data.draw(arrays(np.float64, (5, box.dim), elements=finite))
    corners = np.array(list(itertools.product(*zip(box.lower, box.upper, strict=True))))
    expected = (directions @ corners.T).max(axis=1)
    np.testing.assert_allclose(box.support(directions), expected, rtol=1e-12, atol=1e-12)
    points = box.support_point(directions)
    assert np.all(box.contains(points))
    np.testing.assert_allclose(np.einsum("ij,ij->i", points, directions), expected, atol=1e-12)
    assert isinstance(box.support(directions[0]), float)


def test_box_properties_and_contains():
    box = Box([-1.0, 0.0], [3.0, 0.5])
    np.testing.assert_allclose(box.center, [1.0, 0.25])
    np.testing.assert_allclose(box.half_widths, [2.0, 0.25])
    assert box.contains([3.0, 0.5]) and not box.contains([3.1, 0.0])
    np.testing.assert_array_equal(box.contains([[0.0, 0.1], [0.0, 0.6]]), [True, False])
    assert box.vertices.shape == (4, 2)
    symmetric = Box.symmetric([1.0, 2.0])
    np.testing.assert_allclose(symmetric.lower, [-1.0, -2.0])
    centred = Box.from_center([1.0, 1.0], [0.5, 0.0])
    np.testing.assert_allclose(centred.upper, [1.5, 1.0])


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: Box([1.0, 0.0], [0.0, 1.0]), "lower"),
        (lambda: Box([0.0, np.nan], [1.0, 1.0]), "lower"),
        (lambda: Box([0.0], [1.0, 2.0]), "lower, upper"),
        (lambda: Box.symmetric([1.0, -0.1]), "half_widths"),
        (lambda: Box.from_center([0.0, 0.0], [-1.0, 1.0]), "half_widths"),
        (lambda: Box([[0.0]], [[1.0]]), "lower"),
    ],
)
def test_box_rejects_bad_bounds(make, name):
    with pytest.raises(NerfreachError, match=f"^{name}:"):
        make()


def test_box_support_rejects_wrong_direction_shape():
    with pytest.raises(NerfreachError, match="^directions:"):
        Box.symmetric([1.0, 1.0]).support(np.ones(3))


def test_box_to_polytope():
    box = Box([-1.0, 0.0, 1.0], [1.0, 2.0, 1.5])
    polytope = box.to_polytope()
    directions = np.random.default_rng(0).normal(size=(20, 3))
    np.testing.assert_allclose(polytope.support(directions), box.support(directions), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(
    matrices=arrays(np.float64, (6, 4, 4), elements=st.floats(-3.0, 3.0)),
    scale=st.floats(0.0, 3.0),
)
def test_batch_expm_matches_scipy(matrices, scale):
    stack = matrices * scale
    expected = scipy.linalg.expm(stack)
    result = batch_expm(stack)
    tolerance = 1e-11 * np.maximum(1.0, np.abs(expected).max(axis=(1, 2), keepdims=True))
    assert np.all(np.abs(result - expected) <= tolerance)
