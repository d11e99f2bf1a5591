"""Qhull wrappers: convex hulls of points and vertices of half-space intersections.

Both directions go through scipy's qhull. Qhull triangulates its output (option ``Qt``), so a
face of the polytope comes back as several simplices with the same hyperplane; the functions
here merge those back into one facet each (adjacent simplices whose hyperplanes agree within a
tolerance), so a cube's hull has 6 facets and a box's H-representation gives 8 vertices.

The half-space side uses the polar (dual) construction: with an interior point ``c``, the
set ``{x : A x <= b}`` is bounded exactly when the origin lies strictly inside the hull of
the dual points ``a_i / (b_i - a_i . c)``; the dual hull's vertices are the non-redundant
rows and each dual facet is one primal vertex.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

# Two simplices are one facet when their unit normals and offsets (relative to the cloud's
# size) agree within this tolerance. Qhull gives the simplices of one merged facet identical
# equations, so the tolerance only has to absorb round-off.
FACET_MERGE_TOLERANCE = 1e-9

# A cloud whose thinnest extent is below this fraction of its largest is flat.
FLATNESS_TOLERANCE = 1e-9

# Point clouds larger than this are first filtered by an inner polytope (Akl-Toussaint).
PREFILTER_MIN_POINTS = 2000


class UnboundedError(Exception):
    """Raised internally when a half-space intersection is unbounded."""


@dataclass(frozen=True)
class HullFacets:
    """Merged facets of a convex hull.

    Attributes:
        A: (m, n) unit outward normals.
        b: (m,) offsets, each the maximum of ``A[j] . x`` over the facet's points.
        vertex_indices: indices (into the points given) of the extreme points, sorted.
        incidence: (vertex rows, facet rows) of every vertex-facet incidence, as two
            equally long arrays indexing ``points[vertex_indices]`` and ``A``.
    """

    A: np.ndarray
    b: np.ndarray
    vertex_indices: np.ndarray
    incidence: tuple[np.ndarray, np.ndarray]


def flatness_ratio(points: np.ndarray) -> float:
    """The smallest over the largest singular value of the centred cloud (0 for flat)."""
    centred = points - points.mean(axis=0)
    singular_values = np.linalg.svd(centred, compute_uv=False)
    largest = singular_values[0]
    if largest <= 0.0:
        return 0.0
    return float(singular_values[-1] / largest)


def extreme_point_indices(points: np.ndarray) -> np.ndarray:
    """Indices of the extreme points of a 2-D or 3-D cloud in the axis/edge/corner directions.

    Works on coordinate columns (sums and differences written into one reused buffer),
    which is several times faster than a matrix product with an inner dimension of 3 and
    avoids page-faulting fresh temporaries.
    """
    dim = points.shape[1]
    columns = [np.ascontiguousarray(points[:, axis]) for axis in range(dim)]
    buffer = np.empty_like(columns[0])
    indices: list[int] = []

    def record(values: np.ndarray) -> None:
        indices.append(int(np.argmax(values)))
        indices.append(int(np.argmin(values)))

    for column in columns:
        record(column)
    for first, second in itertools.combinations(range(dim), 2):
        record(np.add(columns[first], columns[second], out=buffer))
        record(np.subtract(columns[first], columns[second], out=buffer))
    if dim == 3:
        x, y, z = columns
        for sign_y, sign_z in ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)):
            np.multiply(y, sign_y, out=buffer)
            buffer += x
            if sign_z > 0:
                buffer += z
            else:
                buffer -= z
            record(buffer)
    return np.unique(np.array(indices))


def is_flat(
    points: np.ndarray,
    extremes: np.ndarray | None = None,
    tolerance: float = FLATNESS_TOLERANCE,
) -> bool:
    """Whether the cloud lies in a hyperplane (thinnest / largest extent below tolerance).

    When ``extremes`` (indices of some of the points) are given, they are tested first: if
    they are not flat, neither is the cloud (a superset has at least their rank).
    """
    dim = points.shape[1]
    if extremes is not None and extremes.size >= dim + 1:
        if flatness_ratio(points[extremes]) >= tolerance:
            return False
    return flatness_ratio(points) < tolerance


def _merge_coplanar(
    equations: np.ndarray, neighbors: np.ndarray, scale: float
) -> tuple[int, np.ndarray]:
    """Labels the simplices of a qhull output so that adjacent coplanar ones share a label."""
    count, dim_plus_one = equations.shape
    dim = dim_plus_one - 1
    rows = np.repeat(np.arange(count), dim)
    cols = neighbors.reshape(-1)
    difference = np.abs(equations[rows] - equations[cols])
    difference[:, -1] /= scale
    same = difference.max(axis=1) <= FACET_MERGE_TOLERANCE
    rows, cols = rows[same], cols[same]
    if rows.size == 0:
        return count, np.arange(count)
    graph = coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(count, count))
    return connected_components(graph, directed=False)


def _inner_polytope_filter(points: np.ndarray, extremes: np.ndarray) -> np.ndarray:
    """Indices of the points that may be hull vertices (Akl-Toussaint heuristic).

    The hull of the extreme points in the axis/edge/corner directions is an inner polytope:
    a point strictly inside it (by a relative margin) cannot be a vertex of the full hull.
    Points inside an axis-aligned box inscribed in it are dropped first (a few comparisons
    each); the rest are tested against its facets, column by column.
    """
    dim = points.shape[1]
    everything = np.arange(points.shape[0])
    if extremes.size < dim + 1 or flatness_ratio(points[extremes]) < 1e-6:
        return everything
    try:
        inner = ConvexHull(points[extremes])
    except QhullError:
        return everything
    extreme_points = points[extremes]
    lower = extreme_points.min(axis=0)
    upper = extreme_points.max(axis=0)
    margin = 1e-9 * float(np.max(upper - lower))
    center = extreme_points.mean(axis=0)
    half_widths = 0.5 * (upper - lower)
    normals = inner.equations[:, :-1]
    offsets = inner.equations[:, -1] + margin  # shrunk by the margin
    # Box centre c, half widths s * w inside {n . x + o <= 0}: n . c + s |n| . w + o <= 0.
    scale = float(np.min(-(normals @ center + offsets) / (np.abs(normals) @ half_widths)))
    if not np.isfinite(scale) or scale <= 0.0:
        return everything
    box_lower = center - scale * half_widths
    box_upper = center + scale * half_widths
    outside = np.zeros(points.shape[0], dtype=bool)
    test = np.empty(points.shape[0], dtype=bool)
    for axis in range(dim):
        column = points[:, axis]
        outside |= np.less_equal(column, box_lower[axis], out=test)
        outside |= np.greater_equal(column, box_upper[axis], out=test)
    survivors = np.flatnonzero(outside)
    columns = [np.ascontiguousarray(points[survivors, axis]) for axis in range(dim)]
    buffer = np.empty(survivors.size)
    term = np.empty(survivors.size)
    keep = np.zeros(survivors.size, dtype=bool)
    test = np.empty(survivors.size, dtype=bool)
    for normal, offset in zip(normals.tolist(), offsets.tolist(), strict=True):
        np.multiply(columns[0], normal[0], out=buffer)
        for axis in range(1, dim):
            buffer += np.multiply(columns[axis], normal[axis], out=term)
        keep |= np.greater(buffer, -offset, out=test)
    return survivors[keep]


def hull_facets(points: np.ndarray, extremes: np.ndarray | None = None) -> HullFacets:
    """Merged facets and extreme points of the convex hull of ``points`` ((k, n), validated).

    Args:
        points: (k, n) finite, not flat.
        extremes: optional ``extreme_point_indices(points)`` when the caller has them.

    Raises:
        QhullError: when qhull fails (callers validate flatness first).
    """
    count, dim = points.shape
    candidates = np.arange(count)
    if count >= PREFILTER_MIN_POINTS and dim in (2, 3):
        if extremes is None:
            extremes = extreme_point_indices(points)
        candidates = _inner_polytope_filter(points, extremes)
    candidate_points = points[candidates]
    # (Axis-0 reductions of tall arrays are slow; the candidates keep the axis extremes.)
    scale = float(np.max(candidate_points.max(axis=0) - candidate_points.min(axis=0)))
    hull = ConvexHull(candidate_points)
    equations = hull.equations
    simplices = hull.simplices
    num_groups, labels = _merge_coplanar(equations, hull.neighbors, scale)
    if num_groups == equations.shape[0]:
        first = np.arange(num_groups)
    else:
        _, first = np.unique(labels, return_index=True)
        # np.unique sorts labels 0..num_groups-1, so first[g] is a simplex of group g.
    A = equations[first, :-1]
    A = A / np.linalg.norm(A, axis=1, keepdims=True)
    # b[g] = max over the points of group g's simplices of A[g] . x (exact containment of
    # those points; every other point is inside by qhull's construction up to round-off).
    group_of_simplex = labels
    values = np.einsum("skd,sd->sk", candidate_points[simplices], A[group_of_simplex])
    if num_groups == equations.shape[0]:
        b = values.max(axis=1)
    else:
        b = np.full(num_groups, -np.inf)
        np.maximum.at(b, group_of_simplex, values.max(axis=1))
    # Extreme points: hull vertices that lie on at least `dim` distinct merged facets.
    codes = simplices.reshape(-1).astype(np.int64) * num_groups + np.repeat(group_of_simplex, dim)
    codes = np.unique(codes)
    incident_vertices, incident_facets = np.divmod(codes, num_groups)
    incidence = np.bincount(incident_vertices, minlength=candidate_points.shape[0])
    vertex_local = np.flatnonzero(incidence >= dim)  # sorted
    # Incidence pairs in terms of the returned vertices (rows of points[vertex_indices]).
    position = np.full(candidate_points.shape[0], -1, dtype=np.int64)
    order = np.argsort(candidates[vertex_local], kind="stable")
    position[vertex_local[order]] = np.arange(vertex_local.size)
    keep = position[incident_vertices] >= 0
    return HullFacets(
        A=A,
        b=b,
        vertex_indices=candidates[vertex_local[order]],
        incidence=(position[incident_vertices[keep]], incident_facets[keep]),
    )


def halfspace_vertices(
    A: np.ndarray, b: np.ndarray, interior_point: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of ``{x : A x <= b}`` and the indices of its non-redundant rows.

    Args:
        A: (m, n) rows, unit norm.
        b: (m,) offsets.
        interior_point: a point with ``A c < b`` strictly.

    Returns:
        (vertices (k, n), kept_rows (r,) sorted indices into A).

    Raises:
        UnboundedError: when the set is unbounded (or the dual hull is degenerate).
    """
    slack = b - A @ interior_point
    if np.any(slack <= 0.0):
        raise ValueError("interior_point is not strictly inside")
    dual_points = A / slack[:, None]
    dim = A.shape[1]
    if dual_points.shape[0] < dim + 1:
        raise UnboundedError
    dual_scale = float(np.max(np.abs(dual_points)))
    try:
        dual_hull = ConvexHull(dual_points)
    except QhullError as error:
        raise UnboundedError from error
    offsets = dual_hull.equations[:, -1]
    # Origin strictly inside the dual hull <=> bounded. -offset is the distance from the
    # origin to a dual facet, i.e. 1 / (distance from c to the primal vertex).
    if np.any(offsets >= -1e-12 * dual_scale):
        raise UnboundedError
    num_groups, labels = _merge_coplanar(
        dual_hull.equations, dual_hull.neighbors, max(dual_scale, 1e-300)
    )
    if num_groups == dual_hull.equations.shape[0]:
        equations = dual_hull.equations
    else:
        _, first = np.unique(labels, return_index=True)
        equations = dual_hull.equations[first]
    vertices = interior_point - equations[:, :-1] / equations[:, -1:]
    kept_rows = np.sort(dual_hull.vertices)
    return vertices, kept_rows
