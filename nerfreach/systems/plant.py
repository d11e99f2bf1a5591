"""The robot's plant: a double integrator as a Drake ``LinearSystem``, and its actuation error.

State ``x = [p; v]`` (position then velocity of the robot's reference point R in the world
frame W), input the commanded acceleration ``u``. With actuation error the plant takes
``[u; w]`` and applies ``u + w`` (``B = [B B]``), where ``w`` lies in the box ``W``; a
:class:`BoxNoiseSource` supplies a seeded, piecewise-constant ``w`` inside ``W``.

The matrices come from :meth:`nerfreach.reach.LinearSystem.double_integrator`, so the plant
and the reachability core describe the same dynamics.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem
from pydrake.systems.primitives import LinearSystem as DrakeLinearSystem

from nerfreach.errors import NerfreachError
from nerfreach.reach import LinearSystem


def make_double_integrator_plant(
    dimension: int = 3, with_actuation_error: bool = False
) -> DrakeLinearSystem:
    """Returns the double integrator ``x' = A x + B u`` as a Drake ``LinearSystem``.

    The output is the full state (``C = I``, ``D = 0``), so the output port ``y0`` is
    ``[p; v]``.

    Args:
        dimension: number of position axes (3 for the paper's robot).
        with_actuation_error: when true the input port ``u0`` has size ``2 * dimension`` and
            carries ``[u; w]``; the plant applies ``u + w`` (``B = [B B]``).

    Returns:
        The plant, named ``"plant"``.
    """
    if dimension < 1:
        raise NerfreachError(f"dimension: expected a positive integer, got {dimension}")
    model = LinearSystem.double_integrator(dim=dimension)
    input_matrix = np.hstack([model.B, model.B]) if with_actuation_error else model.B
    state_dim = model.A.shape[0]
    plant = DrakeLinearSystem(
        A=model.A,
        B=input_matrix,
        C=np.eye(state_dim),
        D=np.zeros((state_dim, input_matrix.shape[1])),
    )
    plant.set_name("plant")
    return plant


class BoxNoiseSource(LeafSystem):
    """A seeded, piecewise-constant error drawn uniformly inside a box.

    The navigation diagram uses two: the actuation error ``w`` inside ``W`` (output port
    ``actuation_error``) and the measurement error ``n`` inside ``E0`` (``estimation_error``).

    The value is held in discrete state and redrawn every ``period`` seconds (offset 0). The
    draw at tick ``k`` depends only on ``(seed, k)``, so a run is reproducible and a fresh
    context replays the same sequence.

    .. pydrake_system::

        name: BoxNoiseSource
        output_ports:
        - noise

    The output port is named ``port_name`` (default ``noise``).

    Args:
        half_widths: half widths of the box (per axis, >= 0).
        period: seconds between draws (use the control period, so that ``u + w`` is constant
            between control ticks and the executed trajectory is piecewise quadratic).
        seed: the random seed.
        port_name: name of the output port.
    """

    def __init__(
        self,
        half_widths: Sequence[float],
        period: float,
        seed: int = 0,
        port_name: str = "noise",
    ) -> None:
        super().__init__()
        half_widths = np.asarray(half_widths, dtype=float).reshape(-1)
        if not np.all(np.isfinite(half_widths)) or np.any(half_widths < 0):
            raise NerfreachError(
                f"half_widths: expected finite non-negative numbers, got {half_widths.tolist()}"
            )
        if not period > 0:
            raise NerfreachError(f"period: expected a positive number of seconds, got {period}")
        self._half_widths = half_widths
        self._period = float(period)
        self._seed = int(seed)
        size = half_widths.size
        self._noise_index = self.DeclareDiscreteState(size)
        self.DeclareInitializationDiscreteUpdateEvent(self.UpdateNoise)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._period, offset_sec=0.0, update=self.UpdateNoise
        )
        self._noise_port = self.DeclareStateOutputPort(port_name, self._noise_index)

    def get_noise_output_port(self):
        """Returns the output port (size = number of axes)."""
        return self._noise_port

    def draw(self, tick: int) -> np.ndarray:
        """Returns the error held over tick ``tick`` (uniform in the box, seeded)."""
        generator = np.random.default_rng([self._seed, int(tick)])
        return generator.uniform(-self._half_widths, self._half_widths)

    def held_error(self, tick: int, state: np.ndarray | None = None) -> np.ndarray:
        """The error held over tick ``tick`` (:meth:`draw`; the state is not used)."""
        del state
        return self.draw(tick)

    def UpdateNoise(self, context: Context, discrete_state: DiscreteValues) -> None:
        """Draws the error for the tick that starts at the context's time."""
        tick = int(round(context.get_time() / self._period))
        discrete_state.get_mutable_vector(self._noise_index).SetFromVector(self.draw(tick))
