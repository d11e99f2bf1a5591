"""A safe corridor along the route: convex free regions grown with Drake ``Iris`` (§6b).

Regions are grown in the C-space of body positions against the explicit C-space
obstacles C_i = O_i ⊕ (−S) (``Iris`` with convex obstacles: exact, no sampling), each
inside the free arena Ω ⊖ S intersected with a box of half-side ``region_radius`` around
its seed, so only the obstacles whose bounding box meets that box are passed to Iris (the
region cannot reach the others). The first seed is the route's start. Where the route
leaves the last region (its *exit*, found exactly by clipping the route's segments against
the region), the next seed is tried at the route point ``overlap_backoff`` (arc length)
before the exit, then just past it, then midway back to the previous seed; the first
whose region contains the route from before the exit to at least ``min_progress`` beyond
it is kept. So consecutive regions share a piece of the route (they intersect), region k
contains the route between its seed and its exit, and the route lies in the union of the
regions, region by region in order. When no seed extends the corridor or the region
budget runs out, the status is "corridor incomplete" and the regions cover the route up
to ``Corridor.covered_arc``. Once the route is covered, one more region is seeded at its end
(a point of the goal set) when the last seed lies before it and the two overlap by
``min_overlap``: the last region, grown around a seed up to a back-off earlier, may hold
only a sliver of the goal set once the MPC shrinks it, and a plan must come to rest there.

Each region is certified clear of the obstacles, with a gap (``region_certificate``), and not
shrunk by any tube: the corridor MPC shrinks its rows by the tube and the chord margin.

Example::

    corridor = plan_corridor(free_arena, cspace_obstacles, start, goal,
                             RouteSettings(), CorridorSettings())
    if corridor.status == "ok":
        corridor.regions                       # tuple of Polytope (unit rows)
        corridor.region_sequence_of(position)  # latest region containing the position
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, normalized_halfspaces
from nerfreach.geometry.hull import UnboundedError, halfspace_vertices
from nerfreach.geometry.polytope import chebyshev_ball_lp
from nerfreach.planning.paths.obstacle_set import ObstacleSet
from nerfreach.planning.paths.route import Route, RouteSettings, plan_route
from nerfreach.planning.safety.region_certificate import certify_region

__all__ = [
    "CORRIDOR_STATUSES",
    "Corridor",
    "CorridorSettings",
    "build_corridor",
    "chebyshev_radius",
    "plan_corridor",
    "should_replan",
]

CORRIDOR_STATUSES = ("ok", "corridor incomplete", "no route", "start blocked", "goal blocked")
"""The values of :attr:`Corridor.status` ("ok", "corridor incomplete" or the route's status)."""

_CONTAINMENT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class CorridorSettings:
    """Settings of :func:`build_corridor`. Lengths in metres."""

    max_regions: int = 64
    """Region budget (>= 1); the corridor is "corridor incomplete" when it runs out."""
    region_radius: float = 1.0
    """Half-side of the box around each seed that bounds its region (> 0). Only the
    obstacles whose bounding box meets it are passed to Iris."""
    overlap_backoff: float = 0.3
    """The next seed lies this far (arc length along the route) before the previous
    region's exit point, at most half the arc that region covers (> 0): the overlap of
    consecutive regions then contains a piece of the route."""
    iteration_limit: int = 3
    """Iris iterations per region (>= 1)."""
    termination_threshold: float = 2e-2
    """Iris stops when the inscribed ellipsoid's volume grows by less than this fraction."""
    min_overlap: float = 0.15
    """Overlap wanted between consecutive regions: the radius of the largest ball in their
    intersection (m, > 0). When the first seed that extends the corridor gives less, the
    other seeds are tried too and the one with the largest overlap is kept. The corridor
    MPC can switch regions only inside the overlap shrunk by its error tube."""
    min_progress: float = 0.02
    """Each new region must extend the covered route by at least this much (m, > 0);
    when no seed does (three are tried: ``overlap_backoff`` before the exit, just past it
    and midway back to the previous seed), the corridor is "corridor incomplete"."""

    def __post_init__(self) -> None:
        if not (isinstance(self.max_regions, int) and self.max_regions >= 1):
            raise NerfreachError(
                f"CorridorSettings.max_regions: expected an integer >= 1, got {self.max_regions!r}"
            )
        for name in (
            "region_radius",
            "overlap_backoff",
            "min_overlap",
            "min_progress",
            "termination_threshold",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise NerfreachError(
                    f"CorridorSettings.{name}: expected a number > 0, got {value!r}"
                )
        if not (isinstance(self.iteration_limit, int) and self.iteration_limit >= 1):
            raise NerfreachError(
                "CorridorSettings.iteration_limit: expected an integer >= 1, got "
                f"{self.iteration_limit!r}"
            )


@dataclass(frozen=True)
class Corridor:
    """Convex free regions along a route (see the module docstring).

    Attributes:
        regions: unit-row H-polytopes inside Ω ⊖ S, clear of every C_i (not shrunk).
        route: the route they cover.
        status: "ok" (the route lies in the union), "corridor incomplete" (the region
            budget ran out or Iris failed; the regions cover the route only up to
            ``covered_arc``), or the route's status when there is no route.
        build_ms: wall time of the corridor (the route's own time excluded), milliseconds.
        seeds: ``(K, 3)`` the seed of each region (a route point).
        arcs: ``(K, 2)`` for each region, the arc lengths of its seed and of its exit: the
            route between them lies in the region.
        detail: a short note (why, when incomplete).
        overlaps: ``(K − 1,)`` the radius of the largest ball in the intersection of
            regions k and k + 1 (m): the room the MPC has to switch from one to the next.
    """

    regions: tuple[Polytope, ...]
    route: Route
    status: str
    build_ms: float
    seeds: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    arcs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    detail: str = ""
    overlaps: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        if self.status not in CORRIDOR_STATUSES:
            raise NerfreachError(
                f"Corridor.status: expected one of {', '.join(CORRIDOR_STATUSES)}, "
                f"got {self.status!r}"
            )
        for name, width in (("seeds", 3), ("arcs", 2)):
            array = np.array(getattr(self, name), dtype=float).reshape(-1, width)
            array.flags.writeable = False
            object.__setattr__(self, name, array)
        overlaps = np.array(self.overlaps, dtype=float).reshape(-1)
        overlaps.flags.writeable = False
        object.__setattr__(self, "overlaps", overlaps)
        object.__setattr__(self, "regions", tuple(self.regions))

    @property
    def ok(self) -> bool:
        """Whether the route lies in the union of the regions (``status == "ok"``)."""
        return self.status == "ok"

    @property
    def num_regions(self) -> int:
        """Number of regions."""
        return len(self.regions)

    @property
    def covered_arc(self) -> float:
        """Arc length up to which the route lies in the union of the regions (m)."""
        return float(self.arcs[-1, 1]) if len(self.arcs) else 0.0

    @property
    def route_ms(self) -> float:
        """The route's build time, milliseconds."""
        return float(self.route.build_ms)

    def regions_containing(self, position: np.ndarray, tol: float = 1e-9) -> list[int]:
        """Indices of all regions that contain ``position`` (``A p <= b + tol``), ascending."""
        position = np.asarray(position, dtype=float).reshape(3)
        return [i for i, region in enumerate(self.regions) if region.contains(position, tol)]

    def region_sequence_of(self, position: np.ndarray, tol: float = 1e-9) -> int:
        """The latest (highest-index) region containing ``position``; -1 when none does."""
        containing = self.regions_containing(position, tol)
        return containing[-1] if containing else -1

    def progress(self, position: np.ndarray) -> float:
        """Arc length along the route of the route point closest to ``position`` (m)."""
        return self.route.project(position)


# ----------------------------------------------------------------------------- helpers


def chebyshev_radius(A: np.ndarray, b: np.ndarray) -> float:
    """Radius of the largest ball in ``{x : A x <= b}`` (rows normalised here) by one LP.

    Returns ``-inf`` when the set is empty; a radius <= 0 means no interior. An unbounded
    set with room gives a large radius (capped at 1e6).
    """
    A, b = normalized_halfspaces(np.asarray(A, dtype=float), np.asarray(b, dtype=float))
    result = chebyshev_ball_lp(A, b, (None, 1e6))
    if result.status == 2:
        return -math.inf
    if result.status != 0 or result.x is None:
        raise NerfreachError(f"chebyshev_radius: the LP failed ({result.message})")
    return float(result.x[-1])


def _contained_interval(region: Polytope, route: Route, arc: float) -> tuple[float, float]:
    """The arc interval ``[entry, exit]`` around ``arc`` in which the route stays in
    ``region`` (exact clipping of the route's segments; ``A p <= b + 1e-9``).

    The route point at ``arc`` must lie in the region (else ``(arc, arc)``).
    """
    points, lengths = route.waypoints, route.arc_lengths
    total = route.length()
    if len(points) < 2:
        return 0.0, total
    A, b = np.asarray(region.A), np.asarray(region.b) + _CONTAINMENT_TOLERANCE
    if not np.all(A @ route.point_at(arc) <= b):
        return arc, arc
    first = int(np.clip(np.searchsorted(lengths, arc, side="right") - 1, 0, len(points) - 2))

    def clip(index: int) -> tuple[float, float]:
        start = points[index]
        rate = A @ (points[index + 1] - start)
        room = b - A @ start
        leaving, entering = rate > 1e-15, rate < -1e-15
        high = float(np.min(room[leaving] / rate[leaving])) if leaving.any() else math.inf
        low = float(np.max(room[entering] / rate[entering])) if entering.any() else -math.inf
        return low, high

    exit_arc = total
    for index in range(first, len(points) - 1):
        length = lengths[index + 1] - lengths[index]
        if length <= 0:
            continue
        begin = (arc - lengths[index]) / length if index == first else 0.0
        _, high = clip(index)
        if high < 1.0:
            exit_arc = float(lengths[index] + max(high, begin) * length)
            break
    entry_arc = 0.0
    for index in range(first, -1, -1):
        length = lengths[index + 1] - lengths[index]
        if length <= 0:
            continue
        end = (arc - lengths[index]) / length if index == first else 1.0
        low, _ = clip(index)
        if low > 0.0:
            entry_arc = float(lengths[index] + min(low, end) * length)
            break
    return entry_arc, exit_arc


def _region_polytope(A: np.ndarray, b: np.ndarray, seed: np.ndarray) -> Polytope:
    """The Iris region as a unit-row :class:`Polytope` without redundant rows.

    The seed serves as the interior point of the vertex enumeration when it is well inside
    (it usually is: Iris grows the region around it); otherwise the polytope's own
    Chebyshev-centre LP finds one.
    """
    A, b = normalized_halfspaces(A, b)
    if float(np.min(b - A @ seed)) >= 1e-3:
        try:
            vertices, kept = halfspace_vertices(A, b, seed)
        except UnboundedError:
            pass
        else:
            return Polytope(A=A[kept], b=b[kept], vertices=vertices)
    return Polytope.from_halfspaces(A, b)


def _domain_rows(
    free_arena: Polytope, seed: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows of Ω ⊖ S ∩ box(seed ± radius) and the box's corners."""
    lower, upper = seed - radius, seed + radius
    A = np.vstack([np.asarray(free_arena.A), np.eye(3), -np.eye(3)])
    b = np.concatenate([np.asarray(free_arena.b), upper, -lower])
    return A, b, lower, upper


def build_corridor(
    route: Route,
    free_arena: Polytope,
    cspace_obstacles: Sequence[Polytope],
    settings: CorridorSettings | None = None,
    *,
    obstacle_set: ObstacleSet | None = None,
) -> Corridor:
    """Grows the regions along ``route`` (see the module docstring); never raises for a
    missing route or a failed Iris (see ``status``).

    Args:
        route: a route from :func:`nerfreach.planning.paths.route.plan_route`.
        free_arena: Ω ⊖ S.
        cspace_obstacles: C_i = O_i ⊕ (−S), uninflated.
        settings: the corridor settings (default ``CorridorSettings()``).
        obstacle_set: the obstacles already stacked (saves the stacking when given).
    """
    from pydrake.geometry.optimization import HPolyhedron, Iris, IrisOptions

    began = time.perf_counter()
    settings = CorridorSettings() if settings is None else settings

    overlaps: list[float] = []

    def result(status: str, regions=(), seeds=(), arcs=(), detail="") -> Corridor:
        return Corridor(
            regions=tuple(regions),
            route=route,
            status=status,
            build_ms=1e3 * (time.perf_counter() - began),
            seeds=np.asarray(seeds, dtype=float).reshape(-1, 3),
            arcs=np.asarray(arcs, dtype=float).reshape(-1, 2),
            detail=detail,
            overlaps=np.asarray(overlaps[: max(len(regions) - 1, 0)], dtype=float),
        )

    if not route.found:
        return result(route.status, detail=route.detail)
    obstacles = ObstacleSet(cspace_obstacles) if obstacle_set is None else obstacle_set
    hpolyhedra: dict[int, HPolyhedron] = {}
    options = IrisOptions()
    options.require_sample_point_is_contained = True
    options.iteration_limit = settings.iteration_limit
    options.termination_threshold = settings.termination_threshold
    total = route.length()
    regions: list[Polytope] = []
    seeds: list[np.ndarray] = []
    arcs: list[tuple[float, float]] = []

    def grow(arc: float) -> tuple[Polytope, np.ndarray, float, float]:
        """The certified Iris region seeded at the route point at ``arc``, its route interval."""
        seed = route.point_at(arc)
        A, b, lower, upper = _domain_rows(free_arena, seed, settings.region_radius)
        near = [int(index) for index in obstacles.near_box(lower, upper)]
        for index in near:
            if index not in hpolyhedra:
                hpolyhedra[index] = HPolyhedron(*obstacles.rows(index))
        found = Iris([hpolyhedra[i] for i in near], seed, HPolyhedron(A, b), options)
        vertices = [cspace_obstacles[i].vertices for i in near]
        region = _region_polytope(*certify_region(found.A(), found.b(), vertices), seed)
        entry, exit_arc = _contained_interval(region, route, arc)
        return region, seed, entry, exit_arc

    def failure(detail: str) -> Corridor:
        return result("corridor incomplete", regions, seeds, arcs, detail)

    try:
        region, seed, _, covered = grow(0.0)
    except Exception as error:  # Iris reports failures as RuntimeError
        return failure(f"Iris failed at the start: {_first_line(error)}")
    regions.append(region)
    seeds.append(seed)
    arcs.append((0.0, covered))
    previous_seed = 0.0
    while covered < total - 1e-9:
        if len(regions) >= settings.max_regions:
            return failure(
                f"max_regions={settings.max_regions} regions cover the route up to "
                f"{covered:.3f} of {total:.3f} m"
            )
        span = covered - previous_seed
        candidates = (
            covered - min(settings.overlap_backoff, 0.5 * span),  # inside the last region
            min(covered + settings.min_progress, total),  # just past its exit
            0.5 * (previous_seed + covered),
        )
        accepted = None
        best_overlap = -math.inf
        errors = []
        for arc in candidates:
            try:
                region, seed, entry, exit_arc = grow(arc)
            except Exception as error:  # Iris reports failures as RuntimeError
                errors.append(_first_line(error))
                continue
            # Contiguous coverage (the new region reaches back into the covered part, so
            # the two regions share route points) and real progress.
            if entry > covered - 1e-9 or exit_arc < min(covered + settings.min_progress, total):
                continue
            overlap = chebyshev_radius(
                np.vstack([regions[-1].A, region.A]), np.concatenate([regions[-1].b, region.b])
            )
            if overlap > best_overlap:
                accepted, best_overlap = (region, seed, arc, exit_arc), overlap
            if overlap >= settings.min_overlap:
                break
        if accepted is None:
            return failure(
                f"no seed near arc {covered:.3f} m extends the corridor"
                + (f" (Iris: {errors[0]})" if errors else "")
            )
        region, seed, arc, exit_arc = accepted
        regions.append(region)
        seeds.append(seed)
        arcs.append((arc, exit_arc))
        overlaps.append(best_overlap)
        previous_seed, covered = arc, exit_arc
    final = _final_region(grow, regions, previous_seed, total, settings)
    if final is not None:
        regions.append(final[0])
        seeds.append(final[1])
        arcs.append((total, total))
        overlaps.append(final[2])
    return result("ok", regions, seeds, arcs, f"{len(regions)} regions")


def _final_region(
    grow: Callable[[float], tuple[Polytope, np.ndarray, float, float]],
    regions: list[Polytope],
    last_seed: float,
    total: float,
    settings: CorridorSettings,
) -> tuple[Polytope, np.ndarray, float] | None:
    """A region seeded at the route's end (a point of the goal set), when the last region's
    seed lies before it: ``(region, seed, overlap)``, or None (no budget, Iris failed, or too
    little overlap with the last region).

    The last region covers the end but is grown around a seed up to an overlap back-off
    earlier, inside a box of half-side ``region_radius`` around it; shrunk by the MPC's tube,
    it may hold only a sliver of the goal set, where a plan must come to rest. A region
    around the end gives the approach its full room."""
    if last_seed >= total - settings.min_progress or len(regions) >= settings.max_regions:
        return None
    try:
        region, seed, _, _ = grow(total)
    except Exception:  # Iris reports failures as RuntimeError
        return None
    overlap = chebyshev_radius(
        np.vstack([regions[-1].A, region.A]), np.concatenate([regions[-1].b, region.b])
    )
    if overlap < settings.min_overlap:
        return None
    return region, seed, overlap


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def plan_corridor(
    free_arena: Polytope,
    cspace_obstacles: Sequence[Polytope],
    start: np.ndarray,
    goal: Polytope,
    route_settings: RouteSettings | None = None,
    corridor_settings: CorridorSettings | None = None,
) -> Corridor:
    """The route (:func:`~nerfreach.planning.paths.route.plan_route`) and its corridor.

    Without a route the corridor has no regions and carries the route's status.
    """
    route = plan_route(free_arena, cspace_obstacles, start, goal, route_settings)
    return build_corridor(route, free_arena, cspace_obstacles, corridor_settings)


def should_replan(
    corridor: Corridor,
    position: np.ndarray,
    progress_history: Sequence[float],
    *,
    window: int = 30,
    min_progress: float = 0.05,
    end_slack: float = 0.1,
    retry_without_corridor: bool = False,
    tol: float = 1e-6,
) -> bool:
    """Whether to plan the route and the corridor again.

    True when the robot is outside every region, or when the route progress
    (``corridor.progress`` per tick, oldest first) grew by less than ``min_progress`` over
    the last ``window`` ticks while the robot is more than ``end_slack`` from the route's
    end. A corridor without regions (no route) gives ``retry_without_corridor``: the scene
    is static, so re-planning each tick would only repeat the same answer.
    """
    if not corridor.regions:
        return bool(retry_without_corridor)
    if corridor.region_sequence_of(position, tol) < 0:
        return True
    if window < 1 or len(progress_history) < window:
        return False
    recent = np.asarray(progress_history[-window:], dtype=float)
    if recent[-1] >= corridor.route.length() - end_slack:
        return False
    return bool(recent.max() - recent[0] < min_progress)
