"""A controller that plays a fixed input schedule, ignoring the state (the open-loop baseline).

.. pydrake_system::

    name: OpenLoopController
    output_ports:
    - control

At each tick ``k`` (period h, from t = 0) the ``control`` output becomes
``plan.input_at(k)`` of an :class:`~nerfreach.planning.paths.gcs_open_loop.OpenLoopPlan` and is
held until the next tick (zero after the schedule ends).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from nerfreach.planning.paths.gcs_open_loop import OpenLoopPlan

__all__ = ["OpenLoopController"]


class OpenLoopController(LeafSystem):
    """Zero-order hold of a precomputed input schedule.

    Args:
        plan: the schedule (its ``time_step`` is the control period).
    """

    def __init__(self, plan: OpenLoopPlan) -> None:
        super().__init__()
        self._plan = plan
        self._period = float(plan.time_step)
        self._control_index = self.DeclareDiscreteState(3)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._period, offset_sec=0.0, update=self._update
        )
        self._control_port = self.DeclareStateOutputPort("control", self._control_index)

    @property
    def plan(self) -> OpenLoopPlan:
        """The schedule."""
        return self._plan

    @property
    def control_period(self) -> float:
        """Seconds between ticks."""
        return self._period

    def get_control_output_port(self):
        """Returns the output port ``control``."""
        return self._control_port

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        tick = int(round(context.get_time() / self._period))
        discrete_state.set_value(self._control_index, np.asarray(self._plan.input_at(tick)))
