"""Capture: render a mesh from cameras on a sphere into a nerfstudio dataset.

The math of the rig lives here (view directions on the sphere, look-at poses, the camera
distance that fits the object in the view, OpenGL <-> Drake camera axes); the Drake
wiring (SceneGraph, RenderEngineVtk, RgbdSensors) lives in :mod:`nerfreach.diagrams.capture`,
imported only when a capture runs.

Camera axes. Drake cameras: x right, y down, z forward (the viewing direction). OpenGL
(nerfstudio, Blender): x right, y up, the camera looks along -z. So
``X_WC_opengl = X_WC_drake @ diag(1, -1, -1, 1)`` (and back: the same matrix).

Pixels. nerfstudio puts the centre of the top-left pixel at (0.5, 0.5): the ray of pixel
(row r, column c) has direction ((c + 0.5 - cx) / fx, -(r + 0.5 - cy) / fy, -1) in OpenGL
camera axes, and a centred camera has ``cx = w / 2``. Drake's ``CameraInfo`` documentation
puts that pixel centre at (0, 0), which would make ``cx = center_x + 0.5``; but Drake 1.51's
``RenderEngineVtk`` renders pixel (r, c) along ((c + 0.5 - center_x) / fx, ...), measured
by ray casting against the mesh (``tests/test_nerf_capture.py``: zero silhouette
mismatches with ``center_x = cx``, about a third of the silhouette off by one pixel with
``center_x = cx - 0.5``). So the rig is given ``center_x = cx``, ``center_y = cy``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_text
from nerfreach.nerf.dataset import NerfstudioWriter
from nerfreach.nerf.objects import load_mesh, write_obj

__all__ = [
    "DEFAULT_FIELD_OF_VIEW_DEG",
    "OPENGL_FROM_DRAKE_CAMERA",
    "bounding_sphere",
    "camera_distance",
    "capture_dataset",
    "capture_dataset_at_poses",
    "focal_length_for",
    "look_at",
    "opengl_to_drake",
    "sphere_directions",
    "sphere_poses",
]

DEFAULT_FIELD_OF_VIEW_DEG = 40.0
"""Field of view across the smaller image dimension."""

DEFAULT_FILL = 0.9
"""The object's bounding sphere spans at most this fraction of the field of view."""

OPENGL_FROM_DRAKE_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])
"""Flips camera y and z: right-multiplying a Drake camera pose gives the OpenGL pose."""

_MAX_UNCOLOURED_MATERIALS = 64


def opengl_to_drake(camera_to_world: np.ndarray) -> np.ndarray:
    """Camera-to-world in OpenGL axes -> Drake camera axes (works both ways; batched)."""
    return np.asarray(camera_to_world, dtype=float) @ OPENGL_FROM_DRAKE_CAMERA


