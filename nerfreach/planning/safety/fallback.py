"""The MPC's safe fallback: the last verified plan shifted, then the bounded position hold.

A failed or unverified solve returns a fallback (``Plan.fallback``): while the last verified
plan lasts, that plan shifted to the current time (it ends at rest and was verified when it
was made; its inputs are applied open-loop, its error tube covers the deviation); after it
has run out, a position hold at its rest point ``p_hold`` from the measured state
(``nerfreach.planning.safety.hold``). ``hold_guarantee.hold_envelope_of`` bounds
``|p − p_hold|`` per axis for all later time; the last segment of every plan is inflated by
that box as well as by the tube (``mpc.constraints.tube_support_function``), so a robot whose
solves keep failing stays collision-free indefinitely, not just for one horizon.

Before the first verified plan (the first tick, or after ``reset``) the fallback holds the
measured position, and nothing has verified that hold: the guarantee starts at the first
verified plan (``MpcProblem.guarantee_from_tick``).
"""

from __future__ import annotations

import time as _time

import numpy as np

from nerfreach.planning.mpc.plan import Plan
from nerfreach.planning.mpc.rollout import rollout, shift_plan
from nerfreach.planning.safety.hold import hold_input
from nerfreach.planning.settings import MpcSettings

__all__ = [
    "Fallback",
    "hold_rollout",
]


def hold_rollout(
    settings: MpcSettings, state: np.ndarray, hold_point: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """States (N+1, 6) and inputs (N, 3) of the hold law in closed loop from ``state``
    (nominal: no error); only ``inputs[0]``, the law at the measured state, is applied."""
    s = settings
    N, h = s.horizon, s.time_step
    stiffness, damping = s.hold_gains
    states = np.empty((N + 1, 6))
    inputs = np.empty((N, 3))
    states[0] = state
    for k in range(N):
        inputs[k] = hold_input(states[k], hold_point, stiffness, damping, s.nominal_acceleration)
        states[k + 1] = rollout(states[k], inputs[k][None], h)[-1]
    return states, inputs


class Fallback:
    """The last verified plan, the hold point, and the fallback plans made from them.

    ``count`` counts every fallback tick; ``safe_count`` those backed by a verified plan
    (its shifted rest, or the hold at its rest point, which the plan's last segment verified
    clear); the others hold the measured position before any plan was verified.

    Args:
        settings: the MPC settings.
    """

    def __init__(self, settings: MpcSettings) -> None:
        self._settings = settings
        self.last_verified: Plan | None = None
        self._hold_point: np.ndarray | None = None
        self.count = 0
        self.safe_count = 0

    def verified(self, plan: Plan) -> None:
        """Records a plan that passed the exact check."""
        self.last_verified = plan
        self._hold_point = None

    def reset(self) -> None:
        """Forgets the last verified plan and the hold point."""
        self.last_verified = None
        self._hold_point = None

    def plan(
        self,
        state: np.ndarray,
        time: float,
        start: float,
        status: str,
        solver_ms: float,
        iterations: int,
    ) -> Plan:
        """The last verified plan shifted to ``time`` while it lasts, then a position hold at
        its rest point (see ``hold_envelope_of``); a hold at the current position when no plan
        was ever verified. ``start``: the tick's ``perf_counter`` at its beginning."""
        self.count += 1
        if self.last_verified is not None:
            self.safe_count += 1
        s = self._settings
        N, h = s.horizon, s.time_step
        verified = self.last_verified
        shift = -1
        if verified is not None:
            shift = int(round((time - verified.times[0]) / h))
        hold_point = None
        if verified is not None and 0 <= shift < N:
            states, inputs = shift_plan(
                verified.positions, verified.velocities, verified.inputs, shift, h
            )
            status = f"{status}; fallback: last verified plan shifted by {shift}"
        elif verified is not None and shift >= N:
            hold_point = verified.positions[-1].copy()
            states, inputs = hold_rollout(s, state, hold_point)
            status = (
                f"{status}; fallback: position hold at the last verified plan's rest point, "
                f"{shift - N} ticks past its end"
            )
        else:
            if self._hold_point is None:
                self._hold_point = state[:3].copy()
            hold_point = self._hold_point.copy()
            states, inputs = hold_rollout(s, state, hold_point)
            status = f"{status}; fallback: no verified plan, position hold"
        record = None
        if verified is not None and shift >= 0 and verified.separation is not None:
            record = verified.separation.shifted(min(shift, N))
        return Plan(
            success=False,
            positions=states[:, :3],
            velocities=states[:, 3:],
            inputs=inputs,
            times=time + h * np.arange(N + 1),
            solve_ms=1e3 * (_time.perf_counter() - start),
            fallback=True,
            cost=float("nan"),
            separation=record,
            status=status,
            solver_ms=solver_ms,
            iterations=iterations,
            hold_point=hold_point,
        )
