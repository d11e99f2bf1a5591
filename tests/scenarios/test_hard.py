"""The hard scenes (issue 7) and the scenario fields of corridor mode.

Each packaged scene is checked against its description with independent arithmetic on the
resolved boxes (pillar sizes and spacing, the window's width against the body, the cup
around the start, the sealing wall), and the planner finds a route in every scene but
``noroute``.
"""

from __future__ import annotations

import itertools
import typing
from pathlib import Path

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.planning.paths.route import plan_route
from nerfreach.planning.settings import MPC_MODES
from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path
from nerfreach.scenarios.resolve import wall_boxes
from nerfreach.scenarios.schema import MpcSpec, OpeningSpec, WallSpec

HARD = ("forest", "window", "slalom", "bugtrap", "maze", "clutter100", "clutter1000", "noroute")


def resolved(name: str, seed: int | None = None):
    return resolve_scenario(load_scenario(scenario_path(name), seed=seed))


def box_of(polytope) -> tuple[np.ndarray, np.ndarray]:
    return polytope.vertices.min(axis=0), polytope.vertices.max(axis=0)


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scene.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def error_of(path: Path) -> str:
    with pytest.raises(NerfreachError) as caught:
        resolve_scenario(load_scenario(path))
    message = str(caught.value)
    assert "\n" not in message
    return message


def test_the_scenario_mode_is_the_planner_mode_type():
    assert typing.get_args(typing.get_type_hints(MpcSpec)["mode"]) == MPC_MODES


@pytest.mark.parametrize("name", HARD)
def test_hard_scene_has_a_route_except_noroute(name):
    scene = resolved(name)
    assert scene.mpc.mode == "corridor"
    route = plan_route(
        scene.free_arena,
        scene.cspace_obstacles(),
        scene.start_position,
        scene.goal,
        scene.route_settings,
    )
    if name == "noroute":
        assert route.status == "no route"
    else:
        assert route.found, route.detail
        assert scene.goal.contains(route.waypoints[-1])


def test_forest_pillars_are_thin_full_height_and_spaced():
    scene = resolved("forest")
    pillars = [
        box_of(o)
        for o, label in zip(scene.obstacles, scene.obstacle_labels, strict=True)
        if label.startswith("pillars")
    ]
    assert len(pillars) >= 20
    arena_low, arena_high = box_of(scene.arena)
    centres = []
    for lower, upper in pillars:
        assert np.allclose(upper[:2] - lower[:2], 0.3)
        assert lower[2] == pytest.approx(arena_low[2]) and upper[2] == pytest.approx(arena_high[2])
        centres.append((lower[:2] + upper[:2]) / 2)
    for a, b in itertools.combinations(centres, 2):
        assert np.linalg.norm(a - b) >= 1.25 - 1e-12
    start_x, goal_x = scene.start_position[0], scene.goal.center()[0]
    assert all(start_x < c[0] < goal_x for c in centres)
    # The straight line is blocked by at least one pillar (in C-space).
    line = np.linspace(scene.start_position, scene.goal.center(), 2000)
    assert any(np.any(c.contains(line, tol=0.0)) for c in scene.cspace_obstacles())


def test_window_is_at_most_0p3_m_wider_than_the_body():
    scene = resolved("window")
    body_low, body_high = box_of(scene.body)
    body_width = body_high - body_low
    parts = [box_of(o) for o in scene.obstacles]
    # The window: the hole left in the wall's plane at the straight line's height.
    y_low = max(upper[1] for lower, upper in parts if upper[1] <= 1e-9)
    y_high = min(lower[1] for lower, upper in parts if lower[1] >= -1e-9)
    z_low = max(upper[2] for lower, upper in parts if upper[2] <= 1e-9)
    z_high = min(lower[2] for lower, upper in parts if lower[2] >= -1e-9)
    width = min(y_high - y_low, z_high - z_low)
    assert 0.0 < y_high - y_low - body_width[1] <= 0.3
    assert y_high - y_low == pytest.approx(z_high - z_low)  # square
    assert width - max(body_width[1], body_width[2]) <= 0.3
    centre = np.array([(y_low + y_high) / 2, (z_low + z_high) / 2])
    assert np.allclose(centre, scene.start_position[1:]) and np.allclose(
        centre, scene.goal.center()[1:]
    )


