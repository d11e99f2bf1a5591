"""Certificates that a joint-space polytope is collision-free, by covering it with joint boxes.

A joint box ``B = q_c ± δ`` is collision-free if every sphere s satisfies

    clearance_s(q_c) > Σ_i r[s, i] δ_i

(``r`` from :func:`nerfreach.arm.kinematics.lipschitz_table`): along the segment from q_c to
any q in B the sphere's centre moves at most the right-hand side, and the sphere stays a
sphere, so it cannot reach an obstacle it was farther from. The clearance at q_c is a lower
bound (:mod:`nerfreach.arm.clearance`), which keeps the test sound.

:func:`certify_polytope` covers a polytope ``P = {q : F q <= g}`` by such boxes: it starts
from P's bounding box, drops boxes that provably miss P, accepts boxes that pass, and bisects
the others along the joint whose term ``max_s r[s, i] δ_i`` is largest. A box that still
fails at the smallest size, and that meets P (an LP), is a *failure*: P is not certified, and
the failure boxes say where. A failure whose centre is in collision is a configuration of P
that collides (reported, for counting the regions that held a collision).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from nerfreach.arm.clearance import ObstacleSet, refine_clearance, sphere_clearance
from nerfreach.arm.kinematics import ArmModel, box_motion, forward_spheres, lipschitz_table
from nerfreach.errors import NerfreachError

__all__ = ["CertificateSettings", "Certificate", "bounding_box", "certify_polytope"]


@dataclass(frozen=True)
class CertificateSettings:
    """Limits of the box subdivision."""

    min_motion: float = 0.004
    """A box whose motion bound ``max_s Σ_i r[s, i] δ_i`` is below this (metres) is not split
    further: if it still fails it is a failure."""
    max_boxes: int = 40_000
    """The most boxes examined for one polytope; past it the polytope is not certified."""
    batch: int = 20_000
    """Boxes evaluated per numpy batch (memory: batch × spheres × facets floats)."""
    exact_below: float = 0.02
    """Clearance bounds below this (metres) at small boxes are recomputed exactly (coal)."""


@dataclass(frozen=True)
class Certificate:
    """The outcome of covering one polytope by certified boxes."""

    certified: bool
    """Every box that meets the polytope passed."""
    boxes_checked: int
    """Boxes whose centre was evaluated."""
    boxes_certified: int
    """Boxes that passed (their union covers the polytope when ``certified``)."""
    failures: np.ndarray
    """(K, 2, n): ``[centre, half widths]`` of the smallest boxes that failed and meet P."""
    colliding: np.ndarray
    """(J, n) failure centres at which some sphere's exact clearance is negative."""
    exhausted: bool
    """The box budget ran out (then ``certified`` is False)."""


