"""The corridor MPC's carrot distance along the route (mode "corridor", DESIGN §6b).

The carrot is the route point a lookahead beyond the robot's progress along the route; the
MPC's goal terms pull toward it (``MpcProblem``). These are the pure parts: the base
lookahead, the reach at full speed, and the lookahead that grows toward that reach where the
route ahead is straight.
"""

from __future__ import annotations

import numpy as np

from nerfreach.planning.paths.route import Route
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "STRAIGHT_ROUTE_TOLERANCE",
    "corridor_full_speed_reach",
    "corridor_lookahead",
    "straight_lookahead",
]


def corridor_lookahead(settings: MpcSettings) -> float:
    """Carrot distance along the route in mode "corridor": the farthest a plan can end from
    its start (rest to rest, per-axis bounds, along a diagonal),
    ``√3 min(v_max T, (u_max − w_max) T²/4)`` with ``T = N h``, so that the carrot stays at
    the edge of the plan's reach and the robot keeps its speed along the route."""
    T = settings.duration
    reach = min(settings.max_speed * T, settings.nominal_acceleration * T * T / 4.0)
    return float(np.sqrt(3.0)) * reach


def corridor_full_speed_reach(settings: MpcSettings) -> float:
    """The farthest a plan can end from its start along a diagonal when it starts at full
    speed: cruise, then brake to rest, ``√3 (v T − v²/(2a))`` with ``v = min(v_max, a T)``,
    ``a = u_max − w_max`` and ``T = N h`` (at least ``corridor_lookahead``)."""
    T, a = settings.duration, settings.nominal_acceleration
    speed = min(settings.max_speed, a * T)
    reach = float(np.sqrt(3.0)) * (speed * T - speed * speed / (2.0 * a))
    return max(reach, corridor_lookahead(settings))


STRAIGHT_ROUTE_TOLERANCE = 0.3
"""How far (m) the route between the progress point and the carrot may stray from their chord
for the carrot to move beyond the base lookahead (``straight_lookahead``)."""


def straight_lookahead(
    route: Route, start_arc: float, covered: float, base: float, longest: float
) -> float:
    """The carrot distance: the base ``corridor_lookahead``, extended toward the reach
    at full speed (``corridor_full_speed_reach``) for as long as the route ahead stays
    within ``STRAIGHT_ROUTE_TOLERANCE`` of the chord from the progress point to the
    carrot. With the base distance a rest-to-rest plan to the carrot cruises below
    ``max_speed`` along a diagonal; on a straight stretch the longer one lets it keep full
    speed, and before a corner the base one keeps the carrot from cutting it. Five longer
    distances up to the full-speed reach are tried at once; the longest one whose
    shorter ones all pass is kept.

    Args:
        route: the corridor's route.
        start_arc: the progress along it (arc length, m).
        covered: the arc length up to which the regions cover it.
        base: ``corridor_lookahead`` of the settings.
        longest: ``corridor_full_speed_reach`` of the settings.
    """
    knots, waypoints = route.arc_lengths, route.waypoints
    if longest <= base or len(waypoints) < 2 or start_arc >= covered:
        return base
    lookaheads = np.linspace(base, longest, 6)[1:]  # (L,)
    end_arcs = np.minimum(start_arc + lookaheads, covered)
    anchors = np.concatenate([[start_arc], end_arcs])
    points = route.point_at(anchors)
    start, chords = points[0], points[1:] - points[0]  # (3,), (L, 3)
    # Waypoints strictly inside each stretch: distance to that stretch's chord.
    ahead = (knots > start_arc) & (knots < end_arcs[-1])
    inner, inner_arcs = waypoints[ahead] - start, knots[ahead]  # (K, 3), (K,)
    squared = np.maximum(np.einsum("ld,ld->l", chords, chords), 1e-12)
    along = np.clip(inner @ chords.T / squared, 0.0, 1.0)  # (K, L)
    gaps = inner[:, None, :] - along[:, :, None] * chords[None, :, :]  # (K, L, 3)
    deviation = np.linalg.norm(gaps, axis=2)
    deviation[inner_arcs[:, None] >= end_arcs[None, :]] = 0.0  # beyond that stretch
    passing = deviation.max(axis=0, initial=0.0) <= STRAIGHT_ROUTE_TOLERANCE  # (L,)
    # Stop at the first failure, and at the first stretch that reaches the covered end.
    count = int(np.argmin(passing)) if not passing.all() else len(lookaheads)
    reaching = np.flatnonzero(end_arcs[:count] >= covered)
    if len(reaching):
        count = int(reaching[0]) + 1
    return float(lookaheads[count - 1]) if count else base
