"""Regression tests for bugs found by an independent audit of the route/corridor planner."""

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning.route import RouteSettings, plan_route


def _window_scene() -> tuple[Polytope, list[Polytope], Polytope]:
    """A C-space wall at x in [2.3, 2.7] with a 0.4 m square hole (y, z in [0.1, 0.5])."""
    free_arena = Polytope.box([0, -1, -1], [5, 1, 1])
    wall = [
        Polytope.box([2.3, -2, -2], [2.7, 0.1, 2]),
        Polytope.box([2.3, 0.5, -2], [2.7, 2, 2]),
        Polytope.box([2.3, 0.1, -2], [2.7, 0.5, 0.1]),
        Polytope.box([2.3, 0.1, 0.5], [2.7, 0.5, 2]),
    ]
    goal = Polytope.box([4.4, -0.1, -0.1], [4.6, 0.1, 0.1])
    return free_arena, wall, goal


def test_window_scene_has_a_route_at_the_default_resolution():
    free_arena, wall, goal = _window_scene()
    route = plan_route(free_arena, wall, np.array([0.5, 0, 0]), goal, RouteSettings())
    assert route.status == "found"


def test_grid_over_max_nodes_is_not_reported_as_no_route():
    free_arena, wall, goal = _window_scene()
    settings = RouteSettings(resolution=0.01)  # 19.3 M nodes > max_nodes = 3 M
    with pytest.raises(NerfreachError, match="^route_resolution: .* exceeds"):
        plan_route(free_arena, wall, np.array([0.5, 0, 0]), goal, settings)
