"""Typed scenario description: the dataclasses a scenario YAML file is loaded into.

Every field has a default, so a scenario file names only what it changes. Lengths are in
metres, times in seconds, accelerations in m/s^2. Vectors are 3-element lists ``[x, y, z]``.
A scenario file looks like::

    name: s1
    seed: 0
    arena: {lower: [-0.5, -0.5, -0.5], upper: [8.5, 8.5, 8.5]}
    start: {position: [0, 0, 0]}
    goal: {kind: point, position: [7.5, 7.5, 7.5], tolerance: 0.25}
    body: {kind: builtin, name: quadrotor}
    obstacles:
      - {kind: box, size: [1, 1, 2], position: [4, 4, 1]}
      - {kind: hull, path: objects/tree/hull.json, position: [2, 5, 0]}
    random_obstacles: {count: 8, min_size: [0.5, 0.5, 0.5], max_size: [2.5, 2.5, 2.5]}
    pillars: {count: 0}        # seeded full-height pillars with a minimum spacing
    walls: []                  # walls across the arena with rectangular openings
    agents: []                 # moving obstacles (nerfreach.scenarios.agent_spec)
    dynamics: {max_acceleration: 2.0, max_speed: 2.0, actuation_error: 0.05,
               errors: random, error_scale: 1.0}   # the simulated errors' model and factor
    mpc: {horizon: 20, control_period_s: 0.1, mode: corridor}
    duration_s: 30

Programmatic changes use :func:`dataclasses.replace`, e.g. the demo's NeRF body::

    scenario = dataclasses.replace(scenario, body=ObjectSpec(kind="hull", path=str(hull_json)))
"""

import dataclasses
from dataclasses import dataclass, field

from nerfreach.planning.paths.corridor import CorridorSettings
from nerfreach.planning.paths.route import RouteSettings
from nerfreach.planning.settings import MpcMode, MpcSettings
from nerfreach.reach.adversary import ErrorModel
from nerfreach.scenarios.agent_spec import AgentSpec

__all__ = [
    "CORRIDOR_SETTINGS_KEYS",
    "MPC_SETTINGS_KEYS",
    "NAVIGATION_SETTINGS",
    "OBJECT_KINDS",
    "ROUTE_SETTINGS_KEYS",
    "WALL_AXES",
    "ArenaSpec",
    "DynamicsSpec",
    "MpcSpec",
    "ObjectSpec",
    "OpeningSpec",
    "PillarsSpec",
    "RandomObstacles",
    "Scenario",
    "StartSpec",
    "WallSpec",
]

OBJECT_KINDS = ("point", "box", "hull", "builtin", "mesh")
"""The kinds of :class:`ObjectSpec`."""

WALL_AXES = ("x", "y", "z")
"""The values of :attr:`WallSpec.axis`."""


def _zeros() -> list[float]:
    return [0.0, 0.0, 0.0]


def _vector(value: float) -> list[float]:
    return [value, value, value]


@dataclass
class ObjectSpec:
    """One object (goal set, robot body or obstacle): its shape and where it is placed.

    The shape is a convex polytope in the object's own frame; ``position`` translates it
    (objects keep their orientation). For the robot body, the object's frame origin is the
    robot state's position and ``position`` offsets the body from it (usually zero).
    """

    kind: str = "box"
    """"point" (goal only: a cube of half-width ``tolerance``), "box" (``size``, centred on
    the origin), "hull" (a ``hull.json`` from ``nerfreach extract``/``hull`` at ``path``),
    "builtin" (the convex hull of ``nerfreach.nerf.capture.objects.OBJECTS[name]``) or "mesh" (the
    convex hull of the vertices of the mesh file at ``path``, read with trimesh)."""

    name: str = ""
    """Built-in object name, for kind "builtin" (e.g. "quadrotor")."""

    path: str = ""
    """File of a "hull" or "mesh" object; relative paths are relative to the YAML's folder
    (load_scenario makes them absolute)."""

    size: list[float] = field(default_factory=lambda: _vector(1.0))
    """Edge lengths of a "box" object, metres (each > 0)."""

    position: list[float] = field(default_factory=_zeros)
    """Translation of the object's frame in the world (for the body: from the state's
    position), metres."""

    tolerance: float = 0.25
    """For kind "point": half-width of the cube around the point that is the goal set, m."""

    scale: float = 1.0
    """Uniform scale applied to a "hull", "builtin" or "mesh" shape before placing it."""


