"""The certified clearance between the robot and each agent over their continuous motion.

Both move as zero-order-hold double integrators on the same sample times, so their
difference ``q(t) = p_robot(t) - p_agent(t)`` is one too (velocities and held accelerations
subtract). The robot body ``S + p_robot`` meets the agent ``P + p_agent`` exactly when
``S + q`` meets ``P``: the time-varying distance between the two moving sets is the distance
of the body translated by ``q(t)`` to the fixed shape ``P``. So the check of static obstacles,
``nerfreach.planning.safety.verification.check_clearance``, certifies it between the samples
unchanged (exact distances at dense times, and bounds from the relative speed
``|v_robot - v_agent|`` and the relative acceleration between them, bisected until they
clear).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning.safety.verification import ClearanceReport, check_clearance

__all__ = ["AgentClearance", "check_agent_clearance"]


@dataclass(frozen=True)
class AgentClearance:
    """The robot's clearance from every agent.

    Attributes:
        reports: one :class:`ClearanceReport` per agent (its ``per_obstacle_min_m`` has one
            entry).
    """

    reports: tuple[ClearanceReport, ...]

    @property
    def collisions(self) -> int:
        """Collisions with any agent (dense samples and gaps, summed over agents)."""
        return int(sum(report.collisions for report in self.reports))

    @property
    def uncertified_gaps(self) -> int:
        """Gap pieces the certificate could not clear (0: the result is a proof)."""
        return int(sum(report.uncertified_gaps for report in self.reports))

    @property
    def min_clearance_m(self) -> float:
        """The smallest distance to any agent (inf without agents)."""
        return min((r.min_clearance_m for r in self.reports), default=float("inf"))

    @property
    def min_clearance_lower_m(self) -> float:
        """The certified lower bound on that distance over the continuous motion."""
        return min((r.min_clearance_lower_m for r in self.reports), default=float("inf"))

    def to_dict(self) -> dict:
        """JSON-ready summary (``inf`` becomes ``None``)."""

        def finite(value: float):
            return float(value) if np.isfinite(value) else None

        return {
            "agent_collisions": self.collisions,
            "agent_min_clearance_m": finite(self.min_clearance_m),
            "agent_min_clearance_lower_m": finite(self.min_clearance_lower_m),
            "agent_uncertified_gaps": self.uncertified_gaps,
            "per_agent_min_m": [finite(r.min_clearance_m) for r in self.reports],
            "per_agent_collisions": [int(r.collisions) for r in self.reports],
        }


def check_agent_clearance(
    times,
    positions,
    velocities,
    inputs,
    body: Polytope,
    agent_shapes: Sequence[Polytope],
    agent_states,
    agent_inputs,
    dense_factor: int = 10,
) -> AgentClearance:
    """Certified distances from the robot to each agent over the continuous trajectories.

    Args:
        times: (K,) sample times.
        positions, velocities: (K, 3) the robot's states.
        inputs: (K, 3) or (K-1, 3) the robot's applied accelerations on ``[t_k, t_k+1)``.
        body: the robot body S.
        agent_shapes: (J,) the agents' shapes P_j in their frames.
        agent_states: (J, K, 6) the agents' states at the same times.
        agent_inputs: (J, K, 3) or (J, K-1, 3) the agents' accelerations, held likewise.
        dense_factor: dense points per interval.
    """
    states = np.asarray(agent_states, dtype=float)
    accels = np.asarray(agent_inputs, dtype=float)
    shapes = list(agent_shapes)
    K = len(np.asarray(times))
    if states.ndim != 3 or states.shape[0] != len(shapes) or states.shape[1:] != (K, 6):
        raise NerfreachError(f"agent_states: expected ({len(shapes)}, {K}, 6), got {states.shape}")
    robot_inputs = np.asarray(inputs, dtype=float)
    rows = len(robot_inputs)
    if accels.ndim != 3 or accels.shape[0] != len(shapes) or accels.shape[1] < rows:
        raise NerfreachError(
            f"agent_inputs: expected ({len(shapes)}, >= {rows}, 3), got {accels.shape}"
        )
    positions = np.asarray(positions, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    reports = []
    for j, shape in enumerate(shapes):
        reports.append(
            check_clearance(
                times,
                positions - states[j, :, :3],
                velocities - states[j, :, 3:],
                robot_inputs - accels[j, :rows],
                body,
                [shape],
                dense_factor=dense_factor,
            )
        )
    return AgentClearance(tuple(reports))
