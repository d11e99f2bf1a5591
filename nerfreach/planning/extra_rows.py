"""Extra separation rows from outside the MPC (moving obstacles, ``nerfreach.agents``).

An :class:`ExtraRowProvider` adds ``num_rows`` separation rows per segment to every tick of
:class:`~nerfreach.planning.MpcProblem`, in either mode, after the mode's own rows (the
obstacle facets or the corridor's region rows). Its rows have the meaning of every
separation row: the plan keeps ``a^T p_k >= offset`` and ``a^T p_{k+1} >= offset`` on segment
k, and the exact check of every answer tests them like the others. It may offer several
alternatives, tried in turn until one gives a verified plan.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from nerfreach.planning.constraints import TickRows

__all__ = ["ExtraRowProvider", "append_rows"]


class ExtraRowProvider(Protocol):
    """What the MPC asks of a provider of extra rows."""

    @property
    def num_rows(self) -> int:
        """Rows per segment (fixed: the QP's sparsity pattern is built once)."""
        ...

    def tick_rows(
        self,
        time: float,
        state: np.ndarray,
        reference: np.ndarray,
        goal_point: np.ndarray,
        tube_support: Callable[[np.ndarray], np.ndarray],
        margins: Callable[[np.ndarray], np.ndarray],
    ) -> list[TickRows]:
        """The rows of the tick at ``time`` (s) from the measured ``state`` (6,), chosen with
        the ``reference`` path (N+1, 3), toward ``goal_point`` (3,), inflated by the robot's
        segment tube ``tube_support`` and chord margin ``margins``: one or more
        alternatives, each ``(N, num_rows)``."""
        ...


def append_rows(rows: TickRows, extra: TickRows) -> TickRows:
    """``rows`` followed by ``extra`` (the columns of one tick's separation block)."""
    return TickRows(
        np.concatenate([rows.normals, extra.normals], axis=1),
        np.concatenate([rows.offsets, extra.offsets], axis=1),
        np.concatenate([rows.keys, extra.keys], axis=1),
    )