@dataclass
class ArenaSpec:
    """The axis-aligned box the whole robot body must stay inside."""

    lower: list[float] = field(default_factory=lambda: _vector(-0.5))
    """Lower corner of the arena, metres. The default is the paper's 8 m cube [0, 8]^3
    enlarged by 0.5 m on every side, so that a body centred at the corner (0, 0, 0) fits."""

    upper: list[float] = field(default_factory=lambda: _vector(8.5))
    """Upper corner of the arena, metres (each coordinate > the lower one)."""


@dataclass
class StartSpec:
    """The robot's initial state."""

    position: list[float] = field(default_factory=_zeros)
    """Initial position of the body frame origin, metres."""

    velocity: list[float] = field(default_factory=_zeros)
    """Initial velocity, m/s."""


@dataclass
class RandomObstacles:
    """A seeded generator of axis-aligned cuboid obstacles inside the arena.

    Each cuboid has edge lengths drawn uniformly in [``min_size``, ``max_size``] per axis and
    a centre drawn uniformly so that it lies inside the arena. A draw is rejected when its
    C-space obstacle (cuboid ⊕ −body) comes within ``clearance`` of the start position or of
    the goal set; after ``max_tries`` rejected draws in total the scenario is an error.
    """

    count: int = 0
    """Number of random cuboids (>= 0)."""

    min_size: list[float] = field(default_factory=lambda: _vector(0.5))
    """Smallest edge lengths, metres (each > 0)."""

    max_size: list[float] = field(default_factory=lambda: _vector(2.5))
    """Largest edge lengths, metres (each >= the matching ``min_size``)."""

    clearance: float = 0.5
    """Free distance kept around the start and the goal set in C-space, metres (>= 0)."""

    max_tries: int = 1000
    """Total number of draws before giving up (>= count)."""


@dataclass
class PillarsSpec:
    """A seeded generator of vertical pillars (square cuboids) with a minimum spacing.

    Pillar centres are drawn uniformly in the rectangle [``lower``, ``upper``] of the x-y
    plane; a draw is rejected when its centre is closer than ``min_spacing`` (in x-y) to an
    earlier pillar's, or when its C-space obstacle (pillar ⊕ −body, by bounding boxes)
    comes within ``clearance`` of the start or the goal set. After ``max_tries`` rejected
    draws in total the scenario is an error. Pillars are added after the explicit
    obstacles and the walls.
    """

    count: int = 0
    """Number of pillars (>= 0)."""

    side: float = 0.3
    """Edge of the pillars' square cross-section, metres (> 0)."""

    height: float = 0.0
    """Pillar height from the arena's floor, metres (>= 0); 0 means the arena's full
    height (floor to ceiling, so nothing can pass above or below)."""

    lower: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Lower corner [x, y] of the rectangle the centres are drawn in, metres."""

    upper: list[float] = field(default_factory=lambda: [1.0, 1.0])
    """Upper corner [x, y] of that rectangle (each >= the lower one), metres."""

    min_spacing: float = 1.25
    """Smallest distance between two pillar centres in the x-y plane, metres (>= 0)."""

    clearance: float = 0.3
    """Free distance kept around the start and the goal set in C-space, metres (>= 0)."""

    max_tries: int = 10000
    """Total number of draws before giving up (>= count)."""


@dataclass
class OpeningSpec:
    """A rectangular opening (window, slot) in a :class:`WallSpec`.

    Coordinates are in the wall's plane: ``(u, v)`` are the two world axes other than the
    wall's normal, in order (normal x: (y, z); normal y: (x, z); normal z: (x, y)). An
    opening may reach past the arena's sides (a slot open to the side).
    """

    center: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Centre [u, v] of the opening, metres."""

    size: list[float] = field(default_factory=lambda: [1.0, 1.0])
    """Width and height [u, v] of the opening, metres (each > 0)."""


