"""Agent controllers: what moves an agent, always within its declared bounds.

Each controller proposes an acceleration; :func:`filter_input` then makes it admissible for
the agent's :class:`~nerfreach.agents.model.AgentModel` over one zero-order-hold period
``h``: inside the acceleration box, the speed under ``v_max`` at the period's end (so on the
whole period: the velocity is affine in time and the ball is convex), and, with a
confinement box Z, a position from which braking (``u_i = clip(-v_i / h, ±a_i)`` per axis,
period after period) keeps the agent in Z. An axis whose proposal fails that test brakes
instead; braking from the current state was itself tested one period earlier, so by
induction the agent never leaves Z (the start must pass :func:`can_stop_inside`).

Controllers (``CONTROLLERS``):

* ``random``: a uniformly random acceleration in the box, redrawn every ``hold_s`` seconds
  (seeded by the agent's seed and the draw index, so a run is reproducible);
* ``constant_velocity``: no acceleration (the agent keeps its velocity until Z stops it);
* ``patrol``: a saturated PD law toward waypoints visited in turn (by default the two ends
  of Z's longest axis through its centre);
* ``adversarial``: pursues the robot (its measured position, led by its velocity) at full
  acceleration, within the bounds and inside Z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nerfreach.agents.model import AgentModel
from nerfreach.errors import NerfreachError

__all__ = [
    "CONTROLLERS",
    "AgentPolicy",
    "agent_input",
    "can_stop_inside",
    "filter_input",
    "propose",
]

CONTROLLERS = ("random", "constant_velocity", "patrol", "adversarial")
"""The agent controllers a scenario may name."""

PATROL_GAIN = 2.0
"""Stiffness of the patrol law, 1/s² (damping ``2 sqrt(gain)``)."""

PATROL_REACHED_M = 0.15
"""A patrol waypoint counts as reached within this distance, m."""

PURSUIT_LEAD_S = 0.5
"""The adversary aims at the robot's position this far ahead along its velocity, s."""


@dataclass(frozen=True)
class AgentPolicy:
    """One agent's controller and its parameters.

    Attributes:
        controller: one of :data:`CONTROLLERS`.
        seed: seed of the random controller's draws.
        hold_s: seconds between the random controller's draws (> 0).
        waypoints: (W, 3) patrol waypoints (empty: the ends of Z's longest axis).
    """

    controller: str
    seed: int = 0
    hold_s: float = 0.5
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise NerfreachError(
                f"controller: expected one of {', '.join(CONTROLLERS)}, got {self.controller!r}"
            )
        if not self.hold_s > 0.0:
            raise NerfreachError(f"hold_s: expected > 0 s, got {self.hold_s!r}")
        points = np.asarray(self.waypoints, dtype=float).reshape(-1, 3)
        object.__setattr__(self, "waypoints", points)


def patrol_points(model: AgentModel, policy: AgentPolicy, start: np.ndarray) -> np.ndarray:
    """The patrol's waypoints: the policy's, else the ends of Z's longest axis (else the start
    and 1 m along x from it)."""
    if len(policy.waypoints):
        return policy.waypoints
    zone = model.confinement
    if zone is None:
        return np.array([start, start + np.array([1.0, 0.0, 0.0])])
    axis = int(np.argmax(zone.half_widths))
    ends = np.repeat(zone.center[None, :], 2, axis=0)
    ends[0, axis] = zone.lower[axis] + 0.1 * (zone.upper[axis] - zone.lower[axis])
    ends[1, axis] = zone.upper[axis] - 0.1 * (zone.upper[axis] - zone.lower[axis])
    return ends


def propose(
    model: AgentModel,
    policy: AgentPolicy,
    time: float,
    state: np.ndarray,
    robot_state: np.ndarray,
    waypoint: int,
    start: np.ndarray,
) -> tuple[np.ndarray, int]:
    """The controller's proposed acceleration (before :func:`filter_input`) and the patrol's
    next waypoint index."""
    a = model.max_acceleration
    p, v = state[:3], state[3:]
    if policy.controller == "random":
        draw = int(np.floor(time / policy.hold_s + 1e-9))
        rng = np.random.default_rng([int(policy.seed), draw])
        return rng.uniform(-a, a), waypoint
    if policy.controller == "constant_velocity":
        return np.zeros(3), waypoint
    if policy.controller == "patrol":
        points = patrol_points(model, policy, start)
        index = int(waypoint) % len(points)
        if np.linalg.norm(points[index] - p) <= PATROL_REACHED_M:
            index = (index + 1) % len(points)
        target = points[index]
        return PATROL_GAIN * (target - p) - 2.0 * np.sqrt(PATROL_GAIN) * v, index
    # adversarial: full acceleration toward the led robot position, damped by the velocity
    # error so that it arrives rather than orbits.
    target = robot_state[:3] + PURSUIT_LEAD_S * robot_state[3:]
    gap = target - p
    desired = gap / max(float(np.linalg.norm(gap)), 1e-9) * model.max_speed
    return (desired - v) * 1e3, waypoint


