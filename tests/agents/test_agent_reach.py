"""The agents' reachable sets: sound (Monte Carlo), equal to the reach core without the speed
cap, tight, and the one-line errors of bad agent declarations."""

from __future__ import annotations

import numpy as np
import pytest

from nerfreach.agents import (
    AgentModel,
    AgentPolicy,
    can_stop_inside,
    check_agent_start,
    filter_input,
    position_support,
    segment_tube_support,
)
from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, axis_directions
from nerfreach.reach import Box, LinearSystem, support_function

SHAPE = Polytope.box([-0.2] * 3, [0.2] * 3)
ZONE = Box(np.array([0.0, 0.0, 0.0]), np.array([3.0, 1.0, 1.0]))


def model(confinement=None, speed=1.5, accel=(2.0, 1.0, 0.5)):
    return AgentModel("agents[0]", SHAPE, accel, speed, [0.03] * 3 + [0.05] * 3, confinement)


def sample_trajectories(agent, measured, h, steps, count, rng, substeps=10):
    """Bounded trajectories: initial states in the measured box (speed <= v_max), piecewise
    constant random bang-bang accelerations filtered to the bounds (speed, Z)."""
    box = agent.measured_box(measured)
    fine = h / substeps
    paths = np.empty((count, steps * substeps + 1, 3))
    for n in range(count):
        while True:
            state = rng.uniform(box.lower, box.upper)
            if np.linalg.norm(state[3:]) <= agent.max_speed and can_stop_inside(agent, state, fine):
                break
        paths[n, 0] = state[:3]
        proposal = np.zeros(3)
        for i in range(steps * substeps):
            if i % rng.integers(1, 2 * substeps) == 0:
                proposal = rng.choice([-1.0, 1.0], size=3) * agent.max_acceleration
            u = filter_input(agent, state, proposal, fine)
            state = np.concatenate(
                [state[:3] + state[3:] * fine + 0.5 * u * fine**2, state[3:] + u * fine]
            )
            paths[n, i + 1] = state[:3]
    return paths


@pytest.mark.parametrize("confined", [False, True])
def test_every_sampled_position_lies_in_its_segment_tube(confined):
    rng = np.random.default_rng(3)
    agent = model(ZONE if confined else None)
    measured = np.array([1.5, 0.5, 0.5, 1.0, -0.4, 0.2])
    h, steps, substeps = 0.2, 8, 10
    paths = sample_trajectories(agent, measured, h, steps, 150, rng, substeps)
    D = axis_directions(3)
    starts = h * np.arange(steps)
    tube = segment_tube_support(agent, measured, starts, starts + h, D)
    heights = paths @ D.T  # (count, T, F)
    for k in range(steps):
        piece = heights[:, k * substeps : (k + 1) * substeps + 1]
        assert np.all(piece <= tube[k][None, None, :] + 1e-9)
        if k < 2:  # and tight: early on, samples come close to the axis facets
            assert np.all((tube[k] - piece.max(axis=(0, 1)))[:6] < 0.06)  # the 6 axes
    if confined:
        assert np.all(paths >= ZONE.lower - 1e-9) and np.all(paths <= ZONE.upper + 1e-9)


def test_without_speed_cap_it_is_the_reach_core_support_function():
    agent = model()
    measured = np.array([0.3, -0.2, 1.0, 0.5, -1.0, 0.0])
    D = axis_directions(3)
    times = np.array([0.0, 0.15, 0.7, 2.0])
    ours = position_support(agent, measured, times, D, speed_cap=False)
    system = LinearSystem.double_integrator(3)
    X0 = agent.measured_box(measured)
    U = Box.symmetric(agent.max_acceleration)
    lifted = np.hstack([D, np.zeros_like(D)])
    for row, t in enumerate(times):
        reference = support_function(system, X0, U, float(t), lifted)
        np.testing.assert_allclose(ours[row], reference, rtol=1e-12, atol=1e-12)


def test_the_bound_is_attained_by_a_bang_bang_trajectory():
    """Along +x from the support corner at full acceleration, capped at the speed bound."""
    agent = model(speed=1.2)
    measured = np.array([0.0, 0.0, 0.0, 0.4, 0.0, 0.0])
    t = 1.0
    value = position_support(agent, measured, [t], np.array([[1.0, 0.0, 0.0]]))[0, 0]
    p, v, a = 0.03, 0.45, 2.0  # the box corner, then accelerate to the cap
    switch = (1.2 - v) / a
    exact = p + v * switch + 0.5 * a * switch**2 + 1.2 * (t - switch)
    assert value == pytest.approx(exact, abs=1e-12)


def test_speed_cap_and_zone_only_tighten():
    agent = model(ZONE)
    measured = np.array([1.0, 0.5, 0.5, 1.0, 0.0, 0.0])
    D = axis_directions(3)
    starts = 0.1 * np.arange(20)
    free = segment_tube_support(
        agent, measured, starts, starts + 0.1, D, speed_cap=False, confine=False
    )
    tight = segment_tube_support(agent, measured, starts, starts + 0.1, D)
    assert np.all(tight <= free + 1e-12)
    assert np.all(tight <= ZONE.support(D)[None, :] + 1e-12)
    assert np.any(tight < free - 0.1)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"accel": (2.0, 0.0, 1.0)}, "max_acceleration"),
        ({"accel": (-1.0, 1.0, 1.0)}, "max_acceleration"),
        ({"speed": 0.0}, "max_speed"),
    ],
)
def test_bad_bounds_name_the_field(kwargs, field):
    with pytest.raises(NerfreachError, match=rf"agents\[0\]\.{field}"):
        model(**kwargs)


def test_bad_starts_name_the_field():
    body = Polytope.box([-0.25] * 3, [0.25] * 3)
    agent = model(ZONE)
    with pytest.raises(NerfreachError, match=r"agents\[0\]\.start\.position: .*outside"):
        check_agent_start(agent, [4.0, 0.5, 0.5, 0, 0, 0], body, [8, 8, 8])
    with pytest.raises(NerfreachError, match=r"agents\[0\]\.start\.position: .*overlaps"):
        check_agent_start(agent, [1.0, 0.5, 0.5, 0, 0, 0], body, [1.3, 0.5, 0.5])
    with pytest.raises(NerfreachError, match=r"agents\[0\]\.start\.velocity"):
        check_agent_start(agent, [1.0, 0.5, 0.5, 3.0, 0, 0], body, [8, 8, 8])
    check_agent_start(agent, [1.0, 0.5, 0.5, 0, 0, 0], body, [1.5, 0.5, 0.5])
    with pytest.raises(NerfreachError, match=r"controller: expected one of .*got 'dance'"):
        AgentPolicy("dance")
