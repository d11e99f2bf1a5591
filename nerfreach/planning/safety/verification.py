"""Independent clearance check of an executed trajectory (not the planner's own view).

Usage::

    from nerfreach.planning.safety.verification import check_clearance

    report = check_clearance(times, positions, velocities, inputs, body, obstacles)
    report.min_clearance_m, report.collisions, report.per_obstacle_min_m
    metrics.update(report.to_dict())            # JSON-ready scalars and lists

Between the samples the double integrator with zero-order-hold input is integrated exactly:
on ``[t_k, t_{k+1})`` the position is ``p(t) = p_k + v_k s + u_k s^2 / 2`` with
``s = t − t_k`` (pass the applied acceleration, actuation error included, when it is known;
``max_integration_gap_m`` reports how far this extrapolation lands from the next recorded
position). At ``dense_factor`` points per interval the exact Euclidean distance between the
robot body translated to ``p(t)`` and every obstacle is computed by coal
(:func:`nerfreach.geometry.translated_distance`: the hulls are built once, each pose is a
transform). Two lower bounds cull the pairs that
cannot change a minimum or be a collision: the largest separation along a set of directions
and, once a pair has been evaluated, the 1-Lipschitz bound ``d(t') >= d(t) − |p(t') − p(t)|``.

**Certificate between the samples.** The distance is 1-Lipschitz in the position, so over a
gap ``[a, a + Δ]`` between dense times it is at least each of

* ``d(a) − |v(a)| Δ − |u| Δ² / 2`` and ``d(a + Δ) − |v(a + Δ)| Δ − |u| Δ² / 2`` (the exact
  displacement bound of ``p(t)`` from either end), and
* ``(d(a) + d(a + Δ) − V Δ) / 2`` with ``V = max(|v(a)|, |v(a + Δ)|)``, the largest speed on
  the gap (``|v(t)|`` is convex in t since ``v`` is affine), and
* once exact: ``d(a) + min_s g . (p(a + s) − p(a))`` (and the same from the other end), with
  ``g = (x − y) / d`` the gradient at the closest points: the distance of the translated
  body is the distance of a point to the convex C-space obstacle, a convex function of the
  position, so its tangent plane is below it everywhere (exact when sliding along a face).

Gaps whose bound is at most ``max(contact_tolerance, best − clearance_resolution)`` are
bisected, with exact distances at the new times, until the bound clears it, a contact is
found, or the piece is shorter than ``min_gap_s`` (counted in ``uncertified_gaps``). So, when
``uncertified_gaps == 0``: ``collisions == 0`` proves the continuous trajectory stays clear of
every obstacle, and the true minimum distance lies in
``[min_clearance_lower_m, min_clearance_m]``, an interval at most ``clearance_resolution``
wide (``min_clearance_m`` is attained at ``min_clearance_time_s``).
``sample_clearance_m`` (exact, at the recorded samples) is for plots;
``dense_clearances=True`` adds the exact nearest distance at every dense time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, axis_directions, cspace_obstacle
from nerfreach.planning.safety.clearance_bounds import (
    dense_motion,
    distance_and_gradient,
    gap_bound,
    lower_bounds,
    nearest,
    tangent_bound,
    vertex_support,
)

__all__ = ["ClearanceReport", "check_clearance", "dense_trajectory"]


@dataclass(frozen=True, eq=False)
class ClearanceReport:
    """Result of :func:`check_clearance`. Distances in metres; ``inf`` when no obstacles."""

    min_clearance_m: float
    """Smallest body-obstacle distance over all dense times (0 when touching/overlapping)."""

    collisions: int
    """Dense samples at which some obstacle is at distance <= contact tolerance, plus gaps
    between two clear dense samples in which the certificate found such a contact."""

    collision_intervals: int
    """Number of contiguous runs of colliding dense samples and gaps."""

    per_obstacle_min_m: np.ndarray
    """(M,) smallest distance to each obstacle."""

    closest_obstacle: int
    """Index of the obstacle at ``min_clearance_m`` (-1 when there are no obstacles)."""

    min_clearance_time_s: float
    """Time of ``min_clearance_m``."""

    dense_times: np.ndarray
    """(D,) the dense times."""

    dense_positions: np.ndarray
    """(D, 3) positions at the dense times."""

    sample_times: np.ndarray
    """(K,) the recorded sample times."""

    sample_clearance_m: np.ndarray
    """(K,) exact distance to the nearest obstacle at each recorded sample (for plots)."""

    dense_clearance_m: np.ndarray | None
    """(D,) exact distance to the nearest obstacle at each dense time, when asked for."""

    max_penetration_m: float
    """Largest penetration depth of the body's position into a C-space obstacle (0 if none)."""

    max_integration_gap_m: float
    """Largest |p_k + v_k h + u_k h^2/2 − p_{k+1}|: how well the samples fit the model."""

    arena_violations: int = 0
    """Dense samples at which the body leaves the arena (when an arena was given), plus gaps
    between two inside samples in which it leaves and comes back (exact: quadratic motion)."""

    max_arena_violation_m: float = 0.0
    """Largest facet violation of the arena by the body over the continuous trajectory."""

    min_clearance_lower_m: float = np.inf
    """Certified lower bound on the distance over the continuous trajectory (0 in contact)."""

    uncertified_gaps: int = 0
    """Gap pieces shorter than ``min_gap_s`` whose bound still allowed contact (0: proof)."""

    certificate_evaluations: int = 0
    """Exact distances evaluated between the dense samples by the certificate."""

    def to_dict(self) -> dict:
        """JSON-ready summary (``inf`` becomes ``None``)."""

        def finite(value: float):
            return float(value) if np.isfinite(value) else None

        return {
            "min_clearance_m": finite(self.min_clearance_m),
            "collisions": int(self.collisions),
            "collision_intervals": int(self.collision_intervals),
            "per_obstacle_min_m": [finite(value) for value in self.per_obstacle_min_m],
            "closest_obstacle": int(self.closest_obstacle),
            "min_clearance_time_s": finite(self.min_clearance_time_s),
            "max_penetration_m": float(self.max_penetration_m),
            "max_integration_gap_m": float(self.max_integration_gap_m),
            "arena_violations": int(self.arena_violations),
            "max_arena_violation_m": float(self.max_arena_violation_m),
            "dense_samples": int(len(self.dense_times)),
            "min_clearance_lower_m": finite(self.min_clearance_lower_m),
            "uncertified_gaps": int(self.uncertified_gaps),
            "certificate_evaluations": int(self.certificate_evaluations),
        }


