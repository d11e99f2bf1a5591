"""The open-loop baseline: the rest-to-rest schedule and GCS's path through joint regions."""

from __future__ import annotations

import numpy as np

from nerfreach.arm.gcs_baseline import gcs_corners
from nerfreach.planning.paths.gcs_open_loop import rest_to_rest_inputs


def rollout(inputs, q0, h):
    q, v, states = q0.copy(), np.zeros_like(q0), [q0.copy()]
    for u in inputs:
        q, v = q + h * v + 0.5 * h * h * u, v + h * u
        states.append(q.copy())
    return np.array(states), v


def test_rest_to_rest_ends_at_the_goal_at_rest_within_the_bounds():
    corners = np.array([np.zeros(7), np.full(7, 0.3), np.r_[0.3, -0.2, np.zeros(5)]])
    h, a_max, v_max = 0.05, 1.5, 0.8
    inputs = rest_to_rest_inputs(corners, a_max, v_max, h)
    states, v = rollout(inputs, corners[0], h)
    np.testing.assert_allclose(states[-1], corners[-1], atol=1e-9)
    np.testing.assert_allclose(v, 0.0, atol=1e-9)
    assert np.abs(inputs).max() <= a_max + 1e-12
    speeds = np.cumsum(inputs, axis=0) * h
    assert np.abs(speeds).max() <= v_max + 1e-9


def test_gcs_path_goes_through_the_overlap_of_two_regions():
    def box(lower, upper):
        return np.vstack([np.eye(2), -np.eye(2)]), np.r_[upper, -np.asarray(lower)]

    regions = [box([0, 0], [1, 0.2]), box([0.8, 0], [1, 1])]
    corners = gcs_corners(regions, np.array([0.1, 0.1]), np.array([0.9, 0.9]))
    assert corners is not None
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        middle = (a + b) / 2  # every segment lies in one region
        assert any(np.all(F @ middle <= g + 1e-6) for F, g in regions)
    assert np.all(corners[1] >= [0.8 - 1e-6, -1e-6]) and corners[1][1] <= 0.2 + 1e-6
