"""Separating-facet selection against brute force, and the chord margin against sampling."""

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning import chord_margins, inflate_obstacles, select_separating_facets


def _random_polytopes(rng, count):
    polytopes = []
    for _ in range(count):
        center = rng.uniform(-3, 3, 3)
        polytopes.append(Polytope.from_points(center + rng.normal(size=(12, 3))))
    return polytopes


def _brute_force(polytopes, offsets_fn, path):
    """Loops over every obstacle, segment and facet."""
    N = len(path) - 1
    best_index = np.zeros((N, len(polytopes)), dtype=int)
    best_value = np.zeros((N, len(polytopes)))
    for i, polytope in enumerate(polytopes):
        for k in range(N):
            values = []
            for j in range(polytope.num_facets):
                a = polytope.A[j] / np.linalg.norm(polytope.A[j])
                offset = offsets_fn(i, k, j)
                values.append(min(a @ path[k] - offset, a @ path[k + 1] - offset))
            best_index[k, i] = int(np.argmax(values))
            best_value[k, i] = max(values)
    return best_index, best_value


def test_selection_matches_brute_force():
    rng = np.random.default_rng(7)
    N = 6
    polytopes = _random_polytopes(rng, 4)
    tube_growth = 0.05

    def tube(directions):
        # support of a ball of radius 0.01 + 0.05 k (any sublinear function works here)
        radii = 0.01 + tube_growth * np.arange(1, N + 1)
        return radii[:, None] * np.linalg.norm(directions, axis=1)[None, :]

    def margins(normals):
        return chord_margins(normals, 1.5, 0.1)

    table = inflate_obstacles([(p.A, p.b) for p in polytopes], N, tube, margins)

    def offsets_fn(i, k, j):
        a = polytopes[i].A[j] / np.linalg.norm(polytopes[i].A[j])
        b = polytopes[i].b[j] / np.linalg.norm(polytopes[i].A[j])
        return b + (0.01 + tube_growth * (k + 1)) + np.abs(a).sum() * 1.5 * 0.01 / 8

    for _ in range(5):
        path = np.cumsum(rng.normal(scale=0.7, size=(N + 1, 3)), axis=0)
        selection = select_separating_facets(table, path)
        index, value = _brute_force(polytopes, offsets_fn, path)
        np.testing.assert_allclose(selection.clearances, value, atol=1e-12)
        np.testing.assert_array_equal(selection.indices, index)
        for i, polytope in enumerate(polytopes):
            for k in range(N):
                j = selection.indices[k, i]
                np.testing.assert_allclose(selection.offsets[k, i], offsets_fn(i, k, j))
                np.testing.assert_allclose(
                    selection.normals[k, i], polytope.A[j] / np.linalg.norm(polytope.A[j])
                )


def test_padded_facets_are_never_selected():
    small = Polytope.box([0, 0, 0], [1, 1, 1])  # 6 facets
    big = Polytope.from_points(np.random.default_rng(1).normal(size=(30, 3)))
    assert big.num_facets > small.num_facets
    table = inflate_obstacles(
        [(small.A, small.b), (big.A, big.b)], 3, None, lambda n: np.zeros(len(n))
    )
    path = np.array([[5.0, 5, 5], [6, 6, 6], [7, 7, 7], [8, 8, 8]])
    selection = select_separating_facets(table, path)
    assert np.all(selection.indices[:, 0] < 6)
    assert np.all(np.isfinite(selection.offsets))


def test_chord_margin_bounds_constant_acceleration_segments():
    """Sampled segments never dip below their chord by more than ||a||_1 u h^2 / 8."""
    rng = np.random.default_rng(3)
    u_max, h = 1.7, 0.2
    times = np.linspace(0, h, 201)
    worst_ratio = 0.0
    for _ in range(300):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        p0, v0 = rng.normal(size=3), rng.normal(size=3)
        u = rng.uniform(-u_max, u_max, 3)
        path = p0 + np.outer(times, v0) + 0.5 * np.outer(times**2, u)
        chord = p0 + np.outer(times / h, path[-1] - p0)
        dip = np.max((chord - path) @ a)
        margin = chord_margins(a, u_max, h)
        assert dip <= margin + 1e-12
        worst_ratio = max(worst_ratio, dip / margin)
    # the bound is attained by bang inputs aligned with a; random ones get reasonably close
    assert worst_ratio > 0.5
    # exact attainment: u = u_max sign(a)
    a = np.array([0.6, -0.8, 0.0])
    u = u_max * np.sign(a)
    path = np.outer(times, np.ones(3)) + 0.5 * np.outer(times**2, u)
    chord = np.outer(times / h, path[-1])
    np.testing.assert_allclose(np.max((chord - path) @ a), chord_margins(a, u_max, h), rtol=1e-9)


def test_bad_inputs_raise():
    table = inflate_obstacles([(np.eye(3), np.ones(3))], 2, None, lambda n: np.zeros(len(n)))
    with pytest.raises(NerfreachError, match="reference_positions"):
        select_separating_facets(table, np.zeros((5, 3)))
    with pytest.raises(NerfreachError, match=r"obstacles\[0\]"):
        inflate_obstacles([(np.ones((3, 2)), np.ones(3))], 2, None, lambda n: np.zeros(len(n)))
