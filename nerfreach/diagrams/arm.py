"""The arm's Meshcat recording: the scene's plant and scene graph with a MeshcatVisualizer.

The executed joint trajectory of a run (:func:`nerfreach.arm.run.run_arm_scene`) is played
through the diagram of :func:`nerfreach.arm.plant.build_arm_diagram`: at each recorded frame
the plant's positions are set and the visualizer publishes, inside a Meshcat recording, which
:func:`record_arm_run` returns as a self-contained ``StaticHtml()`` page.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.framework import DiagramBuilder

from nerfreach.arm.kinematics import ArmModel
from nerfreach.arm.plant import build_arm_diagram
from nerfreach.diagrams.navigation import make_meshcat
from nerfreach.geometry.polytope import Polytope

__all__ = ["record_arm_run"]


def record_arm_run(
    model: ArmModel,
    obstacles: list[Polytope],
    times: np.ndarray,
    positions: np.ndarray,
    frame_rate: float = 20.0,
) -> str:
    """A Meshcat StaticHtml recording of the arm following ``positions`` (J, n) at ``times``."""
    robot_diagram, _ = build_arm_diagram(model, obstacles)
    builder = DiagramBuilder()
    robot = builder.AddSystem(robot_diagram)
    meshcat = make_meshcat()
    params = MeshcatVisualizerParams()
    params.role = Role.kIllustration
    MeshcatVisualizer.AddToBuilder(
        builder, robot.GetOutputPort("scene_graph_query"), meshcat, params
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant = robot_diagram.plant()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    visualizer = diagram.GetSystems()[-1]
    frames = np.arange(0.0, float(times[-1]) + 1e-9, 1.0 / frame_rate)
    indices = np.minimum(np.searchsorted(times, frames), len(times) - 1)
    meshcat.StartRecording(frame_rate, set_visualizations_while_recording=False)
    for t, index in zip(frames, indices, strict=True):
        context.SetTime(float(t))
        plant.SetPositions(plant_context, positions[index])
        visualizer.ForcedPublish(visualizer.GetMyContextFromRoot(context))
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return meshcat.StaticHtml()
