"""Axis-aligned boxes, and the support function of any initial set the reach code accepts.

An initial set may be any :class:`nerfreach.geometry.ConvexSet` (a :class:`Box`, a
``nerfreach.geometry.Polytope``, ...), anything else with a ``vertices`` (k, n) array (its
hull), or a single point (a 1-D array: the degenerate set).
Box and Polytope are read through the same protocol (``dim``, ``support``,
``support_point``, ``contains``); only the fast paths below special-case a Box.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import ConvexSet, Polytope
from nerfreach.geometry.validation import as_directions, as_finite_array


@dataclass(frozen=True, eq=False)
class Box:
    """The axis-aligned box ``{x : lower <= x <= upper}`` (symmetric or not).

    A :class:`nerfreach.geometry.ConvexSet`.

    Attributes:
        lower: (n,) lower corner.
        upper: (n,) upper corner, ``upper >= lower`` element-wise.
    """

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        lower = as_finite_array(self.lower, "lower", ndim=1)
        upper = as_finite_array(self.upper, "upper", ndim=1)
        if lower.shape != upper.shape or lower.size == 0:
            raise NerfreachError(
                f"lower, upper: expected two equal non-empty (n,) shapes, got "
                f"{lower.shape} and {upper.shape}"
            )
        bad = np.flatnonzero(lower > upper)
        if bad.size:
            index = int(bad[0])
            raise NerfreachError(
                f"lower: must be <= upper element-wise (index {index}: "
                f"{lower[index]} > {upper[index]})"
            )
        lower.setflags(write=False)
        upper.setflags(write=False)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @classmethod
    def symmetric(cls, half_widths) -> Box:
        """The box ``[-half_widths, half_widths]`` (half widths >= 0)."""
        widths = as_finite_array(half_widths, "half_widths", ndim=1)
        if np.any(widths < 0):
            raise NerfreachError(f"half_widths: must be >= 0, got {widths.tolist()}")
        return cls(lower=-widths, upper=widths.copy())

    @classmethod
    def from_center(cls, center, half_widths) -> Box:
        """The box ``center +- half_widths`` (half widths >= 0)."""
        middle = as_finite_array(center, "center", ndim=1)
        widths = as_finite_array(half_widths, "half_widths", ndim=1)
        if widths.shape != middle.shape:
            raise NerfreachError(
                f"half_widths: expected shape {middle.shape} like center, got {widths.shape}"
            )
        if np.any(widths < 0):
            raise NerfreachError(f"half_widths: must be >= 0, got {widths.tolist()}")
        return cls(lower=middle - widths, upper=middle + widths)

    @property
    def dim(self) -> int:
        """The dimension n."""
        return self.lower.shape[0]

    @property
    def center(self) -> np.ndarray:
        """The midpoint ``(lower + upper) / 2``."""
        return (self.lower + self.upper) / 2.0

    @property
    def half_widths(self) -> np.ndarray:
        """The half widths ``(upper - lower) / 2`` (>= 0)."""
        return (self.upper - self.lower) / 2.0

    @property
    def vertices(self) -> np.ndarray:
        """The 2^n corners, (2^n, n) (duplicates when some half width is zero)."""
        return np.array(list(itertools.product(*zip(self.lower, self.upper, strict=True))))

    def support(self, directions) -> np.ndarray | float:
        """Returns ``max_{x in box} <d, x> = sum_i max(d_i lower_i, d_i upper_i)``.

        Args:
            directions: (n,) or (k, n).

        Returns:
            A float for one direction, else (k,).
        """
        array, single = as_directions(directions, self.dim)
        values = np.maximum(array * self.lower, array * self.upper).sum(axis=1)
        return float(values[0]) if single else values

    def support_point(self, direction) -> np.ndarray:
        """Returns a corner attaining the support in ``direction`` (centre coordinate where 0)."""
        array, single = as_directions(direction, self.dim, "direction")
        points = box_support_points(self.lower, self.upper, array)
        return points[0] if single else points

    def contains(self, points, tol: float = 1e-9) -> bool | np.ndarray:
        """Whether each point lies in the box, up to ``tol``.

        Args:
            points: (n,) or (k, n).
            tol: allowed violation of each bound.
        """
        array, single = as_directions(points, self.dim, "points")
        inside = np.all((array >= self.lower - tol) & (array <= self.upper + tol), axis=1)
        return bool(inside[0]) if single else inside

    def to_polytope(self) -> Polytope:
        """Returns the box as a ``nerfreach.geometry.Polytope`` (needs positive widths)."""
        return Polytope.box(self.lower, self.upper)


def box_support_points(lower: np.ndarray, upper: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Corners of ``[lower, upper]`` maximising each direction row; the centre where d_i = 0."""
    center = (lower + upper) / 2.0
    return np.where(directions > 0, upper, np.where(directions < 0, lower, center))


