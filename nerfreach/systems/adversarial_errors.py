"""Adversarial error sources: the worst corners of W and E0 against the nearest obstacle.

Drop-in replacements for the two :class:`~nerfreach.systems.BoxNoiseSource` of the
navigation diagram when a scenario says ``dynamics.errors: adversarial``. They read the
plant's true state and apply the corners of :mod:`nerfreach.reach.adversary`:

- :class:`AdversarialActuationError`: ``w`` held over each control tick (discrete state,
  updated at ``t_k`` from ``x(t_k)``), so ``u + w`` stays constant between ticks as the
  clearance check assumes;
- :class:`AdversarialEstimationError`: ``n(x)``, computed from the true state whenever the
  measured state is read (direct feedthrough), so the controller's measurement at ``t_k``
  hides the approach of that very state.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.reach.adversary import (
    ObstacleProximity,
    adversarial_actuation_error,
    adversarial_estimation_error,
)

__all__ = ["AdversarialActuationError", "AdversarialEstimationError"]


def _half_widths(values: Sequence[float], size: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.size != size or not np.all(np.isfinite(array)) or np.any(array < 0):
        raise NerfreachError(
            f"{name}: expected {size} finite non-negative numbers, got {array.tolist()}"
        )
    return array


class AdversarialActuationError(LeafSystem):
    """The corner of W that pushes the robot toward its nearest C-space obstacle.

    .. pydrake_system::

        name: AdversarialActuationError
        input_ports:
        - state
        output_ports:
        - actuation_error

    ``state`` is the plant's true state ``[p; v]`` (6). The output is held in discrete state
    and recomputed every ``period`` seconds (offset 0) and at initialization.

    Args:
        cspace_obstacles: the C-space obstacles ``O_i ⊕ (−S)`` (3-D).
        half_widths: (3,) half widths of W as simulated.
        period: seconds between updates (the control period).
    """

    def __init__(
        self, cspace_obstacles: Sequence[Polytope], half_widths: Sequence[float], period: float
    ) -> None:
        super().__init__()
        if not period > 0:
            raise NerfreachError(f"period: expected a positive number of seconds, got {period}")
        self._half_widths = _half_widths(half_widths, 3, "half_widths")
        self._proximity = ObstacleProximity(cspace_obstacles)
        self._period = float(period)
        self._state_port = self.DeclareVectorInputPort("state", 6)
        self._error_index = self.DeclareDiscreteState(3)
        self.DeclareInitializationDiscreteUpdateEvent(self.UpdateError)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._period, offset_sec=0.0, update=self.UpdateError
        )
        self._error_port = self.DeclareStateOutputPort("actuation_error", self._error_index)

    def get_state_input_port(self):
        """Returns the input port ``state``."""
        return self._state_port

    def get_noise_output_port(self):
        """Returns the output port ``actuation_error`` (the name ``BoxNoiseSource`` uses)."""
        return self._error_port

    def error_for(self, state: np.ndarray) -> np.ndarray:
        """The error this source holds over a tick that starts at the true ``state``."""
        return adversarial_actuation_error(
            np.asarray(state, dtype=float)[:3], self._proximity, self._half_widths
        )

    def held_error(self, tick: int, state: np.ndarray) -> np.ndarray:
        """The error held over tick ``tick``, which started at the true ``state``."""
        del tick  # a function of the state alone
        return self.error_for(state)

    def UpdateError(self, context: Context, discrete_state: DiscreteValues) -> None:
        """Chooses the corner for the tick that starts at the context's time."""
        state = self._state_port.Eval(context)
        discrete_state.get_mutable_vector(self._error_index).SetFromVector(self.error_for(state))


class AdversarialEstimationError(LeafSystem):
    """The corner of E0 that hides the approach to the nearest C-space obstacle.

    .. pydrake_system::

        name: AdversarialEstimationError
        input_ports:
        - state
        output_ports:
        - estimation_error

    ``state`` is the plant's true state; the output ``n`` (6) is added to it to give the
    measured state ``x̂ = x + n``.

    Args:
        cspace_obstacles: the C-space obstacles ``O_i ⊕ (−S)`` (3-D).
        half_widths: (6,) half widths of E0 as simulated (position, then velocity).
    """

    def __init__(self, cspace_obstacles: Sequence[Polytope], half_widths: Sequence[float]) -> None:
        super().__init__()
        self._half_widths = _half_widths(half_widths, 6, "half_widths")
        self._proximity = ObstacleProximity(cspace_obstacles)
        self._state_port = self.DeclareVectorInputPort("state", 6)
        self._error_port = self.DeclareVectorOutputPort(
            "estimation_error",
            6,
            self.CalcError,
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )

    def get_state_input_port(self):
        """Returns the input port ``state``."""
        return self._state_port

    def get_noise_output_port(self):
        """Returns the output port ``estimation_error`` (the name ``BoxNoiseSource`` uses)."""
        return self._error_port

    def error_for(self, state: np.ndarray) -> np.ndarray:
        """The measurement error at the true ``state``."""
        return adversarial_estimation_error(
            state, self._proximity, self._half_widths[:3], self._half_widths[3:]
        )

    def CalcError(self, context: Context, output: BasicVector) -> None:
        """Writes the corner for the current true state."""
        output.SetFromVector(self.error_for(self._state_port.Eval(context)))
