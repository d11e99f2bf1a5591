"""The project's 7-DOF arm: the Franka Panda's published kinematics with spheres for collision.

The joints follow Franka's modified Denavit-Hartenberg table (Craig's convention): the frame
of joint i is reached from that of joint i-1 by ``RotX(alpha) TransX(a) RotZ(q_i) TransZ(d)``
with the row ``(a, d, alpha)`` of :data:`PANDA_DH`; joint i turns about the z axis of its
frame, and link i is rigid in it. The collision geometry is a set of spheres, each fixed in
one link frame (:data:`PANDA_SPHERES`): the link's capsule from its frame origin to the next
joint's, sampled densely, plus a hand. The spheres *are* the arm's collision model (the
Drake plant of :mod:`nerfreach.arm.plant` registers exactly these), so every bound below is
about the model itself, not about an approximation of a mesh.

:func:`forward_spheres` evaluates the sphere centres for a batch of configurations at once
(numpy, no Drake), and :func:`lipschitz_table` gives, for every sphere s and joint i, a
number ``r[s, i]`` with ``|d p_s / d q_i| <= r[s, i]`` at every configuration: the speed of
a point turning about an axis is its distance to that axis times the rate, and that distance
is at most the length of the kinematic chain from joint i's frame origin (a point on the
axis) to the point, a sum of fixed offsets (triangle inequality). So over a joint box
``q_c ± δ`` (convex, hence joined to q_c by a segment) every sphere centre moves at most
``Σ_i r[s, i] δ_i``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "ArmModel",
    "PANDA_DH",
    "PANDA_LOWER",
    "PANDA_SPHERES",
    "PANDA_UPPER",
    "forward_frames",
    "forward_spheres",
    "box_motion",
    "lipschitz_table",
    "panda",
]

PANDA_DH = np.array(
    [
        [0.0, 0.333, 0.0],
        [0.0, 0.0, -np.pi / 2],
        [0.0, 0.316, np.pi / 2],
        [0.0825, 0.0, np.pi / 2],
        [-0.0825, 0.384, -np.pi / 2],
        [0.0, 0.0, np.pi / 2],
        [0.088, 0.0, np.pi / 2],
    ]
)
"""Franka's modified DH rows ``(a, d, alpha)`` of joints 1..7 (metres, radians)."""

PANDA_FLANGE = 0.107
"""Offset of the flange along joint 7's z axis, metres."""

PANDA_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
"""Lower joint limits (rad), from Franka's datasheet."""
PANDA_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
"""Upper joint limits (rad), from Franka's datasheet."""


def _dh_transform(a: float, d: float, alpha: float, q: np.ndarray) -> np.ndarray:
    """``RotX(alpha) TransX(a) RotZ(q) TransZ(d)`` for a batch of angles q: (M,) -> (M, 4, 4)."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    cq, sq = np.cos(q), np.sin(q)
    T = np.zeros(q.shape + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 3] = cq, -sq, a
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = ca * sq, ca * cq, -sa, -sa * d
    T[..., 2, 0], T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = sa * sq, sa * cq, ca, ca * d
    T[..., 3, 3] = 1.0
    return T


def _link_spheres() -> list[tuple[int, tuple[float, float, float], float]]:
    """``(link, centre in the link frame, radius)``: capsules along the links and a hand."""
    spheres: list[tuple[int, tuple[float, float, float], float]] = []

    def capsule(link: int, start, end, radius: float) -> None:
        start, end = np.asarray(start, float), np.asarray(end, float)
        count = max(2, int(np.ceil(np.linalg.norm(end - start) / (0.8 * radius))) + 1)
        for t in np.linspace(0.0, 1.0, count):
            x, y, z = (float(v) for v in start + t * (end - start))
            spheres.append((link, (x, y, z), radius))

    capsule(1, (0.0, 0.0, -0.19), (0.0, 0.0, 0.0), 0.07)  # shoulder, joint 1 to joint 2
    capsule(2, (0.0, 0.0, 0.0), (0.0, -0.316, 0.0), 0.07)  # upper arm
    capsule(3, (0.0, 0.0, -0.10), (0.0825, 0.0, 0.0), 0.065)  # elbow
    capsule(4, (0.0, 0.0, 0.0), (-0.0825, 0.384, 0.0), 0.06)  # forearm
    capsule(5, (0.0, 0.0, -0.22), (0.0, 0.0, 0.0), 0.06)  # wrist, joint 5 to joint 6
    capsule(6, (0.0, 0.0, 0.0), (0.088, 0.0, 0.0), 0.055)  # wrist offset
    capsule(7, (0.0, 0.0, 0.0), (0.0, 0.0, PANDA_FLANGE + 0.06), 0.05)  # flange and hand
    capsule(7, (0.0, -0.05, PANDA_FLANGE + 0.1), (0.0, 0.05, PANDA_FLANGE + 0.1), 0.025)  # fingers
    return spheres


PANDA_SPHERES = tuple(_link_spheres())
"""``(link 1..7, centre in the link frame (m), radius (m))`` of the Panda's collision spheres."""


