"""Joint-space free regions along a route: grown by Drake's IrisZo, then certified or cut.

IrisZo (:func:`pydrake.planning.IrisZo`) grows a polytope around a seed that is collision-free
*with high probability* only. Each grown region goes through
:func:`~nerfreach.arm.certify.certify_polytope`; where the box cover finds a failure, a
half-space that keeps the seed and drops the failing box is added (the failure nearest the
seed first, as IRIS places its planes) and the certificate is run again. A region is used
only once a certificate covers it; one that cannot be certified within ``max_cuts`` rounds is
dropped, and the corridor ends there.

:func:`grow_corridor` seeds the first region at the route's start and each next one at the
last route sample that the previous certified region still holds with the required margin,
until a region holds the goal. Consecutive regions therefore overlap around a route point.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.common import RandomGenerator
from pydrake.geometry.optimization import HPolyhedron, Hyperellipsoid
from pydrake.planning import IrisZo, IrisZoOptions

from nerfreach.arm.certify import Certificate, CertificateSettings, certify_polytope
from nerfreach.arm.clearance import ObstacleSet, refine_clearance, sphere_clearance
from nerfreach.arm.kinematics import ArmModel, forward_spheres

__all__ = [
    "CorridorBuild",
    "GrowthSettings",
    "RegionRecord",
    "certify_with_cuts",
    "grow_corridor",
    "route_frame",
    "sampled_collision",
    "route_samples",
]


@dataclass(frozen=True)
class GrowthSettings:
    """How regions are grown and certified."""

    length: float = 0.35
    """Length (rad, Euclidean in joint space) of the route piece each region is grown along."""
    cross_half_width: float = 0.06
    """Half width (rad) of each region's domain across the route and beyond its ends."""
    margin: float = 0.03
    """Depth (rad, along every row) at which a route point must lie inside a region to seed
    the next one or to count as held (covers the MPC's tube and chord margins)."""
    max_regions: int = 24
    """The most regions for one route."""
    max_cuts: int = 6
    """Rounds of certificate and cuts (or shrinks) per region before it is dropped."""
    shrink: float = 0.7
    """Factor by which a region is scaled toward its seed when its cover needs more than
    ``certificate.max_boxes`` boxes."""
    num_particles: int = 500
    """IrisZo's particles per iteration."""
    seed: int = 0
    """IrisZo's random seed."""
    certificate: CertificateSettings = field(default_factory=CertificateSettings)
    """The box cover's limits."""
    certify: bool = True
    """Certify each region (False: the baseline that uses IrisZo's regions as grown, with
    collisions inside them counted by sampling)."""


@dataclass(frozen=True, eq=False)
class RegionRecord:
    """One region: what IrisZo gave, what was certified, and the work it took."""

    seed: np.ndarray
    """(n,) the seed configuration."""
    raw: tuple[np.ndarray, np.ndarray]
    """``(F, g)`` of IrisZo's region (unit rows)."""
    certified: tuple[np.ndarray, np.ndarray] | None
    """``(F, g)`` of the certified region (IrisZo's rows and the cuts), None if dropped."""
    raw_colliding: bool
    """The box cover of IrisZo's region found a configuration in collision inside it."""
    cuts: int
    """Half-spaces added before the certificate passed."""
    boxes_checked: int
    """Boxes evaluated over all rounds."""
    boxes_certified: int
    """Boxes of the final, passing cover."""
    grow_s: float
    """Wall time of IrisZo, seconds."""
    certify_s: float
    """Wall time of the certificate rounds, seconds."""


