"""One run of an arm scene: certified corridor, joint-space MPC in closed loop, certified check.

For each leg (start → goal 0 → goal 1 ...): the route is the polyline through the leg's via
points; regions are grown along it by IrisZo and certified (:mod:`nerfreach.arm.regions`);
the joint-space corridor MPC (:mod:`nerfreach.arm.mpc`) drives the joint-space double
integrator ``q̈ = u + w`` from noisy estimates (``w`` and the estimation noise drawn
uniformly from their boxes, seeded), integrated exactly. The executed trajectory of all legs
is then checked by :func:`~nerfreach.arm.trajectory_check.check_trajectory`, which is
independent of how it was produced.

``mode`` picks the planner: ``"certified"`` (the default above), ``"uncertified"`` (the
same MPC on IrisZo's regions grown without padding and used as grown, no certificate) or
``"gcs"`` (Drake's GCS shortest path through the certified regions, timed rest to rest and
played open loop).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from nerfreach.arm.clearance import ObstacleSet, sphere_clearance
from nerfreach.arm.kinematics import ArmModel, forward_spheres, panda
from nerfreach.arm.mpc import Corridor, JointCorridorMpc, MpcWeights, gate_points
from nerfreach.arm.plant import build_arm_diagram, collision_checker
from nerfreach.arm.regions import CorridorBuild, GrowthSettings, grow_corridor, route_samples
from nerfreach.arm.scene import ArmScene, scene_obstacles, validate_configurations
from nerfreach.arm.trajectory_check import check_trajectory
from nerfreach.arm.tube import JointTube, joint_tube
from nerfreach.errors import NerfreachError

__all__ = ["ARM_MODES", "ArmRun", "LegResult", "grow_scene_corridors", "run_arm_scene"]

ARM_MODES = ("certified", "uncertified", "gcs")
"""The planners of :func:`run_arm_scene`."""

_SUBSTEPS = 5
"""Samples of the executed trajectory per control period."""


@dataclass
class LegResult:
    """One start-goal leg of a run."""

    reached: bool = False
    status: str = ""
    regions: int = 0
    raw_regions_colliding: int = 0
    cuts: int = 0
    boxes_checked: int = 0
    grow_s: float = 0.0
    certify_s: float = 0.0
    time_s: float = 0.0
    fallbacks: int = 0
    solve_ms: list[float] = field(default_factory=list)


@dataclass
class ArmRun:
    """A run: its legs, the executed trajectory and the certified clearance."""

    scene: str
    seed: int
    mode: str
    legs: list[LegResult]
    times: np.ndarray
    positions: np.ndarray
    min_sample_clearance: float
    min_certified_clearance: float
    builds: list[CorridorBuild]

    def metrics(self) -> dict:
        """The run's numbers as JSON-ready values."""
        solve = [t for leg in self.legs for t in leg.solve_ms]
        return {
            "scene": self.scene,
            "seed": self.seed,
            "mode": self.mode,
            "goals_reached": sum(leg.reached for leg in self.legs),
            "goals": len(self.legs),
            "collision_free": bool(self.min_certified_clearance > 0.0),
            "min_sample_clearance_m": self.min_sample_clearance,
            "min_certified_clearance_m": self.min_certified_clearance,
            "regions": sum(leg.regions for leg in self.legs),
            "raw_regions_colliding": sum(leg.raw_regions_colliding for leg in self.legs),
            "cuts": sum(leg.cuts for leg in self.legs),
            "boxes_checked": sum(leg.boxes_checked for leg in self.legs),
            "grow_s": sum(leg.grow_s for leg in self.legs),
            "certify_s": sum(leg.certify_s for leg in self.legs),
            "fallbacks": sum(leg.fallbacks for leg in self.legs),
            "solve_ms_median": float(np.median(solve)) if solve else None,
            "solve_ms_p99": float(np.percentile(solve, 99)) if solve else None,
            "duration_s": float(self.times[-1]) if len(self.times) else 0.0,
            "legs": [{k: v for k, v in vars(leg).items() if k != "solve_ms"} for leg in self.legs],
        }


def _growth(scene: ArmScene, seed: int, certify: bool) -> GrowthSettings:
    spec = scene.regions
    return GrowthSettings(
        length=spec.length,
        cross_half_width=spec.cross_half_width,
        margin=spec.margin,
        max_regions=spec.max_regions,
        seed=seed,
        certify=certify,
    )


def _tube(scene: ArmScene, n: int) -> JointTube:
    d = scene.dynamics
    return joint_tube(
        n,
        d.max_acceleration,
        d.actuation_error,
        d.estimation_error_position,
        d.estimation_error_velocity,
        scene.mpc.control_period_s,
        scene.mpc.horizon,
    )


class _Plant:
    """The true joint-space double integrator, its noisy estimate and the executed samples."""

    def __init__(self, scene: ArmScene, q0: np.ndarray, rng: np.random.Generator) -> None:
        self.q, self.v = q0.copy(), np.zeros_like(q0)
        self.t = 0.0
        self.rng, self.d = rng, scene.dynamics
        self.times, self.positions = [0.0], [q0.copy()]
        self.speeds: list[np.ndarray] = []

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.q)
        noise_q = self.rng.uniform(-1, 1, n) * self.d.estimation_error_position
        noise_v = self.rng.uniform(-1, 1, n) * self.d.estimation_error_velocity
        return self.q + noise_q, self.v + noise_v

    def apply(self, u: np.ndarray, period: float) -> None:
        w = self.rng.uniform(-1, 1, len(u)) * self.d.actuation_error
        a = u + w
        dt = period / _SUBSTEPS
        for _ in range(_SUBSTEPS):
            v_next = self.v + dt * a
            self.q = self.q + dt * self.v + 0.5 * dt * dt * a
            self.speeds.append(np.maximum(np.abs(self.v), np.abs(v_next)))
            self.v, self.t = v_next, self.t + dt
            self.times.append(self.t)
            self.positions.append(self.q.copy())


