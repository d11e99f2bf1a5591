"""Separation rows that no plan the exact check accepts can meet (mode "corridor"): such a
row set is refused without solving (``nerfreach.planning.qp.program``)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from nerfreach.planning.settings import MpcSettings

__all__ = [
    "unreachable_row",
]


@lru_cache(maxsize=16)
def _reach_terms(
    horizon: int, time_step: float, nominal_acceleration: float, max_speed: float
) -> tuple[np.ndarray, ...]:
    """Per row end (k, s), the point p_j with j = k + s: j h, the box half-widths from the
    inputs, and the speed bound's part that does not depend on v̂_0 (read-only)."""
    N, h = horizon, time_step
    j = (np.arange(N)[:, None] + np.arange(2)[None, :]).reshape(-1, 1).astype(float)
    moved = j >= 1
    terms = (
        j * h,
        0.5 * nominal_acceleration * h * h * j * j,
        np.where(moved, 0.5 * h * max_speed + (j - 1) * h * max_speed, 0.0),
        np.where(moved, 0.5 * h, 0.0),
    )
    for term in terms:
        term.setflags(write=False)
    return terms


def unreachable_row(
    settings: MpcSettings,
    num_rows: int,
    coefficients: np.ndarray,
    lower: np.ndarray,
    state: np.ndarray,
) -> str | None:
    """A description of a separation row that no plan the exact check accepts can meet
    (None: every row is within reach); ``lower`` centred and tightened.

    A checked plan has ``|u_k,i| <= u_max − w_max`` and ``|v_k,i| <= v_max`` (k >= 1) and
    starts at the measured state, so ``p̃_j = p_j − p_0`` lies per axis in
    ``j h v̂_0 ± (u_max − w_max) h² j²/2`` (exact ZOH: ``Σ_{m<j} (j − m − ½) = j²/2``) and
    in ``± (h (|v̂_0,i| + v_max)/2 + (j − 1) h v_max)`` (``p_{m+1} − p_m = h (v_m +
    v_{m+1})/2``). A row ``a^T p̃_j >= l`` whose maximum over that box is below the
    untightened ``l − constraint_tightening`` fails the check for every such plan: such
    an assignment (typically one that enters a region the robot cannot reach in time)
    is refused at once instead of spending OSQP's iterations on an infeasible QP."""
    s = settings
    N, R = s.horizon, int(num_rows)
    jh, half, speed_base, speed_slope = _reach_terms(
        N, s.time_step, s.nominal_acceleration, s.max_speed
    )
    velocity = np.asarray(state[3:], dtype=float)
    middle = jh * velocity  # (2N, 3)
    speed = speed_base + speed_slope * np.abs(velocity)
    low = np.maximum(middle - half, -speed)
    high = np.minimum(middle + half, speed)
    normals = coefficients.reshape(R, 2 * N, 3)
    # max of a^T x over the box [low, high] (per row end): a^T centre + |a|^T half-width
    best = np.einsum("rpd,pd->rp", normals, 0.5 * (low + high))
    best += np.einsum("rpd,pd->rp", np.abs(normals), 0.5 * (high - low))
    gap = best.ravel() - (lower - s.constraint_tightening)
    worst = int(np.argmin(gap))
    if gap[worst] >= 0:
        return None
    r, rest = divmod(worst, 2 * N)
    return f"row {r} of segment {rest // 2} beyond reach by {-gap[worst]:.3g} m"