@dataclass(frozen=True, eq=False)
class CorridorBuild:
    """The regions grown along one route."""

    records: tuple[RegionRecord, ...]
    """Every region, in route order (a dropped one is the last)."""
    reached_goal: bool
    """The last certified region holds the goal with the margin."""

    @property
    def regions(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """The certified regions ``(F, g)``."""
        return tuple(r.certified for r in self.records if r.certified is not None)


def route_samples(corners: np.ndarray, step: float) -> np.ndarray:
    """Points along the polyline through ``corners`` (K, n), at most ``step`` apart (max norm)."""
    points = [corners[0]]
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        count = max(1, int(np.ceil(np.max(np.abs(b - a)) / step)))
        points += [a + (b - a) * t for t in np.linspace(0.0, 1.0, count + 1)[1:]]
    return np.array(points)


def sampled_collision(
    model: ArmModel, obstacles: ObstacleSet, F, g, seed_point, seed: int, count: int = 1000
) -> bool:
    """Whether any of ``count`` hit-and-run samples of ``{F q <= g}`` collides (exact)."""
    generator = RandomGenerator(seed)
    region = HPolyhedron(F, g)
    point = np.asarray(seed_point, float)
    samples = []
    for _ in range(count):
        point = region.UniformSample(generator, point, mixing_steps=5)
        samples.append(point)
    spheres = forward_spheres(model, np.array(samples))
    lower = sphere_clearance(spheres, model.sphere_radius, obstacles)
    exact = refine_clearance(spheres, model.sphere_radius, obstacles, lower, below=0.0)
    return bool(exact.min() < 0.0)


def _unit(F: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norms = np.linalg.norm(F, axis=1)
    return F / norms[:, None], g / norms


def certify_with_cuts(
    model: ArmModel,
    obstacles: ObstacleSet,
    F: np.ndarray,
    g: np.ndarray,
    seed: np.ndarray,
    settings: GrowthSettings,
    frame: np.ndarray | None = None,
) -> tuple[tuple[np.ndarray, np.ndarray] | None, list[Certificate]]:
    """Certifies ``{F q <= g}``, cutting off failures until a certificate passes.

    A round whose cover runs out of boxes scales the region toward the seed instead.

    Returns:
        The certified ``(F, g)`` (None if ``max_cuts`` rounds did not suffice or a cut would
        leave the seed less than ``settings.margin`` deep) and every round's certificate.
    """
    rounds: list[Certificate] = []
    for _ in range(settings.max_cuts + 1):
        certificate = certify_polytope(model, obstacles, F, g, settings.certificate, frame, seed)
        rounds.append(certificate)
        if certificate.certified:
            return (F, g), rounds
        if certificate.exhausted:  # too fine a cover near the boundary: shrink toward the seed
            g = F @ seed + settings.shrink * (g - F @ seed)
            continue
        if not len(certificate.failures):
            return None, rounds
        new_F: list[np.ndarray] = []
        new_g: list[float] = []
        order = np.argsort(np.linalg.norm(certificate.failures[:, 0] - seed, axis=1))
        for center, half in certificate.failures[order]:
            if any(n @ center - np.abs(n) @ half >= b for n, b in zip(new_F, new_g, strict=True)):
                continue  # an earlier cut already drops this box
            normal = center - seed
            normal /= np.linalg.norm(normal)
            offset = normal @ center - np.abs(normal) @ half - 1e-9
            if normal @ seed > offset - settings.margin:
                return None, rounds
            new_F.append(normal)
            new_g.append(offset)
        F, g = np.vstack([F, new_F]), np.concatenate([g, new_g])
    return None, rounds


def route_frame(direction: np.ndarray) -> np.ndarray:
    """An orthonormal basis (columns) whose first vector is ``direction``."""
    n = len(direction)
    basis, _ = np.linalg.qr(np.column_stack([direction, np.eye(n)]))
    if basis[:, 0] @ direction < 0.0:
        basis = -basis
    return basis[:, :n]


def _domain(seed, frame, length, model: ArmModel, half: float) -> HPolyhedron:
    """The route-aligned box ``{q : −half <= y_1 <= length + half, |y_k| <= half}`` with
    ``y = R^T (q − seed)``, intersected with the joint limits."""
    n = len(seed)
    y_upper = np.full(n, half)
    y_upper[0] = length + half
    y_lower = -np.full(n, half)
    A = np.vstack([frame.T, -frame.T, np.eye(n), -np.eye(n)])
    b = np.concatenate(
        [y_upper + frame.T @ seed, -y_lower - frame.T @ seed, model.upper, -model.lower]
    )
    return HPolyhedron(A, b)


def _grow(checker, seed, frame, length, model: ArmModel, settings: GrowthSettings, index: int):
    domain = _domain(seed, frame, length, model, settings.cross_half_width)
    options = IrisZoOptions()
    options.sampled_iris_options.num_particles = settings.num_particles
    options.sampled_iris_options.random_seed = settings.seed + index
    options.sampled_iris_options.verbose = False
    ellipsoid = Hyperellipsoid.MakeHypersphere(1e-3, seed)
    region = IrisZo(checker, ellipsoid, domain, options)
    return _unit(region.A(), region.b())


def _lookahead(route: np.ndarray, index: int, length: float) -> tuple[np.ndarray, float]:
    """The unit direction from ``route[index]`` to the first sample ``length`` away (or the
    end) and that sample's distance."""
    distance = np.linalg.norm(route[index:] - route[index], axis=1)
    ahead = np.flatnonzero(distance >= length)
    j = index + (int(ahead[0]) if len(ahead) else len(distance) - 1)
    step = route[j] - route[index]
    norm = float(np.linalg.norm(step))
    if norm == 0.0:
        return np.eye(len(step))[0], 0.0
    return step / norm, norm


def grow_corridor(
    model: ArmModel,
    obstacles: ObstacleSet,
    checker,
    route: np.ndarray,
    settings: GrowthSettings | None = None,
) -> CorridorBuild:
    """Grows and certifies regions along the sampled route (M, n) from its start to its end.

    Args:
        model: the arm.
        obstacles: the scene's obstacles (for the certificate).
        checker: a ``SceneGraphCollisionChecker`` of the same scene (for IrisZo).
        route: route samples, start first, goal last.
        settings: growth settings.
    """
    settings = settings or GrowthSettings()
    records: list[RegionRecord] = []
    index = 0  # the route sample that seeds the next region
    while len(records) < settings.max_regions:
        seed = route[index]
        direction, length = _lookahead(route, index, settings.length)
        frame = route_frame(direction)
        started = time.perf_counter()
        raw = _grow(checker, seed, frame, length, model, settings, len(records))
        grown = time.perf_counter()
        if settings.certify:
            F, g = raw
            certified, rounds = certify_with_cuts(model, obstacles, F, g, seed, settings, frame)
            colliding = bool(len(rounds[0].colliding))
            checked, passed = sum(r.boxes_checked for r in rounds), rounds[-1].boxes_certified
        else:
            certified, checked, passed = raw, 0, 0
            colliding = sampled_collision(model, obstacles, raw[0], raw[1], seed, settings.seed)
        done = time.perf_counter()
        records.append(
            RegionRecord(
                seed=seed,
                raw=raw,
                certified=certified,
                raw_colliding=colliding,
                cuts=0 if certified is None else len(certified[1]) - len(raw[1]),
                boxes_checked=checked,
                boxes_certified=passed,
                grow_s=grown - started,
                certify_s=done - grown,
            )
        )
        if certified is None:
            return CorridorBuild(tuple(records), False)
        F, g = certified
        inside = np.all(route @ F.T <= g - settings.margin, axis=1)
        if inside[-1]:
            return CorridorBuild(tuple(records), True)
        held = index
        while held + 1 < len(route) and inside[held + 1]:
            held += 1
        if held == index:
            return CorridorBuild(tuple(records), False)
        index = held
    return CorridorBuild(tuple(records), False)
