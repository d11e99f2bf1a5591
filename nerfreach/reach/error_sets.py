"""Reachable sets ``E(t_k)`` of the error dynamics, for the estimator and the MPC.

The estimate is ``x_hat = x + n`` with the measurement error ``n in E0`` (estimation error
box), so the true state is ``x(0) = x_hat - n in x_hat (+) (-E0)``; the applied input is
``u = u_nom + w`` with ``w in W`` (actuation error box). By linearity the reachable set is
``x_nom(tau) (+) E(tau)``, where ``E(tau)`` is the reachable set of ``e' = A e + B w`` from
``e(0) = x - x_hat in -E0`` under ``W`` (DESIGN section 4)::

    rho_E(tau)(l) = rho_{-E0}(Phi(tau)^T l) + int_0^tau rho_W(B^T Phi(r)^T l) dr,
    rho_{-E0}(c) = rho_E0(-c).

For the symmetric boxes of the shipped scenarios ``-E0 = E0``; an off-centre E0 is reflected.

For ``A^2 = 0`` (the double integrator) every value comes from the closed form, vectorised
over all steps and directions at once; other LTI systems use exact transition matrices at the
steps and Gauss-Legendre quadrature between the kinks of the integrand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry.validation import as_count, as_directions, as_time
from nerfreach.reach.sets import Box, set_radius
from nerfreach.reach.support import (
    affine_input_integral,
    box_support,
    cumulative_input_integral,
    transitions,
)
from nerfreach.reach.systems import LinearSystem


@dataclass(frozen=True, eq=False)
class ErrorSets:
    """The error reachable sets ``E(t_k)``, ``t_k = k dt``, k = 0..N; make with :func:`error_sets`.

    Attributes:
        system: the LTI system ``(A, B)``.
        estimation_error: E0, a Box in the state space (n): the measurement error
            ``n = x_hat - x``. The sets start from :attr:`initial_error` ``= -E0``.
        actuation_error: W, a Box in the input space (m).
        time_step: dt in seconds.
        times: (N+1,) ``t_0 = 0, ..., t_N = N dt``.
    """

    system: LinearSystem
    estimation_error: Box
    actuation_error: Box
    time_step: float
    times: np.ndarray
    _transitions: np.ndarray | None = None  # (N+1, n, n) for non-nilpotent A
    _initial: Box = field(init=False, repr=False)
    _e0: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)
    _w: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        E0, W = self.estimation_error, self.actuation_error
        initial = Box(lower=-E0.upper, upper=-E0.lower)
        object.__setattr__(self, "_initial", initial)
        object.__setattr__(self, "_e0", (initial.center, initial.half_widths))
        object.__setattr__(self, "_w", (W.center, W.half_widths))

    @property
    def initial_error(self) -> Box:
        """``E(0) = -E0``: the true error ``x - x_hat = -n`` of the estimate ``x_hat = x + n``."""
        return self._initial

    @property
    def num_steps(self) -> int:
        """N, the number of steps."""
        return self.times.size - 1

    def support(self, directions) -> np.ndarray:
        """Support values of the full-state sets ``E(t_k)``: (n,) or (k, n) -> (N+1, k)."""
        L, _ = as_directions(directions, self.system.state_dim)
        return self._support_rows(L)

    def position_support(self, directions) -> np.ndarray:
        """Support values of ``Pi E(t_k)``, the projections onto the first p state coordinates.

        Args:
            directions: (p,) or (k, p) directions in the position subspace (p <= n; for the
                double integrator p = n / 2 gives the positions of the ``[p; v]`` state).

        Returns:
            (N+1, k): row k' is ``rho_{Pi E(t_k')}(d) = rho_E(t_k')([d; 0])``.
        """
        return self._support_rows(self._lift(directions))

    def position_tube_support(self, directions) -> np.ndarray:
        """Sound upper bounds on the support of ``U_{tau in [t_k, t_k+1]} Pi E(tau)``: (N, k).

        The support of the union is ``max_{tau in [t_k, t_k+1]} rho(tau)`` with
        ``rho(tau) = rho_E(tau)([d; 0])``. If ``rho'' >= -M`` on the interval (in the sense
        that ``rho + M tau^2 / 2`` is convex) then, with ``h = dt``,

            max_{[t_k, t_k+1]} rho <= max(rho(t_k), rho(t_k+1)) + M h^2 / 8

        (``rho - M/2 (tau - t_k)(t_k+1 - tau)`` is convex, so it is below its endpoint values).
        ``rho = rho_{-E0}(Phi(tau)^T l) + int_0^tau g`` with ``g(r) = rho_W(B^T Phi(r)^T l)``.

        * ``A^2 = 0`` (double integrator): ``Phi(tau)^T l`` is affine in tau, so the first term
          is convex; ``g`` is a sum of ``max(lo_i w_i, up_i w_i)`` of affine ``w_i``, hence
          convex, so ``g'`` is non-decreasing and ``M_k = max(0, -g'(t_k+))`` (the right
          derivative). For a box W containing 0 and ``l = [d; 0]``, ``M_k = 0``: the bound
          is the larger endpoint value, which is exact.
        * other LTI: ``rho'' >= -(||A||^2 r_E0 + ||A B|| r_W) ||Phi(tau)^T l||`` with
          ``r_S = max_{x in S} ||x||`` (each term is a max of smooth functions whose second
          derivatives are bounded so), and ``||Phi(tau)^T l|| <= e^{||A|| h} ||Phi(t_k)^T l||``
          on the interval; that product is ``M_k``.

        Args:
            directions: (p,) or (k, p) position directions.

        Returns:
            (N, k) upper bounds, row k' for the interval ``[t_k', t_k'+1]``.
        """
        L = self._lift(directions)
        values, extra = self._support_rows(L, with_curvature=True)
        h = self.time_step
        return np.maximum(values[:-1], values[1:]) + extra * (h * h / 8.0)

    def position_box_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners of the boxes ``Pi E(t_k)`` of a double integrator: 2 x (N+1, d).

        With ``A, B`` of :meth:`LinearSystem.double_integrator` and box E0, W the axes are
        decoupled, so each ``Pi E(t_k)`` is exactly an axis-aligned box.
        """
        dim = self.system.double_integrator_dim
        if dim is None:
            raise NerfreachError(
                "system: position boxes need LinearSystem.double_integrator (decoupled axes)"
            )
        identity = np.eye(dim)
        values = self.position_support(np.vstack([identity, -identity]))
        return -values[:, dim:], values[:, :dim]

    def position_box_half_widths(self) -> np.ndarray:
        """Half widths of the boxes ``Pi E(t_k)`` of a double integrator: (N+1, d)."""
        lower, upper = self.position_box_bounds()
        return (upper - lower) / 2.0

    def _lift(self, directions) -> np.ndarray:
        n = self.system.state_dim
        D = np.asarray(directions, dtype=np.float64)
        p = D.shape[-1] if D.ndim in (1, 2) and D.size else 0
        if not 1 <= p <= n:
            raise NerfreachError(
                f"directions: expected (p,) or (k, p) with 1 <= p <= {n}, got {np.shape(D)}"
            )
        D, _ = as_directions(D, p)
        L = np.zeros((D.shape[0], n))
        L[:, :p] = D
        return L

    def _support_rows(self, L: np.ndarray, with_curvature: bool = False):
        A, B = self.system.A, self.system.B
        E0, W = self._initial, self.actuation_error  # E(0) = -E0 (module docstring)
        times = self.times
        if self._transitions is None:
            LA = L @ A
            W0, W1 = L @ B, LA @ B
            if (L * LA).min() >= 0.0 and (W0 * W1).min() >= 0.0:
                # No coordinate of Phi(tau)^T l or of w(r) changes sign for tau, r >= 0 (always
                # so for position directions of the double integrator): |a + tau b| =
                # |a| + tau |b|, and rho is a quadratic in tau with vector coefficients.
                (e_center, e_half), (w_center, w_half) = self._e0, self._w
                constant = L @ e_center + np.abs(L) @ e_half
                linear = LA @ e_center + np.abs(LA) @ e_half + W0 @ w_center + np.abs(W0) @ w_half
                quadratic = (W1 @ w_center + np.abs(W1) @ w_half) / 2.0
                values = constant + times[:, None] * (linear + times[:, None] * quadratic)
                if not with_curvature:
                    return values
                return values, np.maximum(0.0, -2.0 * quadratic)[None, :]
            G = L[None, :, :] + times[:, None, None] * LA[None, :, :]  # (N+1, k, n)
            values = box_support(E0.lower, E0.upper, G) + affine_input_integral(
                W0[None], W1[None], times[:, None, None], W.lower, W.upper
            )
            if not with_curvature:
                return values
            at_start = W0[None] + times[:-1, None, None] * W1[None]  # (N, k, m)
            heading = np.where(at_start != 0.0, at_start, W1[None])
            slope = (W1[None] * np.where(heading > 0.0, W.upper, W.lower)).sum(axis=-1)
            return values, np.maximum(0.0, -slope)
        G = L @ self._transitions  # (N+1, k, n)
        values = box_support(E0.lower, E0.upper, G) + cumulative_input_integral(
            A, B, W.lower, W.upper, L, times
        )
        if not with_curvature:
            return values
        norm_A = float(np.linalg.norm(A, 2))
        constant = norm_A**2 * set_radius(E0) + float(np.linalg.norm(A @ B, 2)) * set_radius(W)
        growth = math.exp(norm_A * self.time_step)
        return values, constant * growth * np.linalg.norm(G[:-1], axis=-1)


