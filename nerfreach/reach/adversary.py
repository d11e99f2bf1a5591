"""The worst corners of the error boxes W and E0 against the nearest obstacle.

A campaign's adversarial error model (``errors: adversarial``) replaces the random errors
inside W and E0 by the corner that does the most harm at each tick. With ``d`` the unit
direction from the robot's true position to the nearest point of its nearest C-space
obstacle ``C_i = O_i ⊕ (−S)`` (deeper into it when the robot is already inside):

- actuation: the corner of W that maximizes ``d · w``, the push toward the obstacle;
- estimation: the corner of E0 that minimizes ``d · n_p`` and ``d · n_v``, with
  ``x̂ = x + n``: the measured position is displaced away from the obstacle and the measured
  velocity's component toward it is the smallest, so the approach is hidden.

Both objectives are linear in the error, so the box's optimum is the corner
``± sign(d) ⊙ half_widths`` (an axis with ``d_i = 0`` takes ``+``, or ``−`` for the
estimation corner: any corner is optimal there). The distance ``f`` to a convex set is convex
and, outside it, differentiable with gradient ``−d``; its curvature is at most ``1 / f``.
So for a displacement ``δ`` from a corner the push toward the obstacle also gives the
smallest resulting distance over all corners up to ``|δ|² / (2 (f − |δ|))``, and the
estimation corner the largest measured distance up to the same term (the tests check both
against every corner of the box).

The nearest obstacle is found with the geometry core's distance query
(:func:`nerfreach.geometry.nearest_point`, coal in 3-D), after a bounding-box prefilter.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, nearest_point

__all__ = [
    "ERROR_MODELS",
    "ErrorModel",
    "NearestObstacle",
    "ObstacleProximity",
    "adversarial_actuation_error",
    "adversarial_estimation_error",
    "corner_toward",
]

ErrorModel = Literal["random", "adversarial"]
"""A simulated error model: "random" (seeded, uniform inside W and E0) or "adversarial"
(the corners of this module)."""

ERROR_MODELS: tuple[str, ...] = get_args(ErrorModel)
"""The values of :data:`ErrorModel`."""


@dataclass(frozen=True)
class NearestObstacle:
    """The nearest C-space obstacle to a position."""

    index: int
    """Its index in the obstacle list (-1 when there is none)."""

    distance: float
    """Signed distance from the position to it (m): negative inside (minus the depth to the
    nearest facet plane), inf when there is none."""

    direction: np.ndarray
    """(n,) unit vector from the position toward it (into it when inside); zeros when there
    is no obstacle."""


def corner_toward(direction: np.ndarray, half_widths: np.ndarray) -> np.ndarray:
    """The corner of the centred box ``[−h, h]`` that maximizes ``direction · w``.

    Args:
        direction: (n,) any vector.
        half_widths: (n,) the box's half widths (>= 0).

    Returns:
        ``sign(direction) ⊙ half_widths``, with ``+`` on the axes where ``direction`` is 0.
    """
    direction = np.asarray(direction, dtype=float)
    half_widths = np.asarray(half_widths, dtype=float)
    return np.where(direction < 0.0, -half_widths, half_widths)


class ObstacleProximity:
    """The nearest of a fixed list of C-space obstacles to a query position.

    Each obstacle's axis-aligned bounding box gives a lower bound on its distance; exact
    distances are computed in the order of these bounds until the next bound cannot beat
    the best distance found.

    Args:
        obstacles: the C-space obstacles (polytopes of one dimension).
    """

    def __init__(self, obstacles: Sequence[Polytope]) -> None:
        self._obstacles = list(obstacles)
        dims = {obstacle.dim for obstacle in self._obstacles}
        if len(dims) > 1:
            raise NerfreachError(f"obstacles: expected one dimension, got {sorted(dims)}")
        if self._obstacles:
            self._lower = np.array([o.vertices.min(axis=0) for o in self._obstacles])
            self._upper = np.array([o.vertices.max(axis=0) for o in self._obstacles])

    @property
    def obstacles(self) -> list[Polytope]:
        """The obstacles (a new list)."""
        return list(self._obstacles)

    def nearest(self, position: np.ndarray) -> NearestObstacle:
        """The nearest obstacle to ``position`` and the direction toward it."""
        position = np.asarray(position, dtype=float).reshape(-1)
        if not self._obstacles:
            return NearestObstacle(-1, np.inf, np.zeros_like(position))
        gaps = np.maximum(self._lower - position, 0.0) + np.maximum(position - self._upper, 0.0)
        bounds = np.linalg.norm(gaps, axis=1)
        best_index, best_distance, best_point = -1, np.inf, position
        for index in np.argsort(bounds, kind="stable").tolist():
            if bounds[index] >= best_distance:
                break
            obstacle = self._obstacles[index]
            slack = obstacle.A @ position - obstacle.b
            if float(slack.max()) <= 0.0:  # inside: the deepest wins, toward the interior
                facet = int(np.argmax(slack))
                depth = float(slack[facet])
                if depth < best_distance:
                    best_index, best_distance = index, depth
                    best_point = position - obstacle.A[facet]
                continue
            point = nearest_point(position, obstacle)
            value = float(np.linalg.norm(point - position))
            if value < best_distance:
                best_index, best_distance, best_point = index, value, point
        offset = best_point - position
        norm = float(np.linalg.norm(offset))
        direction = offset / norm if norm > 0.0 else np.zeros_like(position)
        return NearestObstacle(best_index, best_distance, direction)


def adversarial_actuation_error(
    position: np.ndarray, proximity: ObstacleProximity, half_widths: np.ndarray
) -> np.ndarray:
    """The corner of W (half widths ``half_widths``) that pushes toward the nearest obstacle.

    Args:
        position: (n,) the robot's true position.
        proximity: the C-space obstacles.
        half_widths: (n,) the half widths of W as simulated.

    Returns:
        (n,) the actuation error w.
    """
    return corner_toward(proximity.nearest(position).direction, half_widths)


def adversarial_estimation_error(
    state: np.ndarray,
    proximity: ObstacleProximity,
    position_half_widths: np.ndarray,
    velocity_half_widths: np.ndarray,
) -> np.ndarray:
    """The corner of E0 that hides the approach to the nearest obstacle.

    Args:
        state: (2n,) the robot's true state ``[p; v]``.
        proximity: the C-space obstacles.
        position_half_widths: (n,) the half widths of E0's position part as simulated.
        velocity_half_widths: (n,) those of its velocity part.

    Returns:
        (2n,) the measurement error n (``x̂ = x + n``): the position part displaces the
        measured position away from the obstacle, the velocity part lowers the measured
        speed toward it.
    """
    state = np.asarray(state, dtype=float).reshape(-1)
    half = state.size // 2
    direction = proximity.nearest(state[:half]).direction
    return np.concatenate(
        [-corner_toward(direction, position_half_widths),
         -corner_toward(direction, velocity_half_widths)]
    )  # fmt: skip
