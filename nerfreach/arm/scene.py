"""Arm scenes: typed dataclasses read from YAML, and their resolution into obstacles.

A scene places objects (NeRF hulls, built-in hulls, boxes: the same ``ObjectSpec`` as the
navigation scenarios) around the arm standing at the world origin, and names the start and
goal configurations in joint space. A scene file looks like::

    name: shelf
    seed: 0
    start: [0.0, -0.6, 0.0, -2.2, 0.0, 1.6, 0.8]
    goals: [[0.3, 0.4, 0.0, -1.7, 0.0, 2.1, 0.8]]
    via: []                       # optional route corners between start and each goal
    obstacles:
      - {kind: builtin, name: mug, position: [0.45, -0.25, 0.06]}
      - {kind: box, size: [0.3, 0.02, 0.4], position: [0.7, 0.2, 0.3]}
    dynamics: {max_acceleration: 2.0, actuation_error: 0.01}

Every field has a default. Angles in radians, lengths in metres, times in seconds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load

from nerfreach.arm.kinematics import ArmModel
from nerfreach.errors import NerfreachError
from nerfreach.geometry.polytope import Polytope
from nerfreach.package_data import packaged_names
from nerfreach.scenarios.loading import _typed  # the schema walker shared with scenarios
from nerfreach.scenarios.resolve import object_polytope
from nerfreach.scenarios.schema import ObjectSpec

__all__ = [
    "PACKAGED_ARM_SCENES",
    "ArmDynamics",
    "ArmMpcSpec",
    "ArmScene",
    "RegionSpec",
    "load_arm_scene",
    "arm_scene_path",
    "scene_obstacles",
    "validate_configurations",
]

PACKAGED_ARM_SCENES = packaged_names("arm/scenes")
"""Names of the arm scenes shipped in this package (``nerfreach/arm/scenes/*.yaml``)."""


@dataclass
class ArmDynamics:
    """The joint-space double integrator ``q̈ = u + w`` and its uncertainty boxes (per joint).

    An inner computed-torque loop is assumed to realise the commanded joint acceleration u up
    to the actuation error w; the tube covers every w in the box W.
    """

    max_acceleration: float = 2.0
    """Joint-acceleration box |u_i| <= this (rad/s²), before the error margin."""
    max_speed: float = 1.0
    """Joint-speed bound |q̇_i| <= this (rad/s) on the nominal plan."""
    actuation_error: float = 0.01
    """Half width of the actuation error box W (rad/s²)."""
    estimation_error_position: float = 0.002
    """Half width of the joint-angle estimation error box (rad)."""
    estimation_error_velocity: float = 0.002
    """Half width of the joint-speed estimation error box (rad/s)."""


@dataclass
class ArmMpcSpec:
    """The joint-space corridor MPC's horizon and weights."""

    horizon: int = 20
    """Number N of steps."""
    control_period_s: float = 0.05
    """Step h of the plan and period of the controller, seconds."""
    goal_weight: float = 10.0
    """Weight of the terminal distance to the reference."""
    running_goal_weight: float = 0.5
    """Weight of each step's distance to the reference."""
    input_weight: float = 0.01
    """Weight of each ||u_k||²."""


@dataclass
class RegionSpec:
    """How the joint-space free regions are grown along the route."""

    padding: float = 0.03
    """Workspace padding (m) between the arm and the objects while IrisZo grows a region."""
    length: float = 0.35
    """Length (rad) of the route piece each region is grown along."""
    cross_half_width: float = 0.06
    """Half width (rad) of each region's domain across the route."""
    margin: float = 0.03
    """Depth (rad) at which route points must lie in a region to seed the next one."""
    route_step: float = 0.02
    """Spacing (rad, max norm) of the route samples used to place seeds."""
    max_regions: int = 24
    """The most regions grown for one start-goal leg."""


@dataclass
class ArmScene:
    """An arm scene: objects, start, goals, dynamics and settings."""

    name: str = "arm"
    """The scene's name (used in outputs)."""
    seed: int = 0
    """Seed of the disturbance and measurement-noise draws (and of IrisZo)."""
    start: list[float] = field(default_factory=list)
    """The start configuration (7 joint angles, rad)."""
    goals: list[list[float]] = field(default_factory=list)
    """The goal configurations, visited in order (each 7 joint angles, rad)."""
    via: list[list[float]] = field(default_factory=list)
    """Route corners: the route of leg j runs start/goal j-1 → via points assigned to leg j →
    goal j; ``via_leg`` says which leg each via point belongs to."""
    via_leg: list[int] = field(default_factory=list)
    """The leg (0-based) of each via point (empty: every via point is on leg 0)."""
    obstacles: list[ObjectSpec] = field(default_factory=list)
    """The objects around the arm, in the world frame (the arm's base is at the origin)."""
    dynamics: ArmDynamics = field(default_factory=ArmDynamics)
    """Joint-space dynamics and uncertainty."""
    mpc: ArmMpcSpec = field(default_factory=ArmMpcSpec)
    """MPC horizon and weights."""
    regions: RegionSpec = field(default_factory=RegionSpec)
    """Region growth settings."""
    duration_s: float = 30.0
    """Simulated time limit per goal, seconds."""
    goal_tolerance: float = 0.02
    """A goal is reached when every joint is within this of it (rad) and the arm is at rest."""
    source_file: str = ""
    """The file the scene was read from (set by the loader)."""


def arm_scene_path(name: str) -> Path:
    """The path of a packaged arm scene (one of :data:`PACKAGED_ARM_SCENES`)."""
    stem = name[:-5] if name.endswith(".yaml") else name
    if stem not in PACKAGED_ARM_SCENES:
        raise NerfreachError(
            f"arm scene {name!r} is not packaged (expected one of "
            f"{', '.join(PACKAGED_ARM_SCENES)} or a .yaml file)"
        )
    return Path(__file__).resolve().parent / "scenes" / f"{stem}.yaml"


def load_arm_scene(path: str | os.PathLike, seed: int | None = None) -> ArmScene:
    """Reads an arm scene file (or a packaged scene's name); ``seed`` replaces the file's."""
    text = str(path)
    path = arm_scene_path(text) if text in PACKAGED_ARM_SCENES else Path(path)
    if not path.is_file():
        raise NerfreachError(f"arm scene file {path} does not exist")
    try:
        raw = yaml_load(filename=str(path))
    except Exception as error:  # yaml raises several parser error types
        raise NerfreachError(f"{path}: not valid YAML: {str(error).splitlines()[0]}") from None
    scene = _typed(raw, ArmScene, ArmScene(), "", path)
    assert isinstance(scene, ArmScene)
    scene.source_file = str(path)
    for spec in scene.obstacles:
        if spec.path and not Path(spec.path).is_absolute():
            spec.path = str(path.parent / spec.path)
    if seed is not None:
        scene.seed = int(seed)
    return scene


def scene_obstacles(scene: ArmScene) -> list[Polytope]:
    """The scene's objects as world-frame polytopes (one-line errors naming the object)."""
    origin = scene.source_file or f"arm scene {scene.name!r}"
    return [
        object_polytope(spec, f"obstacles[{index}]", origin)
        for index, spec in enumerate(scene.obstacles)
    ]


def _configuration(scene: ArmScene, model: ArmModel, where: str, value) -> np.ndarray:
    origin = scene.source_file or f"arm scene {scene.name!r}"
    q = np.asarray(value, dtype=float)
    n = model.num_joints
    if q.shape != (n,) or not np.all(np.isfinite(q)):
        raise NerfreachError(f"{origin}: {where}: expected {n} finite joint angles, got {value}")
    outside = np.flatnonzero((q < model.lower) | (q > model.upper))
    if len(outside):
        i = int(outside[0])
        raise NerfreachError(
            f"{origin}: {where}: {model.joint_names[i]} = {q[i]:g} is outside the joint limits "
            f"[{model.lower[i]:g}, {model.upper[i]:g}]"
        )
    return q


def validate_configurations(scene: ArmScene, model: ArmModel) -> dict[str, np.ndarray]:
    """The scene's start, goals and via points as arrays, checked against the joint limits.

    Returns:
        ``{"start": (n,), "goals": (G, n), "via": (V, n), "via_leg": (V,)}``.

    Raises:
        NerfreachError: naming the field of a wrong-sized or out-of-limits configuration.
    """
    origin = scene.source_file or f"arm scene {scene.name!r}"
    if not scene.goals:
        raise NerfreachError(f"{origin}: goals: expected at least one goal configuration")
    start = _configuration(scene, model, "start", scene.start)
    goals = np.array(
        [_configuration(scene, model, f"goals[{i}]", g) for i, g in enumerate(scene.goals)]
    )
    via = np.array(
        [_configuration(scene, model, f"via[{i}]", v) for i, v in enumerate(scene.via)]
    ).reshape(-1, model.num_joints)
    legs = np.array(scene.via_leg if scene.via_leg else [0] * len(via), dtype=int)
    if len(legs) != len(via) or np.any((legs < 0) | (legs >= len(goals))):
        raise NerfreachError(
            f"{origin}: via_leg: expected one leg in 0..{len(goals) - 1} per via point"
        )
    return {"start": start, "goals": goals, "via": via, "via_leg": legs}
