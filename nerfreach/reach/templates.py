"""Template polytopes: outer approximations of R(t) with facet normals fixed in advance."""

from __future__ import annotations

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, normalized_halfspaces
from nerfreach.geometry.validation import as_finite_array
from nerfreach.reach.sets import Box
from nerfreach.reach.support import check_system, support_function
from nerfreach.reach.systems import LinearSystem, TimeVaryingSystem


def template_polytope(
    system: LinearSystem | TimeVaryingSystem,
    initial_set,
    input_set: Box,
    t: float,
    directions,
    positions_only: bool = True,
    method: str = "auto",
) -> Polytope:
    """The template polytope ``{p : d^T p <= rho_R(t)(Pi^T d), d in D}``.

    Every facet touches the set (its support value is attained, e.g. by the Lemma-1 contact
    point), so the template is the tightest outer polytope with these normals.

    Args:
        system: a :class:`LinearSystem` or :class:`TimeVaryingSystem`.
        initial_set: X0: a :class:`Box`, a ``geometry.Polytope`` or a point (n,).
        input_set: U, a :class:`Box`.
        t: the time >= 0 in seconds.
        directions: (k, p) facet normals D (need not be unit; they must positively span R^p so
            the template is bounded). With ``positions_only`` they live in the position
            subspace: the first p state coordinates (p < n; p = n / 2 for ``[p; v]``), and
            ``Pi^T d = [d; 0]``. Otherwise p = n and the template is in the full state space.
        positions_only: project onto the positions (default) or keep the full state.
        method: as for :func:`support_function`.

    Returns:
        A ``nerfreach.geometry.Polytope`` of dimension p (unit-normal rows, redundant ones
        dropped by ``Polytope.from_halfspaces``).
    """
    system = check_system(system)
    n = system.state_dim
    D = as_finite_array(directions, "directions", ndim=2)
    p = D.shape[1]
    if positions_only and not 1 <= p < n:
        raise NerfreachError(
            f"directions: with positions_only expected (k, p) with 1 <= p < {n}, got {D.shape}"
        )
    if not positions_only and p != n:
        raise NerfreachError(f"directions: expected (k, {n}) full-state normals, got {D.shape}")
    if D.shape[0] == 0 or np.any(np.linalg.norm(D, axis=1) == 0.0):
        raise NerfreachError("directions: expected at least one row and no zero rows")
    L = np.zeros((D.shape[0], n))
    L[:, :p] = D
    values = support_function(system, initial_set, input_set, t, L, method=method)
    return Polytope.from_halfspaces(*normalized_halfspaces(D, values, "directions"))
