"""The paper's Lemma 1 (Varaiya 2000): supporting hyperplanes and their contact trajectories.

For a direction ``l`` at the final time ``t``, the costate ``c(tau) = Phi(t, tau)^T l`` solves
``c' = -A(tau)^T c`` with ``c(t) = l``; at ``tau = 0`` it is the normal ``c0 = c(0)`` of the
hyperplane that supports X0 at the contact point ``z0* = argmax_{z in X0} <c0, z>``. The
contact point moves under the bang-bang control ``u*(tau) = argmax_{u in U} <B(tau)^T c(tau), u>``:
``z*' = A z* + B u*``. Then ``<c(tau), z*(tau)>`` is the support value of ``R(tau)`` in
``c(tau)`` at every ``tau``, and at ``tau = t`` the hyperplane ``<l, z> = <l, z*(t)>`` supports
``R(t)`` and touches it at ``z*(t)``: the same number as :func:`support_function`.

Switching times are the sign changes of ``w(tau) = B^T c(tau)``: exact roots of affine
functions when ``A^2 = 0``, bracketed and refined otherwise. For LTV systems the bracketing
grid is sized from the dynamics (the largest ``|eigenvalue|`` of ``A(tau)`` and t) and
verified by refinement (:func:`nerfreach.reach.support.ltv_sign_changes`). The contact
trajectory is integrated exactly on each piece (zero-order hold through ``expm``) for LTI
systems, and with ``solve_ivp`` between switching times for LTV systems; there the support
value is rounded outward (``error_bounds``): by the support's own two-tolerance bound
(:func:`nerfreach.reach.support.ltv_support`) plus the distance of ``<l, z*(t)>`` from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.integrate

from nerfreach.errors import NerfreachError
from nerfreach.geometry.validation import as_count, as_directions, as_time
from nerfreach.reach.sets import Box, check_set, set_support_points
from nerfreach.reach.support import (
    ODE_ATOL,
    ODE_RTOL,
    batch_expm,
    check_input_set,
    check_system,
    costate_solution,
    costate_weights,
    kinks,
    ltv_grid,
    ltv_sign_changes,
    ltv_support,
    transitions,
    uniform_grid,
)
from nerfreach.reach.systems import LinearSystem, TimeVaryingSystem


@dataclass(frozen=True, eq=False)
class Lemma1Result:
    """Costates, bang-bang inputs and contact trajectories for k directions.

    Attributes:
        times: (M+1,) the grid ``0 = tau_0 < ... < tau_M = t``.
        directions: (k, n) the directions ``l`` at the final time (as given).
        costates: (k, M+1, n) ``c(tau_j) = Phi(t, tau_j)^T l``.
        trajectories: (k, M+1, n) the contact trajectories ``z*(tau_j)``.
        inputs: (k, M+1, m) ``u*(tau_j)`` (right limits; the left limit at ``tau_M``).
        initial_contacts: (k, n) ``z0*``, the support points of X0 in ``c(0)``.
        supporting_values: (k,) ``<l, z*(t)>`` = the support function of R(t) in ``l``.
        input_breakpoints: per direction, (p+1,) times from 0 to t; ``u*`` is constant between.
        input_values: per direction, (p, m) the value of ``u*`` on each piece.
        switching_times: per direction, the sorted times in (0, t) where some ``u*_i`` switches.
        error_bounds: (k,) how far ``supporting_values`` were rounded outward for the
            integrator's error (0 where the pieces are integrated exactly: LTI systems).
    """

    times: np.ndarray
    directions: np.ndarray
    costates: np.ndarray
    trajectories: np.ndarray
    inputs: np.ndarray
    initial_contacts: np.ndarray
    supporting_values: np.ndarray
    input_breakpoints: tuple[np.ndarray, ...]
    input_values: tuple[np.ndarray, ...]
    switching_times: tuple[np.ndarray, ...]
    error_bounds: np.ndarray | None = None

    @property
    def final_contacts(self) -> np.ndarray:
        """(k, n) the contact points ``z*(t)`` on the supporting hyperplanes of R(t)."""
        return self.trajectories[:, -1]

    def input_at(self, index: int, tau) -> np.ndarray:
        """The bang-bang input ``u*(tau)`` of direction ``index`` (right-continuous).

        Args:
            index: which direction.
            tau: a time or an array of times in [0, t].

        Returns:
            (m,) for a scalar ``tau``, else (q, m).
        """
        breaks = self.input_breakpoints[index]
        values = self.input_values[index]
        where = np.searchsorted(breaks, np.asarray(tau, dtype=np.float64), side="right") - 1
        return values[np.clip(where, 0, values.shape[0] - 1)]


def _bang_bang(W: np.ndarray, lower: np.ndarray, upper: np.ndarray, zero_tol) -> np.ndarray:
    """``argmax_{u in [lower, upper]} <w, u>``: upper where w > 0, lower where w < 0, else the
    centre."""
    center = (lower + upper) / 2.0
    return np.where(W > zero_tol, upper, np.where(W < -zero_tol, lower, center))


def _pieces(times: np.ndarray, switches: np.ndarray) -> np.ndarray:
    breaks = np.union1d(times, switches)
    keep = np.concatenate([[True], np.diff(breaks) > 0.0])
    return breaks[keep]


def lemma1_contact(
    system: LinearSystem | TimeVaryingSystem,
    initial_set,
    input_set: Box,
    t: float,
    directions,
    num_steps: int = 50,
) -> Lemma1Result:
    """Lemma 1 / Varaiya: costates, contact points and bang-bang inputs for each direction.

    Args:
        system: a :class:`LinearSystem` or :class:`TimeVaryingSystem`.
        initial_set: X0: a :class:`Box`, a ``geometry.Polytope`` or a point (n,).
        input_set: U, a :class:`Box` of dimension m.
        t: the final time >= 0 in seconds.
        directions: (n,) or (k, n) directions ``l`` of the supporting hyperplanes at time t.
        num_steps: the number M of grid intervals on [0, t] at which the results are sampled
            (the inputs and trajectories themselves are exact between switching times).

    Returns:
        A :class:`Lemma1Result`; its ``supporting_values`` equal
        ``support_function(system, initial_set, input_set, t, directions)``.
    """
    system = check_system(system)
    n, m = system.state_dim, system.input_dim
    initial_set = check_set(initial_set, n, "initial_set")
    input_set = check_input_set(input_set, m)
    time = as_time(t, "t")
    steps = as_count(num_steps, "num_steps", minimum=1)
    L, _ = as_directions(directions, n)
    times = np.linspace(0.0, time, steps + 1)
    if time == 0.0:
        times = np.zeros(steps + 1)
    lower, upper = input_set.lower, input_set.upper
    if time == 0.0:
        return _at_time_zero(initial_set, lower, upper, times, L)
    if isinstance(system, TimeVaryingSystem):  # resolve_method(system, "auto") == "ode"
        return _lemma1_ltv(system, initial_set, lower, upper, time, times, L)
    return _lemma1_lti(system, initial_set, lower, upper, time, times, L)


def _at_time_zero(
    initial_set, lower: np.ndarray, upper: np.ndarray, times: np.ndarray, L: np.ndarray
) -> Lemma1Result:
    k = L.shape[0]
    contacts = set_support_points(initial_set, L)
    centre = (lower + upper) / 2.0
    return Lemma1Result(
        times=times,
        directions=L,
        costates=np.repeat(L[:, None, :], times.size, axis=1),
        trajectories=np.repeat(contacts[:, None, :], times.size, axis=1),
        inputs=np.broadcast_to(centre, (k, times.size, centre.size)).copy(),
        initial_contacts=contacts,
        supporting_values=np.einsum("kn,kn->k", L, contacts),
        input_breakpoints=tuple(np.zeros(2) for _ in range(k)),
        input_values=tuple(centre[None].copy() for _ in range(k)),
        switching_times=tuple(np.zeros(0) for _ in range(k)),
    )


def _lemma1_lti(
    system: LinearSystem,
    initial_set,
    lower: np.ndarray,
    upper: np.ndarray,
    time: float,
    times: np.ndarray,
    L: np.ndarray,
) -> Lemma1Result:
    A, B = system.A, system.B
    k, n = L.shape
    m = B.shape[1]
    to_go = time - times  # (M+1,) r = t - tau
    if system.is_nilpotent:
        LA = L @ A
        costates = L[:, None, :] + to_go[None, :, None] * LA[:, None, :]  # (k, M+1, n)
        W0, W1 = L @ B, LA @ B  # w(tau) = W0 + (t - tau) W1
        with np.errstate(divide="ignore", invalid="ignore"):
            roots = np.where(W1 != 0.0, -W0 / W1, np.nan)  # time to go at the sign change
        inside = (roots > 0.0) & (roots < time)
        switch_lists = [np.unique(time - roots[j][inside[j]]) for j in range(k)]

        def weights(taus: np.ndarray) -> np.ndarray:  # (k, q) -> (k, q, m)
            return W0[:, None, :] + (time - taus)[..., None] * W1[:, None, :]

    else:
        Phi = transitions(A, to_go)  # (M+1, n, n)
        costates = np.transpose(L @ Phi, (1, 0, 2))
        roots, direction, _ = kinks(A, B, L, uniform_grid(A, np.sort(to_go)))
        switch_lists = [np.unique(time - roots[direction == j]) for j in range(k)]
        switch_lists = [s[(s > 0.0) & (s < time)] for s in switch_lists]

        def weights(taus: np.ndarray) -> np.ndarray:  # (k, q) -> (k, q, m)
            Phi = transitions(A, (time - taus).ravel()).reshape(taus.shape + (n, n))
            return np.einsum("ki,kqij,jm->kqm", L, Phi, B)

    initial_contacts = set_support_points(initial_set, costates[:, 0, :])
    scale = np.abs(B).max() * np.abs(costates).max(initial=0.0)
    zero_tol = 0.0 if system.is_nilpotent else 1e-12 * scale
    # Every direction gets the same number of pieces (padded with empty pieces at t), so the
    # exact zero-order-hold recurrence runs once over the pieces for all directions together.
    breaks_list = [_pieces(times, switches) for switches in switch_lists]
    count = max(breaks.size for breaks in breaks_list)
    padded = np.stack(
        [np.concatenate([b, np.full(count - b.size, time)]) for b in breaks_list]
    )  # (k, P)
    middles = (padded[:, :-1] + padded[:, 1:]) / 2.0
    values = _bang_bang(weights(middles), lower, upper, zero_tol)  # (k, P-1, m)
    lengths = np.diff(padded, axis=1)
    transition_pieces, input_pieces = _zoh_pieces(system, lengths.ravel())
    transition_pieces = transition_pieces.reshape(k, count - 1, n, n)
    input_pieces = input_pieces.reshape(k, count - 1, n, m)
    states = np.empty((k, count, n))
    states[:, 0] = initial_contacts
    for piece in range(count - 1):
        states[:, piece + 1] = np.einsum(
            "kij,kj->ki", transition_pieces[:, piece], states[:, piece]
        ) + np.einsum("kij,kj->ki", input_pieces[:, piece], values[:, piece])
    trajectories = np.empty((k, times.size, n))
    values_list = []
    for j, breaks in enumerate(breaks_list):
        trajectories[j] = states[j, np.searchsorted(breaks, times)]
        values_list.append(values[j, : breaks.size - 1])
    result_inputs = _sample_inputs(breaks_list, values_list, times, m)
    return Lemma1Result(
        times=times,
        directions=L,
        costates=costates,
        trajectories=trajectories,
        inputs=result_inputs,
        initial_contacts=initial_contacts,
        supporting_values=np.einsum("kn,kn->k", L, trajectories[:, -1]),
        input_breakpoints=tuple(breaks_list),
        input_values=tuple(values_list),
        switching_times=tuple(switch_lists),
    )


def _zoh_pieces(system: LinearSystem, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``(Phi(h), int_0^h Phi(r) dr B)`` for each piece length ``h``."""
    A, B = system.A, system.B
    n, m = B.shape
    if system.is_nilpotent:
        identity = np.eye(n)
        Phi = identity[None] + lengths[:, None, None] * A[None]
        Gamma = (
            lengths[:, None, None] * identity[None] + (lengths**2 / 2.0)[:, None, None] * A[None]
        ) @ B
        return Phi, Gamma
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = A
    augmented[:n, n:] = B
    exponential = batch_expm(augmented[None] * lengths[:, None, None])
    return exponential[:, :n, :n], exponential[:, :n, n:]