def grow_scene_corridors(scene: ArmScene, mode: str = "certified", seed: int = 0):
    """The corridors of every leg of ``scene`` (routes from the start and the goals, so that
    they do not depend on a run's noise): one :class:`CorridorBuild` per leg.

    ``mode`` "uncertified" grows IrisZo's regions without the padding and uses them as
    grown (the baseline); the other modes grow padded regions and certify them.
    """
    model = panda()
    polytopes = scene_obstacles(scene)
    obstacles = ObstacleSet(polytopes)
    config = validate_configurations(scene, model)
    check_start(model, obstacles, scene, config["start"])
    diagram, arm = build_arm_diagram(model, polytopes)
    certify = mode != "uncertified"
    checker = collision_checker(diagram, arm, padding=scene.regions.padding if certify else 0.0)
    starts = np.vstack([config["start"], config["goals"][:-1]])
    builds = []
    for index, goal in enumerate(config["goals"]):
        corners = np.vstack([starts[index], config["via"][config["via_leg"] == index], goal])
        route = route_samples(corners, scene.regions.route_step)
        builds.append(
            grow_corridor(model, obstacles, checker, route, _growth(scene, seed, certify))
        )
    return builds


def _drive(plant: _Plant, mpc: JointCorridorMpc, goal, scene: ArmScene, leg: LegResult) -> None:
    """Closed loop until the goal is reached at rest or the leg's time runs out."""
    period = scene.mpc.control_period_s
    started = plant.t
    while plant.t - started < scene.duration_s:
        q_hat, v_hat = plant.estimate()
        clock = time.perf_counter()
        u, fallback = mpc.step(q_hat, v_hat)
        leg.solve_ms.append(1e3 * (time.perf_counter() - clock))
        leg.fallbacks += int(fallback)
        plant.apply(u, period)
        if (
            np.max(np.abs(plant.q - goal)) <= scene.goal_tolerance
            and np.max(np.abs(plant.v)) <= 10 * scene.dynamics.estimation_error_velocity
        ):
            leg.reached, leg.status = True, "reached"
            break
    else:
        leg.status = "time limit"
    leg.time_s = plant.t - started


def check_start(model: ArmModel, obstacles: ObstacleSet, scene: ArmScene, q: np.ndarray) -> None:
    """Raises a one-line NerfreachError if the start configuration touches an object."""
    clearance = sphere_clearance(forward_spheres(model, q), model.sphere_radius, obstacles)
    if clearance.min() <= 0.0:
        origin = scene.source_file or f"arm scene {scene.name!r}"
        raise NerfreachError(f"{origin}: start: the configuration is in collision with an object")


def run_arm_scene(
    scene: ArmScene,
    mode: str = "certified",
    seed: int | None = None,
    corridors: list[CorridorBuild] | None = None,
) -> ArmRun:
    """Runs every leg of ``scene`` with the planner ``mode`` (one of :data:`ARM_MODES`).

    Args:
        scene: the scene.
        mode: the planner.
        seed: the noise seed (the scene's when None); it also seeds IrisZo.
        corridors: the legs' corridors from :func:`grow_scene_corridors` for this mode (grown
            here when None), so that runs of several noise seeds can share them.
    """
    if mode not in ARM_MODES:
        raise NerfreachError(f"mode: expected one of {', '.join(ARM_MODES)}, got {mode!r}")
    seed = scene.seed if seed is None else int(seed)
    model = panda()
    polytopes = scene_obstacles(scene)
    obstacles = ObstacleSet(polytopes)
    config = validate_configurations(scene, model)
    check_start(model, obstacles, scene, config["start"])
    if corridors is None:
        corridors = grow_scene_corridors(scene, mode, seed)
    tube = _tube(scene, model.num_joints)
    plant = _Plant(scene, config["start"], np.random.default_rng(seed))
    legs, builds = [], []
    weights = MpcWeights(
        scene.mpc.goal_weight, scene.mpc.running_goal_weight, scene.mpc.input_weight
    )
    for index, goal in enumerate(config["goals"]):
        leg = LegResult()
        legs.append(leg)
        build = corridors[index]
        builds.append(build)
        _record_build(leg, build)
        regions = build.regions
        if not build.reached_goal or not regions:
            leg.status = "no certified corridor"
            break
        try:
            gates = gate_points(regions, scene.regions.margin)
        except ValueError:
            leg.status = "regions do not overlap"
            break
        if mode == "gcs":
            from nerfreach.arm.gcs_baseline import play_gcs_open_loop

            play_gcs_open_loop(plant, regions, goal, scene, leg)
            continue
        mpc = JointCorridorMpc(
            Corridor(regions, goal, gates), tube, scene.dynamics.max_speed, weights
        )
        _drive(plant, mpc, goal, scene, leg)
        if not leg.reached:
            break
    times, positions = np.array(plant.times), np.array(plant.positions)
    result = check_trajectory(model, obstacles, times, positions, np.array(plant.speeds))
    return ArmRun(
        scene.name, seed, mode, legs, times, positions,
        result.min_sample_clearance, result.min_certified_clearance, builds,
    )  # fmt: skip


def _record_build(leg: LegResult, build: CorridorBuild) -> None:
    leg.regions = len(build.regions)
    leg.raw_regions_colliding = sum(r.raw_colliding for r in build.records)
    leg.cuts = sum(r.cuts for r in build.records)
    leg.boxes_checked = sum(r.boxes_checked for r in build.records)
    leg.grow_s = sum(r.grow_s for r in build.records)
    leg.certify_s = sum(r.certify_s for r in build.records)
