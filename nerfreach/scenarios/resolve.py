"""Turning a :class:`Scenario` into world-frame polytopes, with the geometric checks.

Usage::

    from nerfreach.scenarios import load_scenario, resolve_scenario, scenario_path

    resolved = resolve_scenario(load_scenario(scenario_path("s1"), seed=0))
    resolved.arena          # Polytope, the arena box Ω
    resolved.body           # Polytope, the robot body S in its own frame (origin = state position)
    resolved.goal           # Polytope, the goal set G in the world
    resolved.obstacles      # list[Polytope], explicit then random obstacles, world frame
    resolved.obstacle_labels  # ["obstacles[0]", "random_obstacles[0]", ...]
    resolved.start_state    # (6,) [position; velocity]
    resolved.dynamics, resolved.mpc, resolved.duration_s, resolved.reach_lookahead_s
    resolved.mpc_settings()   # nerfreach.planning.MpcSettings built from the scenario
    resolved.route_settings, resolved.corridor_settings   # corridor mode's settings
    resolved.goal_reached(position)
    resolved.scene_dict()     # {"arena": {A, b, vertices}, "body", "goal", "obstacles": [...]}

Checks (one-line ``NerfreachError`` naming the field): the body does not fit in the arena;
the start position is outside the arena shrunk by the body or inside an obstacle's C-space
obstacle (obstacle ⊕ −body); the goal set does not meet the free arena or lies inside the
obstacles; a random cuboid or a pillar cannot be placed within ``max_tries`` draws.

Obstacles come in this order: the explicit ``obstacles``, the ``walls`` (each split into
boxes around its openings, labelled ``walls[i].part[j]``), the ``pillars`` and the
``random_obstacles``.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, cspace_obstacle, load_polytope_json
from nerfreach.planning.mpc.condensed_solver import backend_for
from nerfreach.planning.safety.hold_guarantee import check_settings_hold
from nerfreach.planning.settings import MpcSettings
from nerfreach.scenarios.agent_spec import ResolvedAgent, resolve_agents
from nerfreach.scenarios.loading import validate_scenario
from nerfreach.scenarios.schema import (
    CORRIDOR_SETTINGS_KEYS,
    MPC_SETTINGS_KEYS,
    NAVIGATION_SETTINGS,
    ROUTE_SETTINGS_KEYS,
    WALL_AXES,
    DynamicsSpec,
    MpcSpec,
    ObjectSpec,
    Scenario,
    WallSpec,
)

__all__ = [
    "ResolvedScenario",
    "free_box",
    "object_polytope",
    "resolve_scenario",
    "wall_boxes",
]

_GOAL_SAMPLES = 256
"""Points of the goal set tested for being free (vertices, centre and interior points)."""


@dataclass(frozen=True, eq=False)
class ResolvedScenario:
    """A scenario as world-frame polytopes plus its settings (see the module docstring)."""

    scenario: Scenario
    """The scenario this was resolved from (seed included)."""

    arena: Polytope
    """The arena box Ω (world)."""

    body: Polytope
    """The robot body S in its own frame; the body at position p is ``body.translate(p)``."""

    goal: Polytope
    """The goal set G (world)."""

    obstacles: list[Polytope]
    """All obstacles (world): the explicit ones, then the random cuboids."""

    obstacle_labels: list[str]
    """The field each obstacle came from, e.g. "obstacles[1]" or "random_obstacles[4]"."""

    start_state: np.ndarray
    """(6,) initial state [position; velocity]."""

    free_lower: np.ndarray
    """(3,) lower corner of Ω ⊖ S: the positions at which the whole body is inside the arena."""

    free_upper: np.ndarray
    """(3,) upper corner of Ω ⊖ S."""

    dynamics: DynamicsSpec = field(default_factory=DynamicsSpec)
    mpc: MpcSpec = field(default_factory=MpcSpec)
    agents: tuple[ResolvedAgent, ...] = ()
    """The moving obstacles (``agents:``), as the core's models and policies."""

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def seed(self) -> int:
        return self.scenario.seed

    @property
    def duration_s(self) -> float:
        return self.scenario.duration_s

    @property
    def goal_tolerance_m(self) -> float:
        return self.scenario.goal_tolerance_m

    @property
    def reach_lookahead_s(self) -> float:
        return self.scenario.reach_lookahead_s

    @property
    def start_position(self) -> np.ndarray:
        return self.start_state[:3].copy()

    @property
    def start_velocity(self) -> np.ndarray:
        return self.start_state[3:].copy()

    @property
    def free_arena(self) -> Polytope:
        """Ω ⊖ S as a box polytope (the arena constraint on the position)."""
        return Polytope.box(self.free_lower, self.free_upper)

    def cspace_obstacles(self) -> list[Polytope]:
        """C_i = O_i ⊕ (−S) for every obstacle (exact; computed once, a new list each call).

        A box obstacle with a box body gives a box, built directly.
        """
        key = (id(self.body), tuple(id(obstacle) for obstacle in self.obstacles))
        cached = self.__dict__.get("_cspace_cache")
        if cached is not None and cached[0] == key:
            return list(cached[1])
        cache: list[Polytope] = []
        body_box = _box_corners(self.body)
        for obstacle in self.obstacles:
            obstacle_box = _box_corners(obstacle) if body_box is not None else None
            if body_box is not None and obstacle_box is not None:
                cache.append(
                    Polytope.box(obstacle_box[0] - body_box[1], obstacle_box[1] - body_box[0])
                )
            else:
                cache.append(cspace_obstacle(obstacle, self.body))
        self.__dict__["_cspace_cache"] = (key, cache)
        return list(cache)

    @property
    def route_settings(self):
        """The route search's ``nerfreach.planning.paths.route.RouteSettings`` (corridor mode)."""
        from nerfreach.planning.paths.route import RouteSettings

        return _settings(RouteSettings(), ROUTE_SETTINGS_KEYS, self)

    @property
    def corridor_settings(self):
        """The corridor's ``nerfreach.planning.paths.corridor.CorridorSettings`` (corridor mode)."""
        from nerfreach.planning.paths.corridor import CorridorSettings

        return _settings(CorridorSettings(), CORRIDOR_SETTINGS_KEYS, self)

    def goal_distance(self, position: np.ndarray) -> float:
        """Euclidean distance from ``position`` to the goal set (0 inside)."""
        from nerfreach.geometry import signed_distance

        return max(0.0, float(signed_distance(np.asarray(position, dtype=float), self.goal)))

    def goal_reached(self, position: np.ndarray) -> bool:
        """Whether ``position`` is within ``goal_tolerance_m`` of the goal set."""
        return self.goal_distance(position) <= self.goal_tolerance_m

    def mpc_settings(self):
        """The planner's ``nerfreach.planning.MpcSettings`` for this scenario:
        :data:`~nerfreach.scenarios.schema.NAVIGATION_SETTINGS` with the fields of
        :data:`~nerfreach.scenarios.schema.MPC_SETTINGS_KEYS` read from the scenario.

        Raises:
            NerfreachError: the planner refuses the values, naming the file and the key.
        """
        return _settings(NAVIGATION_SETTINGS, MPC_SETTINGS_KEYS, self)

    def scene_dict(self) -> dict:
        """JSON-ready scene: arena, body, goal and obstacles as {A, b, vertices}, plus labels."""
        return {
            "name": self.name,
            "seed": self.seed,
            "arena": self.arena.to_json_dict(),
            "body": self.body.to_json_dict(),
            "goal": self.goal.to_json_dict(),
            "obstacles": [obstacle.to_json_dict() for obstacle in self.obstacles],
            "obstacle_labels": list(self.obstacle_labels),
            "start_state": self.start_state.tolist(),
        }


