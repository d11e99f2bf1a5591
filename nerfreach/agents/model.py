"""An agent: a moving obstacle with a shape, bounded dynamics and a measured state (DESIGN §6c).

An agent ``j`` is a rigid shape ``P_j`` (a polytope in its own frame, origin at the agent's
position) translating as a double integrator ``p'' = u`` with the acceleration in a box
``|u_i| <= a_i`` and the speed bounded, ``|v| <= v_max`` (Euclidean). Its state is measured
as ``x_hat = x + n`` with ``n`` in the box ``|n_i| <= e_i`` (positions then velocities). It may
be confined to a box ``Z_j`` of positions (a lane, a patrol zone, a conveyor belt's span).

"Within its declared bounds" (the premise of every guarantee) means: the true acceleration
stays in the box, the true speed stays under ``v_max``, the true position stays in ``Z_j``
when one is declared, and every measurement error stays in its box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.reach import Box

__all__ = ["AgentModel", "check_agent_start"]


@dataclass(frozen=True, eq=False)
class AgentModel:
    """The declared bounds of one agent: what the planner may assume about it.

    Attributes:
        name: used in error messages and outputs (e.g. ``"agents[0]"``).
        shape: P, a 3-D polytope in the agent's frame (origin at its position).
        max_acceleration: (3,) half widths ``a_i > 0`` of the acceleration box, m/s².
        max_speed: ``v_max > 0``, the bound on the Euclidean speed ``|v|``, m/s.
        measurement_error: (6,) half widths ``>= 0`` of the measurement error box,
            positions (m) then velocities (m/s).
        confinement: Z, a :class:`~nerfreach.reach.Box` of positions the agent never
            leaves, or None (unconfined: the planner then gives passive safety only).
    """

    name: str
    shape: Polytope
    max_acceleration: np.ndarray
    max_speed: float
    measurement_error: np.ndarray
    confinement: Box | None = None

    def __post_init__(self) -> None:
        name = self.name
        if not isinstance(self.shape, Polytope) or self.shape.dim != 3:
            raise NerfreachError(f"{name}.shape: expected a 3-D polytope")
        accel = _vector(self.max_acceleration, 3, f"{name}.max_acceleration")
        if np.any(accel <= 0.0):
            raise NerfreachError(
                f"{name}.max_acceleration: expected > 0 m/s^2 on every axis, got {accel.tolist()}"
            )
        speed = float(self.max_speed)
        if not np.isfinite(speed) or speed <= 0.0:
            raise NerfreachError(f"{name}.max_speed: expected a speed > 0 m/s, got {speed!r}")
        error = _vector(self.measurement_error, 6, f"{name}.measurement_error")
        if np.any(error < 0.0):
            raise NerfreachError(
                f"{name}.measurement_error: expected half widths >= 0, got {error.tolist()}"
            )
        if self.confinement is not None:
            if not isinstance(self.confinement, Box) or self.confinement.dim != 3:
                raise NerfreachError(f"{name}.confinement: expected a 3-D Box or None")
        accel.setflags(write=False)
        error.setflags(write=False)
        object.__setattr__(self, "max_acceleration", accel)
        object.__setattr__(self, "max_speed", speed)
        object.__setattr__(self, "measurement_error", error)

    @property
    def confined(self) -> bool:
        """Whether a confinement region Z is declared."""
        return self.confinement is not None

    def measured_box(self, measured_state) -> Box:
        """The states consistent with a measurement: ``x in x_hat (+) (-E)`` (a 6-D Box)."""
        state = _vector(measured_state, 6, f"{self.name}: measured state")
        return Box.from_center(state, self.measurement_error)


def check_agent_start(
    model: AgentModel,
    start_state,
    robot_body: Polytope,
    robot_position,
) -> None:
    """Checks an agent's start against its bounds and the robot's start.

    Raises:
        NerfreachError: one line naming the field: a start speed above ``max_speed``, a
            start outside the confinement region Z, or a start where the agent's shape
            overlaps the robot body at its start position.
    """
    state = _vector(start_state, 6, f"{model.name}.start")
    speed = float(np.linalg.norm(state[3:]))
    if speed > model.max_speed + 1e-12:
        raise NerfreachError(
            f"{model.name}.start.velocity: speed {speed:.4g} m/s exceeds max_speed "
            f"{model.max_speed:.4g} m/s"
        )
    zone = model.confinement
    if zone is not None and not bool(zone.contains(state[:3], tol=0.0)):
        raise NerfreachError(
            f"{model.name}.start.position: {state[:3].tolist()} is outside its confinement "
            f"region [{zone.lower.tolist()}, {zone.upper.tolist()}]"
        )
    gap = separation_gap(model.shape, state[:3], robot_body, np.asarray(robot_position, float))
    if gap <= 0.0:
        raise NerfreachError(
            f"{model.name}.start.position: the agent overlaps the robot at its start "
            f"{np.asarray(robot_position, float).tolist()}"
        )


def separation_gap(shape: Polytope, position, body: Polytope, body_position) -> float:
    """The largest separation of ``shape + position`` and ``body + body_position`` along the
    facet normals of both (> 0: disjoint; <= 0: they overlap or touch, by the separating
    axis theorem for the normals tested, conservatively)."""
    directions = np.vstack([np.asarray(shape.A, float), -np.asarray(body.A, float)])
    shape_reach = np.asarray(shape.support(directions), float) + directions @ position
    body_low = -np.asarray(body.support(-directions), float) + directions @ body_position
    return float(np.max(body_low - shape_reach))


def _vector(value, size: int, name: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise NerfreachError(f"{name}: expected {size} numbers") from None
    if array.size == 1 and size > 1:
        array = np.full(size, float(array[0]))
    if array.shape != (size,) or not np.all(np.isfinite(array)):
        raise NerfreachError(f"{name}: expected {size} finite numbers, got shape {array.shape}")
    return array
