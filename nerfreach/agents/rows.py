"""The MPC rows that keep the robot clear of every agent's reachable set (DESIGN §6c).

At a tick at time ``t`` with agent measurements taken at ``t_m``, segment ``k`` of the robot's
plan covers ``[t + k h, t + (k+1) h]``, i.e. ``tau in [t - t_m + k h, t - t_m + (k+1) h]``
after the measurement. The agent's obstacle for that segment is the template

    O_jk = {p : d^T p <= c_jk(d), d in D},
    c_jk(d) = T_jk(d) + rho_P(d) + rho_S(-d),

with ``T_jk`` the reachable-position tube of ``nerfreach.agents.reach``, ``P`` the agent's
shape and ``S`` the robot body: ``O_jk`` contains ``Reach_j(segment) (+) P (+) (-S)``, the
robot positions at which the body would meet the agent somewhere on the segment. As in mode
"facets" for static obstacles (``nerfreach.planning.separation``) one facet per agent and
segment is imposed on both segment ends, inflated by the robot's error tube and the chord
margin: ``d^T p_k >= c_jk(d) + rho_tube_k(-d) + eps(d)`` and the same for ``p_{k+1}``. Every
point of the robot's true continuous path on the segment then lies in the closed half-space
``d^T p >= c_jk(d)``, disjoint from the open interior of ``O_jk``: no overlap with the agent
at any time of the segment, whatever the agent does within its bounds.

Confined agents: the last segment uses ``T = rho_Z`` instead (the agent anywhere in Z), so
the plan's rest point, with the hold's envelope in the last tube, lies outside
``Z (+) P (+) (-S)``: the robot can wait there forever. Unconfined agents have no such
set; the rest point is clear only until the horizon ends (passive safety).

The facet of each agent and segment is the one that best separates the reference (the
previous plan, shifted). For a confined agent whose zone lies between the robot and its goal,
the last segment's facet from the reference keeps the plan on the near side; a second
alternative is offered first, with the facet that the goal clears most among those beyond
which a stop is within reach of the horizon, so that a plan may cross or pass the zone when
the agent leaves a way through.

In the MPC the rows are a ``Separation`` strategy (``nerfreach.planning.mpc.strategy``):
an :class:`AgentRows` is the factory that ``MpcProblem(..., extra_separations=[rows])``
calls with the problem's ``RowContext`` (the robot's tube support, chord margins, body), and
it keeps the latest measurements (:meth:`AgentRows.update`) for the :class:`AgentSeparation`
it made.

``predictor="constant_velocity"`` is the common-practice baseline: each agent moves at its
measured velocity, with no measurement error, acceleration or confinement (no guarantee).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from nerfreach.agents.model import AgentModel
from nerfreach.agents.reach import segment_tube_support
from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, axis_directions
from nerfreach.planning.mpc.constraints import TickRows
from nerfreach.planning.mpc.separation import InflatedObstacles, select_separating_facets
from nerfreach.planning.mpc.strategy import Candidate, RowContext, SeparationTick, TickContext

__all__ = ["PREDICTORS", "AgentRecord", "AgentRows", "AgentSeparation"]

PREDICTORS = ("reachable", "constant_velocity")
"""How :class:`AgentRows` predicts the agents: their reachable sets (sound) or their
measured velocity (the baseline)."""


class AgentRows:
    """Separation rows for the agents, one per agent and segment (module docstring).

    Args:
        agents: the agents' declared bounds.
        body: S, the robot body in its own frame.
        goal_point: (3,) where the robot is headed (for the goal-side alternative).
        horizon: N.
        time_step: h (s).
        nominal_acceleration: the robot's nominal acceleration bound per axis (for the reach
            test of the goal-side alternative).
        max_speed: the robot's per-axis speed bound.
        predictor: one of :data:`PREDICTORS`.
        directions: (F, 3) unit template directions (default the 26 of a cube).
    """

    def __init__(
        self,
        agents: Sequence[AgentModel],
        body: Polytope,
        goal_point,
        horizon: int,
        time_step: float,
        nominal_acceleration: float,
        max_speed: float,
        predictor: str = "reachable",
        directions: np.ndarray | None = None,
    ) -> None:
        if predictor not in PREDICTORS:
            raise NerfreachError(f"predictor: expected one of {PREDICTORS}, got {predictor!r}")
        self.agents = list(agents)
        self.goal_point = np.asarray(goal_point, dtype=float).reshape(3)
        self.predictor = predictor
        self.horizon = int(horizon)
        self.time_step = float(time_step)
        self._accel = float(nominal_acceleration)
        self._speed = float(max_speed)
        D = axis_directions(3) if directions is None else np.asarray(directions, dtype=float)
        self.directions = D / np.linalg.norm(D, axis=1, keepdims=True)
        body_reach = np.asarray(body.support(-self.directions), dtype=float)  # rho_S(-d)
        self._shape_terms = np.array(
            [np.asarray(a.shape.support(self.directions), float) + body_reach for a in self.agents]
        ).reshape(len(self.agents), len(self.directions))
        # Shared with the copies of with_predictor: one update reaches them all.
        self._latest: dict = {"states": np.zeros((len(self.agents), 6)), "time": None}

    def with_predictor(self, predictor: str) -> AgentRows:
        """A copy of these rows with another predictor (:data:`PREDICTORS`)."""
        if predictor not in PREDICTORS:
            raise NerfreachError(f"predictor: expected one of {PREDICTORS}, got {predictor!r}")
        other = copy.copy(self)
        other.predictor = predictor
        return other

    def __call__(self, context: RowContext) -> AgentSeparation:
        """The ``Separation`` of these rows for a problem (``extra_separations``)."""
        if context.horizon != self.horizon or abs(context.time_step - self.time_step) > 1e-12:
            raise NerfreachError(
                f"agent rows: built for N = {self.horizon}, h = {self.time_step}; the problem "
                f"has N = {context.horizon}, h = {context.time_step}"
            )
        return AgentSeparation(self, context)

    @property
    def num_rows(self) -> int:
        """Rows per segment: one per agent."""
        return len(self.agents)

    def update(self, measurements, measured_time: float) -> None:
        """Sets the agents' measured states ``(J, 6)`` taken at ``measured_time`` (s)."""
        states = np.asarray(measurements, dtype=float).reshape(len(self.agents), 6)
        if not np.all(np.isfinite(states)):
            raise NerfreachError("agent measurements: expected finite states")
        self._latest["states"] = states.copy()
        self._latest["time"] = float(measured_time)

    def obstacle_offsets(self, time: float) -> np.ndarray:
        """``c_jk(d)`` for the tick at ``time``: (N, J, F) (module docstring)."""
        measured_time = self._latest["time"]
        if measured_time is None:
            raise NerfreachError("agent rows: no agent measurement before the first tick")
        N, h = self.horizon, self.time_step
        lag = float(time) - measured_time
        if lag < -1e-9:
            raise NerfreachError(f"agent rows: measurement at {measured_time} after {time}")
        lag = max(lag, 0.0)
        starts = lag + h * np.arange(N)
        stops = starts + h
        D = self.directions
        offsets = np.empty((N, len(self.agents), len(D)))
        for j, (model, state) in enumerate(zip(self.agents, self._latest["states"], strict=True)):
            if self.predictor == "constant_velocity":
                heights = D @ state[:3]
                rates = D @ state[3:]
                tube = (
                    heights[None, :]
                    + np.maximum(starts[:, None], stops[:, None]) * np.maximum(rates, 0.0)[None, :]
                    + np.minimum(starts[:, None], stops[:, None]) * np.minimum(rates, 0.0)[None, :]
                )
            else:
                tube = segment_tube_support(model, state, starts, stops, D)
                if model.confinement is not None:
                    tube[-1] = model.confinement.support(D)
            offsets[:, j, :] = tube + self._shape_terms[j][None, :]
        return offsets

    def inflated(self, time: float, tube_support, margins) -> InflatedObstacles:
        """The agents' obstacles inflated by the robot's tube and chord margin."""
        D = self.directions
        J, F = len(self.agents), len(D)
        base = self.obstacle_offsets(time)
        robot = np.asarray(tube_support(-D), dtype=float).reshape(self.horizon, F)
        offsets = base + robot[:, None, :] + np.asarray(margins(D), dtype=float)[None, None, :]
        normals = np.broadcast_to(D, (J, F, 3)).copy()
        return InflatedObstacles(normals, offsets, base[0], np.full(J, F))

    def tick_rows(
        self,
        time: float,
        state: np.ndarray,
        reference: np.ndarray,
        tube_support: Callable[[np.ndarray], np.ndarray],
        margins: Callable[[np.ndarray], np.ndarray],
    ) -> list[TickRows]:
        """The agent rows for this tick, as alternatives to try in turn (one or two).

        Args:
            time: the tick's time (s).
            state: (6,) the robot's measured state.
            reference: (N+1, 3) the reference path that picks the facets.
            tube_support: the robot's segment tube support ``(k, 3) -> (N, k)``.
            margins: the chord margin per normal ``(k, 3) -> (k,)``.
        """
        N = self.horizon
        if not self.agents:
            empty = TickRows(np.zeros((N, 0, 3)), np.zeros((N, 0)), np.zeros((N, 0), dtype=int))
            return [empty]
        inflated = self.inflated(time, tube_support, margins)
        selection = select_separating_facets(inflated, reference)
        rows = TickRows(selection.normals.copy(), selection.offsets.copy(), selection.indices)
        if self.predictor != "reachable":
            return [rows]
        crossing = self._goal_side(rows, inflated, state, self.goal_point)
        return [rows] if crossing is None else [crossing, rows]

    def _goal_side(
        self, rows: TickRows, inflated: InflatedObstacles, state, goal_point
    ) -> TickRows | None:
        """``rows`` with the goal-side facet on the last segment of confined agents whose
        inflated zone lies on the straight way to the goal and whose reference facet the goal
        violates: of the facets beyond which a stop is within reach,
        the one the goal clears most, where it clears it more than the reference's; None if
        there is no such agent."""
        D = self.directions
        last = inflated.offsets[-1]  # (J, F)
        goal = np.asarray(goal_point, dtype=float)
        normals, offsets, keys = rows.normals.copy(), rows.offsets.copy(), rows.keys.copy()
        reach = self._reach_bound(np.asarray(state, dtype=float))
        changed = False
        # Facets beyond which some plan can stop within the horizon (a necessary condition).
        heights = D @ np.asarray(state, dtype=float)[:3] + np.array([reach(d) for d in D])
        for j, model in enumerate(self.agents):
            if model.confinement is None:
                continue
            current = int(keys[-1, j])
            if D[current] @ goal >= last[j, current]:
                continue  # the goal is on the plan's side of this agent already
            if not _segment_meets(D, last[j], np.asarray(state, dtype=float)[:3], goal):
                continue  # the zone is not in the way to the goal
            reachable = heights >= last[j]
            if not reachable.any():
                continue
            best = int(np.argmax(np.where(reachable, D @ goal - last[j], -np.inf)))
            if D[best] @ goal - last[j, best] <= D[current] @ goal - last[j, current]:
                continue  # the reference's facet is as good for the goal
            normals[-1, j], offsets[-1, j], keys[-1, j] = D[best], last[j, best], best
            changed = True
        return TickRows(normals, offsets, keys) if changed else None

    def _reach_bound(self, state: np.ndarray) -> Callable[[np.ndarray], float]:
        """``d -> `` an upper bound on ``d^T (p_N - p_0)`` over plans ending at rest (per axis:
        accelerate, cruise at the speed bound, brake)."""
        T, a, cap = self.horizon * self.time_step, self._accel, self._speed
        v0 = np.clip(state[3:], -cap, cap)

        def forward(v: np.ndarray) -> np.ndarray:
            top = np.minimum(cap, (a * T + v) / 2.0)
            top = np.maximum(top, np.maximum(v, 0.0))
            t1, t2 = (top - v) / a, top / a
            cruise = np.maximum(T - t1 - t2, 0.0)
            return (top * top - v * v) / (2.0 * a) + top * top / (2.0 * a) + top * cruise

        plus, minus = forward(v0), forward(-v0)
        return lambda d: float(np.sum(np.where(d > 0, d * plus, -d * minus)))