def _settings(base, keys: dict[str, str], resolved: ResolvedScenario):
    """``base`` with each field of ``keys`` set from the scenario key it maps to.

    ``resolved`` needs only ``mpc`` and ``dynamics`` (campaigns pass a lighter stand-in).
    A refusal by the settings' own checks, whose message starts with ``Type.field:`` (or
    ``Type:`` for a check of several fields: the position hold's, which a scenario tunes with
    ``mpc.hold_stiffness``), is reported under the scenario key of that field.
    """
    sections = {"mpc": resolved.mpc, "dynamics": resolved.dynamics}
    values = {}
    for name, key in keys.items():
        section, leaf = key.split(".")
        values[name] = getattr(sections[section], leaf)
    try:
        settings = dataclasses.replace(base, **values)
        if isinstance(settings, MpcSettings):
            check_settings_hold(settings)  # the hold's guarantee under the scenario's boxes
            if settings.backend != "program":
                backend_for(settings)  # the solver's package is installed
        return settings
    except NerfreachError as error:
        head, _, rest = str(error).partition(": ")
        field_name = head.partition(".")[2] or "hold_stiffness"
        key = keys.get(field_name, MPC_SETTINGS_KEYS.get(field_name, field_name))
        scenario = getattr(resolved, "scenario", None)
        where = _origin(scenario) if scenario is not None else "scenario"
        raise NerfreachError(f"{where}: {key}: {rest}") from None