def agent_input(
    model: AgentModel,
    policy: AgentPolicy,
    time: float,
    state: np.ndarray,
    robot_state: np.ndarray,
    waypoint: int,
    start: np.ndarray,
    h: float,
) -> tuple[np.ndarray, int]:
    """The acceleration the agent applies over the period ``[time, time + h]``: its
    controller's :func:`propose`, made admissible by :func:`filter_input`; and the patrol's
    next waypoint index."""
    wish, waypoint = propose(model, policy, time, state, robot_state, waypoint, start)
    return filter_input(model, state, wish, h), waypoint


def filter_input(model: AgentModel, state: np.ndarray, proposal: np.ndarray, h: float):
    """The admissible acceleration closest in spirit to ``proposal`` (module docstring).

    Args:
        model: the agent's bounds.
        state: (6,) the true state, within the bounds (speed <= v_max, position in Z and able
            to stop inside it).
        proposal: (3,) the controller's acceleration.
        h: the zero-order-hold period (s).
    """
    a, vmax = model.max_acceleration, model.max_speed
    p, v = np.asarray(state[:3], float), np.asarray(state[3:], float)
    u = np.clip(np.asarray(proposal, dtype=float), -a, a)
    after = v + u * h
    if np.linalg.norm(after) > vmax:
        target = after * (vmax / np.linalg.norm(after))
        u = np.clip((target - v) / h, -a, a)
        low, high = 0.0, 1.0
        if np.linalg.norm(v + u * h) > vmax:
            for _ in range(50):  # alpha = 0 keeps |v| <= vmax; bisect the largest safe alpha
                middle = 0.5 * (low + high)
                if np.linalg.norm(v + middle * u * h) <= vmax:
                    low = middle
                else:
                    high = middle
            u = low * u
    zone = model.confinement
    if zone is not None:
        ok = _stays_inside(p, v, u, a, h, zone.lower, zone.upper)
        brake = np.clip(-v / h, -a, a)
        u = np.where(ok, u, brake)
    return u


def _braking_extent(p: np.ndarray, v: np.ndarray, a: np.ndarray, h: float):
    """Per axis, the lowest and highest positions while braking from ``(p, v)`` to rest."""
    low, high = p.copy(), p.copy()
    pos, vel = p.copy(), v.copy()
    for _ in range(10_000):
        if not np.any(vel != 0.0):
            break
        u = np.clip(-vel / h, -a, a)
        pos = pos + vel * h + 0.5 * u * h * h  # braking never reverses: monotone per step
        vel = np.where(np.abs(vel) <= a * h, 0.0, vel + u * h)
        low, high = np.minimum(low, pos), np.maximum(high, pos)
    return low, high


def _stays_inside(p, v, u, a, h, lower, upper) -> np.ndarray:
    """Per axis: the step under ``u`` and braking afterwards keep the position in bounds."""
    end_p = p + v * h + 0.5 * u * h * h
    end_v = v + u * h
    low, high = np.minimum(p, end_p), np.maximum(p, end_p)
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = np.where(u != 0.0, -v / u, -1.0)
    inside = (vertex > 0.0) & (vertex < h)
    peak = np.where(inside, p + v * vertex + 0.5 * u * vertex * vertex, p)
    low, high = np.minimum(low, peak), np.maximum(high, peak)
    brake_low, brake_high = _braking_extent(end_p, end_v, a, h)
    low, high = np.minimum(low, brake_low), np.maximum(high, brake_high)
    return (low >= lower) & (high <= upper)


def can_stop_inside(model: AgentModel, state, h: float) -> bool:
    """Whether braking from ``state`` keeps the agent inside Z (True without Z)."""
    zone = model.confinement
    if zone is None:
        return True
    state = np.asarray(state, dtype=float)
    low, high = _braking_extent(state[:3], state[3:], model.max_acceleration, h)
    return bool(np.all(low >= zone.lower) and np.all(high <= zone.upper))
