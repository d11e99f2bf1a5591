"""The MPC's QP with the states eliminated: the inputs (and the goal points) are the variables.

The double integrator with exact zero-order hold, ``x_k = [p_k; v_k]``::

    p_{k+1} = p_k + h v_k + h²/2 u_k,    v_{k+1} = v_k + h u_k

is linear in the stacked inputs ``U = [u_0; ...; u_{N−1}]``, so every state of the horizon is
an affine function of the initial state and U (``prediction_matrices``)::

    p_k = Px[k] x_0 + Pu[k] U,    v_k = Vx[k] x_0 + Vu[k] U.

These matrices depend on (N, h) only and are built once. ``CondensedMpcQp`` states the QP of
``nerfreach.planning.qp.program`` (DESIGN §6) over ``z = [U; y; e]`` (3N + 6 variables: the
inputs, the goal point y ∈ G and the terminal error point e ∈ Π E(t_N)), with no equality
rows for the dynamics::

    minimize    ½ z'Hz + f'z + constant
    subject to  −u_max <= U <= u_max                       (variable bounds)
                |Vx[k] x_0 + Vu[k] U|_∞ <= v_max  k = 1..N−1  (speed rows)
                Vx[N] x_0 + Vu[N] U = 0                      (terminal rest: 3 equality rows)
                A_G y <= b_G,  D e <= ρ                      (goal and error rows)
                l_i <= a_i^T p_{j_i} <= u_i                  (position rows: arena, separation)

The cost is the program's: ``goal_weight ||p_N − g||² + running_goal_weight Σ_{k=1..N}
||p_k − y||² + input_weight Σ_k ||u_k||² + velocity_weight Σ_{k=1..N} ||v_k||² +
regularization_weight (||e||² + ||y − g||²)`` or, while a target r is tracked, the goal terms
replaced by ``Σ_{k=1..N} w_k ||p_k − r||²`` (``w_k`` the running weight, plus the goal weight
at k = N). Every term is a weighted least-squares residual affine in z, x_0 and the
references (g, r), so H is fixed per cost mode and only f and the constant change per tick.

Per tick only the right-hand sides (through x_0), the goal rows' bounds and the position rows
change; a position row on step j becomes the row ``a^T Pu[j]`` of U (zero on the inputs from
step j on); a row without a finite bound (an inactive one) is left out. Rows on step 0 do
not depend on U: they are left out of the QP and their largest violation is reported
(``CondensedQp.fixed_violation``; > 0 means the QP is infeasible).

Redundant rows are left out too (``drop_redundant``): over the input box the position p_j
ranges over the box ``Px[j] x_0 ± u_max |Pu[j]| 1`` (exactly its bounding box), so a row
that holds on all of that box holds for every admissible U; leaving it out keeps the
feasible set, and the optimum, as they are. Most obstacle facets of a tick are such rows
(they bound positions the horizon cannot reach), and an active-set solver's work grows
with the number of rows.

Coordinates are the caller's: the MPC centres positions on the measured one (``x_0 = [0;
v_0]``) and passes rows, goal bounds and references in that frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from nerfreach.errors import NerfreachError

__all__ = [
    "SET_POINT_REGULARIZATION",
    "CondensedCost",
    "CondensedMpcQp",
    "CondensedQp",
    "PositionRows",
    "Prediction",
    "prediction_matrices",
]


SET_POINT_REGULARIZATION = 1e-6
"""Weight of ``||y||² + ||e||²`` added when the cost leaves (y, e) out (H singular)."""


@dataclass(frozen=True)
class Prediction:
    """States of the horizon as affine functions of x_0 = [p_0; v_0] and the stacked inputs U.

    ``p_k = position_state[k] @ x_0 + position_input[k] @ U`` (k = 0..N), likewise for v.
    The arrays are read-only.
    """

    horizon: int
    """N, the number of inputs."""
    time_step: float
    """h, the hold time of each input."""
    position_state: np.ndarray
    """``(N+1, 3, 6)``: Px[k]."""
    position_input: np.ndarray
    """``(N+1, 3, 3N)``: Pu[k], zero on the inputs u_k..u_{N−1}."""
    velocity_state: np.ndarray
    """``(N+1, 3, 6)``: Vx[k]."""
    velocity_input: np.ndarray
    """``(N+1, 3, 3N)``: Vu[k]."""


@lru_cache(maxsize=16)
def prediction_matrices(horizon: int, time_step: float) -> Prediction:
    """The prediction matrices of the 3-D double integrator with exact ZOH (built once per
    (N, h) and cached)."""
    N, h = int(horizon), float(time_step)
    if N < 1 or not np.isfinite(h) or h <= 0:
        raise NerfreachError(f"prediction: expected horizon >= 1 and time_step > 0, got {N}, {h}")
    eye = np.eye(3)
    A = np.block([[eye, h * eye], [np.zeros((3, 3)), eye]])
    B = np.vstack([0.5 * h * h * eye, h * eye])
    state = np.empty((N + 1, 6, 6))
    inputs = np.zeros((N + 1, 6, 3 * N))
    state[0] = np.eye(6)
    for k in range(N):
        state[k + 1] = A @ state[k]
        inputs[k + 1] = A @ inputs[k]
        inputs[k + 1][:, 3 * k : 3 * k + 3] += B
    arrays = (state[:, :3], inputs[:, :3], state[:, 3:], inputs[:, 3:])
    frozen = []
    for array in arrays:
        array = np.ascontiguousarray(array)
        array.setflags(write=False)
        frozen.append(array)
    return Prediction(N, h, *frozen)


@dataclass(frozen=True)
class CondensedCost:
    """Weights of the MPC cost (the same terms as ``MpcSettings``)."""

    goal_weight: float = 1.0
    """Weight of ||p_N − g||² (goal mode; g the goal's centre) and of ||p_N − r||² (target
    mode)."""
    running_goal_weight: float = 0.05
    """Weight of each ||p_k − y||² (or ||p_k − r||²), k = 1..N."""
    input_weight: float = 0.1
    """Weight of each ||u_k||²."""
    velocity_weight: float = 0.0
    """Weight of each ||v_k||², k = 1..N."""
    regularization_weight: float = 0.0
    """Weight of ||e||² + ||y − g||² (g: the goal's centre), which makes (y, e) unique."""

    def __post_init__(self) -> None:
        for name in (
            "goal_weight",
            "running_goal_weight",
            "input_weight",
            "velocity_weight",
            "regularization_weight",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise NerfreachError(f"CondensedCost.{name}: expected a number >= 0, got {value}")


@dataclass(frozen=True)
class PositionRows:
    """Rows ``lower_i <= normal_i^T p_{step_i} <= upper_i`` on single positions of the horizon
    (arena facets, obstacle facets, region rows); ``±inf`` for a missing side."""

    step: np.ndarray
    """``(M,)`` int: the step j (0..N) of each row's position."""
    normal: np.ndarray
    """``(M, 3)``: the row's coefficients a_i."""
    lower: np.ndarray
    """``(M,)``: lower bounds (``−inf``: none)."""
    upper: np.ndarray
    """``(M,)``: upper bounds (``inf``: none)."""

    @staticmethod
    def empty() -> PositionRows:
        """No rows."""
        return PositionRows(np.zeros(0, dtype=int), np.zeros((0, 3)), np.zeros(0), np.zeros(0))

    @property
    def count(self) -> int:
        """M, the number of rows."""
        return int(len(self.step))


@dataclass(frozen=True)
class CondensedQp:
    """One tick's condensed QP: minimize ``½ z'Hz + f'z + constant`` subject to ``lower <=
    A z <= upper`` and ``variable_lower <= z <= variable_upper``; rows with ``lower ==
    upper`` are equalities. Rows: speeds, rest, goal, error, then the kept position rows."""

    H: np.ndarray
    f: np.ndarray
    constant: float
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    variable_lower: np.ndarray
    variable_upper: np.ndarray
    position_rows: np.ndarray
    """Indices (into the given ``PositionRows``) of the position rows in A, in order."""
    fixed_violation: float
    """Largest violation of the left-out rows on step 0 (0: none; > 0: infeasible)."""

    def objective(self, z: np.ndarray) -> float:
        """The cost of ``z`` (constant included)."""
        return float(0.5 * z @ self.H @ z + self.f @ z + self.constant)

    def violation(self, z: np.ndarray) -> float:
        """The largest violation of any row or bound at ``z`` (0 when z is feasible)."""
        Az = self.A @ z
        worst = [0.0, np.max(self.lower - Az, initial=0.0), np.max(Az - self.upper, initial=0.0)]
        worst += [np.max(self.variable_lower - z), np.max(z - self.variable_upper)]
        return float(max(max(worst), self.fixed_violation))


class CondensedMpcQp:
    """The condensed MPC QP for one problem: fixed parts built once, one ``CondensedQp`` per
    tick.

    Args:
        horizon: N.
        time_step: h.
        cost: the cost weights.
        input_bound: per-axis bound on each input (``|u_k,i| <= input_bound``).
        speed_bound: per-axis bound on ``v_1..v_{N−1}`` (v_N is at rest).
        goal_rows: ``A_G`` ``(m_G, 3)``: the goal point keeps to ``A_G y <= b_G`` (b_G per tick).
        error_template: ``(D, ρ)``: the terminal error point keeps to ``D e <= ρ``.
    """

    def __init__(
        self,
        horizon: int,
        time_step: float,
        cost: CondensedCost,
        input_bound: float,
        speed_bound: float,
        goal_rows: np.ndarray,
        error_template: tuple[np.ndarray, np.ndarray],
    ) -> None:
        self.prediction = prediction_matrices(horizon, time_step)
        N = self.prediction.horizon
        self.horizon = N
        self.num_vars = 3 * N + 6
        self.u_slice = slice(0, 3 * N)
        self.y_slice = slice(3 * N, 3 * N + 3)
        self.e_slice = slice(3 * N + 3, 3 * N + 6)
        if not (np.isfinite(input_bound) and input_bound >= 0):
            raise NerfreachError(f"input_bound: expected a number >= 0, got {input_bound}")
        if not (np.isfinite(speed_bound) and speed_bound >= 0):
            raise NerfreachError(f"speed_bound: expected a number >= 0, got {speed_bound}")
        self.cost = cost
        goal_A = np.atleast_2d(np.asarray(goal_rows, dtype=float))
        directions, support = (np.asarray(a, dtype=float) for a in error_template)
        directions = np.atleast_2d(directions)
        if goal_A.shape[1:] != (3,) or directions.shape[1:] != (3,):
            raise NerfreachError("goal_rows, error_template: expected (m, 3) row matrices")
        if support.shape != (len(directions),):
            raise NerfreachError("error_template: expected ρ with one entry per row of D")
        self.num_goal_rows = len(goal_A)
        n = self.num_vars
        self.variable_lower = np.concatenate([np.full(3 * N, -input_bound), np.full(6, -np.inf)])
        self.variable_upper = -self.variable_lower

        # Fixed rows: speeds (k = 1..N−1), rest, goal, error.
        pred = self.prediction
        speed = pred.velocity_input[1:N].reshape(-1, 3 * N)
        blocks = [np.hstack([speed, np.zeros((len(speed), 6))])]
        blocks.append(np.hstack([pred.velocity_input[N], np.zeros((3, 6))]))
        goal_block = np.zeros((len(goal_A), n))
        goal_block[:, self.y_slice] = goal_A
        error_block = np.zeros((len(directions), n))
        error_block[:, self.e_slice] = directions
        self._fixed_A = np.vstack(blocks + [goal_block, error_block])
        self._speed_state = pred.velocity_state[1:N].reshape(-1, 6)
        self._speed_bound = float(speed_bound)
        self._error_support = support.copy()
        self.num_fixed_rows = len(self._fixed_A)
        self._objectives = {False: self._objective(False), True: self._objective(True)}
        # Half-widths of the positions' ranges over the input box, per step and axis.
        self._reach = float(input_bound) * np.abs(pred.position_input).sum(axis=2)

    # ----------------------------------------------------------------- cost

    def _residuals(self, tracking: bool) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
        """The cost's least-squares terms ``(w, L, Lx, Lref)``: ``w ||L z + Lx x_0 + Lref
        [g; r]||²``."""
        c, pred, N, n = self.cost, self.prediction, self.horizon, self.num_vars
        eye, zero6 = np.eye(3), np.zeros((3, 6))
        terms = []

        def on(*blocks: tuple[slice, np.ndarray], rows: int = 3) -> np.ndarray:
            L = np.zeros((rows, n))
            for where, value in blocks:
                L[:, where] += value
            return L

        if tracking:
            weights = np.full(N, c.running_goal_weight)
            weights[-1] += c.goal_weight
            target = np.hstack([np.zeros((3, 3)), -eye])
            for k in range(1, N + 1):
                L = on((self.u_slice, pred.position_input[k]))
                terms.append((weights[k - 1], L, pred.position_state[k], target))
        else:
            # ||p_N − g||²: the plan's end to the goal's centre g (as the program's terminal
            # term; a free e ∈ Π E(t_N) there left a dead zone as wide as the terminal tube).
            L = on((self.u_slice, pred.position_input[N]))
            centre = np.hstack([-eye, np.zeros((3, 3))])
            terms.append((c.goal_weight, L, pred.position_state[N], centre))
            for k in range(1, N + 1):
                L = on((self.u_slice, pred.position_input[k]), (self.y_slice, -eye))
                terms.append((c.running_goal_weight, L, pred.position_state[k], zero6))
        inputs = on((self.u_slice, np.eye(3 * N)), rows=3 * N)
        terms.append((c.input_weight, inputs, np.zeros((3 * N, 6)), np.zeros((3 * N, 6))))
        for k in range(1, N + 1):
            L = on((self.u_slice, pred.velocity_input[k]))
            terms.append((c.velocity_weight, L, pred.velocity_state[k], zero6))
        terms.append((c.regularization_weight, on((self.e_slice, eye)), zero6, zero6))
        centre = np.hstack([-eye, np.zeros((3, 3))])
        terms.append((c.regularization_weight, on((self.y_slice, eye)), zero6, centre))
        return [term for term in terms if term[0] > 0]

    def _objective(self, tracking: bool) -> tuple[np.ndarray, ...]:
        """``(H, Fx, Fref, W^½ Lx, W^½ Lref)``: ``f = Fx x_0 + Fref [g; r]`` and the constant
        ``||W^½ (Lx x_0 + Lref [g; r])||²``."""
        terms = self._residuals(tracking)
        root = np.concatenate([np.full(len(L), np.sqrt(w)) for w, L, _, _ in terms])
        L = root[:, None] * np.vstack([t[1] for t in terms])
        Lx = root[:, None] * np.vstack([t[2] for t in terms])
        Lref = root[:, None] * np.vstack([t[3] for t in terms])
        H = 2.0 * L.T @ L
        H = 0.5 * (H + H.T)
        eigenvalues = np.linalg.eigvalsh(H)
        if eigenvalues[0] <= 1e-10 * max(eigenvalues[-1], 1.0):
            # y or e outside the cost (e without regularization; y too while a target is
            # tracked): they only keep to their sets, and a tiny pull toward the origin makes
            # H positive definite, as the active-set solvers require, without changing U.
            for block in (self.y_slice, self.e_slice):
                if not np.any(H[block, block]):  # only the points the cost leaves out
                    H[block, block] += 2.0 * SET_POINT_REGULARIZATION * np.eye(3)
        H.setflags(write=False)
        return H, 2.0 * L.T @ Lx, 2.0 * L.T @ Lref, Lx, Lref

    def hessian(self, tracking: bool = False) -> np.ndarray:
        """H of the goal cost (``tracking=False``) or of the target cost (read-only)."""
        return self._objectives[bool(tracking)][0]

    # ----------------------------------------------------------------- per tick

    def qp(
        self,
        initial_state: np.ndarray,
        rows: PositionRows,
        goal_upper: np.ndarray,
        goal_center: np.ndarray | None = None,
        target: np.ndarray | None = None,
        *,
        drop_redundant: bool = True,
    ) -> CondensedQp:
        """The tick's QP.

        Args:
            initial_state: x_0 = [p_0; v_0].
            rows: the position rows (arena and separation) of this tick.
            goal_upper: b_G.
            goal_center: g, pulled toward by the regularization (None: the origin).
            target: r, tracked instead of the goal (None: the goal cost).
            drop_redundant: leave out the rows that every admissible U meets (see the module
                docstring).
        """
        pred, N = self.prediction, self.horizon
        x0 = np.asarray(initial_state, dtype=float).reshape(6)
        goal_upper = np.asarray(goal_upper, dtype=float).reshape(self.num_goal_rows)
        reference = np.zeros(6)
        if goal_center is not None:
            reference[:3] = goal_center
        if target is not None:
            reference[3:] = target
        H, Fx, Fref, Lx, Lref = self._objectives[target is not None]
        f = Fx @ x0 + Fref @ reference
        offset = Lx @ x0 + Lref @ reference
        constant = float(offset @ offset)

        step = np.asarray(rows.step, dtype=int)
        if np.any((step < 0) | (step > N)):
            raise NerfreachError(f"PositionRows.step: expected steps in 0..{N}")
        positions = pred.position_state @ x0  # (N+1, 3): the positions with U = 0
        free = np.einsum("md,md->m", rows.normal, positions[step])
        needed = (step > 0) & (np.isfinite(rows.lower) | np.isfinite(rows.upper))
        if drop_redundant:
            spread = np.einsum("md,md->m", np.abs(rows.normal), self._reach[step])
            needed &= (free - spread < rows.lower) | (free + spread > rows.upper)
        moving = np.flatnonzero(needed)
        still = step == 0
        fixed_violation = 0.0
        if np.any(still):
            excess = np.concatenate(
                [rows.lower[still] - free[still], free[still] - rows.upper[still]]
            )
            fixed_violation = float(max(0.0, np.max(excess)))

        n, m_fixed = self.num_vars, self.num_fixed_rows
        A = np.zeros((m_fixed + len(moving), n))
        A[:m_fixed] = self._fixed_A
        A[m_fixed:, : 3 * N] = np.einsum(
            "md,mdc->mc", rows.normal[moving], pred.position_input[step[moving]]
        )
        speed_free = self._speed_state @ x0
        rest = -pred.velocity_state[N] @ x0
        v_max = self._speed_bound
        lower = np.concatenate(
            [
                -v_max - speed_free,
                rest,
                np.full(self.num_goal_rows, -np.inf),
                np.full(len(self._error_support), -np.inf),
                rows.lower[moving] - free[moving],
            ]
        )
        upper = np.concatenate(
            [
                v_max - speed_free,
                rest,
                goal_upper,
                self._error_support,
                rows.upper[moving] - free[moving],
            ]
        )
        return CondensedQp(
            H=H,
            f=f,
            constant=constant,
            A=A,
            lower=lower,
            upper=upper,
            variable_lower=self.variable_lower,
            variable_upper=self.variable_upper,
            position_rows=moving,
            fixed_violation=fixed_violation,
        )

    def trajectory(self, initial_state: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(p, v, u, y, e)`` of a condensed solution: p, v ``(N+1, 3)``, u ``(N, 3)``."""
        pred = self.prediction
        x0 = np.asarray(initial_state, dtype=float).reshape(6)
        U = np.asarray(z[self.u_slice], dtype=float)
        p = pred.position_state @ x0 + pred.position_input @ U
        v = pred.velocity_state @ x0 + pred.velocity_input @ U
        return p, v, U.reshape(-1, 3), z[self.y_slice].copy(), z[self.e_slice].copy()