def error_sets(
    system: LinearSystem,
    estimation_error: Box,
    actuation_error: Box,
    dt: float,
    num_steps: int,
) -> ErrorSets:
    """The reachable sets ``E(t_k)`` of the error dynamics from ``-E0`` under W, k = 0..N.

    Args:
        system: an LTI :class:`LinearSystem` (the double integrator gets closed forms).
        estimation_error: E0, a Box in the state space: the measurement error ``n`` of the
            estimate ``x_hat = x + n``; the true error ``x - x_hat = -n`` lies in ``-E0``.
        actuation_error: W, a Box in the input space.
        dt: the step in seconds (> 0).
        num_steps: N >= 1.

    Returns:
        An :class:`ErrorSets` whose support queries are vectorised over steps and directions.
    """
    if not isinstance(system, LinearSystem):
        raise NerfreachError(f"system: expected a LinearSystem, got {type(system).__name__}")
    if not isinstance(estimation_error, Box) or estimation_error.dim != system.state_dim:
        raise NerfreachError(f"estimation_error: expected a Box of dimension {system.state_dim}")
    if not isinstance(actuation_error, Box) or actuation_error.dim != system.input_dim:
        raise NerfreachError(f"actuation_error: expected a Box of dimension {system.input_dim}")
    step = as_time(dt, "dt")
    if step <= 0.0:
        raise NerfreachError(f"dt: expected a time step > 0 s, got {step}")
    count = as_count(num_steps, "num_steps", minimum=1)
    times = np.arange(count + 1) * step
    matrices = None if system.is_nilpotent else transitions(system.A, times)
    return ErrorSets(
        system=system,
        estimation_error=estimation_error,
        actuation_error=actuation_error,
        time_step=step,
        times=times,
        _transitions=matrices,
    )
