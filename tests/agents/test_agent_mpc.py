"""The MPC with agent rows: no collision with agents that keep to their bounds, including an
adversary, and the goal reached where the agents leave a way through. The loop is small:
the MPC with agent rows, true agents under their controllers, seeded measurement and
actuation errors (no Drake systems)."""

from __future__ import annotations

import numpy as np
import pytest

from nerfreach.agents import AgentModel, AgentPolicy, AgentRows, agent_input
from nerfreach.agents.check import check_agent_clearance
from nerfreach.geometry import Polytope
from nerfreach.planning import MpcProblem, MpcSettings
from nerfreach.reach import Box

ARENA = Polytope.box([-0.5, -3.5, -1.0], [6.5, 3.5, 1.0])
BODY = Polytope.box([-0.15] * 3, [0.15] * 3)
GOAL = Polytope.box([5.25, -0.25, -0.25], [5.75, 0.25, 0.25])
LANE = dict(lower=np.array([2.9, -3.0, -0.1]), upper=np.array([3.1, 3.0, 0.1]))


def run_loop(
    agents: list[AgentModel],
    policies: list[AgentPolicy],
    starts: np.ndarray,
    settings: MpcSettings,
    seconds: float = 12.0,
    seed: int = 0,
    predictor: str = "reachable",
    obstacles=(),
):
    rng = np.random.default_rng(seed)
    h = settings.time_step
    rows = AgentRows(
        agents,
        BODY,
        GOAL.center(),
        settings.horizon,
        h,
        settings.nominal_acceleration,
        settings.max_speed,
        predictor=predictor,
    )
    problem = MpcProblem(settings, ARENA, BODY, GOAL, list(obstacles), extra_separations=[rows])
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    agent_x = np.array(starts, dtype=float).copy()
    times, robot, robot_u, agent_states, agent_u = [], [], [], [], []
    waypoints = [0] * len(agents)
    fallbacks = 0
    rests = []
    for tick in range(int(round(seconds / h))):
        t = tick * h
        errors = np.array([m.measurement_error for m in agents]).reshape(len(agents), 6)
        rows.update(agent_x + rng.uniform(-errors, errors), t)
        x_hat = x + rng.uniform(-1, 1, 6) * np.r_[[0.01] * 3, [0.01] * 3]
        plan = problem.solve(x_hat, t)
        fallbacks += bool(plan.fallback)
        rests.append(plan.positions[-1].copy())
        u = plan.inputs[0] + rng.uniform(-settings.actuation_error, settings.actuation_error, 3)
        accels = np.zeros((len(agents), 3))
        for j, (model, policy) in enumerate(zip(agents, policies, strict=True)):
            accels[j], waypoints[j] = agent_input(
                model, policy, t, agent_x[j], x, waypoints[j], starts[j], h
            )
        times.append(t)
        robot.append(x.copy())
        robot_u.append(u)
        agent_states.append(agent_x.copy())
        agent_u.append(accels)
        x = np.r_[x[:3] + x[3:] * h + 0.5 * u * h * h, x[3:] + u * h]
        agent_x = np.hstack(
            [
                agent_x[:, :3] + agent_x[:, 3:] * h + 0.5 * accels * h * h,
                agent_x[:, 3:] + accels * h,
            ]
        )
    times.append(len(times) * h)
    robot.append(x.copy())
    agent_states.append(agent_x.copy())
    robot = np.array(robot)
    report = check_agent_clearance(
        np.array(times),
        robot[:, :3],
        robot[:, 3:],
        np.array(robot_u),
        BODY,
        [m.shape for m in agents],
        np.array(agent_states).transpose(1, 0, 2),
        np.array(agent_u).transpose(1, 0, 2),
    )
    reached = bool(GOAL.contains(robot[-1, :3], tol=0.05))
    return report, reached, fallbacks, robot, np.array(agent_states), np.array(rests)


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
