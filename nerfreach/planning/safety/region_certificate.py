"""Certified free corridor regions: each nearby obstacle lies beyond a region facet by a gap.

Iris separates each obstacle from the region by a plane tangent to the obstacle at a contact
point that its solver finds only to the solver's accuracy, so the region it returns may
overlap a C-space obstacle by about that accuracy. ``certify_region`` makes the region
provably clear of the obstacles it is given, each given by its vertices (C_i is their
convex hull): for each obstacle, the region facet ``a^T x <= b`` that separates it best
(the largest ``min_v a^T v − b`` over the obstacle's vertices v) is moved toward the region,
if needed, until ``a^T v >= b + gap`` for every vertex. Then the obstacle lies in
``{a^T x >= b + gap}`` and the region in ``{a^T x <= b}``: they are disjoint, with ``gap``
between them along ``a``. The test is exact up to the rounding of the products ``a^T v``
(about 1e-15 m at the scale of metres), far below the gap. Moving a facet toward the region
only shrinks it, so a certificate found for one obstacle survives the moves made for the
others.

Obstacles not passed to Iris need no certificate: their bounding boxes miss the box that
the region is kept in (``nerfreach.planning.paths.corridor``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from nerfreach.geometry import normalized_halfspaces

__all__ = [
    "REGION_GAP",
    "certify_region",
    "separation_gaps",
]

REGION_GAP = 1e-6
"""The gap (m) that ``certify_region`` leaves between a region and each obstacle: well above
the rounding of the test, well above Iris's contact accuracy (about 1e-7 m), and far below
any tube or margin of the MPC."""


def separation_gaps(
    A: np.ndarray, b: np.ndarray, obstacle_vertices: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """``(best, facet)``: for each obstacle, the largest ``min_v a_j^T v − b_j`` over the
    region's unit rows j (> 0: that facet separates the obstacle from the region by that
    much) and the facet j that attains it."""
    best = np.full(len(obstacle_vertices), -np.inf)
    facet = np.zeros(len(obstacle_vertices), dtype=int)
    for i, vertices in enumerate(obstacle_vertices):
        gaps = (np.asarray(vertices, dtype=float) @ A.T).min(axis=0) - b  # (m,)
        facet[i] = int(np.argmax(gaps))
        best[i] = gaps[facet[i]]
    return best, facet


def certify_region(
    A: np.ndarray,
    b: np.ndarray,
    obstacle_vertices: Sequence[np.ndarray],
    gap: float = REGION_GAP,
) -> tuple[np.ndarray, np.ndarray]:
    """The region ``{A x <= b}`` (unit rows on return) with facets moved toward it so that
    every obstacle (vertices ``(n_i, 3)`` each) lies at least ``gap`` beyond one facet (see
    the module docstring). The region may become smaller, or empty if an obstacle was not
    separated at all; the caller checks what it still contains."""
    A, b = normalized_halfspaces(np.asarray(A, dtype=float), np.asarray(b, dtype=float))
    if not len(obstacle_vertices):
        return A, b
    best, facet = separation_gaps(A, b, obstacle_vertices)
    moved = b.copy()
    for shortfall, j in zip(gap - best, facet, strict=True):
        if shortfall > 0:
            moved[j] = min(moved[j], b[j] - shortfall)
    return A, moved