def _origin(scenario: Scenario) -> str:
    return scenario.source_file or f"scenario {scenario.name!r}"


def _fail(scenario: Scenario, where: str, message: str):
    raise NerfreachError(f"{_origin(scenario)}: {where}: {message}")


@functools.lru_cache(maxsize=16)
def _builtin_hull_vertices(name: str) -> np.ndarray:
    from nerfreach.nerf.capture.objects import OBJECTS

    vertices = Polytope.from_points(np.asarray(OBJECTS[name]().vertices, dtype=float)).vertices
    vertices = np.array(vertices, dtype=float)
    vertices.setflags(write=False)
    return vertices


def object_polytope(spec: ObjectSpec, where: str = "object", origin: str = "scenario") -> Polytope:
    """The world-frame (or, for the body, body-frame) polytope of one object.

    Args:
        spec: The object.
        where: Its field name for error messages (e.g. "obstacles[2]").
        origin: The scenario file (or name) for error messages.

    Raises:
        NerfreachError: a missing or unreadable file, a degenerate shape.
    """
    position = np.asarray(spec.position, dtype=float)
    try:
        if spec.kind == "box":
            half = np.asarray(spec.size, dtype=float) / 2.0
            if np.any(half <= 0.0):
                raise NerfreachError(f"expected size entries > 0, got {list(spec.size)}")
            return Polytope.box(position - half, position + half)
        if spec.kind == "point":
            if spec.tolerance <= 0.0:
                raise NerfreachError(f"tolerance: expected > 0, got {spec.tolerance!r}")
            half = np.full(3, float(spec.tolerance))
            return Polytope.box(position - half, position + half)
        if spec.kind == "builtin":
            from nerfreach.nerf.capture.objects import OBJECTS

            if spec.name not in OBJECTS:
                raise NerfreachError(
                    f"name: expected a built-in object ({', '.join(sorted(OBJECTS))}), "
                    f"got {spec.name!r}"
                )
            points = _builtin_hull_vertices(spec.name)
        elif spec.kind == "hull":
            if not spec.path or not Path(spec.path).is_file():
                raise NerfreachError(f"path: file {spec.path or '(empty)'} does not exist")
            points = load_polytope_json(spec.path).vertices
        elif spec.kind == "mesh":
            from nerfreach.nerf.capture.objects import load_mesh

            if not spec.path or not Path(spec.path).is_file():
                raise NerfreachError(f"path: file {spec.path or '(empty)'} does not exist")
            points = np.asarray(load_mesh(spec.path).vertices, dtype=float)
        else:
            raise NerfreachError(f"kind: unknown object kind {spec.kind!r}")
        if spec.scale <= 0.0:
            raise NerfreachError(f"scale: expected > 0, got {spec.scale!r}")
        return Polytope.from_points(np.asarray(points, dtype=float) * spec.scale + position)
    except NerfreachError as error:
        raise NerfreachError(f"{origin}: {where}: {error}") from None
    except ValueError as error:  # a degenerate shape reported by geometry
        raise NerfreachError(f"{origin}: {where}: {str(error).splitlines()[0]}") from None


