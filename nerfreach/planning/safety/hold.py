"""The bounded position hold of the MPC's fallback (DESIGN §6).

Once a run of failed solves outlasts the last verified plan, the fallback of ``MpcProblem``
holds the plan's rest point ``p_hold``, ``u = clip(−k_p (p − p_hold) − k_d v, ±(u_max − w_max))``
from the measured state (``hold_input``; ``MpcSettings.hold_stiffness``, ``hold_damping``).
``hold_envelope`` bounds ``|p − p_hold|`` per axis for all later time, starting from
``(p_hold, v_N) + E(t_N)`` (where the plan's tube leaves the robot) with ``|w| <= w_max`` and
the settings' estimation error at every tick; ``hold_spectral_radius`` tells whether the
sampled hold is stable.

The math here takes plain numbers; ``nerfreach.planning.safety.hold_guarantee`` applies it
to an MPC's settings and error sets (and refuses those for which the clip can act).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nerfreach.errors import NerfreachError

__all__ = [
    "HoldEnvelope",
    "hold_envelope",
    "hold_input",
    "hold_spectral_radius",
]


def _hold_closed_loop(stiffness: float, damping: float, time_step: float) -> np.ndarray:
    """The sampled per-axis closed loop ``[e_p; e_v] -> A_cl [e_p; e_v]`` of the hold."""
    h = time_step
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([0.5 * h * h, h])
    return A - np.outer(B, [stiffness, damping])


def hold_spectral_radius(stiffness: float, damping: float, time_step: float) -> float:
    """Spectral radius of the sampled hold's closed loop (< 1: stable)."""
    return float(
        np.max(np.abs(np.linalg.eigvals(_hold_closed_loop(stiffness, damping, time_step))))
    )


def hold_input(
    state: np.ndarray, hold_point: np.ndarray, stiffness: float, damping: float, limit: float
) -> np.ndarray:
    """The position hold law ``clip(−k_p (p − p_hold) − k_d v, ±limit)`` (per axis)."""
    state = np.asarray(state, dtype=float)
    command = -stiffness * (state[:3] - np.asarray(hold_point, dtype=float)) - damping * state[3:]
    return np.clip(command, -limit, limit)


@dataclass(frozen=True)
class HoldEnvelope:
    """What the sampled position hold guarantees, per axis (see :func:`hold_envelope`).

    Attributes:
        stiffness: k_p (1/s²).
        damping: k_d (1/s).
        position_bound: ``(3,)`` bound on ``|p_i(t) − p_hold,i|`` for all t after the hold
            starts (between samples too).
        steady_state_position_bound: ``(3,)`` the same once the start's transient has died
            out (``limsup`` as t → ∞): the disturbances alone.
        speed_bound: ``(3,)`` bound on ``|v_i(t)|``.
        input_bound: ``(3,)`` bound on the unclipped command ``|k_p e_p + k_d ê_v|``.
        spectral_radius: of the sampled closed loop (< 1).
        saturation_free: ``input_bound <= max_input``: the clip never acts, so the bounds
            follow from the linear closed loop (when False they are not guaranteed).
    """

    stiffness: float
    damping: float
    position_bound: np.ndarray
    steady_state_position_bound: np.ndarray
    speed_bound: np.ndarray
    input_bound: np.ndarray
    spectral_radius: float
    saturation_free: bool


def _abs_linear_integral(slope: np.ndarray, intercept: np.ndarray, length: float) -> np.ndarray:
    """``∫_0^length |slope·s + intercept| ds``, elementwise (exact)."""

    def primitive(s: np.ndarray | float) -> np.ndarray:
        return 0.5 * slope * s * s + intercept * s

    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where(slope != 0, -intercept / np.where(slope != 0, slope, 1.0), -1.0)
    inside = (root > 0) & (root < length)
    root = np.where(inside, root, 0.0)
    whole = np.abs(primitive(length))
    split = np.abs(primitive(root)) + np.abs(primitive(length) - primitive(root))
    return np.where(inside, split, whole)


