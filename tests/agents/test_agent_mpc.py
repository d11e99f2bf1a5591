"""The MPC with agent rows: no collision with agents that keep to their bounds, including an
adversary, and the goal reached where the agents leave a way through."""

from __future__ import annotations

import numpy as np
import pytest
from agent_loop import LANE, run_loop

from nerfreach.agents import AgentModel, AgentPolicy
from nerfreach.geometry import Polytope
from nerfreach.planning import MpcSettings
from nerfreach.reach import Box

SETTINGS = MpcSettings(horizon=20, time_step=0.1, goal_weight=10.0, running_goal_weight=0.1)
SHAPE = Polytope.box([-0.15] * 3, [0.15] * 3)


def lane_agent(controller: str, seed: int = 0):
    model = AgentModel("agents[0]", SHAPE, 1.0, 1.0, [0.02] * 3 + [0.05] * 3, Box(**LANE))
    policy = AgentPolicy(controller, seed=seed)
    return model, policy, np.array([3.0, 2.0, 0.0, 0.0, -1.0, 0.0])


@pytest.mark.parametrize("controller", ["patrol", "random"])
def test_crossing_a_lane_without_collision(controller):
    model, policy, start = lane_agent(controller, seed=1)
    report, reached, _, robot, _, _ = run_loop([model], [policy], start[None], SETTINGS)
    assert report.collisions == 0 and report.uncertified_gaps == 0
    assert report.min_clearance_lower_m > 0.0
    assert reached, robot[-1]


def test_an_adversary_in_the_lane_blocks_but_never_hits():
    """The adversary sits on the route: the robot waits, every plan's rest point outside
    Z ⊕ P ⊕ (−S) (where it may wait forever), and nothing collides."""
    model, policy, start = lane_agent("adversarial")
    report, reached, _, robot, _, rests = run_loop(
        [model], [policy], start[None], SETTINGS, seconds=8.0
    )
    assert report.collisions == 0 and report.uncertified_gaps == 0
    assert not reached
    zone = model.confinement
    grown = 0.15 + 0.15  # P and S half widths
    inside = np.all((rests > zone.lower - grown) & (rests < zone.upper + grown), axis=1)
    assert not inside.any()
