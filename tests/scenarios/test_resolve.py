"""Resolving scenarios into polytopes: random obstacles, reproducibility, geometric checks."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, cspace_obstacle, distance, save_polytope_json
from nerfreach.planning import MpcSettings
from nerfreach.planning.paths.corridor import CorridorSettings
from nerfreach.planning.paths.route import RouteSettings
from nerfreach.scenarios import (
    PACKAGED_SCENARIOS,
    DynamicsSpec,
    MpcSpec,
    ObjectSpec,
    RandomObstacles,
    Scenario,
    load_scenario,
    path_exists,
    resolve_scenario,
    scenario_path,
)
from nerfreach.scenarios.schema import (
    CORRIDOR_SETTINGS_KEYS,
    MPC_SETTINGS_KEYS,
    NAVIGATION_SETTINGS,
    ROUTE_SETTINGS_KEYS,
    field_names,
)


def packaged(name: str, seed: int = 0):
    return resolve_scenario(load_scenario(scenario_path(name), seed=seed))


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def resolve_error(tmp_path: Path, text: str) -> str:
    path = write(tmp_path, text)
    with pytest.raises(NerfreachError) as caught:
        resolve_scenario(load_scenario(path))
    message = str(caught.value)
    assert "\n" not in message and str(path) in message
    return message


def test_s1_resolves_with_the_quadrotor_body():
    resolved = packaged("s1")
    assert len(resolved.obstacles) == 8
    assert resolved.obstacle_labels[0] == "random_obstacles[0]"
    np.testing.assert_array_equal(resolved.start_state, np.zeros(6))
    extent = resolved.body.vertices.max(axis=0) - resolved.body.vertices.min(axis=0)
    assert 0.3 < extent.max() < 0.7  # the quadrotor is about half a metre across
    assert resolved.goal.contains(np.array([7.5, 7.5, 7.5]))
    assert resolved.goal_reached([7.5, 7.5, 7.5])
    assert not resolved.goal_reached([7.0, 7.0, 7.0])
    # The body fits at the start: the arena was enlarged for it.
    assert np.all(resolved.free_lower <= 0.0) and np.all(resolved.free_upper >= 7.5)
    assert resolved.reach_lookahead_s == 0.5


def test_s2_resolves_with_the_object_as_goal_set():
    resolved = packaged("s2")
    assert len(resolved.obstacles) == 10
    goal_extent = resolved.goal.vertices.max(axis=0) - resolved.goal.vertices.min(axis=0)
    assert 0.3 < goal_extent.max() < 0.7
    assert resolved.goal.contains(np.array([7.5, 7.5, 7.5]), tol=0.05)
    np.testing.assert_allclose(resolved.body.vertices.max(axis=0), [0.1, 0.1, 0.1])


def test_same_seed_same_obstacles_and_different_seeds_differ():
    first = [obstacle.vertices for obstacle in packaged("s1", seed=3).obstacles]
    again = [obstacle.vertices for obstacle in packaged("s1", seed=3).obstacles]
    other = [obstacle.vertices for obstacle in packaged("s1", seed=4).obstacles]
    for left, right in zip(first, again, strict=True):
        np.testing.assert_array_equal(left, right)
    assert any(not np.allclose(left, right) for left, right in zip(first, other, strict=True))


@pytest.mark.parametrize("name", ["s1", "s2"])
def test_random_obstacles_leave_start_and_goal_free(name):
    for seed in range(6):
        resolved = packaged(name, seed=seed)
        clearance = resolved.scenario.random_obstacles.clearance
        arena_low = resolved.arena.vertices.min(axis=0)
        arena_high = resolved.arena.vertices.max(axis=0)
        for obstacle, region in zip(resolved.obstacles, resolved.cspace_obstacles(), strict=True):
            point = Polytope.box(resolved.start_position - 1e-6, resolved.start_position + 1e-6)
            assert distance(region, point) > clearance
            assert distance(region, resolved.goal) > clearance
            # The body at the start does not touch the obstacle (checked in the workspace).
            moved = resolved.body.translate(resolved.start_position)
            assert distance(moved, obstacle) > 0.0
            assert np.all(obstacle.vertices >= arena_low - 1e-9)
            assert np.all(obstacle.vertices <= arena_high + 1e-9)
            size = obstacle.vertices.max(axis=0) - obstacle.vertices.min(axis=0)
            assert np.all(size >= 0.5 - 1e-9) and np.all(size <= 2.5 + 1e-9)


@pytest.mark.parametrize("name", ["s1", "s2"])
def test_a_path_exists_for_seeds_0_to_4(name):
    for seed in range(5):
        assert path_exists(packaged(name, seed=seed)), f"{name} seed {seed}"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["s1", "s2"])
def test_a_path_exists_for_seeds_5_to_19(name):
    for seed in range(5, 20):
        assert path_exists(packaged(name, seed=seed)), f"{name} seed {seed}"


def test_path_exists_is_false_behind_a_closed_wall(tmp_path):
    # A wall across the whole arena between start and goal.
    text = (
        "arena: {lower: [0, 0, 0], upper: [4, 4, 4]}\n"
        "start: {position: [0.5, 0.5, 0.5]}\n"
        "goal: {kind: point, position: [3.5, 3.5, 3.5], tolerance: 0.2}\n"
        "body: {kind: box, size: [0.2, 0.2, 0.2]}\n"
        "obstacles:\n  - {kind: box, size: [4, 4, 0.4], position: [2, 2, 2]}\n"
    )
    resolved = resolve_scenario(load_scenario(write(tmp_path, text)))
    assert not path_exists(resolved)
    # A wall with a gap wider than the body leaves a path.
    gap = text.replace(
        "  - {kind: box, size: [4, 4, 0.4], position: [2, 2, 2]}\n",
        "  - {kind: box, size: [4, 3, 0.4], position: [2, 1.5, 2]}\n",
    )
    assert path_exists(resolve_scenario(load_scenario(write(tmp_path, gap))))


def test_hull_mesh_and_builtin_objects(tmp_path):
    from nerfreach.nerf.capture.objects import write_object

    hull = Polytope.box([-0.3, -0.2, -0.1], [0.3, 0.2, 0.1])
    save_polytope_json(tmp_path / "hull.json", hull, margin=0.0)
    write_object("crate", tmp_path / "crate.obj")
    text = (
        "body: {kind: hull, path: hull.json}\n"
        "obstacles:\n"
        "  - {kind: mesh, path: crate.obj, position: [4, 4, 4]}\n"
        "  - {kind: builtin, name: tree, position: [2, 6, 2], scale: 2.0}\n"
        "  - {kind: hull, path: hull.json, position: [6, 2, 6]}\n"
    )
    resolved = resolve_scenario(load_scenario(write(tmp_path, text)))
    np.testing.assert_allclose(resolved.body.vertices.min(axis=0), [-0.3, -0.2, -0.1])
    crate = resolved.obstacles[0]
    np.testing.assert_allclose(crate.vertices.min(axis=0), [3.85, 3.85, 3.85], atol=1e-9)
    tree_extent = resolved.obstacles[1].vertices.max(axis=0) - resolved.obstacles[1].vertices.min(
        axis=0
    )
    np.testing.assert_allclose(tree_extent, [1.28, 1.28, 2.08], atol=1e-6)
    np.testing.assert_allclose(resolved.obstacles[2].vertices.max(axis=0), [6.3, 2.2, 6.1])
    assert resolved.obstacle_labels == ["obstacles[0]", "obstacles[1]", "obstacles[2]"]
    scene = resolved.scene_dict()
    assert set(scene) >= {"arena", "body", "goal", "obstacles"}
    assert len(scene["obstacles"]) == 3 and set(scene["body"]) >= {"A", "b", "vertices"}


BASE = (
    "arena: {lower: [0, 0, 0], upper: [8, 8, 8]}\n"
    "start: {position: [1, 1, 1]}\n"
    "body: {kind: box, size: [0.4, 0.4, 0.4]}\n"
)


def test_start_inside_an_obstacle(tmp_path):
    message = resolve_error(
        tmp_path, BASE + "obstacles:\n  - {kind: box, size: [1, 1, 1], position: [1.5, 1, 1]}\n"
    )
    assert "start.position" in message and "obstacles[0]" in message


def test_start_inside_the_cspace_obstacle_only(tmp_path):
    # The point (1, 1, 1) is 0.15 m from the obstacle, less than the body's half-size 0.2.
    message = resolve_error(
        tmp_path, BASE + "obstacles:\n  - {kind: box, size: [1, 1, 1], position: [1.65, 1, 1]}\n"
    )
    assert "start.position" in message and "C-space" in message


def test_start_outside_the_arena_shrunk_by_the_body(tmp_path):
    text = BASE.replace("position: [1, 1, 1]", "position: [0.1, 1, 1]")
    assert "start.position" in resolve_error(tmp_path, text)
    text = BASE.replace("position: [1, 1, 1]", "position: [9, 1, 1]")
    assert "start.position" in resolve_error(tmp_path, text)


def test_goal_inside_an_obstacle(tmp_path):
    message = resolve_error(
        tmp_path,
        BASE + "goal: {kind: point, position: [6, 6, 6], tolerance: 0.2}\n"
        "obstacles:\n  - {kind: box, size: [2, 2, 2], position: [6, 6, 6]}\n",
    )
    assert "goal:" in message and "obstacles[0]" in message


def test_goal_set_empty_in_the_free_arena(tmp_path):
    message = resolve_error(
        tmp_path, BASE + "goal: {kind: point, position: [9.5, 6, 6], tolerance: 0.2}\n"
    )
    assert "goal:" in message and "empty" in message
    # A goal touching the arena's wall from inside but thinner than the body: still empty.
    message = resolve_error(
        tmp_path, BASE + "goal: {kind: box, size: [0.1, 0.1, 0.1], position: [7.95, 6, 6]}\n"
    )
    assert "goal:" in message and "empty" in message


def test_body_larger_than_the_free_space(tmp_path):
    text = BASE.replace("size: [0.4, 0.4, 0.4]", "size: [9, 0.4, 0.4]")
    message = resolve_error(tmp_path, text)
    assert "body:" in message and "does not fit" in message


def test_random_obstacles_that_cannot_be_placed(tmp_path):
    text = BASE + (
        "goal: {kind: point, position: [7, 7, 7]}\n"
        "random_obstacles: {count: 3, min_size: [7.5, 7.5, 7.5], max_size: [8, 8, 8], "
        "max_tries: 50}\n"
    )
    message = resolve_error(tmp_path, text)
    assert "random_obstacles:" in message and "max_tries=50" in message
    text = BASE + "random_obstacles: {count: 1, max_size: [9, 1, 1]}\n"
    assert "random_obstacles.max_size" in resolve_error(tmp_path, text)


def test_programmatic_scenario_and_body_substitution(tmp_path):
    hull = Polytope.box([-0.1, -0.1, -0.1], [0.1, 0.1, 0.1])
    save_polytope_json(tmp_path / "hull.json", hull)
    scenario = dataclasses.replace(
        load_scenario(scenario_path("s1")),
        body=ObjectSpec(kind="hull", path=str(tmp_path / "hull.json")),
    )
    resolved = resolve_scenario(scenario)
    np.testing.assert_allclose(resolved.body.vertices.max(axis=0), [0.1, 0.1, 0.1])
    missing = dataclasses.replace(scenario, body=ObjectSpec(kind="hull", path="/nope/hull.json"))
    with pytest.raises(NerfreachError, match="body.path"):
        resolve_scenario(missing)
    bare = Scenario(name="bare", random_obstacles=RandomObstacles(count=2))
    assert len(resolve_scenario(bare).obstacles) == 2


def test_cspace_obstacles_are_the_minkowski_sums():
    resolved = packaged("s2", seed=1)
    for obstacle, region in zip(resolved.obstacles, resolved.cspace_obstacles(), strict=True):
        expected = cspace_obstacle(obstacle, resolved.body)
        np.testing.assert_allclose(region.vertices.min(axis=0), expected.vertices.min(axis=0))
        np.testing.assert_allclose(
            region.vertices.max(axis=0), obstacle.vertices.max(axis=0) + 0.1, atol=1e-9
        )


def test_mpc_settings_follow_the_scenario(tmp_path):
    text = (
        "dynamics: {max_acceleration: 3.0, max_speed: 1.2, actuation_error: 0.2, "
        "estimation_error_position: 0.02, estimation_error_velocity: 0.03}\n"
        "mpc: {horizon: 12, control_period_s: 0.05, goal_weight: 7, running_goal_weight: 0.5, "
        "input_weight: 0.2}\n"
    )
    settings = resolve_scenario(load_scenario(write(tmp_path, text))).mpc_settings()
    assert (settings.horizon, settings.time_step) == (12, 0.05)
    assert (settings.max_acceleration, settings.max_speed, settings.actuation_error) == (
        3.0,
        1.2,
        0.2,
    )
    assert settings.estimation_error_position == 0.02
    assert settings.estimation_error_velocity == 0.03
    assert (settings.goal_weight, settings.running_goal_weight, settings.input_weight) == (
        7.0,
        0.5,
        0.2,
    )


def test_dynamics_outside_the_guarantee_are_refused_in_yaml_terms(tmp_path):
    """Error boxes under which the fallback's hold could saturate (issue 8, hole 1) are refused
    when the scenario is resolved, naming the scenario's own keys."""
    message = resolve_error(
        tmp_path,
        BASE + "dynamics: {max_acceleration: 1.0, actuation_error: 0.3, "
        "estimation_error_position: 0.05, estimation_error_velocity: 0.05}\n",
    )
    assert "mpc.hold_stiffness: the fallback's position hold can saturate" in message
    assert "actuation_error=0.3" in message and "MpcSettings" not in message


