"""A route through the free C-space: grid search, then shortcuts by exact visibility (§6b).

The route is the homotopy the corridor follows; it carries no safety (the MPC's region rows
and its exact plan check do). It is found in the space of body positions p:

1. **Grid.** Nodes ``lower + i·h`` over the free arena Ω ⊖ S (inset by the clearance r).
   For every node the *slack* ``s(p) = min_i max_j (a_ij·p − b_ij)`` is computed against
   the C-space obstacles C_i = {A_i x <= b_i} (unit rows). Each ``max_j`` is a lower bound
   on the distance to C_i and 1-Lipschitz, so on a grid edge (a, b) of length ℓ every point
   has slack at least ``(s(a) + s(b) − ℓ) / 2``. An edge is kept when that bound exceeds
   r: the whole edge then misses ``C_i ⊕ B(r)`` for every i (exact and conservative; it
   is the "cell centre plus half-diagonal" test made per edge). Obstacles touch only the
   nodes inside their bounding box grown by ``r + 2h`` (numpy per obstacle).
2. **Search.** Weighted A* (``heapq``) on the 26-connected graph, from the nodes visible
   from the start to the goal point (G's centre when it is free, else the free nodes in G).
   An edge with little room (slack, or depth inside Ω ⊖ S) below the preferred clearance
   costs more, so the route keeps to the middle of passages. The heuristic is the
   geodesic distance on a coarse grid (``scipy.sparse.csgraph`` Dijkstra over cells of
   4³ nodes that hold a node with slack > r), which leads A* around walls instead of
   flooding the space in front of them. Before searching, ``scipy.ndimage.label`` on the
   nodes with slack > r (a superset of the graph) proves "no route" quickly when start
   and goal lie in different components. When the search fails, the grid is refined (h/2)
   up to ``refinements`` times while the node count stays below ``max_nodes``.
3. **Shortcut.** Greedy string pulling: a waypoint is dropped when the segment that skips
   it misses every C_i inflated by the preferred clearance (``{A_i x <= b_i + c}``),
   tested exactly by Cyrus–Beck clipping of the segment against each polytope, and keeps
   that clearance from the sides of Ω ⊖ S. When start and goal see each other with that
   clearance the route is the straight segment and no grid is built.

Example::

    route = plan_route(free_arena, cspace_obstacles, start, goal, RouteSettings())
    if route.found:
        route.waypoints      # (K, 3) polyline from the start to a point of G
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning import polyline

__all__ = [
    "ROUTE_STATUSES",
    "ObstacleSet",
    "Route",
    "RouteSettings",
    "plan_route",
    "segment_hits",
]

ROUTE_STATUSES = ("found", "no route", "start blocked", "goal blocked")
"""The values of :attr:`Route.status`."""


@dataclass(frozen=True)
class RouteSettings:
    """Settings of :func:`plan_route`. Lengths in metres."""

    resolution: float = 0.1
    """Grid spacing h (> 0). A C-space passage (a slot between parallel faces) of width w is
    always found when ``w / 2 > r + h`` (a node row lies within h/2 of its middle, and an
    edge of length h along it keeps ``w/2 − h/2 − h/2`` clear); narrower ones may be
    missed at this spacing, and the search then refines (see ``refinements``)."""
    clearance: float = 0.02
    """Route clearance r (>= 0): the route keeps out of ``C_i ⊕ B(r)`` (its grid edges)
    and of ``{A_i x <= b_i + r}`` (its shortcuts). Use the error tube a few steps ahead,
    not the tube at the horizon's end, which would close passages the MPC can cross."""
    heuristic_weight: float = 1.5
    """A* heuristic weight (>= 1): 1 gives a shortest grid path; larger expands fewer nodes
    (the route is shortcut afterwards, so optimality on the grid matters little)."""
    refinements: int = 1
    """How many times the grid may be halved when the search finds no route (>= 0)."""
    max_nodes: int = 3_000_000
    """Largest grid (node count) the search builds, refinements included (>= 1000)."""
    connect_radius: int = 2
    """Start and goal points connect by straight segments to nodes up to this many cells
    away (>= 1)."""
    preferred_clearance: float = 0.25
    """Clearance the route prefers (>= clearance): grid edges with less slack cost more
    (see ``clearance_weight``) and shortcuts must keep this clearance (``{A_i x <= b_i +
    preferred_clearance}``), so the route runs through the middle of passages and its
    corridor regions have room; where it cannot, it keeps at least ``clearance``."""
    clearance_weight: float = 2.0
    """Extra cost factor of an edge with no slack beyond r, relative to one with the
    preferred clearance (>= 0; 0 gives the plain shortest grid path)."""

    def __post_init__(self) -> None:
        for name in ("resolution", "clearance", "preferred_clearance", "clearance_weight"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise NerfreachError(f"RouteSettings.{name}: expected a number, got {value!r}")
        if not (
            math.isfinite(self.preferred_clearance) and self.preferred_clearance >= self.clearance
        ):
            raise NerfreachError(
                "RouteSettings.preferred_clearance: expected a number >= clearance "
                f"({self.clearance!r}), got {self.preferred_clearance!r}"
            )
        if not (math.isfinite(self.clearance_weight) and self.clearance_weight >= 0):
            raise NerfreachError(
                "RouteSettings.clearance_weight: expected a number >= 0, got "
                f"{self.clearance_weight!r}"
            )
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise NerfreachError(
                f"RouteSettings.resolution: expected a number > 0, got {self.resolution!r}"
            )
        if not (math.isfinite(self.clearance) and self.clearance >= 0):
            raise NerfreachError(
                f"RouteSettings.clearance: expected a number >= 0, got {self.clearance!r}"
            )
        if not (math.isfinite(self.heuristic_weight) and self.heuristic_weight >= 1):
            raise NerfreachError(
                "RouteSettings.heuristic_weight: expected a number >= 1, got "
                f"{self.heuristic_weight!r}"
            )
        if not (isinstance(self.refinements, int) and self.refinements >= 0):
            raise NerfreachError(
                f"RouteSettings.refinements: expected an integer >= 0, got {self.refinements!r}"
            )
        if not (isinstance(self.max_nodes, int) and self.max_nodes >= 1000):
            raise NerfreachError(
                f"RouteSettings.max_nodes: expected an integer >= 1000, got {self.max_nodes!r}"
            )
        if not (isinstance(self.connect_radius, int) and self.connect_radius >= 1):
            raise NerfreachError(
                "RouteSettings.connect_radius: expected an integer >= 1, got "
                f"{self.connect_radius!r}"
            )


@dataclass(frozen=True)
class Route:
    """The outcome of :func:`plan_route`.

    Attributes:
        status: one of :data:`ROUTE_STATUSES`.
        waypoints: ``(K, 3)`` the shortcut polyline from the start to a point of the goal
            set (read-only); ``(0, 3)`` when no route was found.
        build_ms: wall time of :func:`plan_route`, milliseconds.
        resolution: the grid spacing that gave the route (the last one tried otherwise).
        detail: a short human-readable note (why, on failure; grid size).
    """

    status: str
    waypoints: np.ndarray
    build_ms: float
    resolution: float = 0.0
    detail: str = ""
    _arc: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.status not in ROUTE_STATUSES:
            raise NerfreachError(
                f"Route.status: expected one of {', '.join(ROUTE_STATUSES)}, got {self.status!r}"
            )
        points = np.array(self.waypoints, dtype=float).reshape(-1, 3)
        arc = polyline.arc_lengths(points)
        points.flags.writeable = False
        arc.flags.writeable = False
        object.__setattr__(self, "waypoints", points)
        object.__setattr__(self, "_arc", arc)

    @property
    def found(self) -> bool:
        """Whether a route was found (``status == "found"``)."""
        return self.status == "found"

    @property
    def arc_lengths(self) -> np.ndarray:
        """``(K,)`` arc length at each waypoint (read-only; empty without a route)."""
        return self._arc

    def length(self) -> float:
        """Length of the polyline, metres (0 without a route)."""
        return float(self._arc[-1]) if len(self._arc) else 0.0

    def point_at(self, arc_length) -> np.ndarray:
        """The route point at ``arc_length`` (clamped to the ends): ``(3,)`` for a float,
        ``(..., 3)`` for an array of arc lengths."""
        if len(self.waypoints) == 0:
            raise NerfreachError("Route.point_at: the route has no waypoints")
        return polyline.point_at(self.waypoints, self._arc, arc_length)

    def project(self, position: np.ndarray) -> float:
        """Arc length of the route point closest to ``position`` (0 without a route)."""
        return polyline.project(self.waypoints, self._arc, position)


# ----------------------------------------------------------------------------- obstacles


class ObstacleSet:
    """C-space obstacles stacked for vectorised queries: rows, offsets and bounding boxes.

    Args:
        obstacles: the polytopes C_i (unit rows, as :class:`Polytope` keeps them).
        inflation: every offset is increased by this (``{A x <= b + inflation}``).
    """

    def __init__(self, obstacles: Sequence[Polytope], inflation: float = 0.0) -> None:
        self.count = len(obstacles)
        self.inflation = float(inflation)
        if self.count == 0:
            self.A = np.zeros((0, 3))
            self.b = np.zeros(0)
            self.owner = np.zeros(0, dtype=int)
            self.facet_counts = np.zeros(0, dtype=int)
            self.starts = np.zeros(0, dtype=int)
            self.lower = np.zeros((0, 3))
            self.upper = np.zeros((0, 3))
            return
        for index, obstacle in enumerate(obstacles):
            if not isinstance(obstacle, Polytope) or obstacle.dim != 3:
                raise NerfreachError(
                    f"cspace_obstacles[{index}]: expected a 3-D Polytope, got {obstacle!r}"
                )
        self.A = np.vstack([obstacle.A for obstacle in obstacles])
        self.b = np.concatenate([obstacle.b for obstacle in obstacles]) + self.inflation
        counts = np.array([obstacle.num_facets for obstacle in obstacles])
        self.owner = np.repeat(np.arange(self.count), counts)
        self.facet_counts = counts
        self.starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.lower = np.array([obstacle.vertices.min(axis=0) for obstacle in obstacles])
        self.upper = np.array([obstacle.vertices.max(axis=0) for obstacle in obstacles])
        self.lower -= self.inflation
        self.upper += self.inflation
        self._rows = [slice(int(s), int(s + c)) for s, c in zip(self.starts, counts, strict=True)]

    def inflated(self, margin: float) -> ObstacleSet:
        """The same obstacles with every offset increased by ``margin`` more."""
        other = object.__new__(ObstacleSet)
        other.__dict__.update(self.__dict__)
        other.inflation = self.inflation + float(margin)
        other.b = self.b + float(margin)
        other.lower = self.lower - float(margin)
        other.upper = self.upper + float(margin)
        return other

    def rows(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """``(A_i, b_i + inflation)`` of obstacle ``index``."""
        rows = self._rows[index]
        return self.A[rows], self.b[rows]

    def near_box(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Indices of the obstacles whose bounding box meets the box [lower, upper]."""
        if self.count == 0:
            return np.zeros(0, dtype=int)
        overlap = np.all((self.lower <= upper) & (self.upper >= lower), axis=1)
        return np.flatnonzero(overlap)

    def contains(self, point: np.ndarray) -> bool:
        """Whether ``point`` lies in some (inflated) obstacle, boundary included."""
        if self.count == 0:
            return False
        near = self.near_box(point, point)
        for index in near:
            A, b = self.rows(int(index))
            if np.all(A @ point <= b):
                return True
        return False


def segment_hits(obstacles: ObstacleSet, start: np.ndarray, end: np.ndarray) -> bool:
    """Whether the closed segment [start, end] meets some (inflated) obstacle, exactly.

    Cyrus–Beck clipping: the segment ``p + t d``, ``t ∈ [0, 1]``, meets ``{A x <= b}``
    iff the interval ``{t ∈ [0, 1] : t (a_j·d) <= b_j − a_j·p  for all j}`` is nonempty.
    Touching counts as meeting. Only obstacles whose bounding box meets the segment's are
    clipped.
    """
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    near = obstacles.near_box(np.minimum(start, end), np.maximum(start, end))
    if len(near) == 0:
        return False
    direction = end - start
    rows = np.concatenate(
        [
            np.arange(obstacles.starts[i], obstacles.starts[i] + c)
            for i, c in zip(near, obstacles.facet_counts[near], strict=True)
        ]
    )
    A, b = obstacles.A[rows], obstacles.b[rows]
    rate = A @ direction
    room = b - A @ start
    tiny = 1e-15
    # Per row: the allowed t-interval [low_j, high_j] of t (a_j·d) <= room_j.
    safe_rate = np.where(np.abs(rate) > tiny, rate, 1.0)
    ratio = room / safe_rate
    low = np.where(rate < -tiny, ratio, -np.inf)
    high = np.where(rate > tiny, ratio, np.inf)
    # A parallel row that fails everywhere empties the interval.
    high = np.where((np.abs(rate) <= tiny) & (room < 0.0), -np.inf, high)
    counts = obstacles.facet_counts[near]
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    low = np.maximum(np.maximum.reduceat(low, offsets), 0.0)
    high = np.minimum(np.minimum.reduceat(high, offsets), 1.0)
    return bool(np.any(low <= high))


# ----------------------------------------------------------------------------- the grid


@dataclass
class _Grid:
    origin: np.ndarray  # (3,) coordinates of node (0, 0, 0)
    spacing: float
    shape: tuple[int, int, int]
    slack: np.ndarray  # (nx, ny, nz) float, capped; -inf outside the free arena
    room: np.ndarray  # (nx, ny, nz) min(slack, distance inside Ω ⊖ S): for the edge costs

    def coordinates(self, flat: np.ndarray | int) -> np.ndarray:
        index = np.stack(np.unravel_index(flat, self.shape), axis=-1)
        return self.origin + index * self.spacing

    def near_nodes(self, point: np.ndarray, radius: int) -> np.ndarray:
        """Flat indices of the nodes within ``radius`` cells (per axis) of ``point``."""
        base = np.floor((point - self.origin) / self.spacing).astype(int)
        ranges = [
            np.arange(max(0, base[d] - radius + 1), min(self.shape[d], base[d] + radius + 1))
            for d in range(3)
        ]
        if any(len(r) == 0 for r in ranges):
            return np.zeros(0, dtype=int)
        mesh = np.meshgrid(*ranges, indexing="ij")
        return np.ravel_multi_index([m.ravel() for m in mesh], self.shape)


def _free_arena_box(free_arena: Polytope, inset: float) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(free_arena.vertices, dtype=float)
    return vertices.min(axis=0) + inset, vertices.max(axis=0) - inset


def _build_grid(
    free_arena: Polytope, obstacles: ObstacleSet, spacing: float, clearance: float, cap: float
) -> _Grid | None:
    """The node slack field; None when the inset free arena holds no node."""
    lower, upper = _free_arena_box(free_arena, clearance)
    extent = upper - lower
    if np.any(extent < 0):
        return None
    counts = np.floor(extent / spacing + 1e-9).astype(int) + 1
    origin = lower + (extent - (counts - 1) * spacing) / 2.0
    shape = (int(counts[0]), int(counts[1]), int(counts[2]))
    axes = [origin[d] + spacing * np.arange(shape[d]) for d in range(3)]
    cap = max(cap, clearance + 2.0 * spacing)
    slack = np.full(shape, cap, dtype=np.float64)
    # Nodes outside Ω ⊖ S shrunk by the clearance (a general polytope) are never used.
    A_arena, b_arena = np.asarray(free_arena.A), np.asarray(free_arena.b) - clearance
    inside = np.ones(shape, dtype=bool)
    depth = np.full(shape, np.inf)  # min_j (b_j − a_j·p): distance inside Ω ⊖ S
    for a, b in zip(A_arena, b_arena, strict=True):
        value = (
            a[0] * axes[0][:, None, None]
            + a[1] * axes[1][None, :, None]
            + a[2] * axes[2][None, None, :]
        )
        inside &= value <= b + 1e-12
        np.minimum(depth, b + clearance - value, out=depth)
    for index in obstacles.near_box(origin - cap, origin + (counts - 1) * spacing + cap):
        low = np.ceil((obstacles.lower[index] - cap - origin) / spacing).astype(int)
        high = np.floor((obstacles.upper[index] + cap - origin) / spacing).astype(int)
        low = np.maximum(low, 0)
        high = np.minimum(high, counts - 1)
        if np.any(high < low):
            continue
        x = axes[0][low[0] : high[0] + 1]
        y = axes[1][low[1] : high[1] + 1]
        z = axes[2][low[2] : high[2] + 1]
        A, b = obstacles.rows(int(index))
        value = _max_slack(A, b, x, y, z)
        block = slack[low[0] : high[0] + 1, low[1] : high[1] + 1, low[2] : high[2] + 1]
        np.minimum(block, value, out=block)
    slack[~inside] = -np.inf
    room = np.minimum(slack, depth)
    return _Grid(origin=origin, spacing=spacing, shape=shape, slack=slack, room=room)


def _max_slack(A: np.ndarray, b: np.ndarray, x, y, z) -> np.ndarray:
    """``max_j (a_j·p − b_j)`` over the nodes ``p`` of the grid ``x × y × z``."""
    if len(A) * len(x) * len(y) * len(z) <= 200_000:
        return (
            A[:, 0, None, None, None] * x[None, :, None, None]
            + A[:, 1, None, None, None] * y[None, None, :, None]
            + A[:, 2, None, None, None] * z[None, None, None, :]
            - b[:, None, None, None]
        ).max(axis=0)
    value = np.full((len(x), len(y), len(z)), -np.inf)
    work = np.empty_like(value)
    for a, offset in zip(A, b, strict=True):
        np.add((a[0] * x - offset)[:, None, None], (a[1] * y)[None, :, None], out=work)
        work += (a[2] * z)[None, None, :]
        np.maximum(value, work, out=value)
    return value


_OFFSETS = np.array(
    [
        (i, j, k)
        for i in (-1, 0, 1)
        for j in (-1, 0, 1)
        for k in (-1, 0, 1)
        if (i, j, k) != (0, 0, 0)
    ]
)


def _coarse_distance(grid: _Grid, clearance: float, targets: dict[int, float], block: int):
    """Geodesic distance to the targets on a coarse grid of ``block``³-node cells (metres).

    A coarse cell is passable when any of its nodes has slack > r, and passable cells that
    touch (26-neighbours) are joined: an optimistic graph, so every node reachable from the
    start lies in a cell joined to a target cell, and the distance guides A* around walls.
    Cells not joined to a target get +inf.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    shape = np.asarray(grid.shape)
    coarse_shape = tuple(int(v) for v in -(-shape // block))
    padded = np.zeros(tuple(int(v) * block for v in coarse_shape), dtype=bool)
    padded[: shape[0], : shape[1], : shape[2]] = grid.slack > clearance
    cx, cy, cz = coarse_shape
    passable: np.ndarray = np.asarray(
        padded.reshape(cx, block, cy, block, cz, block).any(axis=(1, 3, 5))
    )
    index = np.arange(passable.size).reshape(coarse_shape)
    rows, cols, weights = [], [], []
    for offset in _OFFSETS:
        if tuple(offset) <= (0, 0, 0):
            continue
        first = tuple(
            slice(max(0, -d), n - max(0, d)) for d, n in zip(offset, coarse_shape, strict=True)
        )
        second = tuple(
            slice(max(0, d), n - max(0, -d)) for d, n in zip(offset, coarse_shape, strict=True)
        )
        both = passable[first] & passable[second]
        rows.append(index[first][both])
        cols.append(index[second][both])
        weights.append(np.full(int(both.sum()), block * grid.spacing * np.linalg.norm(offset)))
    graph = csr_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(passable.size, passable.size),
    )
    target_cells = {
        int(
            np.ravel_multi_index(
                tuple(np.array(np.unravel_index(node, grid.shape)) // block), coarse_shape
            )
        )
        for node in targets
    }
    distance = dijkstra(graph, directed=False, indices=sorted(target_cells), min_only=True)
    return distance.reshape(coarse_shape)


def _astar(
    grid: _Grid,
    clearance: float,
    sources: dict[int, float],
    targets: dict[int, float],
    goal_point: np.ndarray,
    weight: float,
    preferred: float,
    clearance_weight: float,
    block: int = 4,
) -> list[int] | None:
    """Weighted A* over the padded grid; returns the flat node path (unpadded indices).

    The heuristic is ``weight · max(coarse geodesic distance, Euclidean distance)`` to the
    goal (see :func:`_coarse_distance`); nodes whose coarse cell is not joined to the goal
    are never expanded (they cannot reach it). An edge whose mean end room m (the slack,
    or the depth inside Ω ⊖ S when smaller) is below the preferred clearance c costs
    ``length · (1 + clearance_weight · (1 − m / c))``.
    """
    nx, ny, nz = grid.shape
    h = grid.spacing
    coarse = _coarse_distance(grid, clearance, targets, block)
    axes = [np.arange(n) for n in grid.shape]
    coarse_field = coarse[
        (axes[0] // block)[:, None, None],
        (axes[1] // block)[None, :, None],
        (axes[2] // block)[None, None, :],
    ]
    offsets = [(axes[d] * h + grid.origin[d] - goal_point[d]) ** 2 for d in range(3)]
    euclid = np.sqrt(
        offsets[0][:, None, None] + offsets[1][None, :, None] + offsets[2][None, None, :]
    )
    heuristic_field = np.full((nx + 2, ny + 2, nz + 2), np.inf)
    heuristic_field[1:-1, 1:-1, 1:-1] = weight * np.maximum(coarse_field, euclid)
    padded_slack = np.full((nx + 2, ny + 2, nz + 2), -np.inf)
    padded_slack[1:-1, 1:-1, 1:-1] = np.where(np.isfinite(coarse_field), grid.slack, -np.inf)
    padded_room = np.full((nx + 2, ny + 2, nz + 2), -np.inf)
    padded_room[1:-1, 1:-1, 1:-1] = grid.room
    py, pz = ny + 2, nz + 2
    # Memoryviews of the flat arrays: indexing them gives Python floats, as fast as a list
    # and without converting every node (A* touches few of them).
    slack = np.ascontiguousarray(padded_slack).ravel().data
    room = np.ascontiguousarray(padded_room).ravel().data
    heuristic = np.ascontiguousarray(heuristic_field).ravel().data
    steps = [int(i * py * pz + j * pz + k) for i, j, k in _OFFSETS]
    lengths = [h * float(np.linalg.norm(offset)) for offset in _OFFSETS]
    thresholds = [2.0 * clearance + length for length in lengths]
    neighbours = list(zip(steps, lengths, thresholds, strict=True))
    two_preferred = 2.0 * max(preferred, 1e-12)

    def pad(flat: int) -> int:
        i, rest = divmod(flat, ny * nz)
        j, k = divmod(rest, nz)
        return (i + 1) * py * pz + (j + 1) * pz + (k + 1)

    def unpad(flat: int) -> int:
        i, rest = divmod(flat, py * pz)
        j, k = divmod(rest, pz)
        return (i - 1) * ny * nz + (j - 1) * nz + (k - 1)

    goal_cost = {pad(node): cost for node, cost in targets.items()}
    best: dict[int, float] = {}
    parent: dict[int, int] = {}
    heap: list[tuple[float, float, int]] = []
    for node, cost in sources.items():
        flat = pad(node)
        if cost < best.get(flat, math.inf) and heuristic[flat] < math.inf:
            best[flat] = cost
            parent[flat] = -1
            heapq.heappush(heap, (cost + heuristic[flat], cost, flat))
    closed: set[int] = set()
    finish = -1
    while heap:
        _, cost, node = heapq.heappop(heap)
        if node in closed:
            continue
        closed.add(node)
        if node in goal_cost:
            finish = node
            break
        s_node = slack[node]
        for step, length, threshold in neighbours:
            other = node + step
            if s_node + slack[other] <= threshold or other in closed:
                continue
            total = room[node] + room[other]
            if total < two_preferred:
                new_cost = cost + length * (1.0 + clearance_weight * (1.0 - total / two_preferred))
            else:
                new_cost = cost + length
            if new_cost < best.get(other, math.inf):
                best[other] = new_cost
                parent[other] = node
                heapq.heappush(heap, (new_cost + heuristic[other], new_cost, other))
    if finish < 0:
        return None
    path = []
    node = finish
    while node != -1:
        path.append(unpad(node))
        node = parent[node]
    return path[::-1]


def _connections(
    grid: _Grid,
    point: np.ndarray,
    clearance: float,
    radius: int,
    exact: ObstacleSet,
) -> dict[int, float]:
    """Nodes near ``point`` with slack > r joined to it by a segment that misses every C_i."""
    nodes = grid.near_nodes(point, radius)
    if len(nodes) == 0:
        return {}
    slack = grid.slack.ravel()[nodes]
    nodes = nodes[slack > clearance]
    coordinates = grid.coordinates(nodes)
    distances = np.linalg.norm(coordinates - point, axis=1)
    order = np.argsort(distances)
    found: dict[int, float] = {}
    for index in order:
        if not segment_hits(exact, point, coordinates[index]):
            found[int(nodes[index])] = float(distances[index])
    return found


def _shortcut(
    points: np.ndarray, inflated: ObstacleSet, arena_A: np.ndarray, arena_b: np.ndarray
) -> np.ndarray:
    """Greedy string pulling: a waypoint is skipped when the segment that skips it misses
    every (inflated) obstacle and its ends lie in ``{arena_A x <= arena_b}`` (convex, so
    the whole segment does)."""
    if len(points) <= 2:
        return points
    roomy = np.all(points @ arena_A.T <= arena_b, axis=1)
    kept = [0]
    anchor = 0
    last = len(points) - 1

    def visible(first: int, second: int) -> bool:
        if not (roomy[first] and roomy[second]):
            return False
        return not segment_hits(inflated, points[first], points[second])

    while anchor < last:
        reach = anchor + 1
        while reach < last and visible(anchor, reach + 1):
            reach += 1
        kept.append(reach)
        anchor = reach
    return points[kept]


def _in_arena(free_arena: Polytope, point: np.ndarray) -> bool:
    return bool(np.all(np.asarray(free_arena.A) @ point <= np.asarray(free_arena.b) + 1e-9))


def plan_route(
    free_arena: Polytope,
    cspace_obstacles: Sequence[Polytope],
    start: np.ndarray,
    goal: Polytope,
    settings: RouteSettings | None = None,
) -> Route:
    """A route from ``start`` to a point of ``goal`` through the free C-space (module doc).

    Args:
        free_arena: Ω ⊖ S, the positions at which the body lies inside the arena.
        cspace_obstacles: C_i = O_i ⊕ (−S), uninflated.
        start: ``(3,)`` the start position.
        goal: G, the goal set of positions.
        settings: the route settings (default ``RouteSettings()``).

    Returns:
        The route; never raises for a blocked start or goal or a missing route (see
        ``status``).

    Raises:
        NerfreachError: for malformed inputs (not a 3-D polytope, a non-finite start).
    """
    began = time.perf_counter()
    settings = RouteSettings() if settings is None else settings
    start = np.asarray(start, dtype=float).reshape(3)
    if not np.all(np.isfinite(start)):
        raise NerfreachError(f"start: expected 3 finite numbers, got {start.tolist()}")
    for name, value in (("free_arena", free_arena), ("goal", goal)):
        if not isinstance(value, Polytope) or value.dim != 3:
            raise NerfreachError(f"{name}: expected a 3-D Polytope, got {value!r}")
    r = settings.clearance
    exact = ObstacleSet(cspace_obstacles)
    inflated = exact.inflated(r)
    roomy = exact.inflated(settings.preferred_clearance)
    # Shortcuts keep the preferred clearance from the free arena's sides too, where it
    # has room for it (at most 40 % of its smallest width).
    arena_extent = np.ptp(np.asarray(free_arena.vertices), axis=0)
    arena_margin = min(settings.preferred_clearance, 0.4 * float(arena_extent.min()))
    arena_room_b = np.asarray(free_arena.b) - max(arena_margin, r)

    def result(status: str, waypoints=None, resolution=0.0, detail="") -> Route:
        return Route(
            status=status,
            waypoints=np.zeros((0, 3)) if waypoints is None else waypoints,
            build_ms=1e3 * (time.perf_counter() - began),
            resolution=resolution,
            detail=detail,
        )

    if not _in_arena(free_arena, start) or exact.contains(start):
        return result("start blocked", detail="the start is outside Ω ⊖ S or inside a C_i")

    # The goal point: G's centre when it is free with the clearance, else a free node of G.
    centre = np.asarray(goal.center(), dtype=float)
    centre_free = _in_arena(free_arena, centre) and not inflated.contains(centre)
    if goal.contains(start):
        return result("found", start[None, :], detail="the start lies in the goal set")
    if centre_free and not segment_hits(roomy, start, centre):
        return result("found", np.vstack([start, centre]), detail="straight segment")

    spacing = settings.resolution
    detail = ""
    status = "no route"
    for level in range(settings.refinements + 1):
        if level > 0:
            spacing /= 2.0
        lower, upper = _free_arena_box(free_arena, r)
        nodes = float(np.prod(np.floor(np.maximum(upper - lower, 0) / spacing) + 1))
        if nodes > settings.max_nodes:
            if level == 0:  # nothing searched: a setting to change, not an answer
                raise NerfreachError(
                    f"route_resolution: a grid of {nodes:.0f} nodes at {spacing:g} m exceeds "
                    f"RouteSettings.max_nodes = {settings.max_nodes}; expected a coarser "
                    "resolution for this arena"
                )
            # Refinement stops here; the coarser level's answer stands.
            detail = f"{detail}; refinement to h={spacing:g} m exceeds max_nodes"
            spacing *= 2.0
            break
        grid = _build_grid(free_arena, exact, spacing, r, settings.preferred_clearance)
        if grid is None:
            return result("start blocked", detail="Ω ⊖ S shrunk by the clearance is empty")
        sources = _connections(grid, start, r, settings.connect_radius, exact)
        if not sources:
            status, detail = (
                "start blocked",
                f"no free node visible from the start at h={spacing:g}",
            )
            continue
        if centre_free:
            goal_point = centre
            targets = _connections(grid, centre, r, settings.connect_radius, exact)
        else:
            lo_g, hi_g = goal.vertices.min(axis=0), goal.vertices.max(axis=0)
            candidates = np.flatnonzero(grid.slack.ravel() > r)
            coordinates = grid.coordinates(candidates)
            in_box = np.all((coordinates >= lo_g) & (coordinates <= hi_g), axis=1)
            candidates, coordinates = candidates[in_box], coordinates[in_box]
            in_goal = goal.contains(coordinates, tol=0.0) if len(candidates) else np.zeros(0, bool)
            candidates = candidates[np.asarray(in_goal, dtype=bool)]
            if len(candidates) == 0:
                status, detail = "goal blocked", f"no free point of the goal set at h={spacing:g}"
                continue
            coordinates = grid.coordinates(candidates)
            nearest = int(np.argmin(np.linalg.norm(coordinates - centre, axis=1)))
            goal_point = coordinates[nearest]
            targets = {int(node): 0.0 for node in candidates}
        if not targets:
            status, detail = "goal blocked", f"no free node visible from the goal at h={spacing:g}"
            continue
        # Quick proof of "no route": different components of the node superset graph.
        labels, _ = ndimage.label(grid.slack > r, structure=np.ones((3, 3, 3), dtype=bool))
        flat_labels = labels.ravel()
        source_labels = {int(flat_labels[node]) for node in sources}
        target_labels = {int(flat_labels[node]) for node in targets}
        if not (source_labels & target_labels):
            status, detail = "no route", f"start and goal are not connected at h={spacing:g}"
            continue
        path = _astar(
            grid,
            r,
            sources,
            targets,
            goal_point,
            settings.heuristic_weight,
            settings.preferred_clearance,
            settings.clearance_weight,
        )
        if path is None:
            status, detail = "no route", f"A* found no path at h={spacing:g}"
            continue
        end = goal_point if centre_free else grid.coordinates(path[-1])
        points = np.vstack([start, grid.coordinates(np.asarray(path)), end])
        keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-12])
        points = _shortcut(points[keep], roomy, np.asarray(free_arena.A), arena_room_b)
        return result(
            "found", points, spacing, f"grid {grid.shape} at h={spacing:g} m, {len(path)} nodes"
        )
    return result(status, resolution=spacing, detail=detail)
