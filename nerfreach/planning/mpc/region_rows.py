"""Region rows of the corridor MPC (mode "corridor", DESIGN §6b).

A corridor is a sequence of convex free regions ``{p : F p <= g}`` (unit rows) along a
route. Segment k of a plan is assigned a region σ(k) and keeps both of its ends inside that
region shrunk by the segment's tube and the chord margin::

    F_j p_k <= g_j − ρ_tube_k(F_j) − ε_j   and   F_j p_{k+1} <= g_j − ρ_tube_k(F_j) − ε_j

for every row j of region σ(k). Soundness (continuous time, true trajectory with errors in
E): both ends in the shrunk region put the chord in it (convexity); the nominal path
deviates from the chord by at most ``(u_max − w_max) h²/8`` per axis, hence by at most
``ε_j = ||F_j||_1 (u_max − w_max) h²/8`` in ``F_j p``; the true position is the nominal one
plus ``e ∈ tube_k ⊇ ∪_{t∈[t_k,t_{k+1}]} Π E(t)``, which raises ``F_j p`` by at most
``ρ_tube_k(F_j)``. So ``F p(t) <= g`` on the whole segment: the true position stays in the
region, and the region is clear of every C-space obstacle, so the body clears every obstacle.
Consecutive segments share ``p_{k+1}``, which is then in both regions: any non-decreasing σ
is sound. The last segment's tube includes the hold's envelope (as for the obstacle rows).

In the QP the rows take the separation block's form ``a^T p >= offset`` with ``a = −F_j``
and ``offset = −(g_j − ρ_tube_k(F_j) − ε_j)``; every region is padded to the largest facet
count ``R`` (padding rows inactive: zero coefficients, ``−inf`` bounds), so the sparsity
pattern does not depend on which region a segment uses, and the rows per segment do not
depend on the number of obstacles.

σ is fixed each tick from a reference path: it starts at the previous plan's region (or, at
the first tick of a corridor, the latest region whose shrunk rows hold the start) and moves
to the next region at segment k only if both ends of the reference segment lie in that
region, shrunk for segment k, i.e. in the intersection at the switch; then, from the end, a
segment whose region (shrunk for its step: the tube grows along the horizon) does not hold
the reference segment is moved back to the latest earlier region that does, keeping σ
non-decreasing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning.mpc.constraints import TickRows, TubeSupport, unit_halfspaces

__all__ = [
    "RegionRows",
    "reachable_rows",
]


def reachable_rows(
    rows: TickRows, position: np.ndarray, speed: float, time_step: float, tightening: float
) -> np.ndarray:
    """``(N, R)`` bool: the imposed rows that some point the QP can reach may violate.

    Segment k's ends ``p_k, p_{k+1}`` lie in the box ``p_0 ± (k+1) h v`` with ``v =
    max(|v̂_0|∞, v_max)`` = ``speed`` (the QP bounds v_1..v_{N−1} by v_max, and the exact
    dynamics move p by ``h (v_k + v_{k+1})/2`` per step). A row ``a^T p >= offset`` whose
    half-space, tightened, holds that whole box (``a^T p_0 − ||a||_1 r_k >= offset +
    tightening``) is inactive at every feasible point, so the QP may drop it (``−inf``)
    without changing its solutions. Only the QP drops it: the exact plan check keeps every
    row."""
    N = rows.keys.shape[0]
    radius = time_step * float(speed) * np.arange(1, N + 1)  # (N,)
    lowest = rows.normals @ np.asarray(position, dtype=float)  # (N, R)
    lowest -= np.abs(rows.normals).sum(axis=2) * radius[:, None]
    return rows.active & (lowest < rows.offsets + tightening)


class RegionRows:
    """The rows of a corridor's regions, shrunk per segment, and the per-tick assignment σ.

    Args:
        regions: the corridor's regions (3-D polytopes, in route order).
        horizon: N.
        tube_support: the segments' tube support (``constraints.tube_support_function``).
        margins: the chord margin per normal (``constraints.row_margins``).
        num_rows: pad to at least this many rows per region (keeps a program's pattern).
    """

    def __init__(
        self,
        regions: Sequence[Polytope],
        horizon: int,
        tube_support: TubeSupport,
        margins: Callable[[np.ndarray], np.ndarray],
        num_rows: int = 0,
    ) -> None:
        halfspaces = [
            unit_halfspaces(region, f"corridor.regions[{i}]") for i, region in enumerate(regions)
        ]
        if not halfspaces:
            raise NerfreachError("corridor.regions: expected at least one region")
        self.num_regions = len(halfspaces)
        self.num_rows = max(max(len(b) for _, b in halfspaces), int(num_rows))
        self.horizon = N = int(horizon)
        R = self.num_rows
        counts = np.array([len(b) for _, b in halfspaces])
        F = np.zeros((self.num_regions, R, 3))
        limits = np.full((N, self.num_regions, R), np.inf)
        all_rows = np.vstack([A for A, _ in halfspaces])
        tube = np.asarray(tube_support(all_rows), dtype=float).reshape(N, len(all_rows))
        margin = np.asarray(margins(all_rows), dtype=float)
        start = 0
        for i, (A, b) in enumerate(halfspaces):
            m = len(b)
            F[i, :m] = A
            limits[:, i, :m] = b[None, :] - tube[:, start : start + m] - margin[start : start + m]
            start += m
        self.counts = counts
        self.normals = F  # (G, R, 3) region rows (padding zero)
        self.limits = limits  # (N, G, R) shrunk right-hand sides (padding +inf)
        self.base = [b for _, b in halfspaces]
        # The same data laid out for ``segment_table``'s one matrix product: rows (G·R, 3)
        # and limits (G, R, N), contiguous.
        self._stacked_normals = np.ascontiguousarray(F.reshape(-1, 3))
        self._limits_by_region = np.ascontiguousarray(limits.transpose(1, 2, 0))

    def inside(self, region: int, step: int, points: np.ndarray) -> bool:
        """Whether every point ``(k, 3)`` lies in ``region`` shrunk for segment ``step``."""
        m = self.counts[region]
        values = np.atleast_2d(points) @ self.normals[region, :m].T
        return bool(np.all(values <= self.limits[step, region, :m]))

    def violation(self, region: int, step: int, point: np.ndarray) -> float:
        """``max_j F_j p − limit_j`` of ``point`` for ``region`` shrunk for ``step`` (<= 0:
        inside)."""
        m = self.counts[region]
        return float(np.max(self.normals[region, :m] @ point - self.limits[step, region, :m]))

    def segment_table(self, reference: np.ndarray) -> np.ndarray:
        """``(G, N)`` bool: region g shrunk for segment k holds both ends of the reference
        segment ``[p̄_k, p̄_{k+1}]`` (one batched product; padding rows always hold)."""
        G, R = self.num_regions, self.num_rows
        points = np.asarray(reference, dtype=float)
        heights = (self._stacked_normals @ points.T).reshape(G, R, len(points))
        limits = self._limits_by_region  # (G, R, N)
        inside = (heights[:, :, :-1] <= limits) & (heights[:, :, 1:] <= limits)
        return inside.all(axis=1)

    def assign(self, reference: np.ndarray, first: int | None) -> np.ndarray:
        """σ ``(N,)`` for the reference path ``(N+1, 3)`` (see the module docstring).

        Args:
            reference: the reference positions p̄_0..p̄_N (p̄_0 the measured position).
            first: the previous plan's region for the current step (None: none, or a new
                corridor); kept when both ends of the first reference segment lie in it.
        """
        N = self.horizon
        table = self.segment_table(reference)
        if first is not None and 0 <= first < self.num_regions and table[first, 0]:
            current = int(first)
        else:
            holding = np.flatnonzero(table[:, 0])
            if len(holding):
                current = int(holding[-1])
            else:
                # No region holds the start with its tube: the QP is infeasible and the
                # fallback takes over; the least violated region keeps the rows meaningful.
                violations = [self.violation(r, 0, reference[0]) for r in range(self.num_regions)]
                current = int(np.argmin(violations))
        lowest = current
        holds = table.tolist()  # holds[g][k]: Python lists, for the scalar loops below
        last = self.num_regions - 1
        sigma = [0] * N
        for k in range(N):
            while current < last and holds[current + 1][k]:
                current += 1
            sigma[k] = current
        # Backward repair: a region whose shrunk set (the tube grows along the horizon) no
        # longer holds the reference segment is replaced by the latest earlier one that does.
        cap = last
        for k in range(N - 1, -1, -1):
            region = min(sigma[k], cap)
            if not holds[region][k]:
                for earlier in range(region - 1, lowest - 1, -1):
                    if holds[earlier][k]:
                        region = earlier
                        break
            sigma[k] = cap = region
        return np.array(sigma, dtype=int)

    def tick_rows(self, sigma: np.ndarray) -> TickRows:
        """The separation rows ``a^T p >= offset`` (``a = −F``) of the assignment σ."""
        N, R = self.horizon, self.num_rows
        steps = np.arange(N)
        normals = -self.normals[sigma]  # (N, R, 3)
        limits = self.limits[steps, sigma]  # (N, R)
        real = np.arange(R)[None, :] < self.counts[sigma][:, None]
        offsets = np.where(real, -limits, -np.inf)
        keys = np.where(real, sigma[:, None] * R + np.arange(R)[None, :], -1)
        return TickRows(normals, offsets, keys)

    def start_violations(self, position: np.ndarray) -> list[str]:
        """``["corridor (by d m)"]`` when no region holds ``position`` shrunk for segment 0."""
        worst = min(self.violation(r, 0, position) for r in range(self.num_regions))
        return [] if worst <= 0 else [f"corridor (by {worst:.4g} m)"]