def hold_envelope(
    stiffness: float,
    damping: float,
    time_step: float,
    initial_position_error: np.ndarray,
    initial_velocity_error: np.ndarray,
    actuation_error: float,
    measurement_position_error: float = 0.0,
    measurement_velocity_error: float = 0.0,
    max_input: float = math.inf,
    grid: int = 21,
) -> HoldEnvelope:
    """Worst-case envelope of the sampled position hold, per axis.

    Model (each axis alone; the double integrator and the law decouple): the hold starts at
    t = 0 from a deviation ``(e_p, e_v)`` from ``(p_hold, 0)`` with ``|e_p| <= r_p``,
    ``|e_v| <= r_v``; every period h it measures the state with an error ``|δ_p| <= d_p``,
    ``|δ_v| <= d_v`` and holds ``u_k = −k_p (e_p + δ_p) − k_d (e_v + δ_v)`` (ZOH); the plant
    gets ``u_k + w(t)`` with any measurable ``|w(t)| <= w_max``. The deviation is linear in
    the initial state, the input noise ``ν_k = −k_p δ_p − k_d δ_v`` (``|ν_k| <= ν_max``) and
    ``w``, so its worst case is the sum of the absolute impulse responses: at
    ``t = t_k + τ``, with ``A_cl = A − B K`` and ``c(τ) = [1, τ] − (τ²/2) K``::

        |e_p(t)| <= |c(τ) A_cl^k|·[r_p, r_v]
                    + Σ_{m<k} (|c(τ) A_cl^m B| ν_max + w_max ∫_0^h |c(τ) A_cl^m [s; 1]| ds)
                    + (τ²/2) (ν_max + w_max)

    (the integrals are exact). The supremum over k (summed until ``A_cl^k`` is negligible)
    and over a grid of ``grid`` values of τ, plus the speed bound times half the grid step
    (so the bound holds between grid points), is ``position_bound``. Without the first term
    and as k → ∞ it is ``steady_state_position_bound`` (for a critically damped law and no
    measurement error about ``w_max / k_p``). The same sums with ``K`` (at τ = 0) bound the
    unclipped command; when that bound is at most ``max_input`` the clip never acts and the
    linear analysis is exact.

    Args:
        stiffness: k_p. damping: k_d. time_step: h.
        initial_position_error: ``(3,)`` r_p per axis. initial_velocity_error: ``(3,)`` r_v.
        actuation_error: w_max. measurement_position_error: d_p.
        measurement_velocity_error: d_v. max_input: the clip level (u_max − w_max).
        grid: number of τ samples in a period (>= 2).

    Returns:
        The :class:`HoldEnvelope`.
    """
    kp, kd, h = float(stiffness), float(damping), float(time_step)
    A_cl = _hold_closed_loop(kp, kd, h)
    radius = hold_spectral_radius(kp, kd, h)
    if not radius < 1.0:
        raise NerfreachError(
            f"hold gains: expected a stable sampled hold, got spectral radius {radius:.4g}"
        )
    K = np.array([kp, kd])
    B = np.array([0.5 * h * h, h])
    w = float(actuation_error)
    nu = kp * float(measurement_position_error) + kd * float(measurement_velocity_error)
    # Powers A_cl^m until they are negligible (the tails then add nothing visible).
    steps = int(min(100000, max(50, math.ceil(math.log(1e-14) / math.log(max(radius, 1e-3))))))
    powers = np.empty((steps + 1, 2, 2))
    powers[0] = np.eye(2)
    for m in range(steps):
        powers[m + 1] = A_cl @ powers[m]
    r_p = np.asarray(initial_position_error, dtype=float).reshape(3)
    r_v = np.asarray(initial_velocity_error, dtype=float).reshape(3)
    initial = np.stack([r_p, r_v], axis=1)  # (3, 2)

    def worst(row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(3,) sup over k of the bound for output ``row x_k``, and the steady-state part."""
        rows = np.einsum("j,mjk->mk", row, powers)  # row A_cl^m, (steps+1, 2)
        transient = np.abs(rows) @ initial.T  # (steps+1, 3)
        noise = np.abs(rows @ B) * nu + w * _abs_linear_integral(rows[:, 0], rows[:, 1], h)
        accumulated = np.concatenate([[0.0], np.cumsum(noise)[:-1]])
        return (transient + accumulated[:, None]).max(axis=0), np.full(3, accumulated[-1])

    taus = np.linspace(0.0, h, max(int(grid), 2))
    half_gap = 0.5 * (taus[1] - taus[0])
    input_bound, _ = worst(K)
    input_bound = input_bound + nu
    speed = np.zeros(3)
    position = np.zeros(3)
    steady = np.zeros(3)
    for tau in taus:
        bound, _ = worst(np.array([0.0, 1.0]) - tau * K)
        speed = np.maximum(speed, bound + tau * (nu + w))
        bound, tail = worst(np.array([1.0, tau]) - 0.5 * tau * tau * K)
        extra = 0.5 * tau * tau * (nu + w)
        position = np.maximum(position, bound + extra)
        steady = np.maximum(steady, tail + extra)
    # Between grid points: |dv/dt| <= |u| + w_max and |dp/dt| <= speed bound.
    speed = speed + half_gap * (np.minimum(input_bound, max_input) + w)
    position = position + half_gap * speed
    steady = steady + half_gap * speed
    return HoldEnvelope(
        stiffness=kp,
        damping=kd,
        position_bound=position,
        steady_state_position_bound=steady,
        speed_bound=speed,
        input_bound=input_bound,
        spectral_radius=radius,
        saturation_free=bool(np.all(input_bound <= max_input)),
    )
