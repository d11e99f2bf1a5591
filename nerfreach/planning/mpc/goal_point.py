"""The goal's centre: the point the MPC's terminal cost brings the nominal plan to rest at.

The terminal goal term is ``goal_weight ||p_N − c_G||²`` with ``c_G`` the Chebyshev centre
of G (the centre of the largest ball in G): the point with the most room to every facet, so
that a robot held near it under a push keeps the most distance to G's boundary. A term over
``p_N + e − y`` with ``e`` free in the terminal error set and ``y`` free in G (the distance
from the terminal reachable set to G) is zero anywhere within the terminal tube of G: a dead
zone as wide as the tube, in which nothing pulls the robot back when a push moves it, so it
drifts out of G. The running goal terms keep ``y`` free in G; only the terminal one is fixed.
"""

from __future__ import annotations

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry.polytope import chebyshev_ball_lp

__all__ = ["goal_centre"]


def goal_centre(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The Chebyshev centre of ``{x : A x <= b}`` (unit rows, bounded), by one LP."""
    result = chebyshev_ball_lp(A, b, (0.0, None))
    if result.status != 0 or result.x is None:
        raise NerfreachError(f"goal: could not find the goal's centre ({result.message})")
    return np.asarray(result.x[:-1], dtype=float)
