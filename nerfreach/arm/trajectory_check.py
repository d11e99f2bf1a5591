"""The certified clearance check of an executed joint trajectory.

The trajectory is given at sample times ``t_j`` with the joint angles and an upper bound
``v̄_j`` on every ``|q̇_i(t)|`` over ``[t_j, t_{j+1}]`` (for piecewise-constant acceleration,
the larger of the two end speeds, since q̇ is affine in between). Between samples the centre
of sphere s moves at speed at most ``L_s = Σ_i ρ[s, i] v̄_i``, where ρ bounds the distance to
each joint's axis over the joint box ``q_j ± v̄_j Δt`` that holds the interval
(:func:`~nerfreach.arm.kinematics.box_motion`). With the clearances ``d_j``, ``d_{j+1}`` at
the ends (exact, coal), the sphere is clear at time ``t_j + s`` if ``d_j − L s > 0`` or
``d_{j+1} − L (Δt − s) > 0``, so

    clearance over the interval >= min over s of max(d_j − L s, d_{j+1} − L (Δt − s)),

attained where the two lines cross (or at an end). A positive minimum over all spheres and
intervals certifies that the executed trajectory touched no object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerfreach.arm.clearance import ObstacleSet, refine_clearance, sphere_clearance
from nerfreach.arm.kinematics import ArmModel, box_motion, forward_spheres, lipschitz_table

__all__ = ["TrajectoryClearance", "check_trajectory"]


@dataclass(frozen=True)
class TrajectoryClearance:
    """The result of :func:`check_trajectory`."""

    min_sample_clearance: float
    """The smallest sphere-object clearance at the samples (exact where below
    ``exact_below``), metres."""
    min_certified_clearance: float
    """A lower bound on the clearance over the whole trajectory, metres."""

    @property
    def collision_free(self) -> bool:
        """The bound is positive: the trajectory is certified collision-free."""
        return self.min_certified_clearance > 0.0


def _interval_bound(d0: np.ndarray, d1: np.ndarray, rate: np.ndarray, dt: np.ndarray):
    """``min_s max(d0 − rate s, d1 − rate (dt − s))`` over ``s in [0, dt]``, elementwise."""
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = np.where(rate > 0.0, (d0 - d1 + rate * dt) / (2.0 * rate), 0.0)
    s = np.clip(crossing, 0.0, dt)
    return np.maximum(d0 - rate * s, d1 - rate * (dt - s))


def check_trajectory(
    model: ArmModel,
    obstacles: ObstacleSet,
    times: np.ndarray,
    positions: np.ndarray,
    speed_bounds: np.ndarray,
    exact_below: float = 0.1,
) -> TrajectoryClearance:
    """Certifies the clearance of a sampled trajectory between its samples too.

    Args:
        model: the arm.
        obstacles: every object of the scene.
        times: (J,) sample times, increasing.
        positions: (J, n) joint angles at the samples.
        speed_bounds: (J−1, n) bounds on ``|q̇_i|`` over each interval.
        exact_below: sample clearances whose plane bound is below this are computed exactly
            (coal); larger ones keep the (lower) plane bound.

    Returns:
        The smallest clearance at the samples and the certified lower bound between them.
    """
    times, positions = np.asarray(times, float), np.asarray(positions, float)
    spheres = forward_spheres(model, positions)
    lower = sphere_clearance(spheres, model.sphere_radius, obstacles)
    exact = refine_clearance(spheres, model.sphere_radius, obstacles, lower, below=exact_below)
    if len(times) < 2:
        value = float(exact.min())
        return TrajectoryClearance(value, value)
    dt = np.diff(times)
    speed_bounds = np.asarray(speed_bounds, float)
    sweep = speed_bounds * dt[:, None]  # q(t) stays in q_j ± v̄ Δt over the interval
    _, coefficients = box_motion(model, positions[:-1], sweep, lipschitz_table(model))
    rate = np.einsum("msi,mi->ms", coefficients, speed_bounds)
    bound = _interval_bound(exact[:-1], exact[1:], rate, dt[:, None])
    return TrajectoryClearance(float(exact.min()), float(min(bound.min(), exact.min())))