def bounding_box(F: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tight axis-aligned bounding box of ``{q : F q <= g}`` (2n LPs)."""
    n = F.shape[1]
    lower, upper = np.empty(n), np.empty(n)
    for i in range(n):
        for sign, out in ((1.0, lower), (-1.0, upper)):
            c = np.zeros(n)
            c[i] = sign
            result = linprog(c, A_ub=F, b_ub=g, bounds=[(None, None)] * n, method="highs")
            if result.status != 0:
                raise NerfreachError("region: the polytope is empty or unbounded")
            out[i] = result.x[i]
    return lower, upper


def _meets(F: np.ndarray, g: np.ndarray, center: np.ndarray, half: np.ndarray) -> bool:
    """Whether the box ``center ± half`` meets ``{F q <= g}`` (an LP feasibility problem)."""
    bounds = list(zip(center - half, center + half, strict=True))
    result = linprog(np.zeros(len(center)), A_ub=F, b_ub=g, bounds=bounds, method="highs")
    return result.status == 0


def _margins(model, obstacles, table, centers, halves, exact_below):
    """``min_s (clearance_s(q_c) − motion_s)`` per box (> 0: certified), its largest motion,
    the per-joint weights ``ρ[s*, i]`` of the sphere s* with the smallest margin, and whether
    the centre is in collision (exact clearance < 0) (:func:`box_motion`)."""
    spheres = forward_spheres(model, centers)
    motion, coefficients = box_motion(model, centers, halves, table)
    clearance = sphere_clearance(spheres, model.sphere_radius, obstacles, needed=motion)
    margin = clearance - motion
    failing = np.flatnonzero(margin.min(axis=1) <= 0.0)
    small = failing[
        (motion[failing].max(axis=1) < exact_below) | (clearance[failing].min(axis=1) < 0.0)
    ]
    colliding = np.zeros(len(margin), bool)
    if len(small):
        sub = refine_clearance(
            spheres[small], model.sphere_radius, obstacles, clearance[small], below=exact_below
        )
        margin[small] = sub - motion[small]
        colliding[small] = sub.min(axis=1) < 0.0
    worst = np.argmin(margin, axis=1)
    rows = np.arange(len(margin))
    return margin[rows, worst], motion.max(axis=1), coefficients[rows, worst], colliding


def certify_polytope(
    model: ArmModel,
    obstacles: ObstacleSet,
    F: np.ndarray,
    g: np.ndarray,
    settings: CertificateSettings | None = None,
    frame: np.ndarray | None = None,
    keep: np.ndarray | None = None,
) -> Certificate:
    """Covers ``P = {q : F q <= g}`` by certified boxes, or says where it cannot.

    A box whose centre lies in P and collides is a failure at once, without subdividing it
    further, unless ``keep`` (a configuration the caller will cut failures away from) lies in
    the box's shadow: then it is split until it can be cut off or is smallest.

    The boxes are boxes in the coordinates ``y = R^T q`` of an orthonormal ``frame`` R (the
    joint axes by default): a region that is long along a route and thin across it is then
    covered by few boxes. Each such box ``R (y_c ± δ_y)`` lies in the joint box
    ``q_c ± |R| δ_y``, which is what is tested.

    Args:
        model: the arm (its spheres and kinematics).
        obstacles: the scene's obstacles.
        F: (m, n) rows of P.
        g: (m,) right-hand sides.
        settings: subdivision limits.
        frame: (n, n) orthonormal columns of the box axes (identity when None).
        keep: the seed that cuts must keep (see above), or None.

    Returns:
        A :class:`Certificate`; ``certified`` is True only if every box that meets P passed.
        Its failures are joint boxes (containing the failed boxes).
    """
    settings = settings or CertificateSettings()
    F, g = np.asarray(F, float), np.asarray(g, float)
    R = np.eye(F.shape[1]) if frame is None else np.asarray(frame, float)
    abs_R = np.abs(R)
    Fy = F @ R  # P in the frame's coordinates: Fy y <= g
    table = lipschitz_table(model)
    lower, upper = bounding_box(Fy, g)
    centers = ((lower + upper) / 2.0)[None]
    halves = ((upper - lower) / 2.0 + 1e-12)[None]
    abs_Fy = np.abs(Fy)
    checked = passed = 0
    failures: list[np.ndarray] = []
    while len(centers):
        if checked + len(centers) > settings.max_boxes:
            return Certificate(False, checked, passed, _stack(failures, F), _none(F), True)
        outside = np.any(centers @ Fy.T - halves @ abs_Fy.T > g, axis=1)
        centers, halves = centers[~outside], halves[~outside]
        next_c, next_h = [], []
        for start in range(0, len(centers), settings.batch):
            c, h = centers[start : start + settings.batch], halves[start : start + settings.batch]
            qc, qh = c @ R.T, h @ abs_R.T
            margin, motion, weights, hit = _margins(
                model, obstacles, table, qc, qh, settings.exact_below
            )
            checked += len(c)
            ok = margin > 0.0
            passed += int(ok.sum())
            c, h, motion, weights = c[~ok], h[~ok], motion[~ok], weights[~ok]
            hit = hit[~ok] & np.all(c @ Fy.T <= g, axis=1)  # a colliding centre inside P
            if keep is not None and np.any(hit):
                hit &= _separable(c @ R.T, h @ abs_R.T, keep)
            small = (motion < settings.min_motion) | hit
            for center, half in zip(c[small], h[small], strict=True):
                if _meets(Fy, g, center, half):
                    failures.append(np.stack([R @ center, abs_R @ half]))
            c, h, weights = c[~small], h[~small], weights[~small]
            axis = np.argmax(h * (weights @ abs_R), axis=1)
            rows = np.arange(len(c))
            h = h.copy()
            h[rows, axis] /= 2.0
            shift = np.zeros_like(h)
            shift[rows, axis] = h[rows, axis]
            next_c += [c - shift, c + shift]
            next_h += [h, h]
        centers = np.concatenate(next_c) if next_c else np.empty((0, F.shape[1]))
        halves = np.concatenate(next_h) if next_h else np.empty((0, F.shape[1]))
    failed = _stack(failures, F)
    colliding = _colliding(model, obstacles, failed[:, 0] if len(failed) else _none(F))
    return Certificate(not len(failures), checked, passed, failed, colliding, False)


def _separable(centers: np.ndarray, halves: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Whether the plane through each joint box's nearest side, normal to the direction from
    ``keep`` to its centre, leaves ``keep`` strictly on the other side."""
    normal = centers - keep
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    offset = np.sum(normal * centers, axis=1) - np.sum(np.abs(normal) * halves, axis=1)
    return normal @ keep < offset


def _none(F: np.ndarray) -> np.ndarray:
    return np.empty((0, F.shape[1]))


def _stack(failures: list[np.ndarray], F: np.ndarray) -> np.ndarray:
    return np.stack(failures) if failures else np.empty((0, 2, F.shape[1]))


def _colliding(model: ArmModel, obstacles: ObstacleSet, centers: np.ndarray) -> np.ndarray:
    """The configurations among ``centers`` at which some sphere penetrates an obstacle."""
    if not len(centers):
        return centers
    spheres = forward_spheres(model, centers)
    lower = sphere_clearance(spheres, model.sphere_radius, obstacles)
    exact = refine_clearance(spheres, model.sphere_radius, obstacles, lower, below=0.0)
    return centers[exact.min(axis=1) < 0.0]
