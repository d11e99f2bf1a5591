"""``AgentVisualizer``: draws each agent and its reachable sets over the horizon in Meshcat.

Every agent's shape moves with it. Every ``every`` control periods the reachable sets of the
latest measurement are drawn for a few segments of the horizon (``Reach_j(segment) (+) P_j``,
the template of :mod:`nerfreach.agents.reach`); in a recording each drawing is its own
object, visible until the next one, so the recording shows the sets evolve. A confinement
box is drawn as its edges.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, Rgba
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, EventStatus, LeafSystem

from nerfreach.agents import AgentModel, segment_tube_support
from nerfreach.geometry import Polytope, axis_directions
from nerfreach.systems.visualizer import polytope_shape

__all__ = ["AgentVisualizer"]

ROOT = "/nerfreach_agents"
AGENT_COLOR = Rgba(0.8, 0.1, 0.6, 0.9)
AGENT_REACH_COLOR = Rgba(0.8, 0.1, 0.6, 0.12)
ZONE_COLOR = Rgba(0.8, 0.1, 0.6, 1.0)


class AgentVisualizer(LeafSystem):
    """Draws the agents (input ``agent_states``, 6J) and their reachable sets (input
    ``measurements``, an ``AgentMeasurements``).

    Args:
        meshcat: the viewer.
        models: the agents' declared bounds.
        period: the control period (s).
        horizon: N, the MPC's steps.
        segments: which segments' sets to draw (default: the middle and the last).
        every: draw the sets every this many periods.
        recording: one object per drawing, animated visibility.
    """

    def __init__(
        self,
        meshcat: Meshcat,
        models: Sequence[AgentModel],
        period: float,
        horizon: int,
        segments: Sequence[int] | None = None,
        every: int = 5,
        recording: bool = True,
    ) -> None:
        super().__init__()
        self._meshcat, self._models = meshcat, list(models)
        self._period, self._horizon = float(period), int(horizon)
        self._segments = list(segments) if segments is not None else [horizon // 2 - 1, horizon - 1]
        self._every, self._recording = max(1, int(every)), bool(recording)
        self._directions = axis_directions(3)
        self._states_port = self.DeclareVectorInputPort("agent_states", 6 * len(self._models))
        self._measurements_port = self.DeclareAbstractInputPort(
            "measurements", AbstractValue.Make(None)
        )
        self.DeclareInitializationPublishEvent(self.DrawScene)
        self.DeclarePeriodicPublishEvent(self._period, 0.0, self.DrawMotion)
        self._visible: list[str] = []

    def get_agent_states_input_port(self):
        """Returns the input port ``agent_states``."""
        return self._states_port

    def get_measurements_input_port(self):
        """Returns the input port ``measurements``."""
        return self._measurements_port

    def reachable_sets(self, measured_states: np.ndarray, lag: float = 0.0) -> list[list[Polytope]]:
        """For each agent, ``Reach_j(segment) (+) P_j`` of the drawn segments (templates)."""
        D, h = self._directions, self._period
        starts = lag + h * np.asarray(self._segments, dtype=float)
        result = []
        for model, state in zip(self._models, measured_states, strict=True):
            tube = segment_tube_support(model, state, starts, starts + h, D)
            shape = np.asarray(model.shape.support(D), dtype=float)
            result.append([Polytope.from_halfspaces(D, row + shape) for row in tube])
        return result

    def DrawScene(self, context: Context) -> EventStatus:
        """Draws the agents' shapes and confinement boxes."""
        meshcat = self._meshcat
        meshcat.Delete(ROOT)
        self._visible = []
        for j, model in enumerate(self._models):
            meshcat.SetObject(f"{ROOT}/{j}/body", polytope_shape(model.shape), AGENT_COLOR)
            zone = model.confinement
            if zone is not None:
                box = Polytope.box(zone.lower, zone.upper + 1e-6)
                vertices = np.asarray(box.vertices, dtype=float)
                edges = box.edges()
                meshcat.SetLineSegments(
                    f"{ROOT}/zones/{j}",
                    vertices[edges[:, 0]].T,
                    vertices[edges[:, 1]].T,
                    1.0,
                    ZONE_COLOR,
                )
        return EventStatus.Succeeded()

    def DrawMotion(self, context: Context) -> EventStatus:
        """Moves the agents; every ``every`` periods draws their reachable sets."""
        meshcat = self._meshcat
        time = context.get_time()
        states = np.asarray(self._states_port.Eval(context), dtype=float).reshape(-1, 6)
        for j, state in enumerate(states):
            meshcat.SetTransform(f"{ROOT}/{j}", RigidTransform(state[:3]), time)
        tick = int(round(time / self._period))
        if tick % self._every or not self._measurements_port.HasValue(context):
            return EventStatus.Succeeded()
        measured = self._measurements_port.Eval(context)
        sets = self.reachable_sets(measured.states, max(0.0, time - measured.time))
        prefix = f"{ROOT}/reach/{tick}" if self._recording else f"{ROOT}/reach"
        if not self._recording:
            meshcat.Delete(prefix)
        drawn = []
        for j, polytopes in enumerate(sets):
            for k, polytope in zip(self._segments, polytopes, strict=True):
                path = f"{prefix}/{j}/{k}"
                meshcat.SetObject(path, polytope_shape(polytope), AGENT_REACH_COLOR)
                drawn.append(path)
        if self._recording:
            if time > 0:
                meshcat.SetProperty(prefix, "visible", False, 0.0)
            meshcat.SetProperty(prefix, "visible", True, time)
            for path in self._visible:
                meshcat.SetProperty(path, "visible", False, time)
            self._visible = [prefix]
        return EventStatus.Succeeded()