def _sample_inputs(
    breaks_list: list[np.ndarray], values_list: list[np.ndarray], times: np.ndarray, m: int
) -> np.ndarray:
    inputs = np.empty((len(breaks_list), times.size, m))
    for j, (breaks, values) in enumerate(zip(breaks_list, values_list, strict=True)):
        where = np.searchsorted(breaks, times, side="right") - 1
        inputs[j] = values[np.clip(where, 0, values.shape[0] - 1)]
    return inputs


def _lemma1_ltv(
    system: TimeVaryingSystem,
    initial_set,
    lower: np.ndarray,
    upper: np.ndarray,
    time: float,
    times: np.ndarray,
    L: np.ndarray,
) -> Lemma1Result:
    k, n = L.shape
    m = system.input_dim
    solution = costate_solution(system, L, time, dense_output=True).sol
    weights_at = costate_weights(system, solution, k, n)  # (q,) -> (q, k, m)

    def weights(tau: float) -> np.ndarray:
        return weights_at(np.array([tau]))[0]  # (k, m)

    costates = np.asarray(solution(times), dtype=np.float64).T.reshape(times.size, k, n)
    costates = np.transpose(costates, (1, 0, 2))  # (k, M+1, n)
    grid = ltv_grid(system, time, minimum=4 * (times.size - 1))
    (roots, direction, _), grid = ltv_sign_changes(weights_at, time, grid)
    scale = np.abs(weights_at(grid)).max(initial=0.0)
    zero_tol = 1e-10 * scale
    switches = tuple(np.unique(roots[direction == j]) for j in range(k))
    breaks_list, values_list = [], []
    for j in range(k):
        breaks = np.concatenate([[0.0], switches[j], [time]])
        middles = (breaks[:-1] + breaks[1:]) / 2.0
        values = _bang_bang(weights_at(middles)[:, j], lower, upper, zero_tol)
        breaks_list.append(breaks)
        values_list.append(values)
    initial_contacts = set_support_points(initial_set, costates[:, 0, :])
    trajectories = _integrate_contacts(system, initial_contacts, breaks_list, values_list, times)
    contact_values = np.einsum("kn,kn->k", L, trajectories[:, -1])
    # Round outward: the support at two tolerances bounds the costate's error, and the
    # contact value's distance from the finer support bounds the contact integration's.
    rounded, support_bound = ltv_support(
        system, initial_set, lower, upper, L, time, coarse_solution=solution, grid=grid
    )
    fine = rounded - support_bound
    bounds = support_bound + np.abs(contact_values - fine)
    return Lemma1Result(
        times=times,
        directions=L,
        costates=costates,
        trajectories=trajectories,
        inputs=_sample_inputs(breaks_list, values_list, times, m),
        initial_contacts=initial_contacts,
        supporting_values=fine + bounds,
        input_breakpoints=tuple(breaks_list),
        input_values=tuple(values_list),
        switching_times=switches,
        error_bounds=bounds,
    )


