"""nerfreach.agents: moving obstacles through their reachable sets (DESIGN §6c).

``model`` declares an agent's bounds (shape, acceleration box, speed bound, measurement error
box, optional confinement box Z); ``reach`` bounds its reachable positions over each segment
of a horizon in template directions; ``rows`` turns those sets into the MPC's separation rows
(``AgentRows``, a ``Separation`` factory of ``nerfreach.planning``); ``controllers`` moves an
agent within its bounds (random, constant velocity, patrol, adversarial); ``check`` certifies
the clearance between the robot's and each agent's continuous trajectories. Pure: no Drake
systems.
"""

from nerfreach.agents.controllers import (
    CONTROLLERS,
    AgentPolicy,
    agent_input,
    can_stop_inside,
    filter_input,
    propose,
)
from nerfreach.agents.model import AgentModel, check_agent_start
from nerfreach.agents.reach import position_support, segment_tube_support
from nerfreach.agents.rows import PREDICTORS, AgentRows

__all__ = [
    "CONTROLLERS",
    "PREDICTORS",
    "AgentModel",
    "AgentPolicy",
    "AgentRows",
    "agent_input",
    "can_stop_inside",
    "check_agent_start",
    "filter_input",
    "position_support",
    "propose",
    "segment_tube_support",
]
