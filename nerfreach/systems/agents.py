"""Agents in the diagram: each a double-integrator plant with its own controller, and the
estimator that measures them for the MPC (thin adapters over ``nerfreach.agents``).

::

    plant_j ──x_j──► AgentController_j ──u_j──► plant_j      (robot state ──► controllers)
    plant_0..J-1 ──[x_0; ...]──► AgentEstimator ──measurements──► MpcController, visualizer

Each controller applies :func:`nerfreach.agents.agent_input` (its proposal made admissible
by :func:`nerfreach.agents.filter_input`), so the agent keeps to its declared bounds
(acceleration box, speed, confinement box). The estimator's output is the true states plus
a seeded error inside each agent's measurement box, drawn per control tick; it is computed
from its input (no state), so the MPC's tick at ``t_k`` sees the agents at ``t_k``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from nerfreach.agents import AgentModel, AgentPolicy, agent_input

__all__ = ["AgentController", "AgentEstimator", "AgentMeasurements"]


@dataclass(frozen=True)
class AgentMeasurements:
    """The agents' measured states at one time.

    Attributes:
        time: when they were measured (s).
        states: (J, 6) measured ``[p; v]`` of each agent.
    """

    time: float
    states: np.ndarray


class AgentController(LeafSystem):
    """One agent's controller: a proposal by its policy, made admissible, held for a period.

    .. pydrake_system::

        name: AgentController
        input_ports:
        - agent_state
        - robot_state
        output_ports:
        - acceleration

    Args:
        model: the agent's declared bounds.
        policy: its controller and parameters.
        start: (6,) its start state (the patrol's default waypoints use it).
        period: the control period (s).
    """

    def __init__(
        self, model: AgentModel, policy: AgentPolicy, start: np.ndarray, period: float
    ) -> None:
        super().__init__()
        self._model, self._policy = model, policy
        self._start = np.asarray(start, dtype=float)[:3].copy()
        self._period = float(period)
        self._agent_port = self.DeclareVectorInputPort("agent_state", 6)
        self._robot_port = self.DeclareVectorInputPort("robot_state", 6)
        self._state_index = self.DeclareDiscreteState(4)  # [u; waypoint index]
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._period, offset_sec=0.0, update=self.Update
        )
        self._output = self.DeclareVectorOutputPort("acceleration", 3, self.CalcAcceleration)

    def get_agent_state_input_port(self):
        """Returns the input port ``agent_state``."""
        return self._agent_port

    def get_robot_state_input_port(self):
        """Returns the input port ``robot_state``."""
        return self._robot_port

    def get_acceleration_output_port(self):
        """Returns the output port ``acceleration`` (held over each period)."""
        return self._output

    def Update(self, context: Context, discrete_state: DiscreteValues) -> None:
        """Proposes, filters and holds the acceleration of the period starting now."""
        state = np.asarray(self._agent_port.Eval(context), dtype=float)
        robot = np.asarray(self._robot_port.Eval(context), dtype=float)
        held = context.get_discrete_state(self._state_index).CopyToVector()
        u, waypoint = agent_input(
            self._model,
            self._policy,
            context.get_time(),
            state,
            robot,
            int(held[3]),
            self._start,
            self._period,
        )
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(
            np.concatenate([u, [float(waypoint)]])
        )

    def CalcAcceleration(self, context: Context, output: BasicVector) -> None:
        """The held acceleration."""
        output.SetFromVector(context.get_discrete_state(self._state_index).CopyToVector()[:3])


class AgentEstimator(LeafSystem):
    """The agents' measured states: the true ones plus a seeded error in each error box.

    .. pydrake_system::

        name: AgentEstimator
        input_ports:
        - agent_states
        output_ports:
        - measurements

    ``agent_states`` is ``[x_0; ...; x_J-1]`` (6J); ``measurements`` an
    :class:`AgentMeasurements`. The error of tick ``k`` depends on ``(seed, k)`` only.

    Args:
        models: the agents' declared bounds (their measurement error boxes).
        period: the control period (s): a new error is drawn each period.
        seed: seed of the errors.
        with_error: False measures the true states.
    """

    def __init__(
        self,
        models: Sequence[AgentModel],
        period: float,
        seed: int = 0,
        with_error: bool = True,
    ) -> None:
        super().__init__()
        self._half = np.array([m.measurement_error for m in models]).reshape(len(models), 6)
        if not with_error:
            self._half = np.zeros_like(self._half)
        self._period, self._seed = float(period), int(seed)
        self._states_port = self.DeclareVectorInputPort("agent_states", 6 * len(models))
        self._output = self.DeclareAbstractOutputPort(
            "measurements",
            lambda: AbstractValue.Make(AgentMeasurements(0.0, np.zeros((len(models), 6)))),
            self.CalcMeasurements,
        )

    def get_agent_states_input_port(self):
        """Returns the input port ``agent_states``."""
        return self._states_port

    def get_measurements_output_port(self):
        """Returns the output port ``measurements``."""
        return self._output

    def draw(self, tick: int) -> np.ndarray:
        """The measurement errors of tick ``tick``: (J, 6)."""
        generator = np.random.default_rng([self._seed, int(tick)])
        return generator.uniform(-self._half, self._half)

    def CalcMeasurements(self, context: Context, output) -> None:
        """True states plus this tick's errors."""
        time = context.get_time()
        states = np.asarray(self._states_port.Eval(context), dtype=float).reshape(-1, 6)
        error = self.draw(int(round(time / self._period)))
        output.set_value(AgentMeasurements(float(time), states + error))
