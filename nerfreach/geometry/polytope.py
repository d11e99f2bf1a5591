"""Bounded convex polytopes in both representations, with Drake at the boundary.

A :class:`Polytope` keeps the H-representation ``{x : A x <= b}`` (unit rows, no redundant
rows) and the V-representation (its vertices) together, so support values, containment
tests and Minkowski sums each use the representation that suits them. Inside, everything
is numpy/scipy (qhull for hulls and half-space intersections, HiGHS for one Chebyshev LP);
Drake's ``HPolyhedron`` / ``VPolytope`` are produced and accepted at the boundary.
"""

from __future__ import annotations

import functools
import itertools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import linprog
from scipy.sparse import coo_matrix
from scipy.spatial import ConvexHull, QhullError

from nerfreach.errors import NerfreachError
from nerfreach.geometry.hull import (
    PREFILTER_MIN_POINTS,
    UnboundedError,
    extreme_point_indices,
    halfspace_vertices,
    hull_facets,
    is_flat,
)
from nerfreach.geometry.validation import as_float_array
from nerfreach.io_utils import atomic_write_json

__all__ = [
    "FULL_DIMENSION_TOLERANCE",
    "Polytope",
    "as_float_array",
    "convex_hull",
    "load_polytope_json",
    "normalized_halfspaces",
    "save_polytope_json",
]

if TYPE_CHECKING:
    from pydrake.geometry.optimization import HPolyhedron, VPolytope

# A Chebyshev ball smaller than this (relative to 1 + max |b|) means "not full-dimensional".
FULL_DIMENSION_TOLERANCE = 1e-10

# Row norms below this are treated as zero rows.
ZERO_ROW_TOLERANCE = 1e-12


