"""The open-loop baseline: a GCS path through Iris regions, timed rest to rest, played blind.

:func:`plan_gcs_open_loop` grows Iris regions of the free C-space and finds the shortest
path through them from the start to the goal's centre with Drake's
``GcsTrajectoryOptimization`` (the same construction as the MPC's optional global guide,
:meth:`nerfreach.planning.paths.guide.GlobalGuide.build`). The path is a polyline whose every
segment lies in one region. Each segment is then flown rest to rest with a discrete
bang-coast-bang profile along it: ``n1`` ticks of acceleration ``a`` along the segment,
``n2`` ticks of coasting, ``n1`` ticks of ``−a``, so that the zero-order-hold double
integrator ends each segment exactly at its end point and at rest, with every input inside
U ⊖ W and every speed within v_max (per axis). The nominal trajectory therefore never leaves
the regions' union (the ZOH positions between ticks stay on the segment).

:class:`OpenLoopPlan` holds the resulting inputs, one per control tick. Played open loop,
the actual robot drifts under the actuation error W; that drift, counted by the independent
clearance check, is what the baseline shows.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.planning.paths.guide import GlobalGuide, GuideSettings

__all__ = ["OpenLoopPlan", "path_corners", "plan_gcs_open_loop", "rest_to_rest_inputs"]


@dataclass(frozen=True)
class OpenLoopPlan:
    """An open-loop input schedule (``inputs[k]`` held on ``[k h, (k+1) h)``)."""

    success: bool
    status: str
    """A short human-readable outcome (why not, on failure)."""
    inputs: np.ndarray
    """(K, 3) accelerations, one per tick; (0, 3) on failure (the robot stays at rest)."""
    time_step: float
    corners: np.ndarray
    """(M, 3) the path's corners, start to goal point ((0, 3) on failure)."""
    regions: int
    """Number of Iris regions."""
    build_s: float
    """Wall time of the regions, the GCS path and the timing (s)."""

    @property
    def duration(self) -> float:
        """Seconds until the schedule ends at rest at the goal point."""
        return len(self.inputs) * self.time_step

    @property
    def path_length(self) -> float:
        """Length of the path (m); 0 on failure."""
        if len(self.corners) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.corners, axis=0), axis=1).sum())

    def input_at(self, tick: int) -> np.ndarray:
        """The input of tick ``tick`` (zero after the schedule)."""
        if 0 <= tick < len(self.inputs):
            return self.inputs[tick].copy()
        return np.zeros(3)


def path_corners(waypoints: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
    """The corners of a polyline: its ends and every point where the direction changes."""
    points = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    if len(points) <= 2:
        return points.copy()
    kept = [points[0]]
    for index in range(1, len(points) - 1):
        before = points[index] - kept[-1]
        after = points[index + 1] - points[index]
        cross = np.linalg.norm(np.cross(before, after))
        scale = np.linalg.norm(before) * np.linalg.norm(after)
        if scale > 0 and (cross > tolerance * scale or np.dot(before, after) < 0):
            kept.append(points[index])
    kept.append(points[-1])
    return np.asarray(kept)


def rest_to_rest_inputs(
    corners: np.ndarray, max_acceleration: float, max_speed: float, time_step: float
) -> np.ndarray:
    """ZOH inputs that fly the polyline through ``corners`` (``(N, n)``, any dimension n: 3-D
    positions or joint angles) rest to rest, segment by segment.

    Per segment of length L and direction d: with ``s = ||d||_∞`` (unit d), the bounds along
    it are ``A = max_acceleration / s`` and ``V = max_speed / s``. ``n1`` ticks of
    ``a d``, ``n2`` of zero, ``n1`` of ``−a d`` cover ``a h² n1 (n1 + n2) = L``; ``n1`` is
    the smallest count that keeps ``a <= A`` without coasting, capped so the top speed
    ``a h n1`` stays within V, and ``n2`` the fewest coasting ticks that keep ``a <= A``.

    Returns:
        ``(K, n)`` inputs; every entry within ``max_acceleration``, every speed within
        ``max_speed`` per axis; the exact ZOH rollout from rest at ``corners[0]`` passes every
        corner at rest and ends at rest at ``corners[-1]``.
    """
    if not (max_acceleration > 0 and max_speed > 0 and time_step > 0):
        raise NerfreachError(
            "rest_to_rest_inputs: expected max_acceleration, max_speed and time_step > 0"
        )
    h = float(time_step)
    inputs: list[np.ndarray] = []
    corners = np.atleast_2d(np.asarray(corners, dtype=float))
    n = corners.shape[1]
    for start, end in zip(corners[:-1], corners[1:], strict=True):
        offset = end - start
        length = float(np.linalg.norm(offset))
        if length <= 0:
            continue
        direction = offset / length
        stretch = float(np.max(np.abs(direction)))
        a_max = max_acceleration / stretch
        v_max = max_speed / stretch
        n1 = max(1, math.ceil(math.sqrt(length / (a_max * h * h)) - 1e-12))
        n1 = min(n1, max(1, math.floor(v_max / (a_max * h) + 1e-12)))
        n2 = max(0, math.ceil(length / (a_max * h * h * n1) - n1 - 1e-12))
        a = length / (h * h * n1 * (n1 + n2))
        step = a * direction
        inputs += [step] * n1 + [np.zeros(n)] * n2 + [-step] * n1
    return np.asarray(inputs, dtype=float).reshape(-1, n)


def plan_gcs_open_loop(
    free_arena,
    cspace_obstacles,
    start: np.ndarray,
    goal_point: np.ndarray,
    *,
    max_acceleration: float,
    max_speed: float,
    time_step: float,
    settings: GuideSettings | None = None,
) -> OpenLoopPlan:
    """The open-loop baseline's plan (never raises for a missing path).

    Args:
        free_arena: Ω ⊖ S (a polytope with ``A``, ``b``, or a ``(lower, upper)`` box).
        cspace_obstacles: C_i = O_i ⊕ (−S).
        start: (3,) the start position (the robot starts at rest).
        goal_point: (3,) a point of the goal set (its centre).
        max_acceleration: per-axis input bound of the schedule (U ⊖ W: u_max − w_max).
        max_speed: per-axis speed bound v_max.
        time_step: the control period h.
        settings: the Iris / GCS settings (default ``GuideSettings(max_speed=max_speed)``).

    Returns:
        The :class:`OpenLoopPlan` (``success`` False with an empty schedule when no path).
    """
    began = time.perf_counter()
    settings = GuideSettings(max_speed=max_speed) if settings is None else settings
    guide = GlobalGuide.build(free_arena, list(cspace_obstacles), start, goal_point, settings)
    if not guide.success:
        return OpenLoopPlan(
            success=False,
            status=guide.status,
            inputs=np.zeros((0, 3)),
            time_step=float(time_step),
            corners=np.zeros((0, 3)),
            regions=guide.num_regions,
            build_s=time.perf_counter() - began,
        )
    corners = path_corners(guide.waypoints)
    inputs = rest_to_rest_inputs(corners, max_acceleration, max_speed, time_step)
    return OpenLoopPlan(
        success=True,
        status=f"path through {guide.num_regions} regions, {len(corners) - 1} segments",
        inputs=inputs,
        time_step=float(time_step),
        corners=corners,
        regions=guide.num_regions,
        build_s=time.perf_counter() - began,
    )
