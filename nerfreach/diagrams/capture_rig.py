"""The capture rig: a Drake diagram that renders one mesh from many cameras.

The captures that write its images into nerfstudio datasets live in
:mod:`nerfreach.diagrams.capture`.

The diagram holds a ``SceneGraph`` with a headless ``RenderEngineVtk`` (fixed world lights,
a plain background), the mesh registered as an anchored geometry with perception
properties (a render label; its colours come from the mesh's materials), and one
``RgbdSensor`` per view, each with a colour/label camera and a depth camera that share
one intrinsic model. Each sensor's colour, depth and label ports are evaluated on demand.

Camera poses here are Drake's: ``X_WC`` with camera axes x right, y down, z forward.
The camera math (sphere of views, look-at poses, OpenGL <-> Drake camera axes) lives in
:mod:`nerfreach.nerf.capture.views`.

.. pydrake_system::

    name: CaptureRig (a Diagram)
    output_ports:
    - camera_<k>_rgba (ImageRgba8U), one per view
    - camera_<k>_depth (ImageDepth32F, metres, z-depth)
    - camera_<k>_label (ImageLabel16I)
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    GeometryInstance,
    LightParameter,
    MakeRenderEngineVtk,
    Mesh,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    RenderLabel,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from nerfreach.errors import NerfreachError

RENDERER_NAME = "nerfreach_vtk"
OBJECT_LABEL = 1
"""The render label of the captured object; every other pixel is background."""
ROOM_LABEL = 2
"""The render label of background geometry (the room)."""


@dataclass(frozen=True)
class RenderedView:
    """One camera's images."""

    rgba: np.ndarray
    """(H, W, 4) uint8 colour; alpha is 255 everywhere (as rendered)."""
    depth: np.ndarray
    """(H, W) float32 z-depth in metres; 0 where nothing was hit (or out of range)."""
    label: np.ndarray
    """(H, W) int16 render labels; ``OBJECT_LABEL`` where the object is."""


_KEY_FILL_SIDE = (
    ([-0.3, -0.4, -1.0], 0.75),
    ([0.4, 0.3, 1.0], 0.5),
    ([1.0, -0.6, -0.2], 0.35),
)
_ROOM_FILLS = (([-1.0, 0.5, -0.1], 0.45), ([0.2, 1.0, 0.1], 0.4), ([-0.1, -1.0, 0.1], 0.3))
"""More side lights with a room, so that every wall is lit (the walls face all ways)."""


def _default_lights(room: bool = False) -> list[LightParameter]:
    """Fixed world-frame lights: a key light from above, a fill from below, a side light
    (and three more side lights when a room is rendered).

    Fixed lights make the object's appearance independent of the view (Lambertian
    materials), which is what a radiance field learns most easily.
    """
    lights = []
    for direction, intensity in _KEY_FILL_SIDE + (_ROOM_FILLS if room else ()):
        light = LightParameter()
        light.type = "directional"
        light.frame = "world"
        light.direction = np.asarray(direction, float) / np.linalg.norm(direction)
        light.intensity = intensity
        light.color = Rgba(1.0, 1.0, 1.0, 1.0)
        lights.append(light)
    return lights