def _read_only(array: np.ndarray) -> np.ndarray:
    """A read-only float64 copy (no copy when already read-only, so arrays are shared)."""
    if array.dtype == np.float64 and not array.flags.writeable and array.flags.c_contiguous:
        return array
    array = np.array(array, dtype=np.float64, order="C")
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False, repr=False)
class Polytope:
    """A bounded, full-dimensional convex polytope ``{x : A x <= b}`` in R^n with vertices.

    Build one with :meth:`from_points`, :meth:`from_halfspaces`, :meth:`box` or the Drake
    converters; the plain constructor trusts its arguments (shapes are checked, geometry is
    not), so the two representations must already describe the same set.

    It implements :class:`nerfreach.geometry.ConvexSet` (``dim``, ``support``,
    ``support_point``, ``contains``). Derived data (volume, centre, vertex-facet incidence,
    normal-cone signs, edges, faces) is computed once per polytope
    (``functools.cached_property``; the dataclass is frozen, the cache lives in the
    instance ``__dict__``).

    Attributes:
        A: (m, n) outward facet normals, unit rows.
        b: (m,) offsets.
        vertices: (k, n) the extreme points.
    """

    A: np.ndarray
    b: np.ndarray
    vertices: np.ndarray
    # The vertex-facet incidence when the constructor knows it (qhull, translations).
    _incidence: tuple[np.ndarray, np.ndarray] | None = field(
        default=None, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        A = _read_only(np.asarray(self.A, dtype=np.float64))
        b = _read_only(np.asarray(self.b, dtype=np.float64).reshape(-1))
        vertices = _read_only(np.asarray(self.vertices, dtype=np.float64))
        if A.ndim != 2 or vertices.ndim != 2 or A.shape[1] != vertices.shape[1]:
            raise NerfreachError(
                f"Polytope needs A (m, n) and vertices (k, n), got A {A.shape} and "
                f"vertices {vertices.shape}"
            )
        if b.shape[0] != A.shape[0]:
            raise NerfreachError(f"Polytope needs b of shape ({A.shape[0]},), got {b.shape}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "vertices", vertices)

    def __repr__(self) -> str:
        return (
            f"Polytope(dim={self.dim}, num_facets={self.num_facets}, "
            f"num_vertices={self.vertices.shape[0]})"
        )

    # ----------------------------------------------------------------------------- shape

    @property
    def dim(self) -> int:
        """The ambient dimension n."""
        return int(self.A.shape[1])

    @property
    def num_facets(self) -> int:
        """The number of facets (rows of A)."""
        return int(self.A.shape[0])

    @property
    def num_vertices(self) -> int:
        """The number of vertices."""
        return int(self.vertices.shape[0])

    # ------------------------------------------------------------------------ constructors

    @classmethod
    def from_points(cls, points: Any) -> Polytope:
        """The convex hull of a point cloud (qhull), with coplanar simplices merged.

        Duplicate points are fine. Every vertex of the result is one of the points.

        Args:
            points: (k, n) array, n >= 2, k >= n + 1, finite, not all in one hyperplane.

        Raises:
            NerfreachError: naming ``points`` for too few points, non-finite values, a wrong
                shape or a flat (coplanar / collinear) cloud.
        """
        return _hull_of(points, "points")

    @classmethod
    def from_halfspaces(cls, A: Any, b: Any) -> Polytope:
        """The polytope ``{x : A x <= b}``; rows are normalised and redundant rows removed.

        Args:
            A: (m, n) finite array.
            b: (m,) finite array.

        Raises:
            NerfreachError: naming ``A``/``b`` for wrong shapes, non-finite values, an empty
                or lower-dimensional set, or an unbounded set.
        """
        A = as_float_array(A, "A", (None, None))
        if A.shape[1] < 1 or A.shape[0] < 1:
            raise NerfreachError(f"A must have shape (m, n) with m, n >= 1, got {A.shape}")
        b = as_float_array(b, "b", (A.shape[0],))
        A, b = normalized_halfspaces(A, b)
        interior = _chebyshev_interior_point(A, b)
        return _from_halfspaces_with_interior(A, b, interior, "A, b")

    @classmethod
    def box(cls, lower: Any, upper: Any) -> Polytope:
        """The axis-aligned box ``lower <= x <= upper`` (strictly ``lower < upper``)."""
        lower = as_float_array(lower, "lower", (None,))
        upper = as_float_array(upper, "upper", (lower.shape[0],))
        if lower.shape[0] < 1:
            raise NerfreachError("lower must have at least one component")
        if np.any(upper <= lower):
            raise NerfreachError(
                f"upper must be greater than lower in every component, got lower={lower.tolist()}"
                f" upper={upper.tolist()}"
            )
        dim = lower.shape[0]
        identity = np.eye(dim)
        A = np.vstack([identity, -identity])
        b = np.concatenate([upper, -lower])
        corners = np.array(list(itertools.product((0, 1), repeat=dim)), dtype=bool)
        vertices = np.where(corners, upper, lower)
        return cls(A=A, b=b, vertices=vertices)

    @classmethod
    def from_hpolyhedron(cls, h: HPolyhedron) -> Polytope:
        """From a Drake ``HPolyhedron`` (validated like :meth:`from_halfspaces`)."""
        try:
            A, b = h.A(), h.b()
        except AttributeError:
            raise NerfreachError(
                f"h must be a pydrake HPolyhedron, got {type(h).__name__}"
            ) from None
        return cls.from_halfspaces(A, b)

    @classmethod
    def from_vpolytope(cls, v: VPolytope) -> Polytope:
        """From a Drake ``VPolytope`` (the hull of its vertices)."""
        try:
            points = np.asarray(v.vertices()).T
        except AttributeError:
            raise NerfreachError(f"v must be a pydrake VPolytope, got {type(v).__name__}") from None
        return _hull_of(points, "v")

    def to_hpolyhedron(self) -> HPolyhedron:
        """This polytope as a Drake ``HPolyhedron``."""
        from pydrake.geometry.optimization import HPolyhedron

        return HPolyhedron(np.array(self.A), np.array(self.b))

    def to_vpolytope(self) -> VPolytope:
        """This polytope as a Drake ``VPolytope`` (vertices as columns)."""
        from pydrake.geometry.optimization import VPolytope

        return VPolytope(np.array(self.vertices.T))

    # ---------------------------------------------------------------------------- queries

    def support(self, directions: Any) -> float | np.ndarray:
        """The support function ``h(d) = max_{x in P} d . x``.

        Args:
            directions: (n,) one direction, or (k, n) several (need not be unit).

        Returns:
            a float for one direction, else a (k,) array.
        """
        directions = self._directions(directions, "directions")
        if directions.ndim == 1:
            return float(np.max(self.vertices @ directions))
        return np.max(directions @ self.vertices.T, axis=1)

    def support_point(self, direction: Any) -> np.ndarray:
        """A vertex attaining the support value: (n,) -> (n,), or (k, n) -> (k, n)."""
        direction = self._directions(direction, "direction")
        if direction.ndim == 1:
            return self.vertices[int(np.argmax(self.vertices @ direction))].copy()
        return self.vertices[np.argmax(direction @ self.vertices.T, axis=1)]

    def contains(self, points: Any, tol: float = 1e-9) -> bool | np.ndarray:
        """Whether points satisfy ``A x <= b + tol``.

        Args:
            points: (n,) one point or (k, n) several.
            tol: slack allowed on every facet (metres).

        Returns:
            a bool for one point, else a (k,) bool array.
        """
        points = self._directions(points, "points")
        if points.ndim == 1:
            return bool(np.all(self.A @ points <= self.b + tol))
        return np.all(points @ self.A.T <= self.b + tol, axis=1)

    def volume(self) -> float:
        """The n-dimensional volume (area in 2-D)."""
        return self._volume

    def center(self) -> np.ndarray:
        """The centroid of the vertices (an interior point)."""
        return self._center.copy()

    @functools.cached_property
    def _volume(self) -> float:
        return float(ConvexHull(self.vertices).volume)

    @functools.cached_property
    def _center(self) -> np.ndarray:
        center = self.vertices.mean(axis=0)
        center.flags.writeable = False
        return center

    # ----------------------------------------------------------------------- combinatorics

    @functools.cached_property
    def incidence(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertex_rows, facet_rows)``: every vertex-facet incidence, as two equal arrays.

        From qhull when the polytope came from a hull; otherwise the facets whose slack at
        the vertex is within 1e-9 of the polytope's size. Read-only, sorted by vertex.
        """
        if self._incidence is not None:
            vertex_rows, facet_rows = self._incidence
            if not (vertex_rows.flags.writeable or facet_rows.flags.writeable):
                return vertex_rows, facet_rows  # carried from a polytope that sorted them
        else:
            scale = max(float(np.abs(self.vertices).max(initial=0.0)), 1.0)
            slack = self.b[None, :] - self.vertices @ self.A.T  # (k, m), >= 0
            vertex_rows, facet_rows = np.nonzero(slack <= 1e-9 * scale)
        order = np.lexsort((facet_rows, vertex_rows))
        vertex_rows = np.array(vertex_rows[order], dtype=np.int64)
        facet_rows = np.array(facet_rows[order], dtype=np.int64)
        vertex_rows.flags.writeable = False
        facet_rows.flags.writeable = False
        return vertex_rows, facet_rows

    @functools.cached_property
    def normal_cone_signs(self) -> np.ndarray:
        """(k, n, 2) booleans: may vertex k's normal cone reach ``x_axis > 0`` / ``< 0``?

        The interior of a vertex's normal cone lies in ``{x_axis < 0}`` when no incident facet
        normal has a positive component on that axis, and similarly for the other sign (a
        superset test: it never rules out a direction the cone reaches). Used to prune the
        vertex sums of a Minkowski sum with a box.
        """
        vertex_rows, facet_rows = self.incidence
        positive = self.A > -1e-12
        negative = self.A < 1e-12
        allowed = np.zeros((self.num_vertices, self.dim, 2), dtype=bool)
        for axis in range(self.dim):
            for side, mask in ((0, positive[:, axis]), (1, negative[:, axis])):
                counts = np.bincount(
                    vertex_rows, weights=mask[facet_rows], minlength=self.num_vertices
                )
                allowed[:, axis, side] = counts > 0.5
        allowed.flags.writeable = False
        return allowed

    def edges(self) -> np.ndarray:
        """The edges as ``(E, 2)`` vertex index pairs ``i < j`` (rows of :attr:`vertices`).

        Two vertices span an edge when the facets they share have normals of rank n − 1 (in
        3-D: they share two facets; in 2-D the edges are the facets). Built from the
        vertex-facet incidence and cached.
        """
        return self._edges.copy()

    def faces(self) -> list[np.ndarray]:
        """Each facet's vertex indices, one array per row of A, in cyclic order.

        In 3-D the order is counter-clockwise seen from outside (right-handed about the
        outward normal), so ``P.vertices[face]`` is the facet's polygon; in 2-D each facet
        is its two end points.
        """
        return [face.copy() for face in self._faces]

    @functools.cached_property
    def _edges(self) -> np.ndarray:
        vertex_rows, facet_rows = self.incidence
        incidence = coo_matrix(
            (np.ones(vertex_rows.size), (vertex_rows, facet_rows)),
            shape=(self.num_vertices, self.num_facets),
        ).tocsr()
        shared = (incidence @ incidence.T).tocoo()
        pick = (shared.row < shared.col) & (shared.data >= self.dim - 1 - 0.5)
        pairs = np.column_stack([shared.row[pick], shared.col[pick]]).astype(np.int64)
        if self.dim > 3:
            facets = [set(facet_rows[vertex_rows == v].tolist()) for v in range(self.num_vertices)]
            keep = [
                np.linalg.matrix_rank(self.A[sorted(facets[i] & facets[j])]) == self.dim - 1
                for i, j in pairs
            ]
            pairs = pairs[np.asarray(keep, dtype=bool)]
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))] if pairs.size else pairs
        pairs = pairs.reshape(-1, 2)
        pairs.flags.writeable = False
        return pairs

    @functools.cached_property
    def _faces(self) -> tuple[np.ndarray, ...]:
        vertex_rows, facet_rows = self.incidence
        faces = []
        for facet in range(self.num_facets):
            members = vertex_rows[facet_rows == facet]
            if self.dim == 3 and members.size >= 3:
                points = self.vertices[members]
                centre = points.mean(axis=0)
                normal = self.A[facet]
                axis_u = points[0] - centre
                axis_u = axis_u - normal * (axis_u @ normal)
                axis_u = axis_u / np.linalg.norm(axis_u)
                axis_v = np.cross(normal, axis_u)
                offsets = points - centre
                members = members[np.argsort(np.arctan2(offsets @ axis_v, offsets @ axis_u))]
            members = np.array(members, dtype=np.int64)
            members.flags.writeable = False
            faces.append(members)
        return tuple(faces)

    def _known_incidence(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The incidence if it is already known (given or computed), without computing it."""
        return self.__dict__.get("incidence", self._incidence)

    # ------------------------------------------------------------------------- transforms

    def translate(self, offset: Any) -> Polytope:
        """``P + offset``."""
        offset = as_float_array(offset, "offset", (self.dim,))
        # The vertex-facet incidence does not move.
        return Polytope(
            A=self.A,
            b=self.b + self.A @ offset,
            vertices=self.vertices + offset,
            _incidence=self._known_incidence(),
        )

    def reflect(self) -> Polytope:
        """``-P = {-x : x in P}`` (same vertex-facet incidence)."""
        return Polytope(
            A=-self.A, b=self.b, vertices=-self.vertices, _incidence=self._known_incidence()
        )

    def inflate(self, margin: float) -> Polytope:
        """The outer offset ``{x : A x <= b + margin}`` (every facet pushed out by margin).

        It contains the Euclidean margin-neighbourhood of P and equals it up to the corners.

        Raises:
            NerfreachError: naming ``margin`` when it is negative or not finite.
        """
        try:
            margin = float(margin)
        except (TypeError, ValueError):
            raise NerfreachError(f"margin must be a number, got {margin!r}") from None
        if not np.isfinite(margin) or margin < 0.0:
            raise NerfreachError(f"margin must be finite and >= 0, got {margin}")
        if margin == 0.0:
            return self
        return _from_halfspaces_with_interior(self.A, self.b + margin, self.center(), "margin")

    # -------------------------------------------------------------------------------- json

    def to_json_dict(self) -> dict[str, list]:
        """``{"A": [[...]], "b": [...], "vertices": [[...]]}`` (floats round-trip exactly)."""
        return {
            "A": self.A.tolist(),
            "b": self.b.tolist(),
            "vertices": self.vertices.tolist(),
        }

    @classmethod
    def from_json_dict(cls, d: Any, source: str = "<dict>") -> Polytope:
        """From ``{"A", "b"[, "vertices"]}`` (or ``{"vertices"}`` alone: their hull).

        Args:
            d: the decoded JSON object.
            source: the file or name quoted in error messages.

        Raises:
            NerfreachError: naming ``source`` and the key at fault.
        """
        if not isinstance(d, dict):
            raise NerfreachError(f"{source}: expected a JSON object, got {type(d).__name__}")
        has_halfspaces = "A" in d and "b" in d
        if not has_halfspaces:
            if "vertices" in d:
                return _hull_of(d["vertices"], f"{source}: key 'vertices'")
            raise NerfreachError(f"{source}: expected keys 'A' and 'b' (and 'vertices')")
        A = as_float_array(d["A"], f"{source}: key 'A'", (None, None))
        if A.shape[0] < 1 or A.shape[1] < 1:
            raise NerfreachError(f"{source}: key 'A' must be a non-empty (m, n) array")
        b = as_float_array(d["b"], f"{source}: key 'b'", (A.shape[0],))
        A, b = normalized_halfspaces(A, b, f"{source}: key 'b'")
        interior = None
        if d.get("vertices") is not None:
            vertices = as_float_array(
                d["vertices"], f"{source}: key 'vertices'", (None, A.shape[1])
            )
            if vertices.shape[0] >= A.shape[1] + 1:
                guess = vertices.mean(axis=0)
                if np.all(b - A @ guess > FULL_DIMENSION_TOLERANCE * (1.0 + np.abs(b).max())):
                    interior = guess
        if interior is None:
            interior = _chebyshev_interior_point(A, b, f"{source}: keys 'A', 'b'")
        return _from_halfspaces_with_interior(A, b, interior, f"{source}: keys 'A', 'b'")

    # ----------------------------------------------------------------------------- helpers

    def _directions(self, value: Any, name: str) -> np.ndarray:
        array = np.asarray(value, dtype=np.float64)
        if array.ndim not in (1, 2) or array.shape[-1] != self.dim:
            raise NerfreachError(
                f"{name} must have shape ({self.dim},) or (k, {self.dim}), got {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise NerfreachError(f"{name} must contain only finite values (found NaN or inf)")
        return array


def convex_hull(points: Any) -> Polytope:
    """The convex hull of ``points`` ((k, n)); the same as :meth:`Polytope.from_points`."""
    return _hull_of(points, "points")


def load_polytope_json(path: str | os.PathLike) -> Polytope:
    """Reads a polytope from a JSON file with keys ``A``, ``b`` (and ``vertices``).

    Raises:
        NerfreachError: naming the file (and key) when it is missing or malformed.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise NerfreachError(f"{path}: file not found") from None
    except OSError as error:
        raise NerfreachError(f"{path}: cannot read ({error.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise NerfreachError(
            f"{path}: not valid JSON ({error.msg} at line {error.lineno})"
        ) from None
    return Polytope.from_json_dict(data, source=str(path))


def save_polytope_json(path: str | os.PathLike, P: Polytope, **extra: Any) -> Path:
    """Writes ``P.to_json_dict()`` plus the ``extra`` keys (e.g. ``margin``) to ``path`` atomically.

    Raises:
        NerfreachError: when ``P`` is not a Polytope or an extra key would replace A, b or
            vertices.
    """
    if not isinstance(P, Polytope):
        raise NerfreachError(f"P must be a Polytope, got {type(P).__name__}")
    data = P.to_json_dict()
    for key, value in extra.items():
        if key in data:
            raise NerfreachError(f"extra key {key!r} would overwrite the polytope's own field")
        data[key] = value.tolist() if isinstance(value, np.ndarray) else value
    return atomic_write_json(path, data)


# --------------------------------------------------------------------------- internals


def _hull_of(points: Any, name: str) -> Polytope:
    points = as_float_array(points, name, (None, None))
    count, dim = points.shape
    if dim < 2:
        raise NerfreachError(f"{name} must have at least 2 columns (coordinates), got {dim}")
    if count < dim + 1:
        raise NerfreachError(
            f"{name} needs at least {dim + 1} points in {dim}-D for a hull, got {count}"
        )
    extremes = None
    if count >= PREFILTER_MIN_POINTS and dim in (2, 3):
        extremes = extreme_point_indices(points)
    if is_flat(points, extremes):
        raise NerfreachError(
            f"{name} is flat (all points on one {'line' if dim == 2 else 'plane or line'}): "
            "its hull has no volume"
        )
    try:
        facets = hull_facets(points, extremes)
    except QhullError as error:
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else "failed"
        raise NerfreachError(f"{name}: qhull could not build a hull ({first_line})") from None
    return Polytope(
        A=facets.A,
        b=facets.b,
        vertices=points[facets.vertex_indices],
        _incidence=facets.incidence,
    )


def chebyshev_ball_lp(A: Any, b: Any, radius_bounds: tuple[float | None, float | None]):
    """scipy's result of the LP for the largest ball ``{c + r u : |u| <= 1}`` in
    ``{x : A x <= b}`` (unit rows): maximise ``r`` subject to ``A c + r <= b`` and ``r`` within
    ``radius_bounds``. ``x[:-1]`` is the centre, ``x[-1]`` the radius; status 2: infeasible."""
    A = np.asarray(A, dtype=float)
    count, dim = A.shape
    objective = np.zeros(dim + 1)
    objective[-1] = -1.0
    return linprog(
        objective,
        A_ub=np.hstack([A, np.ones((count, 1))]),
        b_ub=np.asarray(b, dtype=float),
        bounds=[(None, None)] * dim + [radius_bounds],
        method="highs",
    )


def normalized_halfspaces(A: Any, b: Any, b_name: str = "b") -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` of ``{x : A x <= b}`` with unit rows; zero rows that hold are dropped, and a
    zero row that cannot hold (``0 <= b_i < 0``) raises, naming ``b_name``."""
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    norms = np.linalg.norm(A, axis=1)
    zero = norms <= ZERO_ROW_TOLERANCE
    if np.any(zero & (b < 0.0)):
        row = int(np.flatnonzero(zero & (b < 0.0))[0])
        raise NerfreachError(f"{b_name}: row {row} reads 0 <= {b[row]}, so the set is empty")
    keep = ~zero
    A, b, norms = A[keep], b[keep], norms[keep]
    # Rows already unit (to round-off) are kept bit-for-bit, so JSON round trips are exact.
    norms = np.where(np.abs(norms - 1.0) <= 1e-14, 1.0, norms)
    return A / norms[:, None], b / norms


def _chebyshev_interior_point(A: np.ndarray, b: np.ndarray, name: str = "A, b") -> np.ndarray:
    """The centre of the largest ball in ``{x : A x <= b}`` (unit rows), by one LP."""
    count, dim = A.shape
    scale = 1.0 + float(np.abs(b).max()) if b.size else 1.0
    radius_cap = 1e6 * scale
    objective = np.zeros(dim + 1)
    objective[-1] = -1.0
    constraints = np.hstack([A, np.ones((count, 1))])
    bounds = [(None, None)] * dim + [(0.0, radius_cap)]
    result = linprog(objective, A_ub=constraints, b_ub=b, bounds=bounds, method="highs")
    if result.status == 2:
        raise NerfreachError(f"{name}: the set {{x : A x <= b}} is empty")
    if result.status != 0 or result.x is None:
        raise NerfreachError(f"{name}: could not find an interior point ({result.message})")
    center = result.x[:dim]
    radius = float(np.min(b - A @ center))
    if radius <= FULL_DIMENSION_TOLERANCE * scale:
        raise NerfreachError(
            f"{name}: the set {{x : A x <= b}} is empty or not full-dimensional "
            f"(largest inscribed ball radius {max(radius, 0.0):.3g})"
        )
    return center


def _from_halfspaces_with_interior(
    A: np.ndarray, b: np.ndarray, interior: np.ndarray, name: str
) -> Polytope:
    """``{x : A x <= b}`` (unit rows) given a strictly interior point; drops redundant rows."""
    try:
        vertices, kept = halfspace_vertices(A, b, interior)
    except UnboundedError:
        raise NerfreachError(f"{name}: the set {{x : A x <= b}} is unbounded") from None
    return Polytope(A=A[kept], b=b[kept], vertices=vertices)