def free_box(arena_lower, arena_upper, body: Polytope) -> tuple[np.ndarray, np.ndarray]:
    """Corners of Ω ⊖ S for a box arena: positions at which the body lies inside the arena.

    Exact for a box arena: p + S ⊆ Ω iff lower - min(S) <= p <= upper - max(S) per axis. The
    box may be empty (some lower > upper) when the body does not fit.
    """
    vertices = np.asarray(body.vertices, dtype=float)
    lower = np.asarray(arena_lower, dtype=float) - vertices.min(axis=0)
    upper = np.asarray(arena_upper, dtype=float) - vertices.max(axis=0)
    return lower, upper


def _box_corners(polytope: Polytope) -> tuple[np.ndarray, np.ndarray] | None:
    """(lower, upper) when ``polytope`` is an axis-aligned box, else None."""
    A = np.asarray(polytope.A)
    if polytope.num_facets != 6 or polytope.num_vertices != 8:
        return None
    if not np.all(np.sum(np.abs(A) > 1e-12, axis=1) == 1):
        return None
    vertices = np.asarray(polytope.vertices)
    return vertices.min(axis=0), vertices.max(axis=0)


def wall_boxes(
    wall: WallSpec, arena_lower: np.ndarray, arena_upper: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The wall as axis-aligned boxes ``(lower, upper)``: its slab across the arena minus
    the openings (clipped to the arena), cut into strips along the wall's first in-plane
    axis and merged along the second."""
    normal = WALL_AXES.index(wall.axis)
    u_axis, v_axis = [axis for axis in range(3) if axis != normal]
    low_u, high_u = float(arena_lower[u_axis]), float(arena_upper[u_axis])
    low_v, high_v = float(arena_lower[v_axis]), float(arena_upper[v_axis])
    holes = []
    for opening in wall.openings:
        cu, cv = (float(value) for value in opening.center)
        su, sv = (float(value) / 2.0 for value in opening.size)
        hole = (
            max(cu - su, low_u),
            min(cu + su, high_u),
            max(cv - sv, low_v),
            min(cv + sv, high_v),
        )
        if hole[0] < hole[1] and hole[2] < hole[3]:
            holes.append(hole)
    cuts_u = sorted({low_u, high_u, *(h[0] for h in holes), *(h[1] for h in holes)})
    cuts_v = sorted({low_v, high_v, *(h[2] for h in holes), *(h[3] for h in holes)})
    strips: list[tuple[float, float, float, float]] = []  # (u0, u1, v0, v1)
    for u0, u1 in zip(cuts_u[:-1], cuts_u[1:], strict=True):
        mid_u = 0.5 * (u0 + u1)
        start = None
        for v0, v1 in zip(cuts_v[:-1], cuts_v[1:], strict=True):
            mid_v = 0.5 * (v0 + v1)
            solid = not any(h[0] < mid_u < h[1] and h[2] < mid_v < h[3] for h in holes)
            if solid and start is None:
                start = v0
            if not solid and start is not None:
                strips.append((u0, u1, start, v0))
                start = None
        if start is not None:
            strips.append((u0, u1, start, cuts_v[-1]))
    # Merge neighbouring strips with the same v-interval.
    merged: list[list[float]] = []
    for u0, u1, v0, v1 in strips:
        for item in merged:
            if item[1] == u0 and item[2] == v0 and item[3] == v1:
                item[1] = u1
                break
        else:
            merged.append([u0, u1, v0, v1])
    boxes = []
    half = float(wall.thickness) / 2.0
    for u0, u1, v0, v1 in merged:
        lower, upper = np.zeros(3), np.zeros(3)
        lower[normal], upper[normal] = wall.position - half, wall.position + half
        lower[u_axis], upper[u_axis] = u0, u1
        lower[v_axis], upper[v_axis] = v0, v1
        boxes.append((lower, upper))
    return boxes


def _pillars(
    scenario: Scenario, body: Polytope, start: np.ndarray, goal: Polytope
) -> list[Polytope]:
    """Seeded rejection sampling of full- (or given-) height square pillars with a minimum
    spacing between centres, whose C-space box keeps clear of the start and the goal."""
    spec = scenario.pillars
    if spec.count == 0:
        return []
    arena_lower = np.asarray(scenario.arena.lower, dtype=float)
    arena_upper = np.asarray(scenario.arena.upper, dtype=float)
    bottom = arena_lower[2]
    top = arena_upper[2] if spec.height == 0 else bottom + spec.height
    goal_vertices = np.asarray(goal.vertices, dtype=float)
    goal_lower, goal_upper = goal_vertices.min(axis=0), goal_vertices.max(axis=0)
    body_vertices = np.asarray(body.vertices, dtype=float)
    body_min, body_max = body_vertices.min(axis=0), body_vertices.max(axis=0)
    # A seed of its own, so that adding pillars does not change the random cuboids.
    generator = np.random.default_rng([scenario.seed, 1])
    half = spec.side / 2.0
    centres: list[np.ndarray] = []
    pillars: list[Polytope] = []
    tries = 0
    while len(pillars) < spec.count:
        if tries >= spec.max_tries:
            _fail(
                scenario,
                "pillars",
                f"placed only {len(pillars)} of {spec.count} pillars in max_tries="
                f"{spec.max_tries} draws (min_spacing={spec.min_spacing:g} m, clearance="
                f"{spec.clearance:g} m from the start and the goal); lower count or spacing, "
                "or enlarge the rectangle",
            )
        tries += 1
        centre = generator.uniform(spec.lower, spec.upper)
        if centres and np.min(np.linalg.norm(np.asarray(centres) - centre, axis=1)) < (
            spec.min_spacing
        ):
            continue
        lower = np.array([centre[0] - half, centre[1] - half, bottom])
        upper = np.array([centre[0] + half, centre[1] + half, top])
        cspace_lower, cspace_upper = lower - body_max, upper - body_min
        if _box_box_distance(cspace_lower, cspace_upper, start, start) <= spec.clearance:
            continue
        if _box_box_distance(cspace_lower, cspace_upper, goal_lower, goal_upper) <= spec.clearance:
            continue
        centres.append(centre)
        pillars.append(Polytope.box(lower, upper))
    return pillars


def _box_box_distance(lower_a, upper_a, lower_b, upper_b) -> float:
    gap = np.maximum(0.0, np.maximum(lower_a - upper_b, lower_b - upper_a))
    return float(np.linalg.norm(gap))


def _goal_samples(goal: Polytope) -> np.ndarray:
    """Deterministic points of the goal set: its centre, its vertices pulled slightly inward
    and random convex combinations of vertices."""
    vertices = np.asarray(goal.vertices, dtype=float)
    centre = vertices.mean(axis=0)
    generator = np.random.default_rng(0)
    weights = generator.dirichlet(np.full(len(vertices), 0.3), size=_GOAL_SAMPLES)
    return np.vstack([centre, centre + 0.999 * (vertices - centre), weights @ vertices])


def _inside(polytope: Polytope, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """(k,) whether each point satisfies A x <= b + tol (vectorized)."""
    slack = points @ np.asarray(polytope.A).T - np.asarray(polytope.b)
    return np.all(slack <= tol, axis=1)


def _random_cuboids(
    scenario: Scenario,
    body: Polytope,
    start: np.ndarray,
    goal: Polytope,
) -> list[Polytope]:
    """Seeded rejection sampling of cuboids whose C-space box keeps clear of start and goal."""
    spec = scenario.random_obstacles
    if spec.count == 0:
        return []
    arena_lower = np.asarray(scenario.arena.lower, dtype=float)
    arena_upper = np.asarray(scenario.arena.upper, dtype=float)
    min_size = np.asarray(spec.min_size, dtype=float)
    max_size = np.asarray(spec.max_size, dtype=float)
    if np.any(max_size > arena_upper - arena_lower):
        _fail(
            scenario,
            "random_obstacles.max_size",
            f"expected each entry <= the arena's size {(arena_upper - arena_lower).tolist()}, "
            f"got {spec.max_size}",
        )
    goal_vertices = np.asarray(goal.vertices, dtype=float)
    goal_lower, goal_upper = goal_vertices.min(axis=0), goal_vertices.max(axis=0)
    body_vertices = np.asarray(body.vertices, dtype=float)
    body_min, body_max = body_vertices.min(axis=0), body_vertices.max(axis=0)
    generator = np.random.default_rng(scenario.seed)
    cuboids: list[Polytope] = []
    tries = 0
    while len(cuboids) < spec.count:
        if tries >= spec.max_tries:
            _fail(
                scenario,
                "random_obstacles",
                f"placed only {len(cuboids)} of {spec.count} cuboids in max_tries="
                f"{spec.max_tries} draws (each must keep clearance={spec.clearance:g} m from "
                f"the start and the goal in C-space); lower count or sizes, or raise max_tries",
            )
        tries += 1
        size = generator.uniform(min_size, max_size)
        centre = generator.uniform(arena_lower + size / 2.0, arena_upper - size / 2.0)
        lower, upper = centre - size / 2.0, centre + size / 2.0
        # The bounding box of O ⊕ (−S) contains the C-space obstacle, so keeping the box clear
        # keeps the obstacle clear (conservative).
        cspace_lower, cspace_upper = lower - body_max, upper - body_min
        if _box_box_distance(cspace_lower, cspace_upper, start, start) <= spec.clearance:
            continue
        if _box_box_distance(cspace_lower, cspace_upper, goal_lower, goal_upper) <= spec.clearance:
            continue
        cuboids.append(Polytope.box(lower, upper))
    return cuboids


def _agents(scenario: Scenario, body: Polytope, start: np.ndarray, origin: str):
    """The scenario's agents, checked (errors name the file and ``agents[i].<field>``)."""
    shapes = []
    for index, spec in enumerate(scenario.agents):
        shape = spec.shape
        if shape.kind not in ("box", "hull", "builtin", "mesh"):
            _fail(scenario, f"agents[{index}].shape.kind", f"expected box, hull, builtin or "
                  f"mesh, got {shape.kind!r}")  # fmt: skip
        as_object = ObjectSpec(
            kind=shape.kind, name=shape.name, path=shape.path, size=list(shape.size),
            scale=float(shape.scale),
        )  # fmt: skip
        shapes.append(object_polytope(as_object, f"agents[{index}].shape", origin))
    try:
        return resolve_agents(
            scenario.agents, shapes, body, start, float(scenario.mpc.control_period_s),
            int(scenario.seed),
        )  # fmt: skip
    except NerfreachError as error:
        raise NerfreachError(f"{origin}: {error}") from None


def resolve_scenario(scenario: Scenario) -> ResolvedScenario:
    """Builds the world-frame polytopes of ``scenario`` and checks that it is well posed.

    Raises:
        NerfreachError: one line naming the scenario's file and the field (see the module
            docstring for the checks).
    """
    validate_scenario(scenario)
    origin = _origin(scenario)
    arena_lower = np.asarray(scenario.arena.lower, dtype=float)
    arena_upper = np.asarray(scenario.arena.upper, dtype=float)
    arena = Polytope.box(arena_lower, arena_upper)
    body = object_polytope(scenario.body, "body", origin)
    goal = object_polytope(scenario.goal, "goal", origin)

    free_lower, free_upper = free_box(arena_lower, arena_upper, body)
    if np.any(free_upper - free_lower <= 1e-9):
        extent = (body.vertices.max(axis=0) - body.vertices.min(axis=0)).round(3).tolist()
        _fail(
            scenario,
            "body",
            f"the robot body (extent {extent} m) does not fit in the arena "
            f"(size {(arena_upper - arena_lower).round(3).tolist()} m): no free space",
        )
    start = np.asarray(scenario.start.position, dtype=float)
    if np.any(start < free_lower - 1e-9) or np.any(start > free_upper + 1e-9):
        _fail(
            scenario,
            "start.position",
            f"{start.tolist()} is outside the arena shrunk by the robot body "
            f"({free_lower.round(3).tolist()} to {free_upper.round(3).tolist()})",
        )

    obstacles: list[Polytope] = []
    labels: list[str] = []
    for index, spec in enumerate(scenario.obstacles):
        obstacles.append(object_polytope(spec, f"obstacles[{index}]", origin))
        labels.append(f"obstacles[{index}]")
    for index, wall in enumerate(scenario.walls):
        for part, (lower, upper) in enumerate(wall_boxes(wall, arena_lower, arena_upper)):
            obstacles.append(Polytope.box(lower, upper))
            labels.append(f"walls[{index}].part[{part}]")

    # The goal set must have free points: inside Ω ⊖ S and outside every C-space obstacle.
    samples = _goal_samples(goal)
    in_arena = np.all((samples >= free_lower - 1e-9) & (samples <= free_upper + 1e-9), axis=1)
    if not np.any(in_arena):
        _fail(
            scenario,
            "goal",
            "the goal set is empty inside the arena shrunk by the robot body "
            f"({free_lower.round(3).tolist()} to {free_upper.round(3).tolist()})",
        )
    cspace = [cspace_obstacle(obstacle, body) for obstacle in obstacles]
    for label, region in zip(labels, cspace, strict=True):
        if bool(_inside(region, start[None, :], tol=0.0)[0]):
            _fail(
                scenario,
                "start.position",
                f"{start.tolist()} is inside {label} (its C-space obstacle with the robot body)",
            )
    free = in_arena.copy()
    for region in cspace:
        free &= ~_inside(region, samples)
    if not np.any(free):
        blocking = [
            label
            for label, region in zip(labels, cspace, strict=True)
            if np.any(_inside(region, samples))
        ]
        _fail(
            scenario,
            "goal",
            f"the goal set lies inside {', '.join(blocking)} (C-space obstacles with the robot "
            "body): no free goal position",
        )

    pillars = _pillars(scenario, body, start, goal)
    obstacles.extend(pillars)
    labels.extend(f"pillars[{index}]" for index in range(len(pillars)))

    random_cuboids = _random_cuboids(scenario, body, start, goal)
    obstacles.extend(random_cuboids)
    labels.extend(f"random_obstacles[{index}]" for index in range(len(random_cuboids)))

    start_state = np.concatenate([start, np.asarray(scenario.start.velocity, dtype=float)])
    start_state.setflags(write=False)
    agents = _agents(scenario, body, start, origin)
    free_lower.setflags(write=False)
    free_upper.setflags(write=False)
    resolved = ResolvedScenario(
        scenario=scenario,
        arena=arena,
        body=body,
        goal=goal,
        obstacles=obstacles,
        obstacle_labels=labels,
        start_state=start_state,
        free_lower=free_lower,
        free_upper=free_upper,
        dynamics=scenario.dynamics,
        mpc=scenario.mpc,
        agents=agents,
    )
    resolved.mpc_settings()  # settings outside the guarantee are refused here, in YAML terms
    return resolved