def bounding_sphere(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """A sphere holding every vertex: centre = bounding-box centre, radius = farthest vertex."""
    vertices = np.asarray(vertices, dtype=float)
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    return centre, float(np.max(np.linalg.norm(vertices - centre, axis=1)))


def focal_length_for(width: int, height: int, field_of_view_deg: float) -> float:
    """The focal length (pixels) giving ``field_of_view_deg`` across the smaller dimension."""
    return 0.5 * min(width, height) / math.tan(math.radians(field_of_view_deg) / 2.0)


def camera_distance(object_radius: float, field_of_view_deg: float, fill: float = DEFAULT_FILL):
    """Distance from the object's centre at which its bounding sphere fills ``fill`` of the view.

    A sphere of radius r seen from distance D subtends a half angle asin(r / D); it spans
    ``fill`` of the field of view when asin(r / D) = fill * fov / 2.
    """
    half_angle = fill * math.radians(field_of_view_deg) / 2.0
    return object_radius / math.sin(half_angle)


def sphere_directions(count: int, seed: int = 0, jitter: float = 0.25) -> np.ndarray:
    """(count, 3) unit vectors quasi-uniform on the sphere (the paper's (theta, phi) views).

    A Fibonacci lattice (equal-area bands in z, golden-angle steps in azimuth), each point
    moved by a seeded random fraction ``jitter`` of the lattice spacing, the whole set then
    turned by a seeded random azimuth. Seed 0 and the same count always give the same set.
    """
    if count < 1:
        raise NerfreachError(f"capture: views must be at least 1, got {count}")
    generator = np.random.default_rng(seed)
    index = np.arange(count) + 0.5
    z = 1.0 - 2.0 * index / count
    azimuth = math.pi * (3.0 - math.sqrt(5.0)) * index
    spacing = math.sqrt(4.0 * math.pi / count)  # typical neighbour distance (radians)
    polar = np.arccos(np.clip(z, -1.0, 1.0))
    polar = polar + jitter * spacing * generator.uniform(-0.5, 0.5, count)
    azimuth = azimuth + jitter * spacing * generator.uniform(-0.5, 0.5, count) / np.maximum(
        np.sin(polar), 0.2
    )
    azimuth = azimuth + generator.uniform(0.0, 2.0 * math.pi)
    polar = np.clip(polar, 0.0, math.pi)
    return np.column_stack(
        [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)]
    )


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """The OpenGL camera-to-world pose at ``eye`` looking at ``target`` (image up ~ ``up``)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    if abs(float(np.dot(forward, up))) > 0.999 * np.linalg.norm(up):
        up = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    camera_up = np.cross(right, forward)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, camera_up, -forward, eye
    return pose


def sphere_poses(count: int, centre: np.ndarray, distance: float, seed: int = 0) -> np.ndarray:
    """(count, 4, 4) OpenGL camera-to-world poses on a sphere, all looking at ``centre``."""
    centre = np.asarray(centre, dtype=float)
    return np.stack(
        [look_at(centre + distance * d, centre) for d in sphere_directions(count, seed)]
    )


def _render_source(mesh_path: Path, dataset_dir: Path) -> tuple[Path, Path]:
    """Loads and validates the mesh; writes ``ground_truth.obj`` (+ ``.mtl``) into the dataset.

    Returns the file Drake renders (the original OBJ or glTF when it carries its own
    materials, else the written copy) and the ground-truth path.
    """
    mesh = load_mesh(mesh_path)
    colours = np.asarray(mesh.visual.face_colors)
    if len(np.unique(colours, axis=0)) > _MAX_UNCOLOURED_MATERIALS:
        # Per-face colours from a texture or vertex colours: quantise to a few materials.
        quantised = (colours // 64) * 64 + 32
        quantised[:, 3] = 255
        mesh.visual.face_colors = quantised.astype(np.uint8)
    ground_truth = write_obj(mesh, dataset_dir / "ground_truth.obj")
    suffix = mesh_path.suffix.lower()
    if suffix == ".gltf" or (suffix == ".obj" and _obj_has_materials(mesh_path)):
        return mesh_path, ground_truth
    return ground_truth, ground_truth


def _obj_has_materials(path: Path) -> bool:
    with open(path, encoding="utf-8", errors="replace") as stream:
        for line in stream:
            if line.startswith("mtllib "):
                return (path.parent / line.split(maxsplit=1)[1].strip()).is_file()
    return False


def capture_dataset(
    mesh_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    views: int = 48,
    width: int = 128,
    height: int = 128,
    seed: int = 0,
    radius: float | None = None,
    field_of_view_deg: float = DEFAULT_FIELD_OF_VIEW_DEG,
    background: tuple[float, float, float] = (1.0, 1.0, 1.0),
    progress: bool = True,
) -> Path:
    """Renders ``views`` views of a mesh from a sphere around it into a nerfstudio dataset.

    The cameras sit on a sphere about the centre of the mesh's bounding sphere (in the
    mesh's own frame, which the dataset keeps), on :func:`sphere_directions`, all looking
    at the centre, the image's up towards +z.

    Args:
        mesh_path: a mesh file (OBJ with ``.mtl``, glTF, PLY, STL, GLB, ...).
        out_dir: the dataset folder (created; replaced if it already holds a dataset).
        views: the number of cameras.
        width, height: the image size in pixels.
        seed: seeds the jitter of the view directions.
        radius: the cameras' distance from the centre in metres; default: the distance at
            which the bounding sphere fills 90% of the field of view.
        field_of_view_deg: the field of view across the smaller image dimension.
        background: the RGB background colour in [0, 1] (where alpha is 0).
        progress: show a tqdm progress bar over the views.

    Returns:
        The path of the written ``transforms.json``.

    Raises:
        NerfreachError: a missing or unreadable mesh, bad sizes, a radius that puts the
            cameras inside the object, or nothing rendered.
    """
    for name, value in (("views", views), ("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise NerfreachError(f"capture: {name} must be a positive integer, got {value!r}")
    if not 1.0 <= field_of_view_deg <= 170.0:
        raise NerfreachError(
            f"capture: field_of_view_deg must be in [1, 170], got {field_of_view_deg}"
        )
    mesh = load_mesh(mesh_path)
    centre, object_radius = bounding_sphere(mesh.vertices)
    if object_radius <= 0.0:
        raise NerfreachError(f"mesh file {mesh_path} has zero extent")
    if radius is None:
        distance = camera_distance(object_radius, field_of_view_deg)
    else:
        distance = float(radius)
        if not math.isfinite(distance) or distance <= object_radius:
            raise NerfreachError(
                f"capture: radius {radius} must exceed the mesh's bounding radius "
                f"{object_radius:.4g} m (cameras outside the object)"
            )
    poses = sphere_poses(int(views), centre, distance, seed)
    focal = focal_length_for(int(width), int(height), field_of_view_deg)
    near = max(1e-3, 0.5 * (distance - object_radius))
    far = 2.0 * (distance + object_radius)
    return capture_dataset_at_poses(
        mesh_path,
        out_dir,
        poses,
        width=int(width),
        height=int(height),
        focal_x=focal,
        focal_y=focal,
        near=near,
        far=far,
        background=background,
        progress=progress,
        extra={
            "capture": {
                "views": int(views),
                "seed": int(seed),
                "camera_distance_m": distance,
                "object_centre": centre.tolist(),
                "object_radius_m": object_radius,
                "field_of_view_deg": float(field_of_view_deg),
            }
        },
    )


def capture_dataset_at_poses(
    mesh_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    camera_to_world: np.ndarray,
    width: int,
    height: int,
    focal_x: float,
    focal_y: float,
    near: float,
    far: float,
    cx: float | None = None,
    cy: float | None = None,
    background: tuple[float, float, float] = (1.0, 1.0, 1.0),
    test_every: int = 8,
    progress: bool = True,
    extra: dict | None = None,
) -> Path:
    """Renders a mesh from given OpenGL camera-to-world poses into a nerfstudio dataset.

    Args:
        mesh_path: the mesh file.
        out_dir: the dataset folder.
        camera_to_world: (N, 4, 4) OpenGL camera-to-world poses in the mesh's frame.
        width, height: the image size in pixels.
        focal_x, focal_y: focal lengths in pixels.
        near, far: the clipping and depth range in metres.
        cx, cy: the principal point, nerfstudio convention (default: the image centre).
        background: the RGB background colour.
        test_every: every ``test_every``-th view (0, k, 2k, ...) is held out.
        progress: show a tqdm progress bar.
        extra: more top-level keys for ``transforms.json``.

    Returns:
        The path of the written ``transforms.json``.
    """
    from nerfreach.diagrams.capture import OBJECT_LABEL, CaptureRig

    mesh_path = Path(mesh_path)
    poses = np.asarray(camera_to_world, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) == 0:
        raise NerfreachError(f"capture: camera_to_world must be (N, 4, 4), got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise NerfreachError("capture: camera_to_world has non-finite entries")
    cx = width / 2.0 if cx is None else float(cx)
    cy = height / 2.0 if cy is None else float(cy)
    out_dir = Path(out_dir)
    with NerfstudioWriter(out_dir, width, height) as writer:
        render_path, ground_truth = _render_source(mesh_path, writer.temporary_dir)
        rig = CaptureRig(
            render_path,
            [opengl_to_drake(pose) for pose in poses],
            width=width,
            height=height,
            focal_x=focal_x,
            focal_y=focal_y,
            center_x=cx,
            center_y=cy,
            near=near,
            far=far,
            background=background,
        )
        background_bytes = np.round(np.clip(background, 0.0, 1.0) * 255.0).astype(np.uint8)
        object_pixels = 0
        for index in tqdm(
            range(len(poses)), desc="capture", unit="view", disable=not progress, leave=False
        ):
            view = rig.render(index)
            mask = view.label == OBJECT_LABEL
            object_pixels += int(mask.sum())
            rgba = view.rgba.copy()
            # The colour render is anti-aliased, the label render is not: background pixels
            # (by label) get the plain background colour, so alpha and colour agree.
            rgba[~mask, :3] = background_bytes
            rgba[..., 3] = np.where(mask, 255, 0).astype(np.uint8)
            writer.add_frame(rgba, view.depth, poses[index], focal_x, focal_y, cx, cy)
        if object_pixels == 0:
            raise NerfreachError(
                f"capture of {mesh_path}: nothing rendered (the object is in none of the "
                f"{len(poses)} views)"
            )
        atomic_write_text(writer.temporary_dir / "capture_diagram.dot", rig.graphviz())
        count = len(poses)
        test = [i for i in range(count) if test_every > 0 and i % test_every == 0 and count > 1]
        settings = {
            "renderer": "drake RenderEngineVtk",
            "near_m": float(near),
            "far_m": float(far),
            "background": [float(c) for c in background],
            "mesh_source": str(mesh_path),
            "ground_truth_frame": "mesh (no normalisation)",
            **((extra or {}).get("capture", {})),
        }
        return writer.commit(
            test_indices=test,
            ground_truth_mesh=ground_truth.name,
            extra={**(extra or {}), "capture": settings},
        )
