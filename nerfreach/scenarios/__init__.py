"""Navigation scenarios: typed YAML files, their world-frame polytopes and feasibility.

Usage::

    from nerfreach.scenarios import load_scenario, path_exists, resolve_scenario, scenario_path

    scenario = load_scenario(scenario_path("s1"), seed=0)   # or any scenario YAML file
    resolved = resolve_scenario(scenario)                   # ResolvedScenario (polytopes)
    path_exists(resolved)                                   # coarse C-space grid search

The packaged files are the paper's two scenarios, ``s1.yaml`` (8 m cube, 8 random cuboids,
the quadrotor as the robot body) and ``s2.yaml`` (10 random cuboids, the quadrotor's hull as
the goal set, a small box robot), ``wall.yaml`` (a wall with a slot) and the hard scenes of
corridor mode (``forest``, ``window``, ``slalom``, ``bugtrap``, ``maze``, ``clutter100``,
``clutter1000``, ``noroute``; see ``PACKAGED_SCENARIOS``). Substitute another object with
``dataclasses.replace`` (e.g. ``body=ObjectSpec(kind="hull", path="outputs/object/hull.json")``).
"""

from nerfreach.scenarios.feasibility import path_exists
from nerfreach.scenarios.loading import (
    PACKAGED_SCENARIOS,
    load_scenario,
    scenario_path,
    validate_scenario,
)
from nerfreach.scenarios.resolve import (
    ResolvedScenario,
    free_box,
    object_polytope,
    resolve_scenario,
)
from nerfreach.scenarios.schema import (
    NAVIGATION_SETTINGS,
    OBJECT_KINDS,
    ArenaSpec,
    DynamicsSpec,
    MpcSpec,
    ObjectSpec,
    OpeningSpec,
    PillarsSpec,
    RandomObstacles,
    Scenario,
    StartSpec,
    WallSpec,
)

__all__ = [
    "NAVIGATION_SETTINGS",
    "OBJECT_KINDS",
    "PACKAGED_SCENARIOS",
    "ArenaSpec",
    "DynamicsSpec",
    "MpcSpec",
    "ObjectSpec",
    "OpeningSpec",
    "PillarsSpec",
    "RandomObstacles",
    "ResolvedScenario",
    "Scenario",
    "StartSpec",
    "WallSpec",
    "free_box",
    "load_scenario",
    "object_polytope",
    "path_exists",
    "resolve_scenario",
    "scenario_path",
    "validate_scenario",
]