class CaptureRig:
    """Builds and holds the capture diagram for one mesh and a list of camera poses.

    Args:
        mesh_path: an OBJ (its ``.mtl`` gives the colours) or glTF file Drake can render.
        camera_poses: the Drake camera poses ``X_WC`` (4x4 arrays or ``RigidTransform``).
        width, height: the image size in pixels.
        focal_x, focal_y: focal lengths in pixels.
        center_x, center_y: the principal point handed to Drake's ``CameraInfo``. Drake 1.51's
            ``RenderEngineVtk`` renders pixel (r, c) along ((c + 0.5 - center_x) / fx, ...),
            so this equals nerfstudio's ``cx`` (see :mod:`nerfreach.nerf.capture.views`).
        near, far: the clipping and depth range in metres.
        background: the RGB clear colour in [0, 1].
        diffuse: a diffuse colour for meshes without materials (None: the mesh's own).
        background_meshes: more meshes (e.g. a textured room) rendered with
            :data:`ROOM_LABEL`, so the object's label still marks only the object.
    """

    def __init__(
        self,
        mesh_path: str | os.PathLike,
        camera_poses: Sequence[np.ndarray | RigidTransform],
        width: int,
        height: int,
        focal_x: float,
        focal_y: float,
        center_x: float,
        center_y: float,
        near: float,
        far: float,
        background: Sequence[float] = (1.0, 1.0, 1.0),
        diffuse: Sequence[float] | None = None,
        background_meshes: Sequence[str | os.PathLike] = (),
    ) -> None:
        mesh_path = Path(mesh_path)
        if not 0.0 < near < far:
            raise NerfreachError(f"capture: need 0 < near < far, got near={near}, far={far}")
        builder = DiagramBuilder()
        scene_graph = builder.AddSystem(SceneGraph())
        scene_graph.set_name("scene_graph")
        params = RenderEngineVtkParams()
        params.default_clear_color = np.asarray(background, float)[:3]
        params.lights = _default_lights(room=bool(background_meshes))
        scene_graph.AddRenderer(RENDERER_NAME, MakeRenderEngineVtk(params))
        source_id = scene_graph.RegisterSource("captured_object")
        instance = GeometryInstance(RigidTransform(), Mesh(str(mesh_path)), "object")
        properties = PerceptionProperties()
        properties.AddProperty("label", "id", RenderLabel(OBJECT_LABEL))
        if diffuse is not None:
            properties.AddProperty("phong", "diffuse", Rgba(*np.asarray(diffuse, float)[:3], 1.0))
        instance.set_perception_properties(properties)
        instances = [(mesh_path, instance)]
        for index, background_path in enumerate(background_meshes):
            room = GeometryInstance(
                RigidTransform(), Mesh(str(background_path)), f"background_{index}"
            )
            room_properties = PerceptionProperties()
            room_properties.AddProperty("label", "id", RenderLabel(ROOM_LABEL))
            room.set_perception_properties(room_properties)
            instances.append((Path(background_path), room))
        for path, geometry in instances:
            try:
                scene_graph.RegisterAnchoredGeometry(source_id, geometry)
            except RuntimeError as error:
                message = str(error).strip()
                first_line = message.splitlines()[0] if message else "error"
                raise NerfreachError(f"mesh file {path} cannot be rendered: {first_line}") from None

        core = RenderCameraCore(
            RENDERER_NAME,
            CameraInfo(
                width=int(width),
                height=int(height),
                focal_x=float(focal_x),
                focal_y=float(focal_y),
                center_x=float(center_x),
                center_y=float(center_y),
            ),
            ClippingRange(near=float(near), far=float(far)),
            RigidTransform(),
        )
        color_camera = ColorRenderCamera(core, show_window=False)
        depth_camera = DepthRenderCamera(core, DepthRange(float(near), float(far)))

        self._sensors: list[RgbdSensor] = []
        for index, pose in enumerate(camera_poses):
            X_WC = pose if isinstance(pose, RigidTransform) else _rigid_transform(pose)
            sensor = builder.AddSystem(
                RgbdSensor(scene_graph.world_frame_id(), X_WC, color_camera, depth_camera)
            )
            sensor.set_name(f"camera_{index}")
            builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
            builder.ExportOutput(sensor.color_image_output_port(), f"camera_{index}_rgba")
            builder.ExportOutput(sensor.depth_image_32F_output_port(), f"camera_{index}_depth")
            builder.ExportOutput(sensor.label_image_output_port(), f"camera_{index}_label")
            self._sensors.append(sensor)
        self._diagram = builder.Build()
        self._diagram.set_name("capture_rig")
        self._context = self._diagram.CreateDefaultContext()

    @property
    def num_views(self) -> int:
        """The number of cameras."""
        return len(self._sensors)

    @property
    def diagram(self):
        """The built Drake ``Diagram``."""
        return self._diagram

    def graphviz(self) -> str:
        """The diagram's Graphviz text."""
        return self._diagram.GetGraphvizString(max_depth=1)

    def render(self, index: int, depth: bool = True) -> RenderedView:
        """Renders camera ``index``: colour, depth (0 = nothing hit; all 0 when ``depth`` is
        false, which skips the depth render) and labels."""
        sensor = self._sensors[index]
        sensor_context = sensor.GetMyContextFromRoot(self._context)
        try:
            color_image = sensor.color_image_output_port().Eval(sensor_context)
            label_image = sensor.label_image_output_port().Eval(sensor_context)
            depth_image = (
                sensor.depth_image_32F_output_port().Eval(sensor_context) if depth else None
            )
        except RuntimeError as error:
            first_line = str(error).strip().splitlines()[0] if str(error).strip() else "error"
            raise NerfreachError(
                f"capture: rendering camera {index} failed: {first_line}"
            ) from None
        rgba = np.array(color_image.data, copy=True)
        label = np.array(label_image.data)[..., 0]
        if depth_image is None:
            z = np.zeros(label.shape, np.float32)
        else:
            z = np.array(depth_image.data, dtype=np.float32)[..., 0]
            z = np.where(np.isfinite(z) & (label == OBJECT_LABEL), z, 0.0)
        return RenderedView(
            rgba=rgba.astype(np.uint8), depth=z.astype(np.float32), label=label.astype(np.int16)
        )


def _rigid_transform(matrix: np.ndarray) -> RigidTransform:
    matrix = np.asarray(matrix, dtype=float)
    return RigidTransform(RotationMatrix(matrix[:3, :3]), matrix[:3, 3])
