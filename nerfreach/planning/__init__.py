"""nerfreach.planning: the reachable-set MPC (pure: matrices in, plan out).

``MpcProblem`` builds its Drake MathematicalProgram once and updates it in place each tick;
``separation`` holds the per-tick choice of separating facets.
"""

from nerfreach.planning.mpc import MPC_PRESETS, MpcProblem, MpcSettings, Plan, rollout
from nerfreach.planning.separation import (
    InflatedObstacles,
    SeparatingFacets,
    chord_margins,
    inflate_obstacles,
    select_separating_facets,
)

__all__ = [
    "MPC_PRESETS",
    "InflatedObstacles",
    "MpcProblem",
    "MpcSettings",
    "Plan",
    "SeparatingFacets",
    "chord_margins",
    "inflate_obstacles",
    "rollout",
    "select_separating_facets",
]
