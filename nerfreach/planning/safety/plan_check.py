"""The exact check of every MPC answer before any of its inputs is applied (DESIGN §6).

Every returned input is verified: the solver's inputs are clipped to ``U ⊖ W``, rolled out
exactly from the measured state ``x_0`` (``nerfreach.planning.mpc.rollout``), and the rollout is
checked against every constraint, untightened: the input and speed bounds, the terminal rest
(``rest_tolerance`` on ``v_N``, the only tolerance), the arena rows, and the tick's
separation rows (obstacle facets, or the rows of the assigned corridor regions) at both ends
of every segment. The QP is solved with its inequality rows tightened by
``constraint_tightening``, so a converged answer passes without any tolerance here; an answer
that does not is refused (and refined once by the caller).
"""

from __future__ import annotations

import numpy as np

from nerfreach.planning.mpc.constraints import TickRows
from nerfreach.planning.mpc.rollout import rollout
from nerfreach.planning.qp.osqp_workspace import QpAnswer
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "check_answer",
    "plan_violations",
]


def plan_violations(
    states: np.ndarray,
    inputs: np.ndarray,
    settings: MpcSettings,
    arena: tuple[np.ndarray, np.ndarray],
    rows: TickRows,
) -> list[str]:
    """Names (with amounts) of the untightened constraints that a rolled-out plan violates.

    Args:
        states: ``(N+1, 6)`` the exact rollout of ``inputs``.
        inputs: ``(N, 3)``.
        settings: the MPC settings.
        arena: ``(A, limits)``: ``A p_k <= limits[k]``.
        rows: the tick's separation rows.
    """
    s = settings
    positions, velocities = states[:, :3], states[:, 3:]
    problems = []
    if not np.isfinite(states).all():
        return ["non-finite plan"]
    excess = np.abs(inputs).max() - s.nominal_acceleration
    if excess > 0:
        problems.append(f"input bound (by {excess:.3g} m/s²)")
    excess = np.abs(velocities[1:]).max() - s.max_speed
    if excess > 0:
        problems.append(f"speed bound (by {excess:.3g} m/s)")
    rest = np.abs(velocities[-1]).max()
    if rest > s.rest_tolerance:
        problems.append(f"terminal rest ({rest:.3g} m/s)")
    arena_A, arena_limits = arena
    excess = (positions @ arena_A.T - arena_limits).max()
    if excess > 0:
        problems.append(f"arena (by {excess:.3g} m)")
    worst = rows.worst_slack(positions)
    if worst < 0:
        problems.append(f"separating half-space (by {-worst:.3g} m)")
    return problems


def check_answer(
    answer: QpAnswer,
    state: np.ndarray,
    settings: MpcSettings,
    input_indices: np.ndarray,
    arena: tuple[np.ndarray, np.ndarray],
    rows: TickRows,
) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """``((states, inputs), status)`` when the answer's exact rollout passes every check,
    else ``(None, why)``. The inputs (``answer.solution[input_indices]``) are corrected for
    the solver's residual in ``v_N``, clipped to U ⊖ W and rolled out from ``state``."""
    s = settings
    N, h = s.horizon, s.time_step
    accepted = answer.solution is not None and (answer.solved or answer.iteration_limit)
    if not accepted or answer.solution is None:
        return None, f"solver: {answer.status}"
    inputs = answer.solution[input_indices].reshape(N, 3)
    # Remove the solver's residual in v_N = v_0 + h Σ u_k (spread evenly; the QP's input
    # bounds are tightened so this stays inside U ⊖ W), then clip.
    residual = state[3:] + h * inputs.sum(axis=0)
    inputs = np.clip(inputs - residual / (N * h), -s.nominal_acceleration, s.nominal_acceleration)
    states = rollout(state, inputs, h)
    problems = plan_violations(states, inputs, s, arena, rows)
    if problems:
        return None, "check failed: " + "; ".join(problems[:3])
    return (states, inputs), ("solved" if answer.solved else "iteration limit; checked")
