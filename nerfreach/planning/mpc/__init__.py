"""The MPC (DESIGN §6, §6b): ``MpcProblem``, one loop over a separation strategy.

``problem`` (the loop), ``condensed_solver`` and ``tick_solver`` (the QP side of a tick: the
condensed QP on an exact solver, or the uncondensed program on OSQP), ``strategy`` (the
``Separation`` protocol and the composite), ``facet_strategy`` and ``corridor_strategy``
(the two modes), the rows they give
(``constraints``, ``separation``, ``region_rows``), the carrot (``carrot``), the goal's point
(``goal_point``), the exact dynamics (``rollout``) and the ``Plan`` a tick returns (``plan``).
"""

from nerfreach.planning.mpc.plan import Plan
from nerfreach.planning.mpc.problem import MpcProblem, default_error_sets

__all__ = [
    "MpcProblem",
    "Plan",
    "default_error_sets",
]
