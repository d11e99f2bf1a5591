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

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning.paths import polyline
from nerfreach.planning.paths.grid import astar, build_grid, connections, free_arena_box
from nerfreach.planning.paths.obstacle_set import ObstacleSet, segment_hits

__all__ = [
    "ROUTE_STATUSES",
    "Route",
    "RouteSettings",
    "plan_route",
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
        lower, upper = free_arena_box(free_arena, r)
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
        grid = build_grid(free_arena, exact, spacing, r, settings.preferred_clearance)
        if grid is None:
            return result("start blocked", detail="Ω ⊖ S shrunk by the clearance is empty")
        sources = connections(grid, start, r, settings.connect_radius, exact)
        if not sources:
            status, detail = (
                "start blocked",
                f"no free node visible from the start at h={spacing:g}",
            )
            continue
        if centre_free:
            goal_point = centre
            targets = connections(grid, centre, r, settings.connect_radius, exact)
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
        path = astar(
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