def test_a_softer_hold_admits_larger_error_boxes(tmp_path):
    """mpc.hold_stiffness reaches the planner: the same boxes refused with the default hold
    are accepted with a softer one, and a non-positive stiffness names the field."""
    boxes = "dynamics: {actuation_error: 0.2, estimation_error_position: 0.04}\n"
    assert "mpc.hold_stiffness" in resolve_error(tmp_path, BASE + boxes)
    resolved = resolve_scenario(
        load_scenario(write(tmp_path, BASE + boxes + "mpc: {hold_stiffness: 1.0}\n"))
    )
    assert resolved.mpc_settings().hold_stiffness == 1.0
    message = resolve_error(tmp_path, BASE + "mpc: {hold_stiffness: 0}\n")
    assert "mpc.hold_stiffness" in message


RECORDED = json.loads(
    (Path(__file__).parent / "data" / "packaged_scenario_settings.json").read_text()
)


REMOVED_FIELDS = {"accept_iteration_limit", "hold_terminal_margin"}
"""MpcSettings fields recorded then and gone since (options that could take one value only)."""
ADDED_FIELDS = {"backend"}
"""MpcSettings fields added since the recording."""


@pytest.mark.parametrize("name", [n for n in PACKAGED_SCENARIOS if n in RECORDED["scenarios"]])
def test_packaged_scenarios_resolve_to_the_recorded_settings(name):
    """Every packaged scenario's planner, route and corridor settings are the ones it resolved
    to before the scenario schema read its defaults from the planner's settings (recorded in
    tests/data at that commit), field by field (the scenes packaged since have no record)."""
    recorded = RECORDED["scenarios"][name]
    resolved = packaged(name, seed=0)
    for attribute in ("mpc_settings", "route_settings", "corridor_settings"):
        settings = getattr(resolved, attribute)
        settings = settings() if callable(settings) else settings
        values = json.loads(json.dumps(dataclasses.asdict(settings)))  # tuples as lists
        expected = {k: v for k, v in recorded[attribute].items() if k not in REMOVED_FIELDS}
        assert {k: v for k, v in values.items() if k in expected} == expected, (name, attribute)
        assert set(values) - set(expected) <= ADDED_FIELDS, (name, attribute)
    assert resolved.mpc.global_guide == recorded["global_guide"]
    assert resolved.mpc.control_period_s == recorded["control_period_s"]


