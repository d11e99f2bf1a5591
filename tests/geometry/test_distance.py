"""Distances, closest points and signed distances against brute force and an H-form QP."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nerfreach.errors import NerfreachError
from nerfreach.geometry import (
    Polytope,
    closest_points,
    convex_hull,
    distance,
    intersects,
    nearest_point,
    signed_distance,
    signed_distances,
    translated_distance,
)

SETTINGS = settings(max_examples=30, deadline=None)


def random_polytope(rng: np.random.Generator, count: int = 20, spread: float = 3.0) -> Polytope:
    points = rng.normal(size=(count, 3)) * rng.uniform(0.2, 1.0, size=3)
    return convex_hull(points + rng.uniform(-spread, spread, size=3))


def qp_distance(P: Polytope, Q: Polytope) -> float:
    """Independent reference: min ||x - y||^2 s.t. A_P x <= b_P, A_Q y <= b_Q (Drake QP)."""
    from pydrake.solvers import ClarabelSolver, MathematicalProgram

    program = MathematicalProgram()
    x = program.NewContinuousVariables(P.dim, "x")
    y = program.NewContinuousVariables(Q.dim, "y")
    program.AddLinearConstraint(P.A, np.full(P.num_facets, -np.inf), P.b, x)
    program.AddLinearConstraint(Q.A, np.full(Q.num_facets, -np.inf), Q.b, y)
    difference = np.hstack([np.eye(P.dim), -np.eye(P.dim)])
    program.AddQuadraticCost(
        2.0 * difference.T @ difference, np.zeros(2 * P.dim), np.hstack([x, y])
    )
    result = ClarabelSolver().Solve(program)
    assert result.is_success()
    gap = result.GetSolution(x) - result.GetSolution(y)
    return float(np.linalg.norm(gap))


def sample_inside(polytope: Polytope, count: int, rng: np.random.Generator) -> np.ndarray:
    weights = rng.dirichlet(np.full(polytope.num_vertices, 0.2), size=count)
    return weights @ polytope.vertices


@SETTINGS
@given(seed=st.integers(0, 100_000))
def test_distance_matches_qp_and_bounds_sampled_pairs(seed):
    rng = np.random.default_rng(seed)
    P, Q = random_polytope(rng), random_polytope(rng, count=8)
    computed = distance(P, Q)
    reference = qp_distance(P, Q)
    assert abs(computed - reference) <= 1e-6 * max(1.0, reference)
    # Sampled pairs (vertices and interior points) are never closer than the distance.
    first = np.vstack([P.vertices, sample_inside(P, 200, rng)])
    second = np.vstack([Q.vertices, sample_inside(Q, 200, rng)])
    sampled = np.min(np.linalg.norm(first[:, None] - second[None], axis=2))
    assert sampled >= computed - 1e-9
    # Closest points lie in their sets and realise the distance.
    x, y = closest_points(P, Q)
    assert P.contains(x, tol=1e-7) and Q.contains(y, tol=1e-7)
    assert abs(np.linalg.norm(x - y) - computed) <= 1e-9 * max(1.0, computed)
    assert intersects(P, Q) == (computed == 0.0)


def test_distance_between_boxes_closed_form():
    first = Polytope.box([0, 0, 0], [1, 1, 1])
    for offset, expected in [
        ([3, 0, 0], 2.0),
        ([2, 2, 0], np.sqrt(2.0)),
        ([2, 3, 4], np.sqrt(1 + 4 + 9)),
        ([0.5, 0.5, 0.5], 0.0),
        ([1, 0, 0], 0.0),  # touching faces
        ([1, 1, 1], 0.0),  # touching corners
    ]:
        second = Polytope.box([0, 0, 0], [1, 1, 1]).translate(offset)
        assert np.isclose(distance(first, second), expected, atol=1e-12)
        assert np.isclose(distance(second, first), expected, atol=1e-12)
    assert intersects(first, first.translate([1.0, 0.0, 0.0]))
    assert not intersects(first, first.translate([1.1, 0.0, 0.0]))
    assert intersects(first, first.translate([1.1, 0.0, 0.0]), tol=0.1 + 1e-9)


def test_overlapping_polytopes_have_zero_distance_and_a_common_point():
    rng = np.random.default_rng(0)
    for _ in range(20):
        P = random_polytope(rng, spread=0.2)
        Q = random_polytope(rng, spread=0.2).translate(P.center() - rng.normal(size=3) * 0.05)
        if not np.any(Q.contains(sample_inside(P, 500, rng))):
            continue
        assert distance(P, Q) == 0.0
        x, y = closest_points(P, Q)
        assert np.allclose(x, y, atol=1e-9)
        assert P.contains(x, tol=1e-9) and Q.contains(x, tol=1e-9)


def test_signed_distance_to_box_closed_form():
    lower, upper = np.array([0.0, -1.0, 2.0]), np.array([1.0, 3.0, 2.5])
    box = Polytope.box(lower, upper)
    rng = np.random.default_rng(1)
    points = rng.uniform(lower - 1.0, upper + 1.0, size=(400, 3))
    outside = np.linalg.norm(np.maximum(np.maximum(lower - points, points - upper), 0.0), axis=1)
    inside = np.min(np.minimum(points - lower, upper - points), axis=1)
    expected = np.where(outside > 0.0, outside, -inside)
    computed = np.array([signed_distance(point, box) for point in points])
    assert np.allclose(computed, expected, atol=1e-12)
    assert np.allclose(signed_distances(points, box), expected, atol=1e-12)


@SETTINGS
@given(seed=st.integers(0, 100_000))
def test_signed_distance_sign_and_value_against_references(seed):
    rng = np.random.default_rng(seed)
    P = random_polytope(rng, spread=0.0)
    point = rng.normal(size=3) * 1.5
    value = signed_distance(point, P)
    if P.contains(point, tol=0.0):
        assert value <= 0.0
        # Inside: the distance to the boundary is the smallest facet slack.
        assert np.isclose(-value, np.min(P.b - P.A @ point))
        # No boundary point is closer: move towards each vertex until leaving... the ball of
        # radius -value around the point stays inside.
        directions = rng.normal(size=(200, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        assert np.all(P.contains(point + (-value) * directions * (1 - 1e-9), tol=1e-12))
    else:
        assert value > 0.0
        as_polytope = Polytope.box(point - 1e-9, point + 1e-9)
        assert abs(value - qp_distance(P, as_polytope)) <= 2e-6
        samples = np.vstack([P.vertices, sample_inside(P, 500, rng)])
        assert np.min(np.linalg.norm(samples - point, axis=1)) >= value - 1e-9


def test_distance_in_2d():
    square = Polytope.box([0, 0], [1, 1])
    triangle = convex_hull(np.array([[3.0, 0.0], [4.0, 0.0], [3.5, 1.0]]))
    assert np.isclose(distance(square, triangle), 2.0)
    assert np.isclose(signed_distance([0.5, 0.25], square), -0.25)


def test_distance_errors():
    cube = Polytope.box([0, 0, 0], [1, 1, 1])
    with pytest.raises(NerfreachError, match="P must be a Polytope"):
        distance(np.eye(3), cube)
    with pytest.raises(NerfreachError, match="same dimension"):
        distance(cube, Polytope.box([0, 0], [1, 1]))
    with pytest.raises(NerfreachError, match="point"):
        signed_distance([0, 0], cube)
    with pytest.raises(NerfreachError, match="point"):
        signed_distance([0, np.nan, 0], cube)
    with pytest.raises(NerfreachError, match="tol"):
        intersects(cube, cube, tol=-1.0)


def test_flat_body_beside_a_box_face_has_the_gap_as_distance():
    """Regression: coplanar support points made a flat full simplex read as contact.

    The quadrotor's hull (many vertices on its two flat caps) is placed at a known gap in
    front of a large box's face, its footprint inside the face: the distance is the gap.
    """
    from nerfreach.nerf.capture.objects import quadrotor_mesh

    body = Polytope.from_points(quadrotor_mesh().vertices)
    wall = Polytope.box([3.5, -0.5, -0.5], [4.0, 6.5, 8.5])
    reach_x = float(body.vertices[:, 0].max())
    rng = np.random.default_rng(3)
    offsets = [np.array([3.2336286, 1.99029952, 3.98103919])]  # the case that exposed it
    for _ in range(300):
        gap = float(rng.uniform(1e-3, 0.1))
        offsets.append(
            np.array([3.5 - gap - reach_x, rng.uniform(0.5, 5.5), rng.uniform(0.5, 7.5)])
        )
    for offset in offsets:
        gap = 3.5 - offset[0] - reach_x
        assert distance(body.translate(offset), wall) == pytest.approx(gap, abs=1e-9), offset


@SETTINGS
@given(seed=st.integers(0, 100_000))
def test_coal_and_hand_written_gjk_both_match_the_qp(seed):
    """Both distance implementations against the exact QP, on the same random pairs."""
    from nerfreach.geometry.distance import gjk

    rng = np.random.default_rng(seed)
    P, Q = random_polytope(rng), random_polytope(rng, count=8)
    reference = qp_distance(P, Q)
    by_coal = distance(P, Q)  # 3-D: coal
    by_gjk = max(0.0, gjk(P.vertices, Q.vertices)[0])
    assert abs(by_coal - reference) <= 1e-6 * max(1.0, reference)
    assert abs(by_gjk - reference) <= 1e-6 * max(1.0, reference)
    assert abs(by_coal - by_gjk) <= 1e-9 * max(1.0, reference)


def test_translated_distance_equals_the_distance_of_the_moved_polytope():
    rng = np.random.default_rng(8)
    body = random_polytope(rng, spread=0.0)
    obstacle = random_polytope(rng)
    for offset in rng.normal(size=(20, 3)) * 3.0:
        value, x, y = translated_distance(body, obstacle, offset)
        moved = body.translate(offset)
        assert value == pytest.approx(qp_distance(moved, obstacle), abs=1e-6)
        assert moved.contains(x, tol=1e-7) and obstacle.contains(y, tol=1e-7)
        assert np.linalg.norm(x - y) == pytest.approx(value, abs=1e-9)
    with pytest.raises(NerfreachError, match="offset"):
        translated_distance(body, obstacle, [1.0, 2.0])


def test_nearest_point_to_a_box_is_the_clip_and_to_a_hull_solves_the_qp():
    rng = np.random.default_rng(5)
    box = Polytope.box([0.0, -1.0, 2.0], [1.0, 0.5, 3.0])
    for point in rng.uniform(-3.0, 5.0, size=(50, 3)):
        expected = np.clip(point, [0.0, -1.0, 2.0], [1.0, 0.5, 3.0])  # closed form
        np.testing.assert_allclose(nearest_point(point, box), expected, atol=1e-9)
    hull = random_polytope(rng)
    for point in rng.uniform(-6.0, 6.0, size=(10, 3)):
        nearest = nearest_point(point, hull)
        assert hull.contains(nearest, tol=1e-7)
        single = Polytope.box(point - 1e-6, point + 1e-6)  # a tiny box around the point
        assert np.linalg.norm(nearest - point) == pytest.approx(qp_distance(single, hull), abs=3e-6)
    np.testing.assert_allclose(
        nearest_point([0.5, 0.5, 0.5], Polytope.box([0, 0, 0], [1, 1, 1])), 0.5
    )
    square = Polytope.box([0.0, 0.0], [1.0, 1.0])
    np.testing.assert_allclose(nearest_point([3.0, 0.5], square), [1.0, 0.5], atol=1e-9)
