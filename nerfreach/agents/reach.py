"""An agent's reachable positions over the segments of a horizon, in template directions.

From a measurement at time 0 the agent's true state lies in the box ``X0 = x_hat (+) (-E)``.
For a unit direction ``d`` and a time ``tau >= 0`` every reachable position satisfies
``d^T p(tau) <= rho(tau)`` with

    rho(tau) = rho_P0(d) + int_0^tau min(c0 + a_d s, v_max) ds,
    c0 = min(rho_V0(d), v_max),   a_d = sum_i a_i |d_i| (the box's support),

where ``P0, V0`` are the position and velocity parts of X0: along ``d`` the velocity starts
at most at ``c0``, grows at most at ``a_d`` and never exceeds the speed ``v_max`` (``d^T v <=
|v|``). Without the speed cap this is the double integrator's support function
``rho_X0([d; tau d]) + int_0^tau rho_U(s d) ds`` of ``nerfreach.reach`` (the tests check
they agree); the cap only lowers it.

The integrand is non-decreasing in ``s``, so ``rho`` is convex in ``tau`` and its largest value
on a segment ``[t_k, t_k+1]`` is at an end: ``max(rho(t_k), rho(t_k+1))`` bounds the union of
the reachable positions over the whole segment, exactly as the robot's own error tube
(``ErrorSets.position_tube_support``). With a confinement box Z the true position also lies
in Z, so ``min(., rho_Z(d))`` is still an upper bound (the template of the intersection).

The template ``{p : d^T p <= T_k(d), d in D}`` with these values contains every position
the agent can reach on the segment, whatever it does within its bounds.
"""

from __future__ import annotations

import numpy as np

from nerfreach.agents.model import AgentModel
from nerfreach.errors import NerfreachError

__all__ = ["capped_displacement", "position_support", "segment_tube_support"]


def capped_displacement(c0, accel, cap, tau) -> np.ndarray:
    """``int_0^tau min(c0 + accel s, cap) ds``, elementwise with broadcasting.

    Args:
        c0: starting rates (``c0 <= cap``).
        accel: growth rates (> 0).
        cap: the caps (``inf`` entries: no cap).
        tau: times >= 0.
    """
    c0, accel, cap, tau = (np.asarray(x, dtype=float) for x in (c0, accel, cap, tau))
    finite = np.isfinite(cap)
    safe_cap = np.where(finite, cap, 0.0)
    free = c0 * tau + 0.5 * accel * tau * tau
    switch = np.where(finite, (safe_cap - c0) / accel, np.inf)  # when the rate hits the cap
    safe_switch = np.where(finite, switch, 0.0)
    capped = c0 * safe_switch + 0.5 * accel * safe_switch**2 + safe_cap * (tau - safe_switch)
    return np.where(tau <= switch, free, capped)


def position_support(
    model: AgentModel, measured_state, times, directions, speed_cap: bool = True
) -> np.ndarray:
    """``rho(t)``: upper bounds on ``d^T p(t)`` over the agent's reachable positions: (q, k).

    Args:
        model: the agent's bounds.
        measured_state: (6,) ``x_hat = [p; v]`` measured at time 0.
        times: (q,) times >= 0 after the measurement.
        directions: (k, 3) unit directions.
        speed_cap: use the speed bound (False: the plain double integrator, for tests).
    """
    D = np.asarray(directions, dtype=float)
    if D.ndim != 2 or D.shape[1] != 3:
        raise NerfreachError(f"directions: expected (k, 3), got {D.shape}")
    t = np.asarray(times, dtype=float).reshape(-1)
    if np.any(t < 0.0):
        raise NerfreachError("times: expected times >= 0 after the measurement")
    box = model.measured_box(measured_state)
    positions = np.asarray(box.support(np.hstack([D, np.zeros_like(D)])))  # rho_P0(d)
    rates = np.asarray(box.support(np.hstack([np.zeros_like(D), D])))  # rho_V0(d)
    accel = np.abs(D) @ model.max_acceleration
    cap = model.max_speed * np.linalg.norm(D, axis=1) if speed_cap else np.full(len(D), np.inf)
    rates = np.minimum(rates, cap)
    displacement = capped_displacement(rates[None, :], accel[None, :], cap[None, :], t[:, None])
    return positions[None, :] + displacement


def segment_tube_support(
    model: AgentModel,
    measured_state,
    starts,
    stops,
    directions,
    speed_cap: bool = True,
    confine: bool = True,
) -> np.ndarray:
    """Upper bounds on ``d^T p(t)`` over ``t in [starts_k, stops_k]``, every reachable p: (N, k).

    ``max(rho(start), rho(stop))`` (``rho`` is convex, module docstring), then the minimum
    with the support of the confinement box Z when the agent has one and ``confine``.

    Args:
        model: the agent's bounds.
        measured_state: (6,) measured at time 0.
        starts, stops: (N,) segment ends, seconds after the measurement (``0 <= start <=
            stop``).
        directions: (k, 3) unit directions.
        speed_cap: as for :func:`position_support`.
        confine: intersect with Z (when declared).
    """
    starts = np.asarray(starts, dtype=float).reshape(-1)
    stops = np.asarray(stops, dtype=float).reshape(-1)
    if starts.shape != stops.shape or np.any(stops < starts):
        raise NerfreachError("starts, stops: expected equal shapes with start <= stop")
    values = position_support(
        model, measured_state, np.concatenate([starts, stops]), directions, speed_cap
    )
    N = starts.size
    tube = np.maximum(values[:N], values[N:])
    if confine and model.confinement is not None:
        zone = np.asarray(model.confinement.support(np.asarray(directions, float)))
        tube = np.minimum(tube, zone[None, :])
    return tube
