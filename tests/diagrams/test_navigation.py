"""The navigation diagram: short AdvanceTos in facets and corridor mode, one full run each of
S1 and S2 (slow), short runs with injected failures, corridor mode in the hard scenes
(forest, window, bugtrap, slalom and maze reach the goal; noroute stops at its wall, with its
status), and corridor mode's time to goal on S1 and S2 against facets mode."""

import csv
import functools
import json

import numpy as np
import pytest
from PIL import Image
from pydrake.systems.analysis import Simulator

from nerfreach.diagrams.navigation import (
    TRAJECTORY_COLUMNS,
    build_navigation_diagram,
    make_meshcat,
    read_trajectory,
)
from nerfreach.geometry import Polytope
from nerfreach.planning import MpcProblem, rollout
from nerfreach.runs import RUN_FILES, run_navigation, simulate
from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

METRIC_KEYS = (
    "goal_reached",
    "time_to_goal_s",
    "min_clearance_m",
    "collisions",
    "mpc_solve_ms",
    "fallbacks",
    "sim_wall_s",
)


def test_short_advance_follows_the_zero_order_hold_dynamics():
    resolved = resolve_scenario(load_scenario(scenario_path("s2"), seed=0))
    navigation = build_navigation_diagram(resolved)
    simulator = Simulator(navigation.diagram)
    context = simulator.get_mutable_context()
    navigation.set_initial_state(context)
    simulator.AdvanceTo(0.5)

    controller = navigation.controller
    statistics = controller.get_statistics(controller.GetMyContextFromRoot(context))
    np.testing.assert_allclose(statistics.times, [0.0, 0.1, 0.2, 0.3, 0.4])
    trajectory = read_trajectory(navigation, context)
    np.testing.assert_allclose(trajectory.times, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    # Independent reference: the exact ZOH rollout of the applied inputs u + w.
    expected = rollout(resolved.start_state, trajectory.applied_inputs[:-1], 0.1)
    np.testing.assert_allclose(trajectory.states, expected, atol=1e-9)
    # The actuation error is inside W and the commanded input inside U minus W.
    w_max = resolved.dynamics.actuation_error
    u_max = resolved.dynamics.max_acceleration
    assert np.all(np.abs(trajectory.actuation_errors) <= w_max)
    assert np.all(np.abs(trajectory.controls) <= u_max - w_max + 1e-9)
    assert np.any(np.abs(trajectory.actuation_errors) > 0.0)
    # The latest plan is the last tick's (a fresh one starts at that tick's measured state,
    # which is off the true state by a seeded error inside E0, never more); the held control
    # is its first input. R(T) is published.
    plan = controller.get_plan(controller.GetMyContextFromRoot(context))
    assert plan.fallback == statistics.fallbacks[-1]
    if not plan.fallback:
        offset = np.abs(plan.positions[0] - trajectory.positions[-2])
        assert np.all(offset <= resolved.dynamics.estimation_error_position + 1e-12)
        assert np.any(offset > 0.0)
    np.testing.assert_allclose(trajectory.controls[-2], plan.inputs[0])
    estimator_context = navigation.estimator.GetMyContextFromRoot(context)
    reachable = navigation.estimator.get_reachable_set_output_port().Eval(estimator_context)
    assert isinstance(reachable, Polytope) and reachable.contains(
        trajectory.positions[-1] + 0.5 * trajectory.velocities[-1]
    )
    dot = navigation.diagram.GetGraphvizString()
    assert "mpc_controller" in dot and "reachable_set_estimator" in dot
    # One list-valued obstacles port: the controller sees every obstacle of the scene.
    obstacles = navigation.controller.get_obstacles_input_port().Eval(
        navigation.controller.GetMyContextFromRoot(context)
    )
    assert len(obstacles) == len(resolved.obstacles) > 1
    for seen, expected in zip(obstacles, resolved.obstacles, strict=True):
        np.testing.assert_allclose(seen.vertices, expected.vertices)
    assert navigation.corridor_planner is None  # facets mode


def _read_csv(path):
    with open(path, newline="") as stream:
        rows = list(csv.reader(stream))
    return rows[0], np.array(rows[1:], dtype=float)


def _check_run(run, metrics, resolved):
    for name in RUN_FILES:
        assert (run / name).is_file() and (run / name).stat().st_size > 0, name
    stored = json.loads((run / "metrics.json").read_text())
    assert set(METRIC_KEYS) <= set(stored)
    assert stored["goal_reached"] == metrics["goal_reached"]
    assert set(stored["mpc_solve_ms"]) == {"median", "p95", "max"}

    header, table = _read_csv(run / "trajectory.csv")
    assert tuple(header) == TRAJECTORY_COLUMNS
    assert np.all(np.isfinite(table)) and np.all(np.diff(table[:, 0]) > 0)
    # The CSV is the executed ZOH trajectory: every row follows from the previous one.
    h = np.diff(table[:, 0])[:, None]
    p, v, u, w = table[:, 1:4], table[:, 4:7], table[:, 7:10], table[:, 10:13]
    a = (u + w)[:-1]
    np.testing.assert_allclose(p[1:], p[:-1] + v[:-1] * h + 0.5 * a * h**2, atol=1e-7)
    np.testing.assert_allclose(v[1:], v[:-1] + a * h, atol=1e-7)

    scene = json.loads((run / "scene.json").read_text())
    for key in ("arena", "body", "goal"):
        Polytope.from_json_dict(scene[key], source=key)
    assert len(scene["obstacles"]) == len(resolved.obstacles)
    for index, obstacle in enumerate(scene["obstacles"]):
        Polytope.from_json_dict(obstacle, source=f"obstacles[{index}]")

    for name in ("trajectory.png", "timeseries.png"):
        with Image.open(run / name) as image:
            assert image.format == "PNG" and min(image.size) > 100
    dot = (run / "diagram.dot").read_text()
    assert dot.lstrip().startswith("digraph") and "mpc_controller" in dot
    html = (run / "recording.html").read_text()
    assert html.lstrip().lower().startswith("<!doctype html") and "base64," in html


@pytest.mark.slow
@pytest.mark.parametrize(("name", "seed"), [("s1", 0), ("s2", 0)])
def test_full_run_reaches_the_goal_without_collision(tmp_path, name, seed):
    """One full mission per scenario (the seed sweep is benchmarks/bench_navigation.py)."""
    run = tmp_path / f"{name}_{seed}"
    metrics = simulate(scenario_path(name), run, seed=seed).to_dict()
    resolved = resolve_scenario(load_scenario(scenario_path(name), seed=seed))
    _check_run(run, metrics, resolved)
    assert metrics["collisions"] == 0
    assert metrics["min_clearance_m"] > 0.0
    assert metrics["arena_violations"] == 0
    assert metrics["goal_reached"], metrics
    assert metrics["time_to_goal_s"] is not None
    assert metrics["time_to_goal_s"] <= metrics["sim_time_s"] < resolved.duration_s
    # Stopped early at rest in the goal.
    assert metrics["final_goal_distance_m"] <= resolved.goal_tolerance_m
    assert metrics["final_speed_mps"] <= 0.05


def test_injected_solver_failures_fall_back_and_stay_collision_free(tmp_path):
    injected = []

    def every_third(tick: int) -> bool:
        failed = tick % 3 == 1
        injected.append(failed)
        return failed

    factory = functools.partial(MpcProblem, failure_injector=every_third)
    resolved = resolve_scenario(load_scenario(scenario_path("s2"), seed=0))
    result = run_navigation(resolved, problem_factory=factory, duration_s=3.0)
    metrics = result.metrics.to_dict()
    assert sum(injected) > 5
    assert metrics["fallbacks"] >= sum(injected)
    assert metrics["collisions"] == 0
    assert metrics["min_clearance_m"] > 0.0
    assert metrics["arena_violations"] == 0
    # The guarantee starts at the first verified plan (tick 0 here); every later fallback is
    # backed by a verified plan. The metrics come from the controller's statistics in the
    # Context; the problem counts the same on its own.
    problem = result.navigation.controller.problem
    assert metrics["guarantee_from_tick"] == problem.guarantee_from_tick == 0
    assert metrics["safe_fallback_ticks"] == problem.safe_fallback_count == metrics["fallbacks"]


def test_bad_duration_is_a_one_line_error(tmp_path):
    from nerfreach.errors import NerfreachError

    with pytest.raises(NerfreachError, match="duration_s"):
        simulate(scenario_path("s2"), tmp_path / "run", duration_s=0.0)


def test_short_corridor_advance_plans_inside_the_planners_regions():
    """Corridor mode: the planner's corridor reaches the controller, and every verified plan
    keeps both ends of each segment inside its assigned region (exact containment)."""
    resolved = resolve_scenario(load_scenario(scenario_path("window"), seed=0))
    assert resolved.mpc_settings().mode == "corridor"
    navigation = build_navigation_diagram(resolved, meshcat=make_meshcat())
    simulator = Simulator(navigation.diagram)
    context = simulator.get_mutable_context()
    navigation.set_initial_state(context)
    simulator.AdvanceTo(0.5)

    planner = navigation.corridor_planner
    planner_context = planner.GetMyContextFromRoot(context)
    corridor = planner.get_corridor_output_port().Eval(planner_context)
    route = planner.get_route_output_port().Eval(planner_context)
    assert corridor.ok and route is corridor.route
    np.testing.assert_allclose(
        route.waypoints[0],
        resolved.start_position,
        atol=resolved.dynamics.estimation_error_position,
    )
    controller = navigation.controller
    assert controller.problem.corridor is corridor
    plan = controller.problem.last_verified_plan
    assert plan is not None and plan.success and not plan.fallback
    sigma = np.asarray(plan.separation.region_indices)
    assert np.all(sigma >= 0) and np.all(np.diff(sigma) >= 0)
    for k, index in enumerate(sigma):
        region = corridor.regions[index]
        assert region.contains(plan.positions[k], tol=1e-9), k
        assert region.contains(plan.positions[k + 1], tol=1e-9), k
    dot = navigation.diagram.GetGraphvizString()
    assert "corridor_planner" in dot
    assert navigation.meshcat.HasPath("/nerfreach/corridor/0/route")
    assert navigation.meshcat.HasPath(f"/nerfreach/corridor/0/regions/{len(corridor.regions) - 1}")


def _corridor_run(name: str, duration_s: float):
    resolved = resolve_scenario(load_scenario(scenario_path(name), seed=0))
    assert resolved.mpc_settings().mode == "corridor"
    return resolved, run_navigation(resolved, duration_s=duration_s).metrics


@pytest.mark.parametrize(
    ("name", "duration_s"), [("forest", 12.0), ("window", 12.0), ("bugtrap", 15.0)]
)
def test_corridor_mode_reaches_the_goal_of_a_hard_scene(name, duration_s):
    """Judged by the independent clearance check of the executed trajectory."""
    resolved, metrics = _corridor_run(name, duration_s)
    assert metrics.collisions == 0 and metrics.arena_violations == 0
    assert metrics.min_clearance_m is not None and metrics.min_clearance_m > 0.0
    assert metrics.goal_reached, metrics
    assert metrics.final_goal_distance_m <= resolved.goal_tolerance_m
    assert metrics.mode == "corridor" and metrics.corridor is not None
    assert metrics.corridor.route_status == "found" and metrics.corridor.corridor_regions >= 2
    assert metrics.corridor.corridor_status == "ok"
    assert metrics.guarantee_from_tick == 0


@pytest.mark.parametrize(("name", "duration_s"), [("slalom", 14.0), ("maze", 16.0)])
def test_corridor_mode_turns_the_corners_of_slalom_and_maze_without_stalling(name, duration_s):
    """The winding scenes reach the goal with at most a rare safe fallback (the region
    assignment keeps room for the QP's tightening, the previous plan's σ is a candidate)."""
    resolved, metrics = _corridor_run(name, duration_s)
    assert metrics.collisions == 0 and metrics.arena_violations == 0
    assert metrics.goal_reached, metrics
    assert metrics.corridor is not None and metrics.corridor.replans == 0
    assert metrics.fallbacks <= 2, metrics


@pytest.mark.parametrize("name", ["s1", "s2"])
def test_corridor_mode_reaches_the_goal_about_as_fast_as_facets(name):
    """Issue 7's target on seed 0, in simulated time: corridor mode within 10 % of the
    paper's facets form (benchmarks/bench_clutter.py measures it over more seeds)."""
    import dataclasses

    times = {}
    for mode in ("facets", "corridor"):
        scenario = load_scenario(scenario_path(name), seed=0)
        scenario = dataclasses.replace(scenario, mpc=dataclasses.replace(scenario.mpc, mode=mode))
        metrics = run_navigation(resolve_scenario(scenario)).metrics
        assert metrics.mode == mode and metrics.collisions == 0 and metrics.goal_reached
        times[mode] = metrics.time_to_goal_s
    assert times["corridor"] <= 1.1 * times["facets"], times


def test_no_route_scene_ends_with_its_status_stopped_without_collision():
    """Without a route the corridor MPC imposes the facets strategy's rows: it approaches
    the sealing wall and stops in front of it, every plan verified."""
    resolved, metrics = _corridor_run("noroute", 4.0)
    assert metrics.corridor.route_status == "no route"
    assert metrics.corridor.corridor_status == "no route"
    assert "not connected" in metrics.corridor.route_detail
    assert metrics.corridor.corridor_regions == 0
    assert metrics.collisions == 0 and metrics.arena_violations == 0
    assert not metrics.goal_reached
    # Stopped at the wall, at rest, on verified plans (not an unverified hold at the start).
    assert metrics.fallbacks == 0 and metrics.guarantee_from_tick == 0
    assert metrics.final_speed_mps <= 0.05
    assert metrics.min_clearance_m is not None and 0.0 < metrics.min_clearance_m < 0.2
    start_distance = resolved.goal_distance(resolved.start_position)
    assert metrics.final_goal_distance_m < start_distance - 1.0
