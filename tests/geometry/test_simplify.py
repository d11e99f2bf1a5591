"""Outer simplification under a facet budget: containment, budget, volume excess."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nerfreach.errors import NerfreachError
from nerfreach.geometry import (
    Polytope,
    SimplifiedPolytope,
    axis_directions,
    convex_hull,
    fibonacci_directions,
    simplify,
)

SETTINGS = settings(max_examples=20, deadline=None)


def ellipsoid_surface(seed: int, count: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(count, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return (points * [0.3, 0.2, 0.1]) @ rotation.T + rng.normal(size=3)


@SETTINGS
@given(seed=st.integers(0, 10_000), max_facets=st.integers(4, 80))
def test_simplified_hull_contains_every_point_within_budget(seed, max_facets):
    points = ellipsoid_surface(seed, 300)
    rng = np.random.default_rng(seed)
    points = np.vstack([points, points.mean(axis=0) + 0.05 * rng.normal(size=(50, 3))])
    result = simplify(points, max_facets)
    assert isinstance(result, SimplifiedPolytope)
    assert result.polytope.num_facets <= max_facets
    assert np.all(result.polytope.contains(points, tol=1e-9))
    hull_volume = convex_hull(points).volume()
    assert result.volume_excess >= 0.0
    assert np.isclose(result.volume_excess, result.polytope.volume() / hull_volume - 1.0)
    # Every facet is a supporting plane of the points (tight).
    assert np.allclose(np.max(points @ result.polytope.A.T, axis=0), result.polytope.b, atol=1e-9)


def test_excess_shrinks_as_the_budget_grows():
    points = ellipsoid_surface(0, 450)
    excesses = [simplify(points, k).volume_excess for k in (6, 12, 24, 48, 96)]
    pairs = zip(excesses[:-1], excesses[1:], strict=True)
    assert all(later <= earlier + 1e-9 for earlier, later in pairs)
    assert excesses[-1] < 0.05


def test_budget_at_least_the_hull_returns_the_hull():
    cube = convex_hull(np.array(np.meshgrid(*[[0.0, 0.5, 1.0]] * 3)).reshape(3, -1).T)
    result = simplify(cube, 10)
    assert result.polytope.num_facets == 6 and result.volume_excess == 0.0
    assert simplify(cube, 6).polytope is cube


def test_simplex_budget_in_3d():
    points = ellipsoid_surface(3, 200)
    result = simplify(points, 4)
    assert result.polytope.num_facets == 4
    assert np.all(result.polytope.contains(points))


def test_given_directions_give_the_template_polytope():
    points = ellipsoid_surface(4, 200)
    directions = axis_directions()
    result = simplify(points, 26, directions=directions)
    assert result.polytope.num_facets <= 26
    assert np.all(result.polytope.contains(points))
    assert np.allclose(result.polytope.support(directions), np.max(directions @ points.T, axis=1))
    with pytest.raises(NerfreachError, match="directions has 100 rows"):
        simplify(points, 26, directions=fibonacci_directions(100))
    with pytest.raises(NerfreachError, match="directions.*unbounded"):
        simplify(points, 26, directions=np.eye(3))


def test_polytope_input_and_2d():
    hull = convex_hull(ellipsoid_surface(5, 300))
    result = simplify(hull, 20)
    assert result.polytope.num_facets <= 20
    assert np.all(result.polytope.contains(hull.vertices))
    angles = np.linspace(0.0, 2.0 * np.pi, 50, endpoint=False)
    circle = np.column_stack([np.cos(angles), np.sin(angles)])
    octagon = simplify(circle, 8)
    assert octagon.polytope.num_facets <= 8
    assert np.all(octagon.polytope.contains(circle))
    assert octagon.volume_excess < 0.12
    with pytest.raises(NerfreachError, match="max_facets must be at least 3"):
        simplify(circle, 2)


@pytest.mark.parametrize("max_facets", [3, 0, -1])
def test_too_small_budget_is_an_error(max_facets):
    with pytest.raises(NerfreachError, match="max_facets must be at least 4"):
        simplify(ellipsoid_surface(0, 50), max_facets)


def test_bad_inputs():
    with pytest.raises(NerfreachError, match="max_facets must be an integer"):
        simplify(ellipsoid_surface(0, 50), 10.5)
    with pytest.raises(NerfreachError, match="points_or_polytope"):
        simplify(np.zeros((10, 3)), 10)
    with pytest.raises(NerfreachError, match="points_or_polytope"):
        simplify([[0.0, 0.0, np.nan]] * 5, 10)
    assert isinstance(simplify(Polytope.box([0, 0, 0], [1, 1, 1]), 4).polytope, Polytope)
