"""The one interface to a compact convex set that the geometry and reach cores accept.

A :class:`ConvexSet` answers four questions, in the spirit of hj_reachability's sets
(``extreme_point``): its dimension, its support function ``h(d) = max_{x in S} d . x``, a
point attaining it, and membership. ``nerfreach.reach.Box`` and
``nerfreach.geometry.Polytope`` implement it; the reach functions take any ConvexSet as an
initial set.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class ConvexSet(Protocol):
    """A compact convex set in R^n, known through its support function.

    ``support`` and ``support_point`` take one direction (n,) or several (k, n), which need
    not be unit; ``contains`` one point (n,) or several (k, n).
    """

    @property
    def dim(self) -> int:
        """The ambient dimension n."""
        ...

    def support(self, directions: Any) -> float | np.ndarray:
        """``max_{x in S} d . x``: a float for (n,), (k,) for (k, n)."""
        ...

    def support_point(self, direction: Any) -> np.ndarray:
        """A point of S attaining the support: (n,) for (n,), (k, n) for (k, n)."""
        ...

    def contains(self, points: Any, tol: float = 1e-9) -> bool | np.ndarray:
        """Whether each point lies in S, up to ``tol``: a bool for (n,), (k,) for (k, n)."""
        ...