@dataclass
class WallSpec:
    """A wall across the whole arena, normal to one axis, with rectangular openings.

    The wall is the slab ``|x_axis − position| <= thickness / 2`` over the arena's full
    extent in the two other axes, minus the openings; it becomes a few axis-aligned boxes
    (labelled ``walls[i].part[j]``). Without openings it separates the arena in two.
    """

    axis: str = "x"
    """The wall's normal: "x", "y" or "z"."""

    position: float = 0.0
    """Coordinate of the wall's mid-plane along ``axis``, metres."""

    thickness: float = 0.2
    """Wall thickness, metres (> 0)."""

    openings: list[OpeningSpec] = field(default_factory=list)
    """The openings (may be empty)."""


NAVIGATION_SETTINGS = MpcSettings(
    mode="corridor", goal_weight=10.0, running_goal_weight=0.1, input_weight=0.05
)
"""The planner settings a scenario runs with when its file names none: ``MpcSettings``'s own
defaults, but corridor mode (a scenario runs in the navigation diagram, which builds the
route and corridor regions that mode needs; a bare ``MpcProblem`` has none, hence the
planner's "facets") and goal weights tuned for the arena's scale (a stronger terminal pull,
less effort penalty). The defaults of :class:`MpcSpec` and :class:`DynamicsSpec` are read
from it, so each is stated once."""

_ROUTE = RouteSettings()
_CORRIDOR = CorridorSettings()


@dataclass
class DynamicsSpec:
    """Double-integrator limits and the uncertainty model (boxes, per axis); the defaults
    are :data:`NAVIGATION_SETTINGS`'."""

    max_acceleration: float = NAVIGATION_SETTINGS.max_acceleration
    """u_max: the input box U = [-u_max, u_max]^3, m/s^2 (> actuation_error)."""

    max_speed: float = NAVIGATION_SETTINGS.max_speed
    """v_max: the speed bound per axis |v_i| <= v_max, m/s (> 0)."""

    actuation_error: float = NAVIGATION_SETTINGS.actuation_error
    """w: the actuation error box W = [-w, w]^3 added to the input, m/s^2 (>= 0). The
    planner uses U ⊖ W; the simulation draws the error inside W."""

    estimation_error_position: float = NAVIGATION_SETTINGS.estimation_error_position
    """Half-width of the position estimation error box, metres (>= 0)."""

    estimation_error_velocity: float = NAVIGATION_SETTINGS.estimation_error_velocity
    """Half-width of the velocity estimation error box, m/s (>= 0)."""

    errors: ErrorModel = "random"
    """The simulated errors: "random" (seeded, uniform inside the boxes) or "adversarial"
    (each tick the corner of W that pushes toward the nearest obstacle and the corner of E0
    that hides the approach; :mod:`nerfreach.reach.adversary`)."""

    error_scale: float = 1.0
    """Factor on W and E0 for the simulated errors only (> 0); the planner keeps the boxes
    above. Above 1 the errors leave the design bounds the tube covers: a stress test."""


