"""Loading scenario YAML files: packaged scenarios, defaults, and one-line field errors."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from nerfreach.errors import NerfreachError
from nerfreach.scenarios import (
    PACKAGED_SCENARIOS,
    ObjectSpec,
    Scenario,
    load_scenario,
    scenario_path,
    validate_scenario,
)


def write(tmp_path: Path, text: str, name: str = "scenario.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def error_of(path: Path) -> str:
    with pytest.raises(NerfreachError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert "\n" not in message
    return message


def test_packaged_s1_matches_the_paper():
    scenario = load_scenario(scenario_path("s1"))
    assert scenario.name == "s1"
    assert scenario.start.position == [0.0, 0.0, 0.0]
    assert scenario.goal.kind == "point"
    assert scenario.goal.position == [7.5, 7.5, 7.5]
    assert scenario.body.kind == "builtin" and scenario.body.name == "quadrotor"
    assert scenario.random_obstacles.count == 8
    assert scenario.reach_lookahead_s == 0.5
    # The 8 m cube enlarged by 0.5 m on every side (the body must fit at the start corner).
    assert scenario.arena.lower == [-0.5] * 3 and scenario.arena.upper == [8.5] * 3
    assert scenario.source_file == str(scenario_path("s1"))


def test_packaged_s2_has_the_object_as_goal():
    scenario = load_scenario(scenario_path("s2.yaml"))
    assert scenario.random_obstacles.count == 10
    assert scenario.goal.kind == "builtin" and scenario.goal.name == "quadrotor"
    assert scenario.goal.position == [7.5, 7.5, 7.5]
    assert scenario.body.kind == "box" and scenario.body.size == [0.2, 0.2, 0.2]


def test_every_packaged_name_has_a_file():
    for name in PACKAGED_SCENARIOS:
        assert scenario_path(name).is_file()
    with pytest.raises(NerfreachError, match="s3"):
        scenario_path("s3")


def test_seed_override_and_defaults(tmp_path):
    path = write(tmp_path, "name: tiny\nseed: 4\n")
    assert load_scenario(path).seed == 4
    assert load_scenario(path, seed=11).seed == 11
    scenario = load_scenario(path)
    assert scenario.mpc.horizon == Scenario().mpc.horizon
    assert scenario.dynamics == Scenario().dynamics
    with pytest.raises(NerfreachError, match="seed"):
        load_scenario(path, seed=-1)


def test_numbers_in_exponent_form_and_partial_nesting(tmp_path):
    path = write(tmp_path, "dynamics:\n  max_acceleration: 2e0\nrandom_obstacles: {count: 3}\n")
    scenario = load_scenario(path)
    assert scenario.dynamics.max_acceleration == 2.0
    assert scenario.random_obstacles.count == 3
    assert scenario.random_obstacles.max_size == [2.5, 2.5, 2.5]  # the default kept


def test_relative_object_paths_are_resolved_against_the_yaml_folder(tmp_path):
    folder = tmp_path / "sub"
    folder.mkdir()
    (folder / "hull.json").write_text("{}", encoding="utf-8")
    path = write(folder, "body: {kind: hull, path: hull.json}\n")
    scenario = load_scenario(path)
    assert Path(scenario.body.path) == (folder / "hull.json").resolve()


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("bogus: 1\n", "bogus: unknown key"),
        ("goal: {kind: box, sise: [1, 1, 1]}\n", "goal.sise: unknown key"),
        (
            "obstacles:\n  - {kind: box}\n  - {kind: box, colour: red}\n",
            r"obstacles\[1\]\.colour: unknown key",
        ),
        ("random_obstacles: {cont: 3}\n", "random_obstacles.cont"),
        ("mpc: {goal_wieght: 3}\n", r"^\S+scenario\.yaml: mpc\.goal_wieght: unknown key"),
        ("mpc: {mode: tunnel}\n", "mpc.mode: expected one of facets, corridor, got 'tunnel'"),
        (
            "dynamics: {errors: foo}\n",
            "dynamics.errors: expected one of random, adversarial, got 'foo'",
        ),
        ("dynamics: {max_sped: 1}\n", "dynamics.max_sped: unknown key"),
        ("source_file: x.yaml\n", "source_file: unknown key"),
        ("seed: abc\n", "seed: expected an integer"),
        ("seed: 1.5\n", "seed: expected an integer"),
        ("arena: {lower: [0, x, 0]}\n", r"arena.lower\[1\]: expected a number"),
        ("start: {position: 3}\n", "start.position: expected a list"),
        ("goal: [1, 2]\n", "goal: expected a mapping"),
        ("duration_s: true\n", "duration_s: expected a number"),
        ("name: [a]\n", "name: expected a string"),
    ],
)
def test_unknown_keys_and_wrong_types_name_the_field(tmp_path, text, expected):
    path = write(tmp_path, text)
    message = error_of(path)
    assert str(path) in message
    assert re.search(expected, message), message


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("obstacles:\n  - {kind: box, size: [1, -1, 1]}\n", "obstacles[0].size"),
        ("body: {kind: box, size: [0.2, 0.0, 0.2]}\n", "body.size"),
        ("random_obstacles: {count: 2, min_size: [-1, 1, 1]}\n", "random_obstacles.min_size"),
        (
            "random_obstacles: {count: 2, min_size: [2, 2, 2], max_size: [1, 1, 1]}\n",
            "random_obstacles.max_size",
        ),
        ("random_obstacles: {count: -1}\n", "random_obstacles.count"),
        ("random_obstacles: {count: 5, max_tries: 2}\n", "random_obstacles.max_tries"),
        ("random_obstacles: {clearance: -0.1}\n", "random_obstacles.clearance"),
        ("goal: {kind: point, tolerance: 0}\n", "goal.tolerance"),
        ("goal: {kind: point, tolerance: -0.2}\n", "goal.tolerance"),
        ("goal: {kind: box, size: [0, 0, 0]}\n", "goal.size"),
        ("goal: {kind: sphere}\n", "goal.kind"),
        ("body: {kind: point}\n", "body.kind"),
        ("obstacles:\n  - {kind: point}\n", "obstacles[0].kind"),
        ("body: {kind: builtin, name: teapot}\n", "body.name"),
        ("body: {kind: hull, path: missing/hull.json}\n", "body.path"),
        ("goal: {kind: mesh, path: nothing.obj}\n", "goal.path"),
        ("obstacles:\n  - {kind: hull}\n", "obstacles[0].path"),
        ("body: {kind: builtin, name: quadrotor, scale: 0}\n", "body.scale"),
        ("arena: {lower: [0, 0, 0], upper: [8, 0, 8]}\n", "arena.upper"),
        ("arena: {lower: [0, 0]}\n", "arena.lower"),
        ("start: {position: [0, 0, .nan]}\n", "start.position"),
        ("dynamics: {max_acceleration: 0.05, actuation_error: 0.1}\n", "dynamics.max_acceleration"),
        ("dynamics: {max_speed: 0}\n", "dynamics.max_speed"),
        ("dynamics: {estimation_error_position: -1}\n", "dynamics.estimation_error_position"),
        ("dynamics: {error_scale: 0}\n", "dynamics.error_scale"),
        ("dynamics: {error_scale: -2}\n", "dynamics.error_scale"),
        ("mpc: {horizon: 0}\n", "mpc.horizon"),
        ("mpc: {control_period_s: -0.1}\n", "mpc.control_period_s"),
        ("mpc: {input_weight: -1}\n", "mpc.input_weight"),
        ("duration_s: 0\n", "duration_s"),
        ("reach_lookahead_s: 0\n", "reach_lookahead_s"),
        ("goal_tolerance_m: -1\n", "goal_tolerance_m"),
        ("seed: -3\n", "seed"),
    ],
)
def test_bad_values_name_the_field(tmp_path, text, field):
    path = write(tmp_path, text)
    message = error_of(path)
    assert f"{path}: {field}:" in message, message


def test_bad_files(tmp_path):
    assert "does not exist" in error_of(tmp_path / "nope.yaml")
    assert "not valid YAML" in error_of(write(tmp_path, "name: [\n"))
    assert "expected a mapping" in error_of(write(tmp_path, "- 1\n- 2\n"))
    assert "expected a mapping" in error_of(write(tmp_path, ""))


def test_validate_programmatic_scenario_names_the_scenario():
    scenario = dataclasses.replace(Scenario(name="made"), body=ObjectSpec(kind="box", size=[1, 1]))
    with pytest.raises(NerfreachError, match=r"scenario 'made': body.size"):
        validate_scenario(scenario)