def test_slalom_slots_alternate():
    scene = resolved("slalom")
    sides = []
    for index in range(3):
        parts = [
            box_of(o)
            for o, label in zip(scene.obstacles, scene.obstacle_labels, strict=True)
            if label.startswith(f"walls[{index}]")
        ]
        covered_y = [(lower[1], upper[1]) for lower, upper in parts]
        sides.append(np.sign(np.mean([0.5 * (a + b) for a, b in covered_y])))
    assert sides[0] == -sides[1] == sides[2]


def test_bugtrap_cup_holds_the_start_and_opens_away_from_the_goal():
    scene = resolved("bugtrap")
    start, goal = scene.start_position, scene.goal.center()
    boxes = [box_of(o) for o in scene.obstacles]
    direction = np.sign(goal - start)[0]

    # Rays from the start towards the goal and to the sides meet a wall; backwards does not.
    def blocked(ray):
        points = start + np.linspace(0, 4, 400)[:, None] * ray
        return any(np.any(np.all((points >= lo) & (points <= hi), axis=1)) for lo, hi in boxes)

    for ray in ([direction, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]):
        assert blocked(np.array(ray, dtype=float)), ray
    assert not blocked(np.array([-direction, 0, 0], dtype=float))


def test_maze_route_turns_at_least_three_times():
    scene = resolved("maze")
    route = plan_route(
        scene.free_arena,
        scene.cspace_obstacles(),
        scene.start_position,
        scene.goal,
        scene.route_settings,
    )
    assert route.found
    directions = np.diff(route.waypoints, axis=0)
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    # Count the heading reversals along y and x: every gap crossing reverses x.
    heading_x = np.sign(directions[:, 0][np.abs(directions[:, 0]) > 0.5])
    assert np.count_nonzero(np.diff(heading_x) != 0) >= 3


def test_noroute_wall_seals_the_goal_off():
    scene = resolved("noroute")
    free_low, free_high = box_of(scene.free_arena)
    ((low, high),) = [box_of(c) for c in scene.cspace_obstacles()]
    assert np.all(low[1:] <= free_low[1:]) and np.all(high[1:] >= free_high[1:])
    assert scene.start_position[0] < low[0] and scene.goal.vertices[:, 0].min() > high[0]


def test_clutter_scenes_use_small_cuboids_and_a_box_body():
    for name, count in (("clutter100", 100), ("clutter1000", 1000)):
        scene = load_scenario(scenario_path(name))
        assert scene.random_obstacles.count == count
        assert scene.random_obstacles.min_size == [0.1] * 3
        assert scene.random_obstacles.max_size == [0.3] * 3
        assert scene.body.kind == "box" and scene.body.size == [0.2] * 3


def test_hard_scenes_are_seeded():
    first = resolved("forest", seed=1)
    again = resolved("forest", seed=1)
    other = resolved("forest", seed=2)
    assert all(
        np.array_equal(a.vertices, b.vertices)
        for a, b in zip(first.obstacles, again.obstacles, strict=True)
    )
    assert not all(
        np.array_equal(a.vertices, b.vertices)
        for a, b in zip(first.obstacles, other.obstacles, strict=True)
    )


