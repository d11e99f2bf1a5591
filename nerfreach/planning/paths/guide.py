"""A global guide for the MPC: Iris regions in the C-space and a GCS path (DESIGN §6).

A receding-horizon MPC sees only as far as its horizon and can stall behind a wall. The
guide is computed once per scenario: convex regions of the free C-space are grown with
Drake's ``Iris`` (the C-space obstacles C_i = O_i ⊕ (−S) are explicit polytopes, so no
collision checker is needed), from seeds at the start, the goal, and then greedily from
sampled free points that no region covers yet; ``GcsTrajectoryOptimization`` finds the
shortest piecewise-linear path through those regions from start to goal, which is kept
as a polyline. ``GlobalGuide.carrot`` returns the point a lookahead distance beyond the
closest point of that polyline: the MPC tracks it as its objective's target (its
constraints are the same with and without a guide, so the guide never affects safety).

Example::

    guide = GlobalGuide.build((free_lower, free_upper), cspace_obstacles, start, goal_point)
    if guide.success:
        target = guide.carrot(position, lookahead=1.5)
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydrake.geometry.optimization import (
    GraphOfConvexSetsOptions,
    HPolyhedron,
    Iris,
    IrisOptions,
    Point,
)
from pydrake.planning import GcsTrajectoryOptimization

from nerfreach.errors import NerfreachError
from nerfreach.planning.paths import polyline

__all__ = [
    "GlobalGuide",
    "GuideSettings",
]


@dataclass(frozen=True)
class GuideSettings:
    """Settings of :meth:`GlobalGuide.build`."""

    clearance: float = 0.1
    """Every C-space obstacle is enlarged (each facet moved out) and the free box shrunk by
    this much (m) before the regions are grown, so the path keeps clear of the obstacles by
    about the MPC's error tube. Seeds inside an enlarged obstacle are skipped."""
    max_regions: int = 16
    """Region budget of the greedy covering."""
    coverage: float = 0.95
    """Stop the covering once this fraction of the free sample points lies in a region and
    the regions' overlap graph connects the start's region to the goal's."""
    num_samples: int = 2000
    """Uniform samples of the free box used for the covering (and its coverage figure)."""
    seed: int = 0
    """Seed of those samples."""
    max_speed: float = 2.0
    """Per-axis velocity bound of the GCS trajectory (only its path is used)."""
    waypoint_spacing: float = 0.1
    """Largest distance (m) between consecutive waypoints of the sampled polyline."""

    def __post_init__(self) -> None:
        if not (self.clearance >= 0 and np.isfinite(self.clearance)):
            raise NerfreachError(f"GuideSettings.clearance: expected >= 0, got {self.clearance}")
        if not (isinstance(self.max_regions, int) and self.max_regions >= 1):
            raise NerfreachError(
                f"GuideSettings.max_regions: expected an integer >= 1, got {self.max_regions}"
            )
        if not 0 < self.coverage <= 1:
            raise NerfreachError(f"GuideSettings.coverage: expected (0, 1], got {self.coverage}")
        if not (isinstance(self.num_samples, int) and self.num_samples >= 1):
            raise NerfreachError(
                f"GuideSettings.num_samples: expected an integer >= 1, got {self.num_samples}"
            )
        if not self.max_speed > 0:
            raise NerfreachError(f"GuideSettings.max_speed: expected > 0, got {self.max_speed}")
        if not self.waypoint_spacing > 0:
            raise NerfreachError(
                f"GuideSettings.waypoint_spacing: expected > 0, got {self.waypoint_spacing}"
            )


