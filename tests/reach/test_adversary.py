"""The adversarial corners of W and E0 against brute force over every corner of the box."""

import itertools

import numpy as np
import pytest

from nerfreach.geometry import Polytope
from nerfreach.geometry.distance import gjk
from nerfreach.reach.adversary import (
    ObstacleProximity,
    adversarial_actuation_error,
    adversarial_estimation_error,
    corner_toward,
)


def corners(half_widths):
    """Every corner of the centred box, (2^n, n)."""
    half_widths = np.asarray(half_widths, dtype=float)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=half_widths.size)))
    return signs * half_widths


def box_distance(point, lower, upper):
    """Closed-form distance from a point to a box (0 inside)."""
    gap = np.maximum(lower - point, 0.0) + np.maximum(point - upper, 0.0)
    return float(np.linalg.norm(gap))


def random_boxes(rng, count):
    lower = rng.uniform(-3.0, 3.0, size=(count, 3))
    return lower, lower + rng.uniform(0.2, 1.5, size=(count, 3))


def test_corner_toward_maximizes_the_push_over_every_corner():
    rng = np.random.default_rng(0)
    for _ in range(200):
        dim = int(rng.integers(1, 7))
        direction = rng.normal(size=dim)
        direction[rng.random(dim) < 0.2] = 0.0  # ties: any corner is optimal there
        half = rng.uniform(0.0, 2.0, size=dim)
        chosen = corner_toward(direction, half)
        assert chosen @ direction == pytest.approx(np.max(corners(half) @ direction), abs=1e-12)
        assert np.allclose(np.abs(chosen), half)  # a corner, not an interior point


def test_nearest_obstacle_matches_brute_force_inside_and_outside():
    rng = np.random.default_rng(1)
    lower, upper = random_boxes(rng, 12)
    proximity = ObstacleProximity(
        [Polytope.box(lo, hi) for lo, hi in zip(lower, upper, strict=True)]
    )
    inside_seen = 0
    for trial in range(300):
        point = rng.uniform(-4.0, 5.0, size=3)
        if trial % 10 == 0:  # some inside too
            point = rng.uniform(lower[trial % 12], upper[trial % 12])
        distances = [box_distance(point, lo, hi) for lo, hi in zip(lower, upper, strict=True)]
        nearest = proximity.nearest(point)
        if min(distances) > 0.0:
            assert nearest.distance == pytest.approx(min(distances), abs=1e-9)
            target = np.clip(point, lower[nearest.index], upper[nearest.index])
            expected = (target - point) / np.linalg.norm(target - point)
            assert np.allclose(nearest.direction, expected, atol=1e-7)
        else:  # inside a box: toward its interior, away from the nearest face
            inside_seen += 1
            index = nearest.index
            assert distances[index] == 0.0
            depths = np.concatenate([point - lower[index], upper[index] - point])
            assert nearest.distance == pytest.approx(-depths.min())
            axis = int(np.argmin(depths)) % 3
            sign = 1.0 if np.argmin(depths) < 3 else -1.0
            assert np.allclose(nearest.direction, sign * np.eye(3)[axis])
    assert inside_seen >= 30
    empty = ObstacleProximity([]).nearest(np.zeros(3))
    assert empty.index == -1 and np.isinf(empty.distance) and not empty.direction.any()


@pytest.mark.parametrize("shape", ["boxes", "hulls"])
def test_actuation_corner_gives_the_least_distance_over_every_corner(shape):
    """After a step ``δ = w h² / 2``, the chosen corner's distance to the nearest obstacle is
    within the curvature term ``|δ|² / (2 (f − |δ|))`` of the least over all corners (the
    distance is convex with gradient −d); a wrong sign would miss by ``≈ 2 |d · δ|``."""
    rng = np.random.default_rng(2)
    half = np.array([0.05, 0.05, 0.05]) * 4.0
    step = 0.5 * 0.1**2  # h² / 2 with h = 0.1 s
    if shape == "boxes":
        lower, upper = random_boxes(rng, 8)
        obstacles = [Polytope.box(lo, hi) for lo, hi in zip(lower, upper, strict=True)]
    else:
        centres = rng.uniform(-3.0, 3.0, size=(8, 3))
        obstacles = [Polytope.from_points(c + rng.normal(0, 0.5, (12, 3))) for c in centres]
    proximity = ObstacleProximity(obstacles)

    checked = 0
    for _ in range(150):
        point = rng.uniform(-4.0, 4.0, size=3)
        # The nearest obstacle, by brute force with the hand-written GJK (not coal).
        values = [gjk(o.vertices, point[None, :])[0] for o in obstacles]
        nearest = obstacles[int(np.argmin(values))]

        def distance(p, nearest=nearest):
            return gjk(nearest.vertices, p[None, :])[0]

        current = min(values)
        displacement = np.linalg.norm(half) * step
        if current < 10 * displacement:
            continue
        chosen = adversarial_actuation_error(point, proximity, half)
        values = [distance(point + corner * step) for corner in corners(half)]
        slack = displacement**2 / (2.0 * (current - displacement))
        assert distance(point + chosen * step) <= min(values) + slack + 1e-12
        assert distance(point + chosen * step) < distance(point - chosen * step)
        checked += 1
    assert checked > 50


def test_estimation_corner_hides_the_approach_best_over_every_corner():
    """Over the 64 corners of E0: the measured approach speed ``d · (v + n_v)`` is the least
    (linear: exact) and the measured position's distance the largest up to the curvature
    term."""
    rng = np.random.default_rng(3)
    lower, upper = random_boxes(rng, 8)
    proximity = ObstacleProximity(
        [Polytope.box(lo, hi) for lo, hi in zip(lower, upper, strict=True)]
    )
    half_position = np.full(3, 0.04)
    half_velocity = np.full(3, 0.04)
    all_corners = corners(np.concatenate([half_position, half_velocity]))

    checked = 0
    for _ in range(150):
        state = np.concatenate([rng.uniform(-4.0, 4.0, 3), rng.normal(0.0, 1.0, 3)])
        values = [box_distance(state[:3], lo, hi) for lo, hi in zip(lower, upper, strict=True)]
        index = int(np.argmin(values))

        def distance(p, index=index):  # to the nearest obstacle, the one the approach is to
            return box_distance(p, lower[index], upper[index])

        current = values[index]
        shift = np.linalg.norm(half_position)
        if current < 10 * shift:
            continue
        chosen = adversarial_estimation_error(state, proximity, half_position, half_velocity)
        assert np.allclose(np.abs(chosen), np.concatenate([half_position, half_velocity]))
        direction = proximity.nearest(state[:3]).direction
        approach = [(state[3:] + corner[3:]) @ direction for corner in all_corners]
        assert (state[3:] + chosen[3:]) @ direction == pytest.approx(min(approach), abs=1e-12)
        measured = [distance(state[:3] + corner[:3]) for corner in all_corners]
        slack = shift**2 / (2.0 * (current - shift))
        assert distance(state[:3] + chosen[:3]) >= max(measured) - slack - 1e-12
        assert distance(state[:3] + chosen[:3]) > current  # displaced away from it
        checked += 1
    assert checked > 50
