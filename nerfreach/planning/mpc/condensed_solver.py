"""The QP side of an MPC tick on the condensed QP and an exact solver (``MpcSettings.backend``).

``CondensedSolver`` states each candidate's QP over the inputs only
(``nerfreach.planning.qp.condensed``: the prediction matrices are built once, per tick only the
rows and the linear cost change) and answers it with a ``QpBackend`` (DAQP by default, an
active-set solver whose answers are exact up to round-off). Positions are centred on the
measured one, as in the program. The rows of a candidate:

* the arena rows ``A p_k <= limit_k`` (k = 1..N; not with region rows, which imply them:
  ``MpcProgram.arena_in_qp``) and the candidate's separation rows on both
  ends of every segment, each tightened by ``constraint_tightening`` as in the program (the
  input and speed bounds by ``BOUND_TIGHTENING`` only);
* rows that no admissible input can violate are left out (``drop_redundant``), and so are
  repeats (the same row on the same point from two consecutive segments: the tighter bound
  is kept; an active-set solver wants linearly independent active rows), and, with
  ``Candidate.prune_unreachable``, the rows ``region_rows.reachable_rows`` drops;
* rows on the measured position itself are checked, untightened, not solved: one that fails
  makes the QP infeasible (and the exact check would refuse every plan), so it is refused
  without a solve.

Every answer goes through the same exact check as the program's (``safety.plan_check``); an
exact solver's answer meets the tightened rows, so no refinement solve follows a failed check.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.planning.mpc.plan import Plan
from nerfreach.planning.mpc.region_rows import reachable_rows
from nerfreach.planning.mpc.rollout import reference_path
from nerfreach.planning.mpc.strategy import Candidate
from nerfreach.planning.qp.backends import QpBackend, QpStatus, make_backend
from nerfreach.planning.qp.condensed import CondensedCost, CondensedMpcQp, PositionRows
from nerfreach.planning.qp.osqp_workspace import QpAnswer
from nerfreach.planning.safety.plan_check import check_answer
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "BOUND_TIGHTENING",
    "CondensedSolver",
    "backend_for",
]

BOUND_TIGHTENING = 1e-5
"""How far (m/s², m/s) the input and speed bounds are tightened for the exact solvers (their
primal tolerance, 1e-6 for DAQP, is below it): a numerical tolerance only. The program
tightens them by ``constraint_tightening`` (twice for speeds), to cover OSQP's; with that
much, a measured speed above ``max_speed`` can make the exact QP infeasible where the
untightened check has plans."""


def backend_for(settings: MpcSettings) -> QpBackend:
    """The settings' ``backend``, built; a missing package is a one-line error naming the
    field and the pip package."""
    try:
        return make_backend(str(settings.backend))
    except NerfreachError as error:
        raise NerfreachError(f"MpcSettings.backend: {error}") from None


class CondensedSolver:
    """The condensed QP of one problem and the solve of a candidate (module docstring).

    Args:
        settings: the MPC settings (``backend`` names the solver).
        arena: ``(A, limits)``: the arena rows ``A p_k <= limits[k]`` (untightened).
        goal_rows: ``(A, b)`` of the goal point's set (b moved in by the goal margin).
        goal_center: c_G.
        error_template: ``(D, ρ)`` of the terminal error point's set.
        answer_hook: test hook applied to every solver answer before it is checked.
        backend: the solver (None: ``backend_for(settings)``); a test may pass a wrapper.
    """

    def __init__(
        self,
        settings: MpcSettings,
        arena: tuple[np.ndarray, np.ndarray],
        goal_rows: tuple[np.ndarray, np.ndarray],
        goal_center: np.ndarray,
        error_template: tuple[np.ndarray, np.ndarray],
        *,
        answer_hook: Callable[[QpAnswer], QpAnswer] | None = None,
        backend: QpBackend | None = None,
    ) -> None:
        s = self._settings = settings
        tight = s.constraint_tightening
        self._backend = backend if backend is not None else backend_for(settings)
        cost = CondensedCost(
            goal_weight=s.goal_weight,
            running_goal_weight=s.running_goal_weight,
            input_weight=s.input_weight,
            velocity_weight=s.velocity_weight,
            regularization_weight=s.regularization_weight,
        )
        bounds = min(BOUND_TIGHTENING, tight)
        self.qp = CondensedMpcQp(
            s.horizon,
            s.time_step,
            cost,
            s.nominal_acceleration - bounds,
            max(s.max_speed - bounds, 0.0),
            goal_rows[0],
            error_template,
        )
        self._arena = arena
        self._goal_rows = goal_rows
        self._goal_center = np.asarray(goal_center, dtype=float)
        self._answer_hook = answer_hook
        N = s.horizon
        # The arena rows on p_1..p_N, laid out once (their bounds move with the centre).
        arena_A, arena_limits = arena
        count = len(arena_A)
        self._arena_step = np.repeat(np.arange(1, N + 1), count)
        self._arena_normal = np.tile(arena_A, (N, 1))
        self._arena_upper = (arena_limits[1:] - tight).ravel()
        self._ends = np.repeat(np.arange(N), 2) + np.tile([0, 1], N)  # (2N,) p_{k+s}
        self._previous_solution: np.ndarray | None = None
        self._input_indices = np.arange(3 * N)

    def reset(self) -> None:
        """Forgets the last solution."""
        self._previous_solution = None

    def forget_duals(self) -> None:
        """Nothing to forget (no dual warm start)."""

    def reference(
        self, state: np.ndarray, previous: Plan | None, shift: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Reference positions (N+1, 3) for the row selection (the previous plan shifted by
        ``shift`` steps, or the initial guess) and the warm start ``[U; y; e]`` (absolute y)."""
        s = self._settings
        guess = np.zeros(self.qp.num_vars)
        guess[self.qp.y_slice] = self._goal_center
        plan = (
            None if previous is None else (previous.positions, previous.velocities, previous.inputs)
        )
        straight = (self._goal_center, s.max_speed) if s.initial_guess == "straight" else None
        positions, shifted = reference_path(state, plan, shift, s.horizon, s.time_step, straight)
        if shifted is not None:
            guess[self.qp.u_slice] = shifted[1].ravel()
            if self._previous_solution is not None:
                guess[3 * s.horizon :] = self._previous_solution[3 * s.horizon :]
        return positions, guess

    def _rows(self, candidate: Candidate, state: np.ndarray) -> PositionRows:
        """The candidate's position rows and the arena's, centred on the measured position,
        tightened, inactive and repeated rows left out."""
        s = self._settings
        tight = s.constraint_tightening
        rows = candidate.rows()
        active = rows.active
        if candidate.prune_unreachable:
            speed = max(float(np.max(np.abs(state[3:]))), s.max_speed)
            active = reachable_rows(rows, state[:3], speed, s.time_step, tight)
        normals = rows.normals
        lower = rows.offsets + tight - normals @ state[:3]  # (N, R), centred
        # Segment k's end and segment k+1's start are both on p_{k+1}: where they are the same
        # row (the same facet or region row on consecutive segments, the usual case), one
        # row with the tighter bound.
        same = active[:-1] & active[1:] & np.all(normals[:-1] == normals[1:], axis=2)
        starts = lower.copy()
        starts[1:] = np.where(same, np.maximum(lower[:-1], lower[1:]), lower[1:])
        # Rows on the measured position p_0 are checked, not solved (nothing can move it):
        # untightened, as the exact check has them.
        starts[0] -= tight
        ends = active.copy()
        ends[:-1] &= ~same
        k0, r0 = np.nonzero(active)
        k1, r1 = np.nonzero(ends)
        step = np.concatenate([k0, k1 + 1])
        normal = np.concatenate([normals[k0, r0], normals[k1, r1]])
        bound = np.concatenate([starts[k0, r0], lower[k1, r1]])
        if candidate.program_mode == "corridor":
            # Region rows imply the arena rows (``MpcProgram.arena_in_qp``); the check keeps them.
            return PositionRows(step, normal, bound, np.full(len(bound), np.inf))
        arena_upper = self._arena_upper - self._arena_normal @ state[:3]
        return PositionRows(
            np.concatenate([self._arena_step, step]),
            np.vstack([self._arena_normal, normal]),
            np.concatenate([np.full(len(arena_upper), -np.inf), bound]),
            np.concatenate([arena_upper, np.full(len(bound), np.inf)]),
        )

    def attempt(
        self,
        candidate: Candidate,
        state: np.ndarray,
        target: np.ndarray | None,
        guess: np.ndarray,
        time: float,
        last: bool = True,
    ) -> tuple[tuple[QpAnswer, tuple[np.ndarray, np.ndarray]] | None, str, int]:
        """Solves the candidate's QP and checks the answer exactly: ``((answer, (states,
        inputs)) or None, status, iterations)``."""
        s = self._settings
        center = state[:3]
        x0 = np.concatenate([np.zeros(3), state[3:]])
        goal_A, goal_b = self._goal_rows
        qp = self.qp.qp(
            x0,
            self._rows(candidate, state),
            goal_b - goal_A @ center,
            goal_center=self._goal_center - center,
            target=None if target is None else target - center,
        )
        if qp.fixed_violation > 0:
            by = qp.fixed_violation
            return (
                None,
                f"infeasible (not solved): a row on the measured position, by {by:.3g} m",
                0,
            )
        start = guess.copy()
        start[self.qp.y_slice] -= center
        result = self._backend.solve(
            qp.H, qp.f, qp.A, qp.lower, qp.upper, (qp.variable_lower, qp.variable_upper), start
        )
        answer = QpAnswer(
            solution=result.x,
            duals=None,
            cost=qp.objective(result.x) if result.x is not None else float("inf"),
            iterations=max(result.iterations, 0),
            solved=result.status == QpStatus.OPTIMAL,
            iteration_limit=result.status == QpStatus.ITERATION_LIMIT,
            status=result.raw_status or result.status,
        )
        if self._answer_hook is not None:
            answer = self._answer_hook(answer)
        if not answer.solved:
            return None, f"solver: {result.status} ({answer.status})", answer.iterations
        rows = candidate.rows()
        outcome, status = check_answer(answer, state, s, self._input_indices, self._arena, rows)
        if outcome is None:
            return None, status, answer.iterations
        assert answer.solution is not None
        solution = answer.solution.copy()
        solution[self.qp.y_slice] += center
        self._previous_solution = solution
        return (answer, outcome), status, answer.iterations
