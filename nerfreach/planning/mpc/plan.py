"""What one tick of ``MpcProblem.solve`` returns (DESIGN §6)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, ClassVar

import numpy as np

if TYPE_CHECKING:
    from nerfreach.planning.mpc.strategy import SeparationRecord

__all__ = [
    "Plan",
]


@dataclass(frozen=True)
class Plan:
    """One MPC plan (arrays are read-only).

    Attributes:
        success: the solve succeeded and its rollout passed every constraint check.
        positions: ``(N+1, 3)`` nominal positions p_0..p_N (exact rollout of ``inputs``).
        velocities: ``(N+1, 3)``.
        inputs: ``(N, 3)`` nominal accelerations; apply ``inputs[0]`` for one period.
        times: ``(N+1,)`` absolute times of the samples.
        solve_ms: wall time of the whole tick (selection, update, solve, check), in ms.
        fallback: the solve failed or its answer did not pass the check, so this is the
            last verified plan shifted to now, or, once that has run out (or when there was
            none), a position hold (``hold_point``; inputs: the hold law in closed loop).
        cost: the QP's optimal cost (NaN for a fallback).
        separation: the strategy's record of the rows the plan kept to (``FacetRecord`` of
            mode "facets", ``CorridorRecord`` of mode "corridor", ``CompositeRecord`` with
            extra rows; ``nerfreach.planning.mpc.strategy``); a fallback carries its verified
            plan's, shifted; None for a hold that no verified plan backs.
        status: a short human-readable outcome.
        solver_ms: time in the QP solver (ms): ``OsqpSolver.Solve`` for the "drake"
            backend; the workspace update, warm start and solve for "osqp".
        iterations: OSQP iterations (−1 when not solved; first solve plus refinement).
        hold_point: for a fallback that holds position (the last verified plan has run
            out, or there was none), the point held; None otherwise.
    """

    success: bool
    positions: np.ndarray
    velocities: np.ndarray
    inputs: np.ndarray
    times: np.ndarray
    solve_ms: float
    fallback: bool
    cost: float
    separation: SeparationRecord | None
    status: str = ""
    solver_ms: float = 0.0
    iterations: int = -1
    hold_point: np.ndarray | None = None
    _field_names: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        names = Plan._field_names
        if not names:
            names = Plan._field_names = tuple(field.name for field in fields(self))
        for name in names:
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    @property
    def state(self) -> np.ndarray:
        """The plan's initial state [p_0; v_0]."""
        return np.concatenate([self.positions[0], self.velocities[0]])
