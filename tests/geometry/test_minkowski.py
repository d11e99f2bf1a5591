"""Minkowski sums and C-space obstacles against sampled sums and support-function algebra."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nerfreach.errors import NerfreachError
from nerfreach.geometry import (
    Polytope,
    axis_directions,
    convex_hull,
    cspace_obstacle,
    fibonacci_directions,
    intersects,
    minkowski_sum,
    minkowski_sum_support,
)

SETTINGS = settings(max_examples=20, deadline=None)


def random_polytope(seed: int, count: int = 25) -> Polytope:
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(count, 3)) * rng.uniform(0.2, 1.5, size=3) + rng.normal(size=3)
    return convex_hull(points)


def sample_inside(polytope: Polytope, count: int, rng: np.random.Generator) -> np.ndarray:
    """Random convex combinations of the vertices (points of the polytope)."""
    weights = rng.dirichlet(np.full(polytope.num_vertices, 0.3), size=count)
    return weights @ polytope.vertices


@SETTINGS
@given(seed_p=st.integers(0, 10_000), seed_q=st.integers(0, 10_000))
def test_exact_sum_contains_sampled_sums_and_support_values_add(seed_p, seed_q):
    P, Q = random_polytope(seed_p), random_polytope(seed_q + 20_000, 12)
    S = minkowski_sum(P, Q)
    rng = np.random.default_rng(seed_p + seed_q)
    sums = sample_inside(P, 300, rng) + sample_inside(Q, 300, rng)
    assert np.all(S.contains(sums, tol=1e-9))
    # Vertex sums all inside; every vertex of S is a vertex sum.
    pairwise = (P.vertices[:, None] + Q.vertices[None]).reshape(-1, 3)
    assert np.all(S.contains(pairwise, tol=1e-9))
    gaps = np.min(np.linalg.norm(S.vertices[:, None] - pairwise[None], axis=2), axis=1)
    assert np.all(gaps <= 1e-12)
    directions = rng.normal(size=(40, 3))
    assert np.allclose(S.support(directions), P.support(directions) + Q.support(directions))


def test_sum_of_boxes_is_a_box():
    first = Polytope.box([0, 0, 0], [1, 2, 3])
    second = Polytope.box([-1, -1, -1], [1, 1, 1])
    total = minkowski_sum(first, second)
    assert total.num_facets == 6 and total.num_vertices == 8
    assert np.isclose(total.volume(), 3 * 4 * 5)


def test_ellipsoid_hull_plus_box_facet_structure():
    rng = np.random.default_rng(0)
    surface = rng.normal(size=(300, 3))
    surface = surface / np.linalg.norm(surface, axis=1, keepdims=True) * [0.3, 0.2, 0.1]
    hull = convex_hull(surface)
    box = Polytope.box([-0.5, -0.4, -0.3], [0.5, 0.4, 0.3])
    total = minkowski_sum(hull, box)
    # The six box faces appear (translated by the hull's support values).
    for axis in range(3):
        for sign in (1.0, -1.0):
            normal = np.zeros(3)
            normal[axis] = sign
            assert np.any(np.all(np.isclose(total.A, normal, atol=1e-9), axis=1))
    directions = fibonacci_directions(200)
    assert np.allclose(
        total.support(directions), hull.support(directions) + box.support(directions)
    )


def test_support_variant_contains_exact_sum_and_touches_in_each_direction():
    P, Q = random_polytope(1), random_polytope(2, 15)
    directions = axis_directions()
    outer = minkowski_sum_support(P, Q, directions)
    exact = minkowski_sum(P, Q)
    assert np.all(outer.contains(exact.vertices, tol=1e-9))
    assert outer.volume() >= exact.volume() - 1e-9
    assert np.allclose(outer.support(directions), exact.support(directions), atol=1e-9)
    # More directions: tighter; the exact sum's own facet normals give the exact sum.
    fine = minkowski_sum_support(P, Q, fibonacci_directions(400))
    assert exact.volume() - 1e-9 <= fine.volume() < outer.volume()
    own = minkowski_sum_support(P, Q, exact.A)
    assert np.isclose(own.volume(), exact.volume())


def test_support_variant_rejects_non_spanning_directions():
    P = Polytope.box([0, 0, 0], [1, 1, 1])
    with pytest.raises(NerfreachError, match="directions.*unbounded"):
        minkowski_sum_support(P, P, np.eye(3))
    with pytest.raises(NerfreachError, match="directions"):
        minkowski_sum_support(P, P, np.zeros((6, 3)))
    with pytest.raises(NerfreachError, match="directions"):
        minkowski_sum_support(P, P, np.ones((6, 2)))


def test_cspace_obstacle_is_the_set_of_colliding_positions():
    obstacle = random_polytope(3)
    body = random_polytope(4, 10).translate([0.0, 0.0, 0.0])
    body = body.translate(-body.center())  # body frame origin inside the body
    region = cspace_obstacle(obstacle, body)
    rng = np.random.default_rng(5)
    lower = region.vertices.min(axis=0) - 0.5
    upper = region.vertices.max(axis=0) + 0.5
    positions = rng.uniform(lower, upper, size=(150, 3))
    for position in positions:
        inside = bool(region.contains(position, tol=0.0))
        overlap = intersects(body.translate(position), obstacle)
        slack = float(np.max(region.A @ position - region.b))
        if abs(slack) > 1e-7:  # away from the boundary the two tests must agree
            assert inside == overlap


def test_dimension_and_type_errors():
    cube = Polytope.box([0, 0, 0], [1, 1, 1])
    square = Polytope.box([0, 0], [1, 1])
    with pytest.raises(NerfreachError, match="same dimension"):
        minkowski_sum(cube, square)
    with pytest.raises(NerfreachError, match="Q must be a Polytope"):
        minkowski_sum(cube, np.eye(3))
    with pytest.raises(NerfreachError, match="body must be a Polytope"):
        cspace_obstacle(cube, None)


@SETTINGS
@given(seed=st.integers(0, 10_000), box_first=st.booleans())
def test_box_fast_path_equals_hull_of_all_vertex_sums(seed, box_first):
    rng = np.random.default_rng(seed)
    surface = rng.normal(size=(150, 3))
    surface /= np.linalg.norm(surface, axis=1, keepdims=True)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    body = convex_hull((surface * rng.uniform(0.1, 0.5, 3)) @ rotation.T)
    box = Polytope.box(-rng.uniform(0.1, 1.0, 3), rng.uniform(0.1, 1.0, 3))
    total = minkowski_sum(box, body) if box_first else minkowski_sum(body, box)
    all_sums = (body.vertices[:, None] + box.vertices[None]).reshape(-1, 3)
    reference = convex_hull(all_sums)
    assert np.isclose(total.volume(), reference.volume(), rtol=1e-12)
    assert set(map(tuple, np.round(total.vertices, 12))) == set(
        map(tuple, np.round(reference.vertices, 12))
    )
    assert np.all(total.contains(all_sums, tol=1e-9))
