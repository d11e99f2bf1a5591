"""MPC tick with moving agents: 10 agents in their cells among clutter100's 100 cuboids.

Closed loop in plain Python (exact ZOH steps, seeded actuation and measurement errors, no
Drake diagram) on the packaged scene ``clutter100`` (100 small cuboids in a 4.2 m cube,
corridor mode: the route and Iris regions are planned once, first), with 10 agents (0.1 m
boxes, 1 m/s², 0.6 m/s) moving at random inside 0.3 m cells at seeded free places: the
corridor MPC keeps its region rows and adds one separating facet per agent and step
(``nerfreach.agents.AgentRows``). Each tick is timed as ``Plan.solve_ms`` (agent rows, row
selection, update, solve, check); the same scene runs without agents for comparison.
Targets: median <= 3 ms, p99 <= 10 ms with 10 agents; and, a correctness target, no
collision with an agent or an obstacle (certified checks of the continuous motions).

Usage::

    nice -n 10 .venv/bin/python benchmarks/bench_agents.py            # 3 seeds x 100 ticks
    nice -n 10 .venv/bin/python benchmarks/bench_agents.py --quick    # 1 seed, 30 ticks

Writes ``outputs/bench/agents.json``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from _report import Target, write_results

from nerfreach.agents import AgentModel, AgentPolicy, AgentRows, agent_input
from nerfreach.agents.check import check_agent_clearance
from nerfreach.geometry import Polytope
from nerfreach.planning import MpcProblem
from nerfreach.planning.paths.corridor import plan_corridor
from nerfreach.planning.safety.verification import check_clearance
from nerfreach.reach import Box
from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

CELL_HALF = 0.15
AGENT_HALF = 0.05


def agents(resolved, seed: int, count: int) -> tuple[list[AgentModel], list[np.ndarray]]:
    """``count`` agents in cells at seeded places whose inflated cell clears the obstacles,
    the start, the goal and the other cells."""
    rng = np.random.default_rng(1000 + seed)
    grown = CELL_HALF + AGENT_HALF + 0.1 + 0.05  # + P + S + room
    models, starts, centres = [], [], []
    obstacles = [(o.vertices.min(axis=0), o.vertices.max(axis=0)) for o in resolved.obstacles]
    keep_clear = [resolved.start_state[:3], resolved.goal.center()]
    while len(models) < count:
        c = rng.uniform(0.5, 3.1, 3)
        if any(np.all(np.abs(c - p) < grown + 0.3) for p in keep_clear):
            continue
        if any(np.all(np.abs(c - q) < 2 * grown) for q in centres):
            continue
        if any(np.all((c + grown > lo) & (c - grown < hi)) for lo, hi in obstacles):
            continue
        zone = Box(c - CELL_HALF, c + CELL_HALF)
        shape = Polytope.box([-AGENT_HALF] * 3, [AGENT_HALF] * 3)
        name = f"agents[{len(models)}]"
        models.append(AgentModel(name, shape, 1.0, 0.6, [0.02] * 3 + [0.05] * 3, zone))
        starts.append(np.concatenate([c, np.zeros(3)]))
        centres.append(c)
    return models, starts


def run(seed: int, ticks: int, agent_count: int) -> dict:
    """One closed loop; returns its tick times and its checks."""
    resolved = resolve_scenario(load_scenario(scenario_path("clutter100"), seed=seed))
    settings = resolved.mpc_settings()
    rng = np.random.default_rng(seed)
    h, body = settings.time_step, resolved.body
    models, starts = agents(resolved, seed, agent_count)
    policies = [AgentPolicy("random", seed=seed * 100 + j) for j in range(agent_count)]
    rows = AgentRows(
        models,
        body,
        resolved.goal.center(),
        settings.horizon,
        h,
        settings.nominal_acceleration,
        settings.max_speed,
    )
    obstacles = list(resolved.obstacles)
    problem = MpcProblem(
        settings, resolved.arena, body, resolved.goal, obstacles, None,
        extra_separations=[rows] if models else [],
    )  # fmt: skip
    x = resolved.start_state.copy()
    problem.set_corridor(
        plan_corridor(
            resolved.free_arena,
            resolved.cspace_obstacles(),
            x[:3],
            resolved.goal,
            resolved.route_settings,
            resolved.corridor_settings,
        )  # fmt: skip
    )
    agent_x = np.array(starts).reshape(-1, 6)
    errors = np.array([m.measurement_error for m in models]).reshape(-1, 6)
    times, robot, robot_u, agent_states, agent_u, ticks_ms = [], [], [], [], [], []
    waypoints = [0] * agent_count
    for tick in range(ticks):
        t = tick * h
        if models:
            rows.update(agent_x + rng.uniform(-errors, errors), t)
        plan = problem.solve(x + rng.uniform(-0.01, 0.01, 6), t)
        ticks_ms.append(plan.solve_ms)
        u = plan.inputs[0] + rng.uniform(-settings.actuation_error, settings.actuation_error, 3)
        accels = np.zeros((agent_count, 3))
        for j, model in enumerate(models):
            accels[j], waypoints[j] = agent_input(
                model, policies[j], t, agent_x[j], x, waypoints[j], starts[j], h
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
    times.append(ticks * h)
    robot.append(x.copy())
    agent_states.append(agent_x.copy())
    robot_states = np.array(robot)
    static = check_clearance(
        np.array(times), robot_states[:, :3], robot_states[:, 3:], np.array(robot_u), body,
        obstacles,
    )  # fmt: skip
    hits = static.collisions
    if models:
        moving = check_agent_clearance(
            np.array(times), robot_states[:, :3], robot_states[:, 3:], np.array(robot_u), body,
            [m.shape for m in models], np.array(agent_states).transpose(1, 0, 2),
            np.array(agent_u).transpose(1, 0, 2),
        )  # fmt: skip
        hits += moving.collisions + moving.uncertified_gaps
    return {
        "ticks_ms": ticks_ms,
        "collisions": int(hits),
        "goal_distance_m": float(resolved.goal_distance(robot_states[-1, :3])),
        "fallbacks": int(problem.fallback_count),
    }


def summarize(label: str, results: list[dict]) -> dict:
    ticks = np.concatenate([np.asarray(r["ticks_ms"][1:], dtype=float) for r in results])
    summary = {
        "median_ms": float(np.median(ticks)),
        "p99_ms": float(np.percentile(ticks, 99)),
        "max_ms": float(np.max(ticks)),
        "ticks": int(ticks.size),
        "collisions": int(sum(r["collisions"] for r in results)),
        "fallbacks": int(sum(r["fallbacks"] for r in results)),
        "goal_distance_m": [r["goal_distance_m"] for r in results],
    }
    print(
        f"{label:28s} median {summary['median_ms']:7.2f} ms  p99 {summary['p99_ms']:7.2f} ms  "
        f"max {summary['max_ms']:7.2f} ms  ticks {summary['ticks']}  collisions "
        f"{summary['collisions']}  fallbacks {summary['fallbacks']}",
        flush=True,
    )
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one seed of 30 ticks")
    parser.add_argument("--seeds", type=int, default=3, help="seeds (full run)")
    parser.add_argument("--ticks", type=int, default=100, help="ticks per seed (full run)")
    args = parser.parse_args(argv)
    seeds = 1 if args.quick else args.seeds
    ticks = 30 if args.quick else args.ticks
    figures = {}
    for label, count in (("100 obstacles, no agents", 0), ("100 obstacles, 10 agents", 10)):
        results = [run(seed, ticks, count) for seed in range(seeds)]
        figures[label] = summarize(label, results)
    with_agents = figures["100 obstacles, 10 agents"]
    targets = [
        Target("tick median, 10 agents + 100 obstacles", with_agents["median_ms"], "<=", 3.0, "ms"),
        Target("tick p99, 10 agents + 100 obstacles", with_agents["p99_ms"], "<=", 10.0, "ms"),
        Target(
            "collisions (agents and obstacles, certified)",
            with_agents["collisions"] + figures["100 obstacles, no agents"]["collisions"],
            "==",
            0,
            correctness=True,
        ),
    ]
    return write_results("agents", figures, targets, quick=args.quick)


if __name__ == "__main__":
    sys.exit(main())