def _as_array(name: str, value, shape_tail: tuple[int, ...]) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise NerfreachError(f"{name}: expected an array of numbers") from None
    if array.ndim != 1 + len(shape_tail) or array.shape[1:] != shape_tail:
        expected = "(K,)" if not shape_tail else f"(K, {', '.join(map(str, shape_tail))})"
        raise NerfreachError(f"{name}: expected shape {expected}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise NerfreachError(f"{name}: expected finite values")
    return array


def dense_trajectory(
    times, positions, velocities, inputs, dense_factor: int = 10
) -> tuple[np.ndarray, np.ndarray, float]:
    """Dense times and exact ZOH double-integrator positions between the samples.

    Args:
        times: (K,) strictly increasing sample times.
        positions: (K, 3) positions p_k.
        velocities: (K, 3) velocities v_k.
        inputs: (K, 3) or (K−1, 3) accelerations u_k held on [t_k, t_{k+1}) (a last row,
            if any, is not used).
        dense_factor: Points per interval (>= 1).

    Returns:
        (dense_times (D,), dense_positions (D, 3), max_integration_gap_m) with
        D = (K−1) dense_factor + 1.
    """
    times = _as_array("times", times, ())
    positions = _as_array("positions", positions, (3,))
    velocities = _as_array("velocities", velocities, (3,))
    inputs = _as_array("inputs", inputs, (3,))
    count = len(times)
    if count < 1:
        raise NerfreachError("times: expected at least one sample")
    if len(positions) != count or len(velocities) != count:
        raise NerfreachError(
            f"positions/velocities: expected {count} rows like times, got "
            f"{len(positions)} and {len(velocities)}"
        )
    if len(inputs) not in (count, count - 1):
        raise NerfreachError(f"inputs: expected {count} or {count - 1} rows, got {len(inputs)}")
    if isinstance(dense_factor, bool) or int(dense_factor) != dense_factor or dense_factor < 1:
        raise NerfreachError(f"dense_factor: expected an integer >= 1, got {dense_factor!r}")
    dense_factor = int(dense_factor)
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        raise NerfreachError("times: expected strictly increasing sample times")
    if count == 1:
        return times.copy(), positions.copy(), 0.0
    fractions = np.arange(dense_factor) / dense_factor  # (F,)
    offsets = steps[:, None] * fractions[None, :]  # (K-1, F)
    held = inputs[: count - 1]
    dense = (
        positions[:-1, None, :]
        + velocities[:-1, None, :] * offsets[..., None]
        + 0.5 * held[:, None, :] * offsets[..., None] ** 2
    ).reshape(-1, 3)
    dense_times = (times[:-1, None] + offsets).reshape(-1)
    dense_positions = np.vstack([dense, positions[-1:]])
    dense_times = np.concatenate([dense_times, times[-1:]])
    predicted = positions[:-1] + velocities[:-1] * steps[:, None] + 0.5 * held * steps[:, None] ** 2
    gap = float(np.max(np.linalg.norm(predicted - positions[1:], axis=1)))
    return dense_times, dense_positions, gap


def check_clearance(
    times,
    positions,
    velocities,
    inputs,
    body: Polytope,
    obstacles: list[Polytope],
    dense_factor: int = 10,
    contact_tolerance: float = 1e-9,
    arena: Polytope | None = None,
    dense_clearances: bool = False,
    clearance_resolution: float = 1e-4,
    min_gap_s: float = 1e-9,
) -> ClearanceReport:
    """Exact distances of the translated body to every obstacle, certified between samples.

    Args:
        times: (K,) sample times, strictly increasing.
        positions: (K, 3) positions p_k of the body frame origin.
        velocities: (K, 3) velocities v_k.
        inputs: (K, 3) or (K−1, 3) accelerations u_k applied on [t_k, t_{k+1}).
        body: The robot body in its own frame (the body at p is ``body.translate(p)``).
        obstacles: World-frame obstacles.
        dense_factor: Dense points per sample interval.
        contact_tolerance: A distance at or below this counts as a collision.
        arena: When given, also counts the dense samples at which the body leaves it.
        dense_clearances: Also compute the exact nearest-obstacle distance at every dense
            time (``dense_clearance_m``); the minima and collisions are exact either way.
        clearance_resolution: Width (m) to which the certificate brackets the continuous
            minimum distance (``min_clearance_lower_m`` .. ``min_clearance_m``).
        min_gap_s: Shortest gap piece the certificate bisects into.

    Returns:
        The :class:`ClearanceReport`.

    Raises:
        NerfreachError: inconsistent shapes, non-finite values, non-increasing times, a
            resolution or gap that is not positive.
    """
    dense_times, dense_positions, gap = dense_trajectory(
        times, positions, velocities, inputs, dense_factor
    )
    for name, value in (("clearance_resolution", clearance_resolution), ("min_gap_s", min_gap_s)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0.0):
            raise NerfreachError(f"{name}: expected a positive number, got {value!r}")
    dense_velocities, dense_inputs = dense_motion(
        times, velocities, inputs, dense_times, int(dense_factor)
    )
    obstacles = list(obstacles)
    sample_count, obstacle_count = len(dense_times), len(obstacles)
    if body.dim != 3 or any(obstacle.dim != 3 for obstacle in obstacles):
        raise NerfreachError("body/obstacles: expected 3-D polytopes")
    extra = axis_directions(3)
    bounds = np.empty((obstacle_count, sample_count))
    for index, obstacle in enumerate(obstacles):
        bounds[index] = lower_bounds(dense_positions, body, obstacle, extra)
    exact = np.full((obstacle_count, sample_count), np.nan)

    gradients: dict[tuple[int, int], np.ndarray | None] = {}

    def distance_at(obstacle_index: int, position: np.ndarray):
        return distance_and_gradient(body, obstacles[obstacle_index], position)

    def evaluate(obstacle_index: int, sample: int) -> float:
        value = exact[obstacle_index, sample]
        if np.isnan(value):
            value, gradients[obstacle_index, sample] = distance_at(
                obstacle_index, dense_positions[sample]
            )
            exact[obstacle_index, sample] = value
            # The distance is 1-Lipschitz in the position: tighten the other samples' bounds.
            reach = value - np.linalg.norm(dense_positions - dense_positions[sample], axis=1)
            np.maximum(bounds[obstacle_index], reach, out=bounds[obstacle_index])
            bounds[obstacle_index, sample] = value
        return float(value)

    # The nearest obstacle at each recorded sample (exact values in order of the lower
    # bounds, stopping once the next bound cannot beat the best exact value). These also
    # tighten the bounds of the dense samples between them.
    sample_indices = np.arange(0, sample_count, dense_factor)
    sample_clearance = nearest(sample_indices, bounds, evaluate)

    # Collisions: every pair whose lower bound does not exclude contact is evaluated exactly.
    for obstacle_index in range(obstacle_count):
        for candidate in np.nonzero(bounds[obstacle_index] <= contact_tolerance)[0].tolist():
            if bounds[obstacle_index, candidate] <= contact_tolerance:
                evaluate(obstacle_index, candidate)

    # Per-obstacle minima over the dense samples: exact values in increasing order of that
    # obstacle's bounds, until the smallest remaining bound is no better than the best value.
    per_obstacle = np.full(obstacle_count, np.inf)
    per_obstacle_time = np.full(obstacle_count, np.inf)
    for obstacle_index in range(obstacle_count):
        known = exact[obstacle_index]
        best = float(np.nanmin(known)) if np.any(~np.isnan(known)) else np.inf
        while True:
            pending = np.where(np.isnan(known), bounds[obstacle_index], np.inf)
            sample = int(np.argmin(pending))
            if pending[sample] >= best:
                break
            best = min(best, evaluate(obstacle_index, sample))
        per_obstacle[obstacle_index] = best
        if np.isfinite(best):
            known = np.where(np.isnan(exact[obstacle_index]), np.inf, exact[obstacle_index])
            per_obstacle_time[obstacle_index] = dense_times[int(np.argmin(known))]

    colliding_pairs = ~np.isnan(exact) & (np.nan_to_num(exact, nan=np.inf) <= contact_tolerance)
    colliding = colliding_pairs.any(axis=0)

    # Certificate between the dense samples (module docstring).
    gap_colliding = np.zeros(max(sample_count - 1, 0), dtype=bool)
    lower_bound = float(per_obstacle.min()) if obstacle_count else np.inf
    uncertified = 0
    evaluations = 0
    if obstacle_count and sample_count > 1:
        best = float(per_obstacle.min())
        widths = np.diff(dense_times)
        speeds = np.linalg.norm(dense_velocities, axis=1)
        accels = np.linalg.norm(dense_inputs[:-1], axis=1)
        gap_bounds = gap_bound(
            bounds[:, :-1], bounds[:, 1:], speeds[:-1], speeds[1:], accels, widths
        )
        skip = colliding[:-1] | colliding[1:]  # counted at a sample already
        suspect = gap_bounds <= max(contact_tolerance, best - clearance_resolution)
        if np.any(~suspect):
            lower_bound = min(lower_bound, float(gap_bounds[~suspect].min()))
        for obstacle_index, gap_index in zip(*np.nonzero(suspect), strict=True):
            if skip[gap_index] or gap_colliding[gap_index]:
                continue
            o, j = int(obstacle_index), int(gap_index)
            start = dense_times[j]
            p0, v0, u0 = dense_positions[j], dense_velocities[j], dense_inputs[j]
            accel = float(accels[j])
            d_start, d_stop = evaluate(o, j), evaluate(o, j + 1)
            stack = [(0.0, float(widths[j]), d_start, gradients[o, j], d_stop, gradients[o, j + 1])]
            while stack:
                left, right, d_left, g_left, d_right, g_right = stack.pop()
                width = right - left
                v_left, v_right = v0 + u0 * left, v0 + u0 * right
                bound = max(
                    float(
                        gap_bound(
                            d_left,
                            d_right,
                            float(np.linalg.norm(v_left)),
                            float(np.linalg.norm(v_right)),
                            accel,
                            width,
                        )
                    ),
                    tangent_bound(d_left, g_left, v_left, u0, width),
                    tangent_bound(d_right, g_right, -v_right, u0, width),
                )
                target = max(contact_tolerance, best - clearance_resolution)
                if bound > target:
                    lower_bound = min(lower_bound, bound)
                    continue
                if width <= min_gap_s:
                    lower_bound = min(lower_bound, max(bound, 0.0))
                    if bound <= contact_tolerance:
                        uncertified += 1
                    continue
                middle = (left + right) / 2.0
                position = p0 + v0 * middle + 0.5 * u0 * middle * middle
                d_middle, g_middle = distance_at(o, position)
                evaluations += 1
                if d_middle < per_obstacle[o]:
                    per_obstacle[o], per_obstacle_time[o] = d_middle, start + middle
                best = min(best, d_middle)
                if d_middle <= contact_tolerance:
                    gap_colliding[j] = True
                    lower_bound = 0.0
                    break
                stack.append((middle, right, d_middle, g_middle, d_right, g_right))
                stack.append((left, middle, d_left, g_left, d_middle, g_middle))
        if colliding.any():
            lower_bound = 0.0
        lower_bound = min(lower_bound, float(per_obstacle.min()))

    dense_clearance = None
    if dense_clearances:
        dense_clearance = nearest(np.arange(sample_count), bounds, evaluate)

    # Events in time order: sample 0, gap 0, sample 1, ... (gaps only between clear samples).
    events = np.zeros(2 * sample_count - 1, dtype=bool)
    events[0::2] = colliding
    events[1::2] = gap_colliding | (colliding[:-1] & colliding[1:])
    collisions = int(colliding.sum() + gap_colliding.sum())
    intervals = int(np.sum(events[1:] & ~events[:-1]) + (1 if events[:1].any() else 0))
    penetration = 0.0
    for obstacle_index in np.nonzero(colliding_pairs.any(axis=1))[0].tolist():
        region = cspace_obstacle(obstacles[int(obstacle_index)], body)
        for colliding_sample in np.nonzero(colliding_pairs[obstacle_index])[0].tolist():
            depth = -float(np.max(region.A @ dense_positions[colliding_sample] - region.b))
            penetration = max(penetration, depth)

    if obstacle_count:
        closest = int(np.argmin(per_obstacle))
        min_clearance = float(per_obstacle[closest])
        min_time = float(per_obstacle_time[closest])
    else:
        min_clearance, closest, min_time = np.inf, -1, np.inf

    arena_violations, max_arena_violation = 0, 0.0
    if arena is not None:
        A = np.asarray(arena.A, dtype=float)
        reach = vertex_support(np.asarray(body.vertices, dtype=float), A)
        offsets = reach - np.asarray(arena.b, dtype=float)
        worst = (dense_positions @ A.T + offsets).max(axis=1)
        arena_violations = int(np.sum(worst > contact_tolerance))
        max_arena_violation = float(max(0.0, worst.max()))
        if sample_count > 1:
            # Between the dense samples a . p(t) is a quadratic in s: its exact maximum per
            # gap and facet is at an end or at the vertex s* = -(a . v) / (a . u).
            gap_width = np.diff(dense_times)[:, None]
            slope = dense_velocities[:-1] @ A.T
            curvature = dense_inputs[:-1] @ A.T
            with np.errstate(divide="ignore", invalid="ignore"):
                vertex = np.where(curvature < 0.0, -slope / curvature, -1.0)
            inside = (vertex > 0.0) & (vertex < gap_width)
            peak = np.where(inside, slope * vertex + 0.5 * curvature * vertex**2, 0.0)
            gap_worst = (dense_positions[:-1] @ A.T + offsets + peak).max(axis=1)
            clear_ends = (worst[:-1] <= contact_tolerance) & (worst[1:] <= contact_tolerance)
            arena_violations += int(np.sum(clear_ends & (gap_worst > contact_tolerance)))
            max_arena_violation = max(max_arena_violation, float(gap_worst.max()))

    return ClearanceReport(
        min_clearance_m=min_clearance,
        collisions=collisions,
        collision_intervals=intervals,
        per_obstacle_min_m=per_obstacle,
        closest_obstacle=closest,
        min_clearance_time_s=min_time,
        dense_times=dense_times,
        dense_positions=dense_positions,
        sample_times=dense_times[sample_indices],
        sample_clearance_m=sample_clearance,
        dense_clearance_m=dense_clearance,
        max_penetration_m=penetration,
        max_integration_gap_m=gap,
        arena_violations=arena_violations,
        max_arena_violation_m=max_arena_violation,
        min_clearance_lower_m=lower_bound,
        uncertified_gaps=uncertified,
        certificate_evaluations=evaluations,
    )
