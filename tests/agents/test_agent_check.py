"""The agent clearance check: exact where the answer is known, including a contact that
happens only between two samples."""

from __future__ import annotations

import numpy as np

from nerfreach.agents.check import check_agent_clearance
from nerfreach.geometry import Polytope

BODY = Polytope.box([-0.15] * 3, [0.15] * 3)
SHAPE = Polytope.box([-0.2] * 3, [0.2] * 3)


def straight(start, velocity, times):
    positions = np.asarray(start) + np.outer(times, velocity)
    return np.hstack([positions, np.broadcast_to(velocity, positions.shape)])


def test_passing_side_by_side_has_the_exact_gap():
    times = np.linspace(0.0, 2.0, 21)
    robot = straight([0.0, 0.0, 0.0], [2.0, 0.0, 0.0], times)
    agent = straight([4.0, 0.6, 0.0], [-2.0, 0.0, 0.0], times)
    report = check_agent_clearance(
        times,
        robot[:, :3],
        robot[:, 3:],
        np.zeros((20, 3)),
        BODY,
        [SHAPE],
        agent[None],
        np.zeros((1, 20, 3)),
    )
    assert report.collisions == 0
    np.testing.assert_allclose(report.min_clearance_m, 0.6 - 0.35, atol=1e-6)


def test_a_contact_between_two_samples_is_found():
    """Head-on at 7 m/s each: at the samples 0.7 m apart on either side, overlapping between."""
    times = np.array([0.0, 0.1])
    robot = straight([-0.35, 0.0, 0.0], [7.0, 0.0, 0.0], times)
    agent = straight([0.35, 0.0, 0.0], [-7.0, 0.0, 0.0], times)
    assert np.all(np.abs(robot[:, 0] - agent[:, 0]) >= 0.7 - 1e-12)
    report = check_agent_clearance(
        times,
        robot[:, :3],
        robot[:, 3:],
        np.zeros((1, 3)),
        BODY,
        [SHAPE],
        agent[None],
        np.zeros((1, 1, 3)),
        dense_factor=1,
    )
    assert report.collisions >= 1 and report.min_clearance_lower_m == 0.0