@dataclass(frozen=True, eq=False)
class ArmModel:
    """A serial arm of revolute joints (modified DH) whose collision model is spheres.

    Build the Panda with :func:`panda`. Arrays are read-only.
    """

    dh: np.ndarray
    """(n, 3) rows ``(a, d, alpha)`` of joints 1..n."""
    lower: np.ndarray
    """(n,) lower joint limits, rad."""
    upper: np.ndarray
    """(n,) upper joint limits, rad."""
    sphere_link: np.ndarray
    """(S,) the link (1..n) each sphere is fixed in."""
    sphere_center: np.ndarray
    """(S, 3) sphere centres in their link frames, metres."""
    sphere_radius: np.ndarray
    """(S,) sphere radii, metres."""
    base_height: float = 0.0
    """Height of joint 1's frame base above the world origin (the arm stands at the origin)."""
    joint_names: tuple[str, ...] = field(default=())
    """Names of the joints, ``joint1`` .. ``joint<n>`` unless given."""

    def __post_init__(self) -> None:
        for name in ("dh", "lower", "upper", "sphere_link", "sphere_center", "sphere_radius"):
            array = np.array(getattr(self, name))
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        if not self.joint_names:
            names = tuple(f"joint{i + 1}" for i in range(self.num_joints))
            object.__setattr__(self, "joint_names", names)

    @property
    def num_joints(self) -> int:
        """The number n of joints (the dimension of the configuration space)."""
        return len(self.dh)

    @property
    def num_spheres(self) -> int:
        """The number S of collision spheres."""
        return len(self.sphere_radius)

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Whether each configuration of ``q`` ((n,) or (M, n)) lies inside the joint limits."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)


def panda() -> ArmModel:
    """The project's Panda: Franka's kinematics and joint limits, spheres for collision."""
    links, centres, radii = zip(*PANDA_SPHERES, strict=True)
    return ArmModel(
        dh=PANDA_DH,
        lower=PANDA_LOWER,
        upper=PANDA_UPPER,
        sphere_link=np.array(links, dtype=int),
        sphere_center=np.array(centres, dtype=float),
        sphere_radius=np.array(radii, dtype=float),
    )


