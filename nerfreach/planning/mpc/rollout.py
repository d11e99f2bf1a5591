"""Exact zero-order-hold rollout of the 3-D double integrator (closed form).

``rollout`` is the single dynamics model that every plan is checked against: the QP's
dynamics rows are the same closed form, and every input that leaves the MPC has been rolled
out here from the measured state. ``shift_plan`` advances a plan along its own inputs;
``reference_path`` is a tick's reference (the previous plan shifted, or the initial guess).
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = [
    "reference_path",
    "rollout",
    "shift_plan",
]


def rollout(state: np.ndarray, inputs: np.ndarray, time_step: float) -> np.ndarray:
    """Exact zero-order-hold rollout of the 3-D double integrator.

    Args:
        state: ``(6,)`` initial [p; v].
        inputs: ``(K, 3)`` accelerations, each held for ``time_step``.
        time_step: h.

    Returns:
        ``(K+1, 6)`` states at the sample times.
    """
    state = np.asarray(state, dtype=float).reshape(6)
    inputs = np.asarray(inputs, dtype=float).reshape(-1, 3)
    transfer = _rollout_matrix(len(inputs), float(time_step))
    return (transfer @ np.concatenate([state, inputs.ravel()])).reshape(-1, 6)


@functools.lru_cache(maxsize=64)
def _rollout_matrix(num_steps: int, h: float) -> np.ndarray:
    """``T`` with ``rollout(x0, u, h).ravel() == T @ [x0; u.ravel()]``: the closed form
    ``v_k = v_0 + h Σ_{m<k} u_m``, ``p_k = p_0 + k h v_0 + h² Σ_{m<k} (k − m − ½) u_m``."""
    eye = np.eye(3)
    transfer = np.zeros((num_steps + 1, 6, 6 + 3 * num_steps))
    for k in range(num_steps + 1):
        transfer[k, :3, :3] = eye
        transfer[k, :3, 3:6] = k * h * eye
        transfer[k, 3:, 3:6] = eye
        for m in range(k):
            transfer[k, :3, 6 + 3 * m : 9 + 3 * m] = (k - m - 0.5) * h * h * eye
            transfer[k, 3:, 6 + 3 * m : 9 + 3 * m] = h * eye
    matrix = transfer.reshape(6 * (num_steps + 1), 6 + 3 * num_steps)
    matrix.flags.writeable = False
    return matrix


def shift_plan(
    positions: np.ndarray, velocities: np.ndarray, inputs: np.ndarray, shift: int, time_step: float
) -> tuple[np.ndarray, np.ndarray]:
    """States ``(N+1, 6)`` and inputs ``(N, 3)`` of a plan advanced by ``shift`` steps (clamped
    to 0..N), padded with zero input (exact rollout from the plan's state at ``shift``)."""
    N = len(inputs)
    shift = min(max(int(shift), 0), N)
    shifted = np.vstack([inputs[shift:], np.zeros((shift, 3))])
    start = np.concatenate([positions[shift], velocities[shift]])
    return rollout(start, shifted, time_step), shifted


def reference_path(
    state: np.ndarray,
    previous: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
    shift: int,
    horizon: int,
    time_step: float,
    straight: tuple[np.ndarray, float] | None = None,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """A tick's reference positions ``(N+1, 3)``, starting at the measured position, and the
    shifted previous plan's ``(states, inputs)`` (None when it is not used).

    Args:
        state: the measured ``[p; v]``.
        previous: the previous plan's ``(positions, velocities, inputs)`` (None: none).
        shift: its shift to now in steps (< 0: not usable).
        horizon: N.
        time_step: h.
        straight: without a usable previous plan, ``(point, speed)``: head for the point at
            half the speed bound (the initial guess "straight"); None: stay at the measured
            position ("rest").
    """
    state = np.asarray(state, dtype=float)
    shifted: tuple[np.ndarray, np.ndarray] | None = None
    if previous is not None and shift >= 0:
        shifted = shift_plan(*previous, shift, time_step)
        positions = shifted[0][:, :3].copy()
    else:
        positions = np.repeat(state[None, :3], horizon + 1, axis=0)
        if straight is not None:
            point, speed = straight
            offset = np.asarray(point, dtype=float) - state[:3]
            distance = float(np.linalg.norm(offset))
            if distance > 0:
                reach = 0.5 * float(speed) * time_step * np.arange(horizon + 1)
                positions = state[:3] + np.minimum(1.0, reach / distance)[:, None] * offset
    positions[0] = state[:3]
    return positions, shifted
