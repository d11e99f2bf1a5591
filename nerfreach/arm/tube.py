"""The joint-space error tube of ``q̈ = u + w`` and the margins of the corridor rows.

The arm is a joint-space double integrator: an inner computed-torque loop (assumed, not
simulated) turns the commanded joint acceleration u into ``q̈ = u + w`` with the actuation
error w in the box W, for every joint at once. The estimate ``x̂ = [q̂; q̇̂]`` has its error in
the box E0. The reach core's :func:`~nerfreach.reach.error_sets` gives the error sets
``E(t_k)`` of this n-D LTI system (DESIGN §4), and their projections onto the joint angles
bound how far the true configuration can be from the nominal plan:

* ``segment_margin(F)[k, j]`` bounds ``f_j·(q(t) − q_nom(t))`` over ``[t_k, t_{k+1}]``
  (the union of the projected sets over the segment, :meth:`ErrorSets.position_tube_support`);
* ``chord_margin(F)[j]`` bounds how far the nominal, which accelerates at a constant
  ``|u_i| <= ū_i`` over a step of length h, leaves the chord between its step ends along
  ``f_j``: ``Σ_i |f_ij| ū_i h² / 8``.

A row ``f·q <= g`` of a region then holds for the true configuration on the whole segment if
both nominal step ends satisfy ``f·q <= g − segment_margin − chord_margin`` (the nominal
segment lies in the convex shrunk region up to the chord bound).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerfreach.reach import Box, ErrorSets, LinearSystem, error_sets

__all__ = ["JointTube", "joint_tube"]


@dataclass(frozen=True, eq=False)
class JointTube:
    """The error sets of the joint-space double integrator over one horizon."""

    sets: ErrorSets
    """``E(t_k)``, k = 0..N, of the 2n-dimensional state error."""
    nominal_input: np.ndarray
    """(n,) the nominal input bound ``ū = u_max − w`` per joint (the box U ⊖ W)."""
    time_step: float
    """h, seconds."""

    @property
    def horizon(self) -> int:
        """N, the number of steps."""
        return self.sets.num_steps

    def segment_margin(self, F: np.ndarray) -> np.ndarray:
        """(N, m): bounds on ``f_j·e`` over each segment's error sets, for rows F (m, n)."""
        return self.sets.position_tube_support(np.atleast_2d(F))

    def point_margin(self, F: np.ndarray) -> np.ndarray:
        """(N+1, m): support of the projected error sets ``E(t_k)`` along the rows F."""
        return self.sets.position_support(np.atleast_2d(F))

    def chord_margin(self, F: np.ndarray) -> np.ndarray:
        """(m,): ``Σ_i |F_ji| ū_i h² / 8``, the nominal's bulge off its chords along each row."""
        return np.abs(np.atleast_2d(F)) @ self.nominal_input * self.time_step**2 / 8.0


def joint_tube(
    num_joints: int,
    max_acceleration: float,
    actuation_error: float,
    estimation_error_position: float,
    estimation_error_velocity: float,
    time_step: float,
    horizon: int,
) -> JointTube:
    """The tube of ``q̈ = u + w`` (n joints) for boxes W and E0 of the given half widths."""
    n = int(num_joints)
    system = LinearSystem.double_integrator(n)
    e0 = Box.symmetric(
        np.concatenate(
            [
                np.full(n, float(estimation_error_position)),
                np.full(n, float(estimation_error_velocity)),
            ]
        )
    )
    w = Box.symmetric(np.full(n, float(actuation_error)))
    sets = error_sets(system, e0, w, time_step, horizon)
    nominal = np.full(n, float(max_acceleration) - float(actuation_error))
    return JointTube(sets=sets, nominal_input=nominal, time_step=float(time_step))