def test_a_scenario_without_settings_runs_the_navigation_settings(tmp_path):
    settings = resolve_scenario(load_scenario(write(tmp_path, BASE))).mpc_settings()
    assert settings == NAVIGATION_SETTINGS
    assert settings.mode == "corridor"
    assert dataclasses.replace(settings, mode="facets", goal_weight=1.0, running_goal_weight=0.05,
                               input_weight=0.1) == MpcSettings()  # fmt: skip


def test_every_mpc_key_sets_one_settings_field():
    """No scenario key is dropped on the way to the settings: each ``mpc`` and ``dynamics``
    key maps to a field of MpcSettings, RouteSettings or CorridorSettings (the global guide
    is the controller's option, the simulated errors' model and scale the diagram's), and
    each field named exists."""
    tables = (
        (MPC_SETTINGS_KEYS, MpcSettings),
        (ROUTE_SETTINGS_KEYS, RouteSettings),
        (CORRIDOR_SETTINGS_KEYS, CorridorSettings),
    )
    keys = []
    for table, settings_type in tables:
        assert set(table) <= {item.name for item in dataclasses.fields(settings_type)}
        keys += table.values()
    assert len(keys) == len(set(keys))
    expected = {f"mpc.{name}" for name in field_names(MpcSpec)} - {"mpc.global_guide"}
    expected |= {f"dynamics.{name}" for name in field_names(DynamicsSpec)}
    expected -= {"dynamics.errors", "dynamics.error_scale"}
    assert set(keys) == expected


def test_an_unknown_or_missing_qp_backend_names_the_field(tmp_path, monkeypatch):
    """mpc.backend: an unknown name, and a backend whose package is missing (named with its
    pip package), are each one line naming the scenario's key."""
    message = resolve_error(tmp_path, BASE + "mpc: {backend: qpoases}\n")
    assert "mpc.backend: expected" in message and "qpoases" in message and "\n" not in message
    monkeypatch.setitem(sys.modules, "piqp", None)  # importing piqp raises ImportError
    message = resolve_error(tmp_path, BASE + "mpc: {backend: piqp}\n")
    assert "mpc.backend:" in message and "pip install piqp" in message and "\n" not in message