def _integrate_contacts(
    system: TimeVaryingSystem,
    initial_contacts: np.ndarray,
    breaks_list: list[np.ndarray],
    values_list: list[np.ndarray],
    times: np.ndarray,
) -> np.ndarray:
    """Integrates every contact trajectory at once, restarting at every switching time."""
    k, n = initial_contacts.shape
    breaks = np.unique(np.concatenate(breaks_list))
    state = initial_contacts.ravel().copy()
    trajectories = np.empty((k, times.size, n))
    trajectories[:, 0] = initial_contacts
    for start, stop in zip(breaks[:-1], breaks[1:], strict=True):
        middle = (start + stop) / 2.0
        inputs = np.stack(
            [
                values[np.clip(np.searchsorted(piece_breaks, middle) - 1, 0, len(values) - 1)]
                for piece_breaks, values in zip(breaks_list, values_list, strict=True)
            ]
        )  # (k, m)

        def rhs(tau: float, y: np.ndarray, inputs=inputs) -> np.ndarray:
            Z = y.reshape(k, n)
            A = np.asarray(system.A(tau), dtype=np.float64)
            B = np.asarray(system.B(tau), dtype=np.float64)
            return (Z @ A.T + inputs @ B.T).ravel()

        inside = np.flatnonzero((times > start) & (times <= stop))
        evaluate_at = np.union1d(times[inside], [stop])
        result = scipy.integrate.solve_ivp(
            rhs,
            (start, stop),
            state,
            method="DOP853",
            rtol=ODE_RTOL,
            atol=ODE_ATOL,
            t_eval=evaluate_at,
        )
        if not result.success:
            raise NerfreachError(f"system: the contact trajectory ODE failed ({result.message})")
        for index in inside:
            column = np.searchsorted(evaluate_at, times[index])
            trajectories[:, index] = result.y[:, column].reshape(k, n)
        state = result.y[:, -1]
    return trajectories
