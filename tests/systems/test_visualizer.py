"""NavigationVisualizer: what it draws into Meshcat, live and in a recording."""

import base64
import re

import numpy as np
import pytest
from pydrake.geometry import Convex
from pydrake.systems.analysis import Simulator

from nerfreach.diagrams.navigation import make_meshcat
from nerfreach.geometry import Polytope
from nerfreach.systems import NavigationVisualizer, polytope_shape
from nerfreach.systems.visualizer import ROOT


def recorded_payloads(html: str) -> list[bytes]:
    """The msgpack commands a Meshcat StaticHtml page replays (base64 data URLs)."""
    return [
        base64.b64decode(match)
        for match in re.findall(r'fetch\("data:application/octet-binary;base64,([^"]*)"\)', html)
    ]


@pytest.fixture(scope="module")
def meshcat():
    return make_meshcat(live=False)


class _Plan:
    """Stands in for a planning.Plan: the visualizer reads ``positions`` only."""

    def __init__(self, positions):
        self.positions = np.asarray(positions, dtype=float)


def _visualizer(meshcat, recording: bool):
    obstacles = [Polytope.box([2, 2, 2], [3, 3, 3]), Polytope.box([5, 1, 1], [6, 2, 4])]
    visualizer = NavigationVisualizer(
        meshcat, arena=Polytope.box([0] * 3, [8] * 3), recording=recording
    )
    simulator = Simulator(visualizer)
    context = simulator.get_mutable_context()
    visualizer.get_state_input_port().FixValue(context, np.array([1.0, 1.5, 2.0, 0.5, 0, 0]))
    visualizer.get_body_input_port().FixValue(context, Polytope.box([-0.2] * 3, [0.2] * 3))
    visualizer.get_goal_input_port().FixValue(context, Polytope.box([7] * 3, [7.5] * 3))
    visualizer.get_obstacles_input_port().FixValue(context, obstacles)
    visualizer.get_plan_input_port().FixValue(context, _Plan([[1, 1.5, 2], [2, 2, 2], [3, 3, 2.5]]))
    visualizer.get_reachable_set_input_port().FixValue(
        context, Polytope.box([1.0, 1.3, 1.8], [1.6, 1.9, 2.3])
    )
    visualizer.get_goal_point_cloud_input_port().FixValue(
        context, np.array([[7.1, 7.1, 7.1], [7.2, 7.3, 7.4]])
    )
    return simulator


def test_polytope_shape_is_a_convex_of_the_vertices():
    shape = polytope_shape(Polytope.box([0, 0, 0], [1, 2, 3]))
    assert isinstance(shape, Convex)


def test_recorded_drawing_has_one_object_per_tick(meshcat):
    simulator = _visualizer(meshcat, recording=True)
    meshcat.StartRecording(frames_per_second=10.0)
    simulator.AdvanceTo(0.25)
    meshcat.StopRecording()
    for path in (
        "arena",
        "obstacles/0",
        "obstacles/1",
        "goal/hull",
        "goal/point_cloud",
        "robot/body",
        "plan/0",
        "plan/2",
        "reachable_set/0",
        "reachable_set/2",
        "reachable_set_trail/0",
        "path/1",
        "path/2",
    ):
        assert meshcat.HasPath(f"{ROOT}/{path}"), path
    # The unconnected body point cloud is skipped; no tick 3 yet.
    assert not meshcat.HasPath(f"{ROOT}/robot/point_cloud")
    assert not meshcat.HasPath(f"{ROOT}/plan/3")
    meshcat.PublishRecording()
    payloads = recorded_payloads(meshcat.StaticHtml())
    assert any(b"set_animation" in payload for payload in payloads)
    assert any(f"{ROOT}/reachable_set/2".encode() in payload for payload in payloads)
    meshcat.DeleteRecording()


def test_live_drawing_redraws_in_place(meshcat):
    simulator = _visualizer(meshcat, recording=False)
    simulator.AdvanceTo(0.25)
    assert meshcat.HasPath(f"{ROOT}/plan")
    assert meshcat.HasPath(f"{ROOT}/reachable_set")
    assert not meshcat.HasPath(f"{ROOT}/plan/0")
    assert not meshcat.HasPath(f"{ROOT}/reachable_set/1")


class _Route:
    """Stands in for a planning.route.Route: the visualizer reads ``waypoints`` only."""

    def __init__(self, waypoints):
        self.waypoints = np.asarray(waypoints, dtype=float)


class _Corridor:
    """Stands in for a planning.corridor.Corridor: the visualizer reads ``regions`` only."""

    def __init__(self, regions):
        self.regions = tuple(regions)


def test_route_and_corridor_are_drawn_once_per_version(meshcat):
    simulator = _visualizer(meshcat, recording=True)
    visualizer = simulator.get_system()
    context = simulator.get_mutable_context()
    regions = [Polytope.box([0.5, 0.5, 0.5], [4, 3, 3]), Polytope.box([3, 2, 1], [7, 7, 7])]
    visualizer.get_route_input_port().FixValue(
        context, _Route([[1, 1.5, 2], [3.5, 2.5, 2], [7, 7, 7]])
    )
    visualizer.get_corridor_input_port().FixValue(context, _Corridor(regions))
    meshcat.StartRecording(frames_per_second=10.0)
    simulator.AdvanceTo(0.25)
    for path in ("corridor/0/route", "corridor/0/regions/0", "corridor/0/regions/1"):
        assert meshcat.HasPath(f"{ROOT}/{path}"), path
    assert not meshcat.HasPath(f"{ROOT}/corridor/1")  # same objects: not drawn again
    # A re-plan (new objects) is drawn as the next version.
    visualizer.get_route_input_port().FixValue(context, _Route([[1, 1.5, 2], [7, 7, 7]]))
    visualizer.get_corridor_input_port().FixValue(context, _Corridor(regions[:1]))
    simulator.AdvanceTo(0.35)
    assert meshcat.HasPath(f"{ROOT}/corridor/1/route")
    assert meshcat.HasPath(f"{ROOT}/corridor/1/regions/0")
    assert not meshcat.HasPath(f"{ROOT}/corridor/1/regions/1")
    meshcat.StopRecording()
    meshcat.DeleteRecording()


def test_live_corridor_is_redrawn_in_place(meshcat):
    simulator = _visualizer(meshcat, recording=False)
    visualizer = simulator.get_system()
    context = simulator.get_mutable_context()
    visualizer.get_route_input_port().FixValue(context, _Route([[1, 1.5, 2], [7, 7, 7]]))
    visualizer.get_corridor_input_port().FixValue(
        context, _Corridor([Polytope.box([0.5] * 3, [7.5] * 3)])
    )
    simulator.AdvanceTo(0.15)
    assert meshcat.HasPath(f"{ROOT}/corridor/route")
    assert meshcat.HasPath(f"{ROOT}/corridor/regions/0")
    assert not meshcat.HasPath(f"{ROOT}/corridor/0")
