"""The joint-space corridor MPC (DESIGN §6b in n dimensions): region rows, rest, check, fallback.

The plan is the stacked inputs ``U = [u_0; ...; u_{N−1}]`` of the n-joint double integrator
with exact zero-order hold; every state is affine in U (``q_k = q_0 + k h q̇_0 + Σ_{j<k}
(k − j − ½) h² u_j``, ``q̇_k = q̇_0 + h Σ_{j<k} u_j``), so the QP is dense and small and goes to
the project's :class:`~nerfreach.planning.qp.QpBackend` (DAQP by default)::

    minimize   Σ_{k=1..N} w_k ||q_k − r||² + w_u ||U||²      (w_N includes the goal weight)
    subject to |u_k| <= ū                                     (U ⊖ W, per joint)
               F_σ(k) q_k, F_σ(k) q_{k+1} <= g_σ(k) − τ_k − ε  (region rows, k = 0..N−1)
               |q̇_k| <= v_max,  q̇_N = 0                       (speeds; the plan ends at rest)

``τ_k`` is the tube's segment margin and ε the chord margin (:mod:`nerfreach.arm.tube`).
Step k uses region σ(k) of the corridor, non-decreasing in k; σ comes from the previous
plan: a step moves on to the next region when the previous plan's segment there already lies
in it. The reference r is the corridor's *gate* after region σ(N−1) (the centre of its
overlap with the next region) or the goal in the last region.

Every solution is checked exactly (:meth:`JointCorridorMpc.check`: rows, bounds, speeds,
rest, recomputed from the inputs). A failed solve or check leaves the previous verified plan
in charge (the *safe fallback*): its inputs are applied in order, and the tube computed when
it was made still covers the true state. The fallback ends at the plan's rest point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from nerfreach.arm.tube import JointTube
from nerfreach.planning.qp import QpBackend, make_backend

__all__ = ["Corridor", "JointCorridorMpc", "JointPlan", "MpcWeights", "gate_points"]


@dataclass(frozen=True)
class MpcWeights:
    """Weights of the joint-space MPC cost."""

    goal_weight: float = 10.0
    """Extra weight of ``||q_N − r||²``."""
    running_goal_weight: float = 0.5
    """Weight of each ``||q_k − r||²``, k = 1..N."""
    input_weight: float = 0.01
    """Weight of each ``||u_k||²``."""


@dataclass(frozen=True, eq=False)
class Corridor:
    """Certified joint-space regions ``{q : F_j q <= g_j}`` in route order, and the goal."""

    regions: tuple[tuple[np.ndarray, np.ndarray], ...]
    """``(F_j, g_j)`` with unit rows."""
    goal: np.ndarray
    """(n,) the goal configuration (inside the last region)."""
    gates: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    """(R−1, n) a point deep inside each overlap of consecutive regions."""


@dataclass(frozen=True, eq=False)
class JointPlan:
    """A verified plan: inputs, the nominal states, and the region of each step."""

    inputs: np.ndarray
    """(N, n) accelerations."""
    positions: np.ndarray
    """(N+1, n) nominal joint angles (from the estimate at the planning tick)."""
    velocities: np.ndarray
    """(N+1, n) nominal joint speeds."""
    regions: np.ndarray
    """(N,) the region index σ(k) of each step."""


def _unit(F: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norms = np.linalg.norm(F, axis=1)
    return F / norms[:, None], g / norms


def gate_points(regions, margin: float) -> np.ndarray:
    """Chebyshev centres of the overlaps of consecutive regions shrunk by ``margin``.

    Raises:
        ValueError: an overlap has no interior point at that margin.
    """
    gates = []
    for (F0, g0), (F1, g1) in zip(regions[:-1], regions[1:], strict=True):
        F, g = np.vstack([F0, F1]), np.concatenate([g0, g1]) - margin
        n = F.shape[1]
        c = np.zeros(n + 1)
        c[-1] = -1.0
        A = np.hstack([F, np.ones((len(F), 1))])
        result = linprog(c, A_ub=A, b_ub=g, bounds=[(None, None)] * n + [(0, None)], method="highs")
        if result.status != 0:
            raise ValueError("consecutive regions do not overlap with the required margin")
        gates.append(result.x[:n])
    return np.array(gates).reshape(-1, regions[0][0].shape[1])


def _prediction(n: int, N: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(N+1, n, nN) input maps of the joint angles and speeds (the free response separate)."""
    pos = np.zeros((N + 1, N))
    vel = np.zeros((N + 1, N))
    for k in range(1, N + 1):
        j = np.arange(k)
        pos[k, j] = (k - j - 0.5) * h * h
        vel[k, j] = h
    eye = np.eye(n)
    return (
        np.stack([np.kron(pos[k], eye) for k in range(N + 1)]),
        np.stack([np.kron(vel[k], eye) for k in range(N + 1)]),
    )