@dataclass(frozen=True)
class AgentRecord:
    """The agent facets a plan kept to: ``keys`` (N, J) the template direction of each agent
    and segment."""

    keys: np.ndarray

    def shifted(self, shift: int) -> AgentRecord:
        """The record of the plan shifted by ``shift`` steps (the last step repeated)."""
        step = min(max(int(shift), 0), len(self.keys))
        if step == 0:
            return self
        return AgentRecord(np.concatenate([self.keys[step:], np.repeat(self.keys[-1:], step, 0)]))


class AgentSeparation:
    """The agents' rows as a ``Separation`` of one problem (made by :class:`AgentRows`)."""

    def __init__(self, rows: AgentRows, context: RowContext) -> None:
        self.rows = rows
        self._context = context

    def tick(self, context: TickContext) -> SeparationTick:
        """One or two candidates (the goal-side alternative first, module docstring)."""
        alternatives = self.rows.tick_rows(
            context.time,
            context.state,
            context.reference,
            self._context.tube_support,
            self._context.margins,
        )
        return SeparationTick([_candidate(choice) for choice in alternatives])

    def start_violations(self, position: np.ndarray) -> list[str]:
        """None: an agent's rows move with it; a start inside one is refused by the scenario
        (``agents[i].start.position``) and otherwise makes the tick fall back."""
        return []


def _segment_meets(D: np.ndarray, offsets: np.ndarray, start: np.ndarray, stop: np.ndarray):
    """Whether the segment ``[start, stop]`` meets ``{p : D p <= offsets}``."""
    base, slope = offsets - D @ start, D @ (stop - start)  # D (start + t slope) <= offsets
    low, high = 0.0, 1.0
    for b, a in zip(base, slope, strict=True):
        if abs(a) < 1e-12:
            if b < 0.0:
                return False
        elif a > 0.0:
            high = min(high, b / a)
        else:
            low = max(low, b / a)
    return low <= high


def _candidate(rows: TickRows) -> Candidate:
    """A candidate that imposes ``rows``."""

    def build() -> TickRows:
        return rows

    return Candidate(build, AgentRecord(rows.keys))