@dataclass
class MpcSpec:
    """Model-predictive controller settings: a subset of ``MpcSettings`` (the defaults are
    :data:`NAVIGATION_SETTINGS`'), of ``RouteSettings`` and ``CorridorSettings`` (their own
    defaults), and the global guide. :data:`MPC_SETTINGS_KEYS`, :data:`ROUTE_SETTINGS_KEYS`
    and :data:`CORRIDOR_SETTINGS_KEYS` say which field each key sets; the planner's other
    settings keep their defaults.
    """

    horizon: int = NAVIGATION_SETTINGS.horizon
    """Number of steps N of the plan (>= 1)."""

    control_period_s: float = NAVIGATION_SETTINGS.time_step
    """Control period h (the ZOH step and the MPC tick), seconds (> 0)."""

    goal_weight: float = NAVIGATION_SETTINGS.goal_weight
    """Weight of the terminal term ||p_N - c_G||^2, to the goal's Chebyshev centre (>= 0)."""

    running_goal_weight: float = NAVIGATION_SETTINGS.running_goal_weight
    """Weight of the same distance on the intermediate steps (>= 0)."""

    input_weight: float = NAVIGATION_SETTINGS.input_weight
    """Weight of the input effort sum ||u_k||^2 (>= 0)."""

    hold_stiffness: float = NAVIGATION_SETTINGS.hold_stiffness
    """Stiffness k_p of the fallback's position hold, 1/s^2 (> 0; damping 2 sqrt(k_p)). A
    softer hold saturates later, so it admits larger error boxes (the scenario is refused
    when the hold could saturate), at the price of a wider hold envelope on the last step."""

    mode: MpcMode = NAVIGATION_SETTINGS.mode
    """The MPC's obstacle constraints: "corridor" (the default; DESIGN §6b: a route through
    the free C-space, convex Iris regions along it, and per step the rows of one region
    shrunk by the error tube; the rows do not grow with the obstacle count) or "facets"
    (the paper's form, one separating facet per obstacle and step; a local method that
    stalls in front of pillars and windows)."""

    route_resolution: float = _ROUTE.resolution
    """Corridor mode: grid spacing of the route search, metres (> 0). A C-space passage of
    width w is found when w/2 exceeds about route_clearance + route_resolution; the search
    halves the spacing once when it finds no route."""

    route_clearance: float = _ROUTE.clearance
    """Corridor mode: the least clearance of the route from the C-space obstacles, metres
    (>= 0). Use the error tube a few steps ahead (the route carries no safety)."""

    route_preferred_clearance: float = _ROUTE.preferred_clearance
    """Corridor mode: the clearance the route prefers, so that it runs through the middle
    of passages, metres (>= route_clearance)."""

    corridor_max_regions: int = _CORRIDOR.max_regions
    """Corridor mode: region budget of the corridor (>= 1)."""

    corridor_region_radius: float = _CORRIDOR.region_radius
    """Corridor mode: each region lies in a box of this half-side around its seed, metres
    (> 0); only the obstacles that meet the box are passed to Iris."""

    backend: str = NAVIGATION_SETTINGS.backend
    """The MPC's QP solver (``MpcSettings.backend``): "daqp", "piqp", "osqp", "drake-clarabel",
    "drake-osqp" or "cvxpy" on the condensed QP, or "program" (the uncondensed program on a
    persistent OSQP workspace)."""

    global_guide: bool = False
    """Track a global guide (DESIGN §6, last bullet): at initialization the controller grows
    Iris regions in the free C-space and finds a path from the start to the goal through them
    with GcsTrajectoryOptimization (``nerfreach.planning.paths.guide``); each tick the MPC's goal
    terms pull toward a point a lookahead distance ahead on that path instead of the goal set,
    until the rest of the path is within that distance. The constraints, the check of every
    plan and the fallback are the same as without a guide. Off by default; when no path is
    found the MPC runs unguided (``guide_status`` in metrics.json says why). Mode "facets"
    only: with ``mode: corridor`` it is refused (the corridor's route guides the MPC)."""


