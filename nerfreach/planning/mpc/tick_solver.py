"""The QP side of an MPC tick: the programs, their warm starts, and one candidate's attempt.

``TickSolver`` holds one ``MpcProgram`` per separation row count and QP tuning (built on
first use), the last solution (for the warm start of y and e) and the last duals (shifted
along the horizon for the next solve of the same program). ``attempt`` writes a candidate's
rows and the measured state into its program, solves, checks the answer exactly
(``nerfreach.planning.safety.plan_check``) and refines once when the check fails: an answer
that fails the check (typically a row violated by about the solver tolerance) is solved
again, warm-started from it at ``refinement_tolerance`` with polishing, and checked again;
only an answer that passes is returned.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from nerfreach.planning.mpc.constraints import TickRows
from nerfreach.planning.mpc.plan import Plan
from nerfreach.planning.mpc.region_rows import reachable_rows
from nerfreach.planning.mpc.rollout import reference_path
from nerfreach.planning.mpc.strategy import Candidate
from nerfreach.planning.qp.osqp_workspace import QpAnswer
from nerfreach.planning.qp.program import MpcProgram
from nerfreach.planning.safety.plan_check import check_answer
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "TickSolver",
]


class TickSolver:
    """The programs of one problem and the solve of a candidate (see the module docstring).

    Args:
        settings: the MPC settings.
        arena: ``(A, limits)``: the arena rows ``A p_k <= limits[k]`` (untightened).
        goal_rows: ``(A, b)`` of the goal point's set (b moved in by the goal margin).
        goal_center: c_G.
        error_template: ``(D, ρ)`` of the terminal error point's set.
        target_tracking: build the target terms.
        answer_hook: test hook applied to every solver answer before it is checked.
        rebuild_each_tick: build a fresh program at every attempt (for comparison).
    """

    def __init__(
        self,
        settings: MpcSettings,
        arena: tuple[np.ndarray, np.ndarray],
        goal_rows: tuple[np.ndarray, np.ndarray],
        goal_center: np.ndarray,
        error_template: tuple[np.ndarray, np.ndarray],
        *,
        target_tracking: bool,
        answer_hook: Callable[[QpAnswer], QpAnswer] | None = None,
        rebuild_each_tick: bool = False,
    ) -> None:
        self._settings = settings
        self._arena = arena
        self._goal_rows = goal_rows
        self._goal_center = goal_center
        self._error_template = error_template
        self._target_tracking = target_tracking
        self._answer_hook = answer_hook
        self._rebuild_each_tick = rebuild_each_tick
        self._programs: dict[tuple[int, str], MpcProgram] = {}
        self._program: MpcProgram | None = None
        self._previous_duals: tuple[MpcProgram, float, np.ndarray, np.ndarray] | None = None
        self._previous_solution: np.ndarray | None = None

    @property
    def program(self) -> MpcProgram:
        """The program of the last attempt (or the last one selected)."""
        assert self._program is not None
        return self._program

    def select(self, num_rows: int, mode: str) -> MpcProgram:
        """Makes the program for ``(num_rows, mode)`` the current one (built now if new)."""
        self._program = self.program_for(num_rows, mode)
        return self._program

    def forget_duals(self) -> None:
        """Drops the last duals (the rows they belong to are gone)."""
        self._previous_duals = None

    def reset(self) -> None:
        """Forgets the last solution and duals."""
        self._previous_duals = None
        self._previous_solution = None

    def program_for(self, num_rows: int, mode: str) -> MpcProgram:
        """The program for ``num_rows`` separation rows per segment and the QP tuning of
        ``mode`` (built once per pair)."""
        key = (int(num_rows), str(mode))
        program = self._programs.get(key)
        if program is None:
            settings = self._settings
            if settings.mode != mode:
                settings = dataclasses.replace(settings, mode=mode)  # type: ignore[arg-type]
            program = MpcProgram(
                settings,
                arena_rows=self._arena,
                goal_rows=self._goal_rows,
                goal_center=self._goal_center,
                error_template=self._error_template,
                separation_rows=key[0],
                target_tracking=self._target_tracking,
                answer_hook=self._answer_hook,
            )
            self._programs[key] = program
        return program

    def reference(
        self, state: np.ndarray, previous: Plan | None, shift: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Reference positions (N+1, 3) for the row selection (the previous plan shifted by
        ``shift`` steps, or the initial guess) and a warm start vector."""
        s = self._settings
        program = self.program
        guess = np.zeros(program.num_vars)
        index = program.variable_indices
        plan = (
            None if previous is None else (previous.positions, previous.velocities, previous.inputs)
        )
        straight = (self._goal_center, s.max_speed) if s.initial_guess == "straight" else None
        positions, shifted = reference_path(state, plan, shift, s.horizon, s.time_step, straight)
        guess[index("y")] = self._goal_center
        if shifted is not None:
            states, inputs = shifted
            guess[index("v")] = states[:, 3:].ravel()
            guess[index("u")] = inputs.ravel()
            if self._previous_solution is not None:
                guess[index("y")] = self._previous_solution[index("y")]
                guess[index("e")] = self._previous_solution[index("e")]
        guess[index("p")] = positions.ravel()
        guess[index("v")[:3]] = state[3:]
        return positions, guess

    def attempt(
        self,
        candidate: Candidate,
        state: np.ndarray,
        target: np.ndarray | None,
        guess: np.ndarray,
        time: float,
        last: bool = True,
    ) -> tuple[tuple[QpAnswer, tuple[np.ndarray, np.ndarray]] | None, str, int]:
        """Writes the candidate's rows and the state into the program, solves, checks, and
        refines once when the answer fails the check: ``((answer, (states, inputs)) or None,
        status, iterations)``. Not ``last`` (another row set follows): an answer that stopped
        at the iteration limit is not refined (such a QP is often infeasible, and the
        refinement would spend its iterations finding that out)."""
        s = self._settings
        rows = candidate.rows()
        program = self._program = self.program_for(rows.keys.shape[1], candidate.program_mode)
        if self._rebuild_each_tick:
            program.build()
        program.set_target(target)
        live = None
        if program.num_separation_rows:
            lower = rows.lower_bounds(s.constraint_tightening)
            if candidate.prune_unreachable:
                speed = max(float(np.max(np.abs(state[3:]))), s.max_speed)
                live = reachable_rows(rows, state[:3], speed, s.time_step, s.constraint_tightening)
                lower[~np.repeat(live.T, 2, axis=1).ravel()] = -np.inf
            program.set_tick(rows.coefficients(), lower, state)
        else:
            program.set_tick(None, None, state)
        arena = self._arena
        inputs_index = program.variable_indices("u")
        answer = program.solve(guess, self._shifted_duals(program, time, rows, live), final=last)
        iterations = max(answer.iterations, 0)
        outcome, status = check_answer(answer, state, s, inputs_index, arena, rows)
        if (
            outcome is None
            and s.refinement_iterations > 0
            and answer.solution is not None
            and (answer.solved or (answer.iteration_limit and last))
        ):
            # The answer is not usable as it stands (typically a row violated by about the
            # solver tolerance, see ``MpcSettings.refinement_iterations``): continue from it
            # at a tighter tolerance, with polishing, and check again.
            refined = program.solve(guess, None, answer)
            iterations += max(refined.iterations, 0)
            outcome, refined_status = check_answer(refined, state, s, inputs_index, arena, rows)
            if outcome is None:
                status = f"{status}; refinement: {refined_status}"
            else:
                answer, status = refined, f"refined after {status}; {refined_status}"
        if outcome is None:
            return None, status, iterations
        assert answer.solution is not None  # checked answers have one
        self._previous_solution = program.absolute(answer.solution)
        if answer.duals is not None:
            self._previous_duals = (program, time, answer.duals, rows.keys.copy())
        return (answer, outcome), status, iterations

    def _shifted_duals(
        self, program: MpcProgram, time: float, rows: TickRows, live: np.ndarray | None = None
    ) -> np.ndarray | None:
        """The last solve's duals moved to ``time``, when it was of the same program; a
        separation row's dual is kept only where the same row (same key) is imposed again
        (and, with ``live``, not dropped)."""
        if self._previous_duals is None:
            return None
        N = self._settings.horizon
        then_program, then, duals, old_keys = self._previous_duals
        if then_program is not program:
            return None
        shift = int(round((time - then) / self._settings.time_step))
        if shift < 0 or shift > N:
            return None
        shifted = program.shift_duals(duals, shift)
        if shifted is None:
            return None
        if program.num_separation_rows:
            moved = np.full_like(old_keys, -2)
            moved[: N - shift] = old_keys[shift:]
            keep = (moved == rows.keys) & (rows.keys >= 0)  # (N, R)
            if live is not None:
                keep &= live
            shifted[program.separation_row_indices()] *= np.repeat(keep.T, 2, axis=1).ravel()
        return shifted
