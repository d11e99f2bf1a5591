"""Reachable position sets from a moving state by superposition: templates once, translated.

For an LTI system the reachable set from ``x (+) X`` under U is ``Phi(t) x (+) R_X(t)``, with
``R_X(t)`` the reachable set from X alone: the position templates ``Pi R_X(t)`` are computed
once (:func:`nerfreach.reach.template_polytope`) and each query only translates them by
``Pi Phi(t) x``. The ``ReachableSetEstimator`` LeafSystem calls this every tick.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, axis_directions
from nerfreach.geometry.validation import as_float_array, as_time
from nerfreach.reach.sets import Box
from nerfreach.reach.systems import LinearSystem
from nerfreach.reach.templates import template_polytope


@dataclass(frozen=True, eq=False)
class TranslatedTemplates:
    """Position templates ``Pi R_X(t)`` and transitions ``Phi(t)`` at fixed times.

    Make with :func:`translated_templates`.

    Attributes:
        times: (T,) the times (seconds, > 0), in the order given.
        transitions: (T, n, n) ``Phi(t)``.
        templates: the templates ``Pi R_X(t)`` (relative to the state), one per time.
        position_dim: p, the number of leading state coordinates that are positions.
    """

    times: np.ndarray
    transitions: np.ndarray
    templates: tuple[Polytope, ...]
    position_dim: int

    def index_of(self, time: float) -> int:
        """The index of ``time`` among :attr:`times` (to 1e-12 s)."""
        matches = np.flatnonzero(np.abs(self.times - float(time)) <= 1e-12)
        if matches.size == 0:
            raise NerfreachError(f"time: {time} s is not one of {self.times.tolist()}")
        return int(matches[0])

    def at(self, state, time: float) -> Polytope:
        """``Pi (Phi(t) x (+) R_X(t))``: the reachable positions at ``time`` from ``x + X``."""
        index = self.index_of(time)
        x = as_float_array(state, "state", (self.transitions.shape[1],))
        return self.templates[index].translate((self.transitions[index] @ x)[: self.position_dim])

    def all(self, state) -> list[Polytope]:
        """:meth:`at` for every time, in order."""
        x = as_float_array(state, "state", (self.transitions.shape[1],))
        moved = np.einsum("tij,j->ti", self.transitions, x)[:, : self.position_dim]
        return [
            template.translate(offset)
            for template, offset in zip(self.templates, moved, strict=True)
        ]


def translated_templates(
    system: LinearSystem,
    relative_set: Box,
    input_set: Box,
    times: Sequence[float],
    directions: np.ndarray | None = None,
) -> TranslatedTemplates:
    """Position templates of the reachable sets from ``x (+) relative_set``, for any x later.

    Args:
        system: an LTI :class:`LinearSystem` whose first ``n / 2`` states are positions.
        relative_set: X, the initial set relative to the state (for an estimate
            ``x_hat = x + n`` with ``n in E0`` this is ``-E0``).
        input_set: U.
        times: the times (seconds, >= 0).
        directions: (k, p) template normals; default the 3^p - 1 axis/edge/corner ones.

    Returns:
        A :class:`TranslatedTemplates`.
    """
    if not isinstance(system, LinearSystem):
        raise NerfreachError(f"system: expected a LinearSystem, got {type(system).__name__}")
    position_dim = system.state_dim // 2
    if position_dim < 1:
        raise NerfreachError(f"system: expected at least 2 states, got {system.state_dim}")
    D = axis_directions(position_dim) if directions is None else np.asarray(directions, float)
    values = np.array([as_time(t, "times") for t in times], dtype=np.float64)
    templates = tuple(
        template_polytope(system, relative_set, input_set, float(t), D, positions_only=True)
        for t in values
    )
    transitions = np.stack([system.transition(float(t)) for t in values])
    transitions.flags.writeable = False
    values.flags.writeable = False
    return TranslatedTemplates(
        times=values, transitions=transitions, templates=templates, position_dim=position_dim
    )