MPC_SETTINGS_KEYS = {
    "horizon": "mpc.horizon",
    "time_step": "mpc.control_period_s",
    "goal_weight": "mpc.goal_weight",
    "running_goal_weight": "mpc.running_goal_weight",
    "input_weight": "mpc.input_weight",
    "hold_stiffness": "mpc.hold_stiffness",
    "mode": "mpc.mode",
    "backend": "mpc.backend",
    "max_acceleration": "dynamics.max_acceleration",
    "max_speed": "dynamics.max_speed",
    "actuation_error": "dynamics.actuation_error",
    "estimation_error_position": "dynamics.estimation_error_position",
    "estimation_error_velocity": "dynamics.estimation_error_velocity",
}
"""The ``MpcSettings`` fields a scenario sets, and the scenario key each is read from."""

ROUTE_SETTINGS_KEYS = {
    "resolution": "mpc.route_resolution",
    "clearance": "mpc.route_clearance",
    "preferred_clearance": "mpc.route_preferred_clearance",
}
"""The ``RouteSettings`` fields a scenario sets, and their scenario keys."""

CORRIDOR_SETTINGS_KEYS = {
    "max_regions": "mpc.corridor_max_regions",
    "region_radius": "mpc.corridor_region_radius",
}
"""The ``CorridorSettings`` fields a scenario sets, and their scenario keys."""


@dataclass
class Scenario:
    """A navigation problem: arena, start, goal set, robot body, obstacles and settings."""

    name: str = "scenario"
    """Name used in outputs and error messages."""

    seed: int = 0
    """Seed of the random obstacles (a simulation may also draw its actuation error from it)."""

    arena: ArenaSpec = field(default_factory=ArenaSpec)
    """The arena box Ω."""

    start: StartSpec = field(default_factory=StartSpec)
    """Initial state."""

    goal: ObjectSpec = field(
        default_factory=lambda: ObjectSpec(kind="point", position=_vector(7.5))
    )
    """The goal set G (any kind; "point" is a small cube)."""

    body: ObjectSpec = field(default_factory=lambda: ObjectSpec(kind="box", size=_vector(0.2)))
    """The robot body S in its own frame (kinds "box", "hull", "builtin", "mesh")."""

    obstacles: list[ObjectSpec] = field(default_factory=list)
    """Explicit obstacles, any kind except "point" (an obstacle may come from a NeRF hull)."""

    random_obstacles: RandomObstacles = field(default_factory=RandomObstacles)
    """Random cuboid obstacles, added after the explicit ones, the walls and the pillars."""

    walls: list[WallSpec] = field(default_factory=list)
    """Walls across the arena with openings, added after the explicit obstacles."""

    pillars: PillarsSpec = field(default_factory=PillarsSpec)
    """Seeded vertical pillars with a minimum spacing, added after the walls."""

    agents: list[AgentSpec] = field(default_factory=list)
    """Moving obstacles, each with a shape, a controller and declared bounds
    (:mod:`nerfreach.scenarios.agent_spec`). The MPC keeps clear of each one's reachable set;
    the guarantee holds for agents that keep to their bounds, and without a confinement
    region it is passive safety only (no collision while the robot moves)."""

    dynamics: DynamicsSpec = field(default_factory=DynamicsSpec)
    """Limits and uncertainty."""

    mpc: MpcSpec = field(default_factory=MpcSpec)
    """Controller settings."""

    duration_s: float = 30.0
    """Simulated time, seconds (> 0)."""

    goal_tolerance_m: float = 0.05
    """The goal counts as reached when the position is within this distance of the goal
    set, metres (>= 0)."""

    reach_lookahead_s: float = 0.5
    """Lookahead T of the reachable set R(T) that is drawn and published (the paper's
    0.5 s), seconds (> 0)."""

    source_file: str = ""
    """The YAML file the scenario was read from (set by load_scenario; not a YAML key)."""


RESERVED_KEYS = {"source_file"}
"""Scenario fields that a YAML file may not set."""


def field_names(schema: type) -> list[str]:
    """The dataclass field names of ``schema``, in declaration order."""
    return [item.name for item in dataclasses.fields(schema)]
