"""nerfreach.planning: the reachable-set MPC (pure: matrices in, plan out).

``MpcProblem`` builds its Drake MathematicalProgram once and updates it in place each tick;
``separation`` holds the per-tick choice of separating facets; ``hold_envelope`` bounds the
position hold that follows a verified plan once fallbacks outlast it; ``verification`` is the
independent clearance check of an executed trajectory.
"""

from nerfreach.planning.mpc import (
    MPC_PRESETS,
    HoldEnvelope,
    MpcProblem,
    MpcSettings,
    Plan,
    hold_envelope,
    hold_input,
    rollout,
)
from nerfreach.planning.separation import (
    InflatedObstacles,
    SeparatingFacets,
    chord_margins,
    inflate_obstacles,
    select_separating_facets,
)

__all__ = [
    "MPC_PRESETS",
    "HoldEnvelope",
    "InflatedObstacles",
    "MpcProblem",
    "MpcSettings",
    "Plan",
    "SeparatingFacets",
    "chord_margins",
    "hold_envelope",
    "hold_input",
    "inflate_obstacles",
    "rollout",
    "select_separating_facets",
]
