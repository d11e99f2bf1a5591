"""``GuideTracker``: the MPC's target along a guide path (the carrot), and the progress on it.

A controller that tracks a :class:`~nerfreach.planning.paths.guide.GlobalGuide` asks, each tick,
where the MPC's objective should pull: a point a lookahead distance beyond the robot's
progress along the path, or the goal set itself once the rest of the path is within that
distance. The progress (the arc length reached so far) only moves forward, so the carrot
never jumps back where the path passes near itself.

The tracker is pure: the progress is an argument and a result, never a member, so a
Drake system can hold it in its Context (a Simulator reset or a cloned context then starts
from its own progress). Example::

    tracker = GuideTracker(guide, GuideTracker.default_lookahead(settings))
    progress = 0.0
    target, progress = tracker.target(position, progress)   # target None: aim at the goal set
"""

from __future__ import annotations

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.planning.paths.guide import GlobalGuide
from nerfreach.planning.settings import MpcSettings

__all__ = ["GuideTracker"]


class GuideTracker:
    """Carrot and progress along a guide path.

    Args:
        guide: the guide; when its ``success`` is False the tracker never gives a target.
        lookahead: carrot distance along the path (m, >= 0).
    """

    def __init__(self, guide: GlobalGuide, lookahead: float) -> None:
        lookahead = float(lookahead)
        if not np.isfinite(lookahead) or lookahead < 0:
            raise NerfreachError(f"lookahead: expected a finite distance >= 0 m, got {lookahead}")
        self._guide = guide
        self._lookahead = lookahead

    @staticmethod
    def default_lookahead(settings: MpcSettings) -> float:
        """The farthest a plan can end from its start (m): rest to rest, per-axis bounds,
        along a diagonal, ``√3 min(v_max T, (u_max − w_max) T² / 4)`` with ``T = N h``.

        A carrot at this distance stays at the edge of the plan's reach, so the robot keeps
        its speed along the path.
        """
        T = settings.duration
        reach = min(settings.max_speed * T, settings.nominal_acceleration * T * T / 4.0)
        return float(np.sqrt(3.0)) * reach

    @property
    def guide(self) -> GlobalGuide:
        """The guide tracked."""
        return self._guide

    @property
    def lookahead(self) -> float:
        """Carrot distance along the path (m)."""
        return self._lookahead

    @property
    def active(self) -> bool:
        """Whether the guide has a path to track."""
        return bool(self._guide.success)

    def target(self, position: np.ndarray, progress: float) -> tuple[np.ndarray | None, float]:
        """The MPC's target for a robot at ``position`` that has reached ``progress``.

        Args:
            position: ``(3,)`` the robot's position.
            progress: arc length reached so far (m).

        Returns:
            ``(target, progress)``: the carrot (None once the rest of the path is within the
            lookahead, or without a path: the goal set takes over) and the new progress,
            ``max(progress, projection of position)``.
        """
        position = np.asarray(position, dtype=float).reshape(3)
        progress = float(progress)
        guide = self._guide
        if not guide.success:
            return None, progress
        progress = max(progress, guide.project(position))
        if guide.path_length - progress <= self._lookahead:
            return None, progress
        return guide.carrot(position, self._lookahead, progress), progress