def test_wall_boxes_are_the_slab_minus_the_openings():
    wall = WallSpec(
        axis="y",
        position=1.0,
        thickness=0.2,
        openings=[
            OpeningSpec(center=[0.5, 0.0], size=[0.4, 0.6]),
            OpeningSpec(center=[2.0, 1.9], size=[1.0, 0.5]),
        ],
    )
    lower, upper = np.array([-1.0, -1.0, -1.0]), np.array([3.0, 3.0, 2.0])
    boxes = wall_boxes(wall, lower, upper)
    rng = np.random.default_rng(0)
    points = rng.uniform([-1.0, 0.9, -1.0], [3.0, 1.1, 2.0], (5000, 3))
    in_wall = np.zeros(len(points), dtype=bool)
    for low, high in boxes:
        inside = np.all((points > low) & (points < high), axis=1)
        assert not np.any(in_wall & inside)  # the boxes do not overlap
        in_wall |= inside
    in_opening = ((np.abs(points[:, 0] - 0.5) < 0.2) & (np.abs(points[:, 2]) < 0.3)) | (
        (np.abs(points[:, 0] - 2.0) < 0.5) & (points[:, 2] > 1.65)
    )
    assert np.array_equal(in_wall, ~in_opening)


def test_route_and_corridor_settings_follow_the_scenario(tmp_path):
    path = write(
        tmp_path,
        """
name: t
arena: {lower: [0, 0, 0], upper: [4, 4, 4]}
start: {position: [1, 1, 1]}
goal: {kind: point, position: [3, 3, 3]}
mpc: {mode: corridor, route_resolution: 0.05, route_clearance: 0.03,
      route_preferred_clearance: 0.2, corridor_max_regions: 7, corridor_region_radius: 0.8}
""",
    )
    scene = resolve_scenario(load_scenario(path))
    assert scene.mpc_settings().mode == "corridor"
    assert scene.route_settings.resolution == 0.05
    assert scene.route_settings.clearance == 0.03
    assert scene.route_settings.preferred_clearance == 0.2
    assert scene.corridor_settings.max_regions == 7
    assert scene.corridor_settings.region_radius == 0.8


BASE = """
name: t
arena: {lower: [0, 0, 0], upper: [4, 4, 4]}
start: {position: [1, 1, 1]}
goal: {kind: point, position: [3, 3, 3]}
"""


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ("mpc: {mode: tunnel}", "mpc.mode"),
        ("mpc: {route_resolution: 0}", "mpc.route_resolution"),
        ("mpc: {route_resolution: -0.1}", "mpc.route_resolution"),
        ("mpc: {corridor_max_regions: 0}", "mpc.corridor_max_regions"),
        ("mpc: {route_clearance: -1}", "mpc.route_clearance"),
        (
            "mpc: {route_clearance: 0.3, route_preferred_clearance: 0.1}",
            "mpc.route_preferred_clearance",
        ),
        ("mpc: {corridor_region_radius: 0}", "mpc.corridor_region_radius"),
        ("walls: [{axis: w}]", "walls[0].axis"),
        ("walls: [{thickness: 0}]", "walls[0].thickness"),
        ("walls: [{openings: [{size: [1, 0]}]}]", "walls[0].openings[0].size"),
        ("walls: [{openings: [{center: [1]}]}]", "walls[0].openings[0].center"),
        ("pillars: {count: -1}", "pillars.count"),
        ("pillars: {count: 1, side: 0}", "pillars.side"),
        ("pillars: {count: 1, lower: [2, 2], upper: [1, 3]}", "pillars.upper"),
        ("pillars: {count: 5, max_tries: 2}", "pillars.max_tries"),
        ("pillars: {count: 30, lower: [0.5, 0.5], upper: [1.5, 1.5], min_spacing: 1.0}", "pillars"),
    ],
)
def test_bad_fields_give_one_line_errors_naming_them(tmp_path, extra, field):
    message = error_of(write(tmp_path, BASE + extra + "\n"))
    assert f": {field}:" in message, message


def test_a_wall_over_the_start_is_refused(tmp_path):
    message = error_of(write(tmp_path, BASE + "walls: [{axis: x, position: 1.0}]\n"))
    assert "start.position" in message and "walls[0].part[0]" in message