def set_dim(region, name: str) -> int:
    """The dimension of an initial set (a ConvexSet or a point)."""
    if isinstance(region, ConvexSet):
        return int(region.dim)
    vertices = getattr(region, "vertices", None)
    if vertices is not None:
        return np.asarray(vertices).shape[1]
    if isinstance(region, (np.ndarray, list, tuple)):
        point = as_finite_array(region, name, ndim=1)
        return point.shape[0]
    raise NerfreachError(
        f"{name}: expected a Box, a Polytope (a ConvexSet) or a point, got {type(region).__name__}"
    )


def set_support(region, directions: np.ndarray) -> np.ndarray:
    """Support values of an initial set in each row of ``directions`` (k, n) -> (k,)."""
    if isinstance(region, Box):  # fast path: no argument checks on the hot loop
        return np.maximum(directions * region.lower, directions * region.upper).sum(axis=-1)
    if isinstance(region, ConvexSet):
        return np.asarray(region.support(directions), dtype=np.float64).reshape(-1)
    vertices = getattr(region, "vertices", None)
    if vertices is not None:
        return (directions @ np.asarray(vertices, dtype=np.float64).T).max(axis=-1)
    return directions @ np.asarray(region, dtype=np.float64)


def set_support_points(region, directions: np.ndarray) -> np.ndarray:
    """Points of an initial set attaining the support in each row of ``directions``."""
    if isinstance(region, Box):
        return box_support_points(region.lower, region.upper, directions)
    if isinstance(region, ConvexSet):
        return np.asarray(region.support_point(directions), dtype=np.float64).reshape(
            directions.shape
        )
    vertices = getattr(region, "vertices", None)
    if vertices is not None:
        vertices = np.asarray(vertices, dtype=np.float64)
        return vertices[np.argmax(directions @ vertices.T, axis=1)]
    point = np.asarray(region, dtype=np.float64)
    return np.broadcast_to(point, directions.shape).copy()


def set_radius(region) -> float:
    """``max_{x in set} ||x||``: the largest Euclidean norm of a point of the set."""
    if isinstance(region, Box):
        return float(np.linalg.norm(np.maximum(np.abs(region.lower), np.abs(region.upper))))
    vertices = getattr(region, "vertices", None)
    if vertices is not None:
        return float(np.linalg.norm(np.asarray(vertices, dtype=np.float64), axis=1).max())
    if isinstance(region, ConvexSet):
        raise NerfreachError(f"region: the radius of a {type(region).__name__} needs its vertices")
    return float(np.linalg.norm(np.asarray(region, dtype=np.float64)))


def check_set(region, dim: int, name: str):
    """Checks that an initial set has dimension ``dim``; returns it (a point as an array)."""
    found = set_dim(region, name)
    if found != dim:
        raise NerfreachError(f"{name}: expected dimension {dim}, got {found}")
    if not isinstance(region, ConvexSet) and getattr(region, "vertices", None) is None:
        return as_finite_array(region, name, ndim=1)
    return region
