"""The joint-space tube against its closed form, and the corridor MPC in closed loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nerfreach.arm.mpc import Corridor, JointCorridorMpc, gate_points
from nerfreach.arm.tube import joint_tube

N, H = 20, 0.05
EQ, EV, W, UMAX = 0.002, 0.003, 0.01, 2.0


@pytest.fixture(scope="module")
def tube():
    return joint_tube(7, UMAX, W, EQ, EV, H, N)


def test_tube_margins_match_the_closed_form(tube):
    """Along a row f the joint error is at most Σ|f_i| (e_q + e_v t + w t²/2), which grows
    with t, so the segment margin is its value at the segment's end."""
    rng = np.random.default_rng(0)
    F = rng.normal(size=(5, 7))
    F /= np.linalg.norm(F, axis=1, keepdims=True)
    t = np.arange(N + 1) * H
    closed = np.abs(F).sum(axis=1)[None, :] * (EQ + EV * t + W * t * t / 2)[:, None]
    np.testing.assert_allclose(tube.point_margin(F), closed, atol=1e-12)
    np.testing.assert_allclose(tube.segment_margin(F), closed[1:], atol=1e-12)
    np.testing.assert_allclose(tube.chord_margin(F), np.abs(F).sum(1) * (UMAX - W) * H * H / 8)


def box(lower, upper):
    n = len(lower)
    return np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([upper, -np.asarray(lower)])


@pytest.fixture(scope="module")
def corridor():
    """Two 7-D boxes that overlap around q = (0.3, 0, ..., 0); the goal is in the second."""
    first = box(
        np.full(7, -0.08) - [0.1, 0, 0, 0, 0, 0, 0], np.full(7, 0.08) + [0.3, 0, 0, 0, 0, 0, 0]
    )
    second = box(
        np.array([0.25, 0.0, -0.08, -0.08, -0.08, -0.08, -0.08]),
        np.array([0.4, 0.5, 0.08, 0.08, 0.08, 0.08, 0.08]),
    )
    regions = (first, second)
    goal = np.array([0.33, 0.4, 0, 0, 0, 0, 0])
    return Corridor(regions, goal, gate_points(regions, 0.03))


def in_region(region, q, tol=1e-9):
    F, g = region
    return np.all(q @ F.T <= g + tol, axis=-1)


def test_closed_loop_stays_in_the_corridor_and_reaches_the_goal(tube, corridor):
    mpc = JointCorridorMpc(corridor, tube, max_speed=1.0)
    rng = np.random.default_rng(1)
    q, v = np.zeros(7), np.zeros(7)
    fine = []
    for _ in range(120):
        q_hat = q + rng.uniform(-1, 1, 7) * EQ
        v_hat = v + rng.uniform(-1, 1, 7) * EV
        u, _ = mpc.step(q_hat, v_hat)
        assert mpc.previous is not None and np.all(np.abs(mpc.previous.velocities[-1]) < 1e-9)
        a = u + rng.uniform(-1, 1, 7) * W
        for s in np.linspace(0, H, 6)[1:]:
            fine.append(q + s * v + 0.5 * s * s * a)
        q, v = q + H * v + 0.5 * H * H * a, v + H * a
    fine = np.array(fine)
    inside = np.zeros(len(fine), bool)
    for region in corridor.regions:
        inside |= in_region(region, fine)
    assert inside.all()
    assert np.max(np.abs(q - corridor.goal)) < 0.01


def test_check_rejects_a_plan_outside_its_region_or_not_at_rest(tube, corridor):
    mpc = JointCorridorMpc(corridor, tube, max_speed=1.0)
    plan = mpc.solve(np.zeros(7), np.zeros(7))
    assert plan is not None and mpc.check(plan)
    moved = dataclasses.replace(plan, positions=plan.positions + [0.0, 0.2, 0, 0, 0, 0, 0])
    assert not mpc.check(moved)
    moving = dataclasses.replace(plan, velocities=plan.velocities + 0.01)
    assert not mpc.check(moving)


def test_fallback_applies_the_previous_plan_when_no_plan_verifies(tube, corridor):
    mpc = JointCorridorMpc(corridor, tube, max_speed=1.0)
    u0, fallback = mpc.step(np.zeros(7), np.zeros(7))
    assert not fallback
    previous = mpc.previous
    outside = np.full(7, 5.0)  # in no region: no plan can be verified
    u1, fallback = mpc.step(outside, np.zeros(7))
    assert fallback and np.array_equal(u1, previous.inputs[1])
    u2, fallback = mpc.step(outside, np.zeros(7))
    assert fallback and np.array_equal(u2, previous.inputs[2])