class JointCorridorMpc:
    """The joint-space corridor MPC: one QP per tick, exact check, safe fallback.

    Args:
        corridor: the certified regions, the gates and the goal.
        tube: the joint-space error tube (fixes N, h and ū).
        max_speed: |q̇_i| bound of the nominal plan, rad/s.
        weights: the cost's weights.
        backend: a QP backend (DAQP when None).
    """

    def __init__(
        self,
        corridor: Corridor,
        tube: JointTube,
        max_speed: float,
        weights: MpcWeights | None = None,
        backend: QpBackend | None = None,
    ) -> None:
        self.corridor = Corridor(
            tuple(_unit(F, g) for F, g in corridor.regions), corridor.goal, corridor.gates
        )
        self.tube = tube
        self.max_speed = float(max_speed)
        self.weights = weights or MpcWeights()
        self.backend = backend or make_backend("daqp")
        self.n = corridor.goal.shape[0]
        self.N, self.h = tube.horizon, tube.time_step
        self._Pu, self._Vu = _prediction(self.n, self.N, self.h)
        self._shrunk = [self._shrink(F, g) for F, g in self.corridor.regions]
        w = np.full(self.N, self.weights.running_goal_weight)
        w[-1] += self.weights.goal_weight
        self._step_weights = w
        Pu = self._Pu[1:]
        H = 2.0 * np.einsum("k,kia,kib->ab", w, Pu, Pu)
        self._H = H + 2.0 * self.weights.input_weight * np.eye(self.n * self.N)
        self.previous: JointPlan | None = None
        self._previous_age = 0

    def _shrink(self, F: np.ndarray, g: np.ndarray) -> np.ndarray:
        """(N, m): right-hand sides of region rows on segment k (tube + chord margins)."""
        return g[None, :] - self.tube.segment_margin(F) - self.tube.chord_margin(F)[None, :]

    def _free(self, q0, v0) -> tuple[np.ndarray, np.ndarray]:
        k = np.arange(self.N + 1)[:, None]
        return q0[None, :] + k * self.h * v0[None, :], np.broadcast_to(v0, (self.N + 1, self.n))

    def _assign(self, q0: np.ndarray) -> np.ndarray | None:
        """σ(k) for this tick from the previous plan's progress (None: q0 is in no region)."""
        last = len(self.corridor.regions) - 1
        start = 0
        if self.previous is not None:
            start = int(self.previous.regions[min(self._previous_age, self.N - 1)])
        candidates = [r for r in range(min(start + 1, last), -1, -1)]
        first = next(
            (
                r
                for r in candidates
                if np.all(self.corridor.regions[r][0] @ q0 <= self._shrunk[r][0])
            ),
            None,
        )
        if first is None:
            return None
        sigma = np.full(self.N, first)
        if self.previous is not None:
            old = self.previous.positions[self._previous_age :]
            old = np.vstack([old, np.repeat(old[-1:], self._previous_age, axis=0)])
            for k in range(1, self.N):
                current = sigma[k - 1]
                nxt = min(current + 1, last)
                F, _ = self.corridor.regions[nxt]
                rhs = self._shrunk[nxt][k]
                if nxt != current and np.all(F @ old[k] <= rhs) and np.all(F @ old[k + 1] <= rhs):
                    current = nxt
                sigma[k] = current
        return sigma

    def _reference(self, sigma: np.ndarray) -> np.ndarray:
        last = sigma[-1]
        if last >= len(self.corridor.regions) - 1:
            return self.corridor.goal
        return self.corridor.gates[last]

    def _region_rows(self, sigma: np.ndarray, free_q: np.ndarray):
        """The region rows on the joint angles of steps 1..N as rows of U.

        Step s is an end of segments s−1 and s; a region that both use keeps the tighter
        right-hand side. A row that holds for every input in the box (the step's angles range
        over ``free_q[s] ± |Pu[s]| ū``) is left out: it cannot change the feasible set.
        """
        rows, upper = [], []
        ubar = np.tile(self.tube.nominal_input, self.N)
        for s in range(1, self.N + 1):
            bounds: dict[int, np.ndarray] = {}
            for k in (s - 1, s):
                if k < self.N:
                    r = int(sigma[k])
                    rhs = self._shrunk[r][k]
                    bounds[r] = np.minimum(bounds[r], rhs) if r in bounds else rhs
            reach = np.abs(self._Pu[s]) @ ubar  # (n,) half widths of the step's angle box
            for r, rhs in bounds.items():
                F = self.corridor.regions[r][0]
                room = rhs - F @ free_q[s]
                keep = np.abs(F) @ reach > room
                if np.any(keep):
                    rows.append(F[keep] @ self._Pu[s])
                    upper.append(room[keep])
        return rows, upper

    def solve(self, q0: np.ndarray, v0: np.ndarray) -> JointPlan | None:
        """Plans from the estimate ``(q0, v0)``; None when no verified plan was found."""
        q0, v0 = np.asarray(q0, float), np.asarray(v0, float)
        sigma = self._assign(q0)
        if sigma is None:
            return None
        free_q, free_v = self._free(q0, v0)
        r = self._reference(sigma)
        Pu, Vu = self._Pu, self._Vu
        f = 2.0 * np.einsum("k,kia,ki->a", self._step_weights, Pu[1:], free_q[1:] - r)
        rows, upper = self._region_rows(sigma, free_q)
        A_region = np.vstack(rows) if rows else np.zeros((0, self.n * self.N))
        lower_region = np.full(len(A_region), -np.inf)
        A_speed = Vu[1 : self.N].reshape(-1, self.n * self.N)
        speed = free_v[1 : self.N].reshape(-1)
        A_rest = Vu[self.N]
        A = np.vstack([A_region, A_speed, A_rest])
        lower = np.concatenate([lower_region, -self.max_speed - speed, -v0])
        region_upper = np.concatenate(upper) if upper else np.zeros(0)
        upper = np.concatenate([region_upper, self.max_speed - speed, -v0])
        ubar = np.tile(self.tube.nominal_input, self.N)
        warm = None
        if self.previous is not None:
            shifted = np.vstack([self.previous.inputs[1:], np.zeros((1, self.n))])
            warm = shifted.reshape(-1)
        result = self.backend.solve(self._H, f, A, lower, upper, (-ubar, ubar), warm)
        if not result.optimal or result.x is None:
            return None
        plan = self._plan(q0, v0, result.x.reshape(self.N, self.n), sigma)
        return plan if self.check(plan) else None

    def _plan(self, q0, v0, inputs, sigma) -> JointPlan:
        positions, velocities = [q0], [v0]
        for u in inputs:
            q, v = positions[-1], velocities[-1]
            positions.append(q + self.h * v + 0.5 * self.h * self.h * u)
            velocities.append(v + self.h * u)
        return JointPlan(inputs, np.array(positions), np.array(velocities), np.asarray(sigma))

    def check(self, plan: JointPlan, tol: float = 1e-7) -> bool:
        """Exact check of a plan: every region row with its margins, input and speed bounds,
        rest at the end, and σ non-decreasing by at most one per step."""
        if np.any(np.abs(plan.inputs) > self.tube.nominal_input + tol):
            return False
        if np.any(np.abs(plan.velocities[1:-1]) > self.max_speed + tol):
            return False
        if np.any(np.abs(plan.velocities[-1]) > 1e-6):
            return False
        if np.any(np.diff(plan.regions) < 0) or np.any(np.diff(plan.regions) > 1):
            return False
        for k in range(self.N):
            F, _ = self.corridor.regions[plan.regions[k]]
            rhs = self._shrunk[plan.regions[k]][k] + tol
            if np.any(F @ plan.positions[k] > rhs) or np.any(F @ plan.positions[k + 1] > rhs):
                return False
        return True

    def step(self, q0: np.ndarray, v0: np.ndarray) -> tuple[np.ndarray, bool]:
        """The input to apply now and whether it comes from the fallback.

        A fresh verified plan replaces the previous one; otherwise the previous plan's next
        input is applied (zero once it is used up: its nominal is then at rest).
        """
        plan = self.solve(q0, v0)
        if plan is not None:
            self.previous, self._previous_age = plan, 0
            self._previous_age = 1
            return plan.inputs[0], False
        if self.previous is None:
            return np.zeros(self.n), True
        age = self._previous_age
        self._previous_age += 1
        if age >= self.N:
            return np.zeros(self.n), True
        return self.previous.inputs[age], True
