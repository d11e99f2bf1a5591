"""The arm and its scene as a Drake MultibodyPlant + SceneGraph, and a collision checker on it.

:func:`arm_urdf` writes the :class:`~nerfreach.arm.kinematics.ArmModel` as a URDF string:
one revolute joint per DH row (the joint origin ``RotX(alpha) TransX(a) TransZ(d)`` folded
into ``xyz``/``rpy``, since ``RotZ(q)`` commutes with ``TransZ(d)``), and the collision
spheres as ``<collision>`` spheres of their links (drawn as visuals too). The objects are
registered on the world body as ``Convex`` shapes from their hull vertices.
:func:`build_arm_diagram` returns the ``RobotDiagram`` (Drake's planning-side diagram of a
plant and a scene graph) and :func:`collision_checker` a ``SceneGraphCollisionChecker`` for
IrisZo, with the arm's self-collisions filtered: the project's certificate covers arm-object
contact only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, Convex, GeometrySet
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.planning import RobotDiagram, RobotDiagramBuilder, SceneGraphCollisionChecker

from nerfreach.arm.kinematics import ArmModel
from nerfreach.geometry.polytope import Polytope

__all__ = ["ARM_MODEL_NAME", "arm_urdf", "build_arm_diagram", "collision_checker"]

ARM_MODEL_NAME = "nerfreach_arm"
"""The model instance name of the arm in the plant."""

_COLOURS = ("0.9 0.9 0.92 1", "0.25 0.25 0.28 1")


def arm_urdf(model: ArmModel) -> str:
    """The arm as a URDF string (links ``link0`` .. ``link<n>``, joints ``model.joint_names``)."""
    lines = [f'<robot name="{ARM_MODEL_NAME}">', '  <link name="link0"/>']
    for i, (a, d, alpha) in enumerate(model.dh):
        link = i + 1
        lines.append(f'  <link name="link{link}">')
        lines.append(
            '    <inertial><mass value="1.0"/>'
            '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
        )
        for s in np.flatnonzero(model.sphere_link == link):
            x, y, z = model.sphere_center[s]
            radius = model.sphere_radius[s]
            origin = f'<origin xyz="{x:.6f} {y:.6f} {z:.6f}"/>'
            sphere = f'<geometry><sphere radius="{radius:.6f}"/></geometry>'
            colour = _COLOURS[link % 2]
            lines.append(f'    <collision name="sphere{s}">{origin}{sphere}</collision>')
            lines.append(
                f'    <visual name="sphere{s}">{origin}{sphere}'
                f'<material name="m{link}"><color rgba="{colour}"/></material></visual>'
            )
        lines.append("  </link>")
        xyz = (a, -d * np.sin(alpha), d * np.cos(alpha))
        height = model.base_height if i == 0 else 0.0
        lines.append(
            f'  <joint name="{model.joint_names[i]}" type="revolute">'
            f'<parent link="link{link - 1}"/><child link="link{link}"/>'
            f'<origin xyz="{xyz[0]:.6f} {xyz[1]:.6f} {xyz[2] + height:.6f}" '
            f'rpy="{alpha:.9f} 0 0"/><axis xyz="0 0 1"/>'
            f'<limit lower="{model.lower[i]:.6f}" upper="{model.upper[i]:.6f}" '
            f'effort="100" velocity="2.5"/></joint>'
        )
    lines.append("</robot>")
    return "\n".join(lines)


def build_arm_diagram(
    model: ArmModel, obstacles: Sequence[Polytope]
) -> tuple[RobotDiagram, ModelInstanceIndex]:
    """A RobotDiagram of the arm welded at the origin and the objects fixed in the world.

    Returns:
        The built diagram and the arm's model instance.
    """
    builder = RobotDiagramBuilder(time_step=0.0)
    plant = builder.plant()
    (arm,) = builder.parser().AddModelsFromString(arm_urdf(model), "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("link0", arm))
    world = plant.world_body()
    for index, polytope in enumerate(obstacles):
        shape = Convex(np.asarray(polytope.vertices, float).T, f"object{index}")
        name = f"object{index}"
        plant.RegisterCollisionGeometry(
            world, RigidTransform(), shape, name, CoulombFriction(0.9, 0.8)
        )
        plant.RegisterVisualGeometry(
            world, RigidTransform(), shape, name, np.array([0.8, 0.5, 0.2, 0.6])
        )
    plant.Finalize()
    _filter_self_collisions(builder, plant, arm)
    return builder.Build(), arm


def _filter_self_collisions(builder: RobotDiagramBuilder, plant, arm: ModelInstanceIndex) -> None:
    bodies = [plant.get_body(index) for index in plant.GetBodyIndices(arm)]
    geometries = GeometrySet(
        [g for body in bodies for g in plant.GetCollisionGeometriesForBody(body)]
    )
    manager = builder.scene_graph().collision_filter_manager()
    manager.Apply(CollisionFilterDeclaration().ExcludeWithin(geometries))


def collision_checker(
    diagram: RobotDiagram, arm: ModelInstanceIndex, padding: float = 0.0, edge_step: float = 0.02
) -> SceneGraphCollisionChecker:
    """A collision checker of the arm against the objects, with a workspace ``padding`` (m)."""
    checker = SceneGraphCollisionChecker(
        model=diagram,
        robot_model_instances=[arm],
        edge_step_size=edge_step,
        env_collision_padding=padding,
        self_collision_padding=0.0,
    )
    return checker
