"""The ``agents:`` of a scenario: moving obstacles with declared bounds (DESIGN §6c).

A scenario's agents look like::

    agents:
      - shape: {kind: box, size: [0.3, 0.3, 0.3]}   # any object kind but "point"
        start: {position: [3, 2, 0], velocity: [0, -1, 0]}
        controller: patrol        # random, constant_velocity, patrol or adversarial
        max_acceleration: 1.0     # the acceleration box, m/s^2 per axis (> 0)
        max_speed: 1.0            # the bound on |v|, m/s (> 0)
        measurement_error_position: 0.02
        measurement_error_velocity: 0.05
        confinement: {lower: [2.9, -3, -0.1], upper: [3.1, 3, 0.1]}   # optional
        waypoints: []             # patrol: visited in turn (default: Z's long axis)

:func:`resolve_agents` turns them into the pure core's ``AgentModel`` and ``AgentPolicy``,
checking each against its bounds and the robot's start.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nerfreach.agents import AgentModel, AgentPolicy, can_stop_inside, check_agent_start
from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.reach import Box

__all__ = ["AgentSpec", "ConfinementSpec", "ResolvedAgent", "resolve_agents"]


def _zeros() -> list[float]:
    return [0.0, 0.0, 0.0]


@dataclass
class ConfinementSpec:
    """The box Z an agent's position never leaves; both lists empty: no confinement (the
    robot then has passive safety only with respect to that agent)."""

    lower: list[float] = field(default_factory=list)
    """Lower corner of Z, metres (3 numbers, or empty)."""

    upper: list[float] = field(default_factory=list)
    """Upper corner of Z, metres (3 numbers, each > the lower one, or empty)."""


@dataclass
class AgentStartSpec:
    """An agent's initial state."""

    position: list[float] = field(default_factory=_zeros)
    """Initial position of the agent's frame origin, metres (inside Z when confined)."""

    velocity: list[float] = field(default_factory=_zeros)
    """Initial velocity, m/s (speed <= max_speed; able to stop inside Z)."""


@dataclass
class AgentShapeSpec:
    """The agent's shape in its own frame (as an obstacle's ``ObjectSpec``, origin at the
    agent's position)."""

    kind: str = "box"
    """"box", "hull", "builtin" or "mesh" (as for obstacles)."""

    name: str = ""
    """Built-in object name, for kind "builtin" (e.g. "quadrotor")."""

    path: str = ""
    """File of a "hull" or "mesh" shape (relative to the YAML's folder)."""

    size: list[float] = field(default_factory=lambda: [0.3, 0.3, 0.3])
    """Edge lengths of a "box", metres."""

    scale: float = 1.0
    """Uniform scale of a "hull", "builtin" or "mesh" shape."""


@dataclass
class AgentSpec:
    """One agent: shape, start, controller and the bounds the planner may assume."""

    shape: AgentShapeSpec = field(default_factory=AgentShapeSpec)
    """The agent's shape P."""

    start: AgentStartSpec = field(default_factory=AgentStartSpec)
    """Initial state."""

    controller: str = "random"
    """What moves it: "random" (a random acceleration every hold_s), "constant_velocity",
    "patrol" (waypoints in turn) or "adversarial" (pursues the robot within its bounds)."""

    max_acceleration: float = 1.0
    """Half width of the acceleration box, m/s^2 per axis (> 0)."""

    max_speed: float = 1.0
    """Bound on the agent's speed |v|, m/s (> 0)."""

    measurement_error_position: float = 0.02
    """Half width of the position measurement error box, metres (>= 0)."""

    measurement_error_velocity: float = 0.05
    """Half width of the velocity measurement error box, m/s (>= 0)."""

    confinement: ConfinementSpec = field(default_factory=ConfinementSpec)
    """The box Z the agent stays in (optional)."""

    waypoints: list[list[float]] = field(default_factory=list)
    """Patrol waypoints, metres (empty: the two ends of Z's longest axis)."""

    hold_s: float = 0.5
    """The random controller redraws its acceleration this often, seconds (> 0)."""


@dataclass(frozen=True)
class ResolvedAgent:
    """An agent as the core's types."""

    model: AgentModel
    policy: AgentPolicy
    start_state: np.ndarray
    """(6,) initial ``[p; v]``."""


def resolve_agents(
    specs: list[AgentSpec],
    shapes: list[Polytope],
    robot_body: Polytope,
    robot_start: np.ndarray,
    period: float,
    seed: int,
) -> tuple[ResolvedAgent, ...]:
    """The agents as core types, each checked (raises a one-line ``NerfreachError`` naming
    ``agents[i].<field>``; the caller prefixes the file).

    Args:
        specs: the scenario's agents.
        shapes: their shapes as polytopes (resolved by the caller).
        robot_body: the robot body S.
        robot_start: (3,) the robot's start position.
        period: the control period (s).
        seed: the scenario's seed (each agent's random draws derive from it).
    """
    resolved = []
    for index, (spec, shape) in enumerate(zip(specs, shapes, strict=True)):
        name = f"agents[{index}]"
        zone = _confinement(spec.confinement, f"{name}.confinement")
        model = AgentModel(
            name=name,
            shape=shape,
            max_acceleration=np.full(3, float(spec.max_acceleration)),
            max_speed=float(spec.max_speed),
            measurement_error=np.array(
                [spec.measurement_error_position] * 3 + [spec.measurement_error_velocity] * 3,
                dtype=float,
            ),
            confinement=zone,
        )
        try:
            policy = AgentPolicy(
                spec.controller,
                seed=int(seed) * 1009 + index,
                hold_s=float(spec.hold_s),
                waypoints=np.asarray(spec.waypoints, dtype=float).reshape(-1, 3),
            )
        except NerfreachError as error:
            raise NerfreachError(f"{name}.{error}") from None
        except ValueError:
            raise NerfreachError(f"{name}.waypoints: expected a list of [x, y, z]") from None
        start = np.concatenate(
            [np.asarray(spec.start.position, float), np.asarray(spec.start.velocity, float)]
        )
        check_agent_start(model, start, robot_body, robot_start)
        if not can_stop_inside(model, start, period):
            raise NerfreachError(
                f"{name}.start.velocity: the agent cannot stop inside its confinement region "
                "from this velocity"
            )
        start.setflags(write=False)
        resolved.append(ResolvedAgent(model, policy, start))
    return tuple(resolved)


def _confinement(spec: ConfinementSpec, where: str) -> Box | None:
    if not spec.lower and not spec.upper:
        return None
    lower, upper = np.asarray(spec.lower, float), np.asarray(spec.upper, float)
    if lower.shape != (3,) or upper.shape != (3,) or np.any(upper <= lower):
        raise NerfreachError(
            f"{where}: expected lower and upper of 3 numbers each, upper > lower, got "
            f"{list(spec.lower)} and {list(spec.upper)}"
        )
    return Box(lower, upper)
