"""``ReachableSetEstimator``: the robot's reachable sets from its current state (paper Lemma 1).

Two kinds of set come out, both computed by :mod:`nerfreach.reach`:

- The error sets ``E(t_k)``, ``t_k = k h`` for ``k = 0..N``: the reachable sets of the error
  dynamics ``e' = A e + B w`` from the estimation-error box ``E0`` under the actuation-error
  box ``W``. The true state is ``x(t) ∈ x_nom(t) ⊕ E(t)`` whatever nominal plan the
  controller follows, so the controller inflates its C-space obstacles by ``Π E(t_k)``. For
  an LTI plant they do not depend on the state and are computed once, at construction.
- The robot's reachable set at the lookahead T (the paper's ``R(T)``, drawn at T = 0.5 s):
  every position the robot can reach at time ``t + T`` from the current state box
  ``X0 = x ⊕ E0`` under *any* admissible input in ``U``. It contains every position the
  controller could drive the robot to (the commanded ``u ∈ U ⊖ W`` plus the error
  ``w ∈ W`` stays in ``U``), so it shows the robot's full capability over the lookahead, not
  the nominal plan's neighbourhood. The tube is the list of these sets at the sample times
  ``t_k ∈ (0, T]``.

Positions are projected with a template direction set (the 26 axis/edge/corner directions
by default): ``{p : d^T p <= ρ_R(Π^T d), d ∈ D}``, a tight outer approximation.

The estimate is ``x̂ = x + n`` with ``n ∈ E0``, so the true state lies in ``x̂ ⊕ (−E0)``. For
an LTI plant the reachable set from it is ``Φ(t) x̂ ⊕ R_{−E0}(t)`` (superposition):
:func:`nerfreach.reach.translated_templates` computes the templates once and this system
only asks it to translate them. The test suite checks the result against the closed form
and Monte-Carlo trajectories.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem

from nerfreach.errors import NerfreachError
from nerfreach.reach import Box, LinearSystem, error_sets, translated_templates


class ReachableSetEstimator(LeafSystem):
    """Publishes the error sets, the reachable set at the lookahead T, and the tube up to T.

    .. pydrake_system::

        name: ReachableSetEstimator
        input_ports:
        - state
        output_ports:
        - error_sets
        - reachable_set
        - reachable_tube

    ``state`` is the estimate ``x = [p; v]``. ``error_sets`` holds a
    :class:`~nerfreach.reach.ErrorSets` (constant for an LTI plant); ``reachable_set`` a
    :class:`~nerfreach.geometry.Polytope` of positions in W (the paper's ``R(T)``);
    ``reachable_tube`` a list of such polytopes, ``R(t_k)`` for the sample times
    ``t_k = k h`` with ``0 < t_k < T``, then ``R(T)``.

    Args:
        system: the plant's dynamics (a :class:`nerfreach.reach.LinearSystem`).
        input_set: the admissible input box U.
        estimation_error: the estimation-error box E0 (state dimension, centred on 0).
        actuation_error: the actuation-error box W (input dimension, centred on 0).
        time_step: the control period h (seconds).
        num_steps: the horizon N (number of error sets after E(0)).
        lookahead: T, the time of the published reachable set (seconds, > 0).
        directions: position directions of the template, ``(k, 3)``; default the 26
            axis, edge and corner directions.
    """

    def __init__(
        self,
        system: LinearSystem,
        input_set: Box,
        estimation_error: Box,
        actuation_error: Box,
        time_step: float,
        num_steps: int,
        lookahead: float = 0.5,
        directions: np.ndarray | None = None,
    ) -> None:
        super().__init__()
        if not lookahead > 0:
            raise NerfreachError(f"lookahead: expected a positive time in seconds, got {lookahead}")
        self._lookahead = float(lookahead)
        self._error_sets = error_sets(
            system, estimation_error, actuation_error, time_step, num_steps
        )
        sample_times = [
            k * time_step for k in range(1, num_steps + 1) if k * time_step < lookahead - 1e-9
        ]
        self._tube_times = np.array([*sample_times, self._lookahead])
        # The estimate is x_hat = x + n with n in E0, so the true state lies in x_hat - E0.
        self._templates = translated_templates(
            system,
            Box(-estimation_error.upper, -estimation_error.lower),
            input_set,
            self._tube_times,
            directions,
        )

        self._state_port = self.DeclareVectorInputPort("state", system.state_dim)
        self._error_sets_port = self.DeclareAbstractOutputPort(
            "error_sets",
            alloc=lambda: AbstractValue.Make(self._error_sets),
            calc=self.CalcErrorSets,
        )
        self._reachable_set_port = self.DeclareAbstractOutputPort(
            "reachable_set",
            alloc=lambda: AbstractValue.Make(None),
            calc=self.CalcReachableSet,
        )
        self._reachable_tube_port = self.DeclareAbstractOutputPort(
            "reachable_tube",
            alloc=lambda: AbstractValue.Make([]),
            calc=self.CalcReachableTube,
        )

    @property
    def lookahead(self) -> float:
        """The lookahead T (seconds)."""
        return self._lookahead

    @property
    def tube_times(self) -> np.ndarray:
        """The times (after the current one) of the sets in ``reachable_tube``."""
        return self._tube_times.copy()

    @property
    def error_sets(self):
        """The error sets E(t_k) (the value of the ``error_sets`` port)."""
        return self._error_sets

    def get_state_input_port(self):
        """Returns the input port ``state``."""
        return self._state_port

    def get_error_sets_output_port(self):
        """Returns the output port ``error_sets``."""
        return self._error_sets_port

    def get_reachable_set_output_port(self):
        """Returns the output port ``reachable_set``."""
        return self._reachable_set_port

    def get_reachable_tube_output_port(self):
        """Returns the output port ``reachable_tube``."""
        return self._reachable_tube_port

    def CalcErrorSets(self, context: Context, output: AbstractValue) -> None:
        """Writes the (constant) error sets."""
        output.set_value(self._error_sets)

    def CalcReachableSet(self, context: Context, output: AbstractValue) -> None:
        """Writes R(T) of the current state box under U, projected on the positions."""
        output.set_value(self._reachable_positions(context, self._lookahead))

    def CalcReachableTube(self, context: Context, output: AbstractValue) -> None:
        """Writes R(t_k) for the tube's sample times up to T."""
        state = np.asarray(self._state_port.Eval(context), dtype=float)
        output.set_value(self._templates.all(state))

    def _reachable_positions(self, context: Context, time: float):
        state = np.asarray(self._state_port.Eval(context), dtype=float)
        return self._templates.at(state, time)