def forward_frames(model: ArmModel, q: np.ndarray) -> np.ndarray:
    """World poses of the link frames 1..n for a batch of configurations.

    Args:
        model: the arm.
        q: (n,) or (M, n) joint angles, rad.

    Returns:
        (M, n, 4, 4) homogeneous transforms ``X_WL_i`` (M = 1 for a single configuration).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    count, n = q.shape
    frames = np.empty((count, n, 4, 4))
    current = np.broadcast_to(np.eye(4), (count, 4, 4)).copy()
    current[:, 2, 3] = model.base_height
    for i, (a, d, alpha) in enumerate(model.dh):
        current = current @ _dh_transform(a, d, alpha, q[:, i])
        frames[:, i] = current
    return frames


def forward_spheres(model: ArmModel, q: np.ndarray) -> np.ndarray:
    """World positions of every sphere centre: (n,) or (M, n) -> (M, S, 3)."""
    frames = forward_frames(model, q)
    out = np.empty((frames.shape[0], model.num_spheres, 3))
    for link in np.unique(model.sphere_link):
        index = np.flatnonzero(model.sphere_link == link)
        frame = frames[:, link - 1]
        local = model.sphere_center[index].T  # (3, S_l)
        out[:, index] = np.swapaxes(frame[:, :3, :3] @ local, 1, 2) + frame[:, None, :3, 3]
    return out


def lipschitz_table(model: ArmModel) -> np.ndarray:
    """``r[s, i]``: a bound on how far sphere s's centre moves per radian of joint i: (S, n).

    Zero for joints after the sphere's link (they do not move it). For joint i <= link l it is
    the chain length ``Σ_{j=i+1..l} |o_j − o_{j−1}| + |c_s|``, where ``|o_j − o_{j−1}|`` is
    the fixed distance between consecutive frame origins (``sqrt(a_j² + d_j²)``) and ``c_s``
    the centre in the link frame: an upper bound on the distance from the centre to a point
    of joint i's axis (its frame origin), hence on the distance to the axis, at every
    configuration.
    """
    n = model.num_joints
    step = np.hypot(model.dh[:, 0], model.dh[:, 1])  # |o_j - o_{j-1}| for j = 1..n
    reach = np.linalg.norm(model.sphere_center, axis=1)
    table = np.zeros((model.num_spheres, n))
    for s, link in enumerate(model.sphere_link):
        for i in range(link):  # joints 1..link (index i is joint i + 1)
            table[s, i] = step[i + 1 : link].sum() + reach[s]
    return table


def box_motion(
    model: ArmModel, centers: np.ndarray, halves: np.ndarray, table: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on how far each sphere centre moves over joint boxes ``centers ± halves``.

    Along the segment from q_c to any q of the box, the centre p of sphere s moves at speed at
    most ``Σ_i |q̇_i| dist(p, axis_i)``. The distance to joint i's axis is a function of the
    joints after i only (both p and the axis are fixed in frame i otherwise), and p moves in
    frame i by at most ``Σ_{j>i} r[s, j] |Δq_j|`` (:func:`lipschitz_table`), so over the box

        dist(p, axis_i) <= dist(p(q_c), axis_i(q_c)) + Σ_{j>i} r[s, j] δ_j =: ρ[s, i],

    and the displacement is at most ``Σ_i ρ[s, i] δ_i`` (joints i <= the sphere's link).

    Args:
        model: the arm.
        centers: (M, n) box centres q_c.
        halves: (M, n) half widths δ (>= 0).
        table: :func:`lipschitz_table` of the model (computed when None).

    Returns:
        ``(motion, coefficients)``: (M, S) displacement bounds, and (M, S, n) the ρ[s, i]
        (zero for joints after the sphere's link).
    """
    table = lipschitz_table(model) if table is None else table
    frames = forward_frames(model, centers)
    points = forward_spheres(model, centers)
    offset = points[:, :, None, :] - frames[:, None, :, :3, 3]  # (M, S, n, 3)
    axis = frames[:, None, :, :3, 2]
    along = np.sum(offset * axis, axis=-1, keepdims=True)
    distance = np.linalg.norm(offset - along * axis, axis=-1)  # (M, S, n)
    later = table[None, :, :] * halves[:, None, :]  # r[s, j] δ_j
    tail = np.cumsum(later[:, :, ::-1], axis=-1)[:, :, ::-1] - later  # Σ_{j>i}
    coefficients = np.where(table[None] > 0.0, distance + tail, 0.0)
    return np.einsum("msi,mi->ms", coefficients, halves), coefficients