def _halfspaces(value: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` with unit rows of a Polytope or HPolyhedron."""
    if isinstance(value, HPolyhedron):
        A, b = value.A(), value.b()
    else:
        A, b = getattr(value, "A", None), getattr(value, "b", None)
    if A is None or b is None:
        raise NerfreachError(f"{name}: expected a polytope (A, b) or an HPolyhedron")
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    if A.ndim != 2 or A.shape[1] != 3 or b.shape != (len(A),):
        raise NerfreachError(f"{name}: expected a 3-D polytope")
    norms = np.linalg.norm(A, axis=1)
    return A / norms[:, None], b / norms


@dataclass(frozen=True)
class GlobalGuide:
    """Iris regions of the free C-space and the GCS path through them (read-only arrays).

    Attributes:
        success: a path from start to goal was found.
        status: a short human-readable outcome (why not, on failure).
        regions: the Iris regions (``HPolyhedron``), all inside the (shrunk) free box and
            outside every (enlarged) C-space obstacle.
        waypoints: ``(K, 3)`` the path as a polyline, from the start to the goal point
            (empty on failure).
        coverage: fraction of the free sample points inside some region.
        build_s: wall time of ``build`` (regions and path), s.
    """

    success: bool
    status: str
    regions: tuple[HPolyhedron, ...]
    waypoints: np.ndarray
    coverage: float
    build_s: float
    _arc_lengths: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        waypoints = np.asarray(self.waypoints, dtype=float).reshape(-1, 3)
        lengths = polyline.arc_lengths(waypoints)
        waypoints.flags.writeable = False
        lengths.flags.writeable = False
        object.__setattr__(self, "waypoints", waypoints)
        object.__setattr__(self, "_arc_lengths", lengths)

    @property
    def num_regions(self) -> int:
        """Number of Iris regions."""
        return len(self.regions)

    @property
    def path_length(self) -> float:
        """Length of the polyline (m); 0 on failure."""
        return float(self._arc_lengths[-1]) if len(self._arc_lengths) else 0.0

    @classmethod
    def build(
        cls,
        arena_free_box: Any,
        cspace_obstacles: list[Any],
        start: np.ndarray,
        goal_point: np.ndarray,
        settings: GuideSettings | None = None,
    ) -> GlobalGuide:
        """Grows the regions and finds the path; never raises for a missing path.

        Args:
            arena_free_box: Ω ⊖ S, the positions at which the body is inside the arena:
                a box ``(lower, upper)`` or a polytope (``A``, ``b``).
            cspace_obstacles: C_i = O_i ⊕ (−S) (polytopes with ``A``, ``b``, or HPolyhedra).
            start: ``(3,)`` the start position.
            goal_point: ``(3,)`` a point of the goal set (e.g. its centre).
            settings: the guide settings (default ``GuideSettings()``).

        Returns:
            The guide; ``success`` is False (with ``status``) when no path was found.
        """
        settings = GuideSettings() if settings is None else settings
        began = _time.perf_counter()
        start = np.asarray(start, dtype=float).reshape(3)
        goal_point = np.asarray(goal_point, dtype=float).reshape(3)
        margin = settings.clearance
        if isinstance(arena_free_box, tuple) and len(arena_free_box) == 2:
            lower = np.asarray(arena_free_box[0], dtype=float).reshape(3)
            upper = np.asarray(arena_free_box[1], dtype=float).reshape(3)
            domain_A = np.vstack([np.eye(3), -np.eye(3)])
            domain_b = np.concatenate([upper, -lower])
        else:
            domain_A, domain_b = _halfspaces(arena_free_box, "arena_free_box")
        domain_b = domain_b - margin
        domain = HPolyhedron(domain_A, domain_b)
        obstacles = [
            _halfspaces(c, f"cspace_obstacles[{i}]") for i, c in enumerate(cspace_obstacles)
        ]
        obstacles = [(A, b + margin) for A, b in obstacles]
        obstacle_sets = [HPolyhedron(A, b) for A, b in obstacles]

        def free(points: np.ndarray) -> np.ndarray:
            points = np.atleast_2d(points)
            inside_domain = np.all(points @ domain_A.T <= domain_b, axis=1)
            hit = np.zeros(len(points), dtype=bool)
            for A, b in obstacles:
                hit |= np.all(points @ A.T < b, axis=1)
            return inside_domain & ~hit

        def failure(status: str, regions=(), coverage=0.0) -> GlobalGuide:
            return cls(
                success=False,
                status=status,
                regions=tuple(regions),
                waypoints=np.zeros((0, 3)),
                coverage=coverage,
                build_s=_time.perf_counter() - began,
            )

        for name, point in (("start", start), ("goal", goal_point)):
            if not free(point)[0]:
                return failure(f"{name} {point.tolist()} is not in the free space (with clearance)")

        # Free samples of the domain's bounding box for the covering.
        rng = np.random.default_rng(settings.seed)
        vertices_lower, vertices_upper = _bounding_box(domain)
        samples = rng.uniform(vertices_lower, vertices_upper, (settings.num_samples, 3))
        samples = samples[free(samples)]
        if len(samples) == 0:
            return failure("no free sample points")

        options = IrisOptions()
        options.require_sample_point_is_contained = True
        options.iteration_limit = 20
        options.random_seed = settings.seed
        regions: list[HPolyhedron] = []
        covered = np.zeros(len(samples), dtype=bool)
        seeds = [start, goal_point]
        while len(regions) < settings.max_regions:
            if seeds:
                seed_point = seeds.pop(0)
                if any(region.PointInSet(seed_point) for region in regions):
                    continue
            else:
                if covered.mean() >= settings.coverage and _connected(regions, start, goal_point):
                    break
                if covered.all():
                    break
                seed_point = samples[rng.choice(np.flatnonzero(~covered))]
            try:
                region = Iris(obstacle_sets, seed_point, domain, options)
            except Exception as error:
                covered[np.all(samples == seed_point, axis=1)] = True
                if len(regions) == 0:
                    return failure(f"Iris failed at the start: {error}")
                continue
            if region.IsEmpty():
                continue
            regions.append(region)
            A, b = region.A(), region.b()
            covered |= np.all(samples @ A.T <= b[None, :] + 1e-9, axis=1)
        coverage = float(covered.mean())

        gcs = GcsTrajectoryOptimization(3)
        main = gcs.AddRegions(regions, order=1, h_min=0.0, h_max=1e3, name="free")
        source = gcs.AddRegions([Point(start)], order=0, name="start")
        target = gcs.AddRegions([Point(goal_point)], order=0, name="goal")
        gcs.AddEdges(source, main)
        gcs.AddEdges(main, target)
        gcs.AddPathLengthCost()
        gcs.AddVelocityBounds(np.full(3, -settings.max_speed), np.full(3, settings.max_speed))
        gcs_options = GraphOfConvexSetsOptions()
        gcs_options.max_rounded_paths = 5
        try:
            trajectory, result = gcs.SolvePath(source, target, gcs_options)
        except Exception as error:
            return failure(f"GCS failed: {error}", regions, coverage)
        if not result.is_success():
            return failure(
                f"GCS found no path ({result.get_solution_result().name})", regions, coverage
            )
        waypoints = _polyline(trajectory, start, goal_point, settings.waypoint_spacing)
        return cls(
            success=True,
            status=f"path through {len(regions)} regions",
            regions=tuple(regions),
            waypoints=waypoints,
            coverage=coverage,
            build_s=_time.perf_counter() - began,
        )

    def project(self, position: np.ndarray) -> float:
        """Arc length (m) of the path point closest to ``position``."""
        return polyline.project(self.waypoints, self._arc_lengths, position)

    def point_at(self, arc_length: float) -> np.ndarray:
        """The path point at ``arc_length`` (m), clamped to the path's ends."""
        if len(self.waypoints) == 0:
            raise NerfreachError("GlobalGuide.point_at: the guide has no path")
        return polyline.point_at(self.waypoints, self._arc_lengths, arc_length)

    def carrot(self, position: np.ndarray, lookahead: float, progress: float = 0.0) -> np.ndarray:
        """The path point ``lookahead`` m beyond the point closest to ``position``.

        Args:
            position: ``(3,)`` the robot's position.
            lookahead: distance along the path beyond the closest point, m (>= 0).
            progress: arc length already reached (the closest point is taken no earlier),
                so a controller that passes its last progress never sees the carrot move
                back where the path passes near itself.
        """
        arc = max(self.project(position), float(progress))
        return self.point_at(arc + max(float(lookahead), 0.0))


def _connected(regions: list[HPolyhedron], start: np.ndarray, goal: np.ndarray) -> bool:
    """Whether a chain of pairwise intersecting regions leads from one containing ``start``
    to one containing ``goal``."""
    reached = [i for i, region in enumerate(regions) if region.PointInSet(start)]
    seen = set(reached)
    while reached:
        i = reached.pop()
        if regions[i].PointInSet(goal):
            return True
        for j, region in enumerate(regions):
            if j not in seen and regions[i].IntersectsWith(region):
                seen.add(j)
                reached.append(j)
    return False


def _bounding_box(domain: HPolyhedron) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box of a bounded HPolyhedron."""
    from pydrake.solvers import MathematicalProgram, Solve

    lower, upper = np.zeros(3), np.zeros(3)
    for d in range(3):
        for sign, out in ((1.0, lower), (-1.0, upper)):
            prog = MathematicalProgram()
            x = prog.NewContinuousVariables(3)
            domain.AddPointInSetConstraints(prog, x)
            prog.AddLinearCost(sign * np.eye(3)[d], 0.0, x)
            result = Solve(prog)
            if not result.is_success():
                raise NerfreachError("arena_free_box: expected a bounded, nonempty set")
            out[d] = result.GetSolution(x)[d]
    return lower, upper


def _polyline(trajectory: Any, start: np.ndarray, goal: np.ndarray, spacing: float) -> np.ndarray:
    """The GCS trajectory's path as waypoints at most ``spacing`` apart (start and goal
    exact, repeated points removed)."""
    corners = [start]
    for index in range(trajectory.get_number_of_segments()):
        segment = trajectory.segment(index)
        for time in (segment.start_time(), segment.end_time()):
            corners.append(np.asarray(segment.value(time), dtype=float).reshape(3))
    corners.append(goal)
    kept = [corners[0]]
    for point in corners[1:]:
        if np.linalg.norm(point - kept[-1]) > 1e-9:
            kept.append(point)
    points = [kept[0]]
    for a, b in zip(kept[:-1], kept[1:], strict=True):
        count = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        for t in np.linspace(0.0, 1.0, count + 1)[1:]:
            points.append(a + t * (b - a))
    return np.asarray(points)
