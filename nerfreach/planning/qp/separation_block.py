"""The separation block of the MPC's QP: its fixed sparsity pattern and its inactive rows.

Each segment k has ``R`` separation rows ``a_rk^T p_k >= l_rk`` and ``a_rk^T p_{k+1} >= l_rk``
(the obstacle facets of mode "facets", the region rows of mode "corridor"); the block keeps
one sparsity pattern whatever rows a tick imposes (``nerfreach.planning.qp.program``).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "INACTIVE_ROW_BOUND",
    "drop_repeated_rows",
    "separation_pattern",
]


def separation_pattern(num_rows: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, cols)`` of the separation block's fixed sparsity pattern: row ``2(rN + k) + s``
    holds ``a_rk^T p_{k+s}`` (columns of ``p_{k+s}`` in the raveled ``p`` block), entries in
    ``(r, k, s, d)`` order."""
    r, k, s, d = np.meshgrid(
        np.arange(num_rows), np.arange(horizon), np.arange(2), np.arange(3), indexing="ij"
    )
    rows = (2 * (r * horizon + k) + s).ravel()
    cols = (3 * (k + s) + d).ravel()
    return rows.astype(int), cols.astype(int)


INACTIVE_ROW_BOUND = 1.0e3
"""Mode "corridor", persistent workspace: an inactive separation row (``−inf`` lower bound:
dropped as repeated or unreachable, or padding) goes to OSQP as the zero row ``0 >= −1000``
instead of ``a^T p̃ >= −inf``. The QP is the same (both rows hold everywhere), but every
row stays an inequality from tick to tick: OSQP refactors its KKT matrix whenever a row
switches between free and inequality (its step size changes), which the dropped rows would
do nearly every tick, on top of the refactorization for the new region rows' values. The
MathematicalProgram keeps the rows as given."""


def drop_repeated_rows(
    coefficients: np.ndarray, lower: np.ndarray, num_rows: int, horizon: int
) -> np.ndarray:
    """``lower`` with the weaker of each pair of repeated separation rows made inactive
    (``−inf``).

    Segments k−1 and k both constrain ``p_k``: row ``(r, k−1, s=1)`` is ``a^T p_k >= l`` and
    row ``(r, k, s=0)`` is ``a'^T p_k >= l'``. Where ``a = a'`` (the same facet or region row
    on consecutive segments, the usual case) the larger bound implies the smaller one, so the
    weaker row is dropped from the QP (a tie drops ``(r, k−1, 1)``). The feasible set is
    unchanged and the exact plan check still tests every row; ADMM converges faster without
    the duplicates.

    Args:
        coefficients: the separation coefficients in the pattern's ``(r, k, s, d)`` order.
        lower: ``(2 N R,)`` lower bounds in ``2(rN + k) + s`` order (``−inf``: inactive).
        num_rows: R.
        horizon: N.
    """
    R, N = int(num_rows), int(horizon)
    if N < 2 or R == 0:
        return lower
    normals = coefficients.reshape(R, N, 2, 3)
    bounds = np.array(lower, dtype=float).reshape(R, N, 2)
    same = np.all(normals[:, :-1, 1] == normals[:, 1:, 0], axis=2)  # (R, N−1)
    end, start = bounds[:, :-1, 1], bounds[:, 1:, 0]  # views on p_1..p_{N−1}
    drop_end = same & (end <= start)
    drop_start = same & ~drop_end
    end[drop_end] = -np.inf
    start[drop_start] = -np.inf
    return bounds.ravel()
