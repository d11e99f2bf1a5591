"""Captures: render a mesh (in a room, on a support) with the capture rig into a dataset.

:func:`capture_dataset` places cameras on a sphere around the mesh and
:func:`capture_dataset_at_poses` at given poses; both render with
:class:`~nerfreach.diagrams.capture_rig.CaptureRig` and write a nerfstudio dataset through
:class:`~nerfreach.nerf.data.formats.nerfstudio_writer.NerfstudioWriter` (a crash leaves no
half-written dataset). Lens distortion is applied to the pinhole renders with OpenCV's
``remap`` (:func:`nerfreach.nerf.data.cameras.distortion_warp`).
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from nerfreach.diagrams.capture_rig import OBJECT_LABEL, CaptureRig
from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_json, atomic_write_text
from nerfreach.nerf.capture.objects import load_mesh, write_obj
from nerfreach.nerf.capture.placements import PLACEMENTS, Placement, plan_placement, write_support
from nerfreach.nerf.capture.room import ROOM_SIZE_FACTOR, write_room
from nerfreach.nerf.capture.views import (
    BACKGROUNDS,
    DEFAULT_FIELD_OF_VIEW_DEG,
    DEFAULT_HEIGHT,
    DEFAULT_VIEWS,
    DEFAULT_WIDTH,
    bounding_sphere,
    camera_distance,
    focal_length_for,
    look_at,
    opengl_to_drake,
    sphere_poses,
)
from nerfreach.nerf.data.cameras import CAMERA_MODELS, DISTORTION_KEYS, distortion_warp
from nerfreach.nerf.data.formats.nerfstudio_writer import NerfstudioWriter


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


_MAX_UNCOLOURED_MATERIALS = 64
_DISTORTION_SUPERSAMPLE = 2


def _obj_has_materials(path: Path) -> bool:
    with open(path, encoding="utf-8", errors="replace") as stream:
        for line in stream:
            if line.startswith("mtllib "):
                return (path.parent / line.split(maxsplit=1)[1].strip()).is_file()
    return False


def _lens(camera_model: str, distortion) -> tuple[str, np.ndarray]:
    """(model, 8 coefficients) from a model name and None / a dict / 8 numbers."""
    if camera_model not in CAMERA_MODELS:
        raise NerfreachError(
            f"capture: camera_model {camera_model!r} is not supported; expected one of "
            f"{', '.join(CAMERA_MODELS)}"
        )
    if distortion is None:
        return camera_model, np.zeros(8)
    if isinstance(distortion, dict):
        unknown = set(distortion) - set(CAMERA_MODELS[camera_model])
        if unknown:
            raise NerfreachError(
                f"capture: distortion {sorted(unknown)} not coefficients of {camera_model} "
                f"(which reads {' '.join(CAMERA_MODELS[camera_model]) or 'none'})"
            )
        values = np.array([float(distortion.get(key, 0.0)) for key in DISTORTION_KEYS])
    else:
        values = np.asarray(distortion, dtype=float).reshape(-1)
        if values.shape != (8,):
            raise NerfreachError(
                f"capture: distortion must have 8 coefficients ({' '.join(DISTORTION_KEYS)}), "
                f"got {values.size}"
            )
    if not np.all(np.isfinite(values)):
        raise NerfreachError(f"capture: distortion coefficients must be finite, got {values}")
    return camera_model, values


def capture_dataset(
    mesh_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    views: int = DEFAULT_VIEWS,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    seed: int = 0,
    radius: float | None = None,
    field_of_view_deg: float = DEFAULT_FIELD_OF_VIEW_DEG,
    background: str | tuple[float, float, float] = (1.0, 1.0, 1.0),
    camera_model: str = "OPENCV",
    distortion=None,
    jpeg_quality: int | None = None,
    progress: bool = True,
    placement: str = "floating",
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
        seed: seeds the jitter of the view directions (and the room's texture).
        radius: the cameras' distance from the centre in metres; default: the distance at
            which the bounding sphere fills 90% of the field of view.
        field_of_view_deg: the field of view across the smaller image dimension.
        background: an RGB colour in [0, 1] or ``"white"`` (RGBA images, depth), or
            ``"room"``: the object inside a textured room (:mod:`nerfreach.nerf.capture.room`),
            RGB images without alpha or depth.
        camera_model: the lens model written (``OPENCV``, ``OPENCV_FISHEYE``, ...).
        distortion: the lens's coefficients: a dict (``{"k1": -0.1, "p1": 1e-3}``) or 8
            numbers in :data:`~nerfreach.nerf.data.cameras.DISTORTION_KEYS` order; the images are
            warped with OpenCV to match. None: no distortion.
        jpeg_quality: save JPEGs of this quality (1..100; images then hold no alpha).
        progress: show a tqdm progress bar over the views.
        placement: with the room, one of :data:`~nerfreach.nerf.capture.placements.PLACEMENTS`:
            the object floating (cameras on the sphere), or on the floor, a table, a
            cushion or against a wall (cameras on the free side's zone); the dataset then
            holds ``placement.json`` (the support's planes in the dataset's frame).

    Returns:
        The path of the written ``transforms.json``.

    Raises:
        NerfreachError: a missing or unreadable mesh, bad sizes, a radius that puts the
            cameras inside the object, a placement without the room, or nothing rendered.
    """
    for name, value in (("views", views), ("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise NerfreachError(f"capture: {name} must be a positive integer, got {value!r}")
    if not 1.0 <= field_of_view_deg <= 170.0:
        raise NerfreachError(
            f"capture: field_of_view_deg must be in [1, 170], got {field_of_view_deg}"
        )
    in_room = isinstance(background, str) and background == "room"
    if placement not in PLACEMENTS:
        raise NerfreachError(
            f"capture: placement must be one of {', '.join(PLACEMENTS)}, got {placement!r}"
        )
    if placement != "floating" and not in_room:
        raise NerfreachError(
            f"capture: placement {placement!r} needs the room background (--background room)"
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
    room = plan = None
    if in_room:
        half = np.asarray(ROOM_SIZE_FACTOR) * distance
        plan = plan_placement(placement, mesh.vertices, distance, half, int(views), seed)
        eyes = centre + distance * plan.directions
        poses = np.stack([look_at(eye, centre) for eye in eyes])
        room = (plan.room_centre, half)
        near, far = plan.clipping_range(eyes, near, 1.1 * (distance + float(np.linalg.norm(half))))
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
        room=room,
        room_seed=seed,
        placement=plan,
        camera_model=camera_model,
        distortion=distortion,
        jpeg_quality=jpeg_quality,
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
    background: str | tuple[float, float, float] = (1.0, 1.0, 1.0),
    room: tuple[np.ndarray, np.ndarray] | None = None,
    room_seed: int = 0,
    placement: Placement | None = None,
    camera_model: str = "OPENCV",
    distortion=None,
    jpeg_quality: int | None = None,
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
        background: an RGB colour, ``"white"``, or ``"room"`` (needs ``room``).
        room: (centre, half extents) of a textured room around the object; with it the
            images are RGB without alpha, and no depth is written.
        room_seed: seeds the room's texture.
        placement: the object's supports (rendered as background, beside the room) and
            the record written as ``placement.json``; None: none.
        camera_model, distortion: the lens (see :func:`capture_dataset`).
        jpeg_quality: save JPEGs of this quality (no alpha).
        test_every: every ``test_every``-th view (0, k, 2k, ...) is held out.
        progress: show a tqdm progress bar.
        extra: more top-level keys for ``transforms.json``.

    Returns:
        The path of the written ``transforms.json``.
    """
    mesh_path = Path(mesh_path)
    poses = np.asarray(camera_to_world, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) == 0:
        raise NerfreachError(f"capture: camera_to_world must be (N, 4, 4), got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise NerfreachError("capture: camera_to_world has non-finite entries")
    if isinstance(background, str):
        if background not in BACKGROUNDS:
            raise NerfreachError(
                f"capture: background must be one of {', '.join(BACKGROUNDS)} or an RGB "
                f"colour, got {background!r}"
            )
        if background == "room" and room is None:
            raise NerfreachError("capture: background 'room' needs the room's box")
        colour = (1.0, 1.0, 1.0)
    else:
        colour = tuple(float(c) for c in background)
    in_room = room is not None
    camera_model, coefficients = _lens(camera_model, distortion)
    cx = width / 2.0 if cx is None else float(cx)
    cy = height / 2.0 if cy is None else float(cy)
    distorted = bool(CAMERA_MODELS[camera_model]) and bool(np.any(coefficients))
    render_width, render_height, render_cx, render_cy = width, height, cx, cy
    warp = None
    render_focal_x, render_focal_y = focal_x, focal_y
    s = 1
    if distorted:
        # With alpha (labels) to resample: render a pinhole image SUPERSAMPLE times finer, so
        # that resampling it moves an edge by at most 1 / (2 SUPERSAMPLE) of a pixel. Colour
        # alone (the room) is resampled bilinearly from a pinhole image of the same scale.
        s = 1 if in_room else _DISTORTION_SUPERSAMPLE
        warp = distortion_warp(width, height, focal_x, focal_y, cx, cy, camera_model, coefficients)
        render_width, render_height = s * warp["pinhole_width"], s * warp["pinhole_height"]
        render_cx, render_cy = s * warp["pinhole_cx"], s * warp["pinhole_cy"]
        render_focal_x, render_focal_y = s * focal_x, s * focal_y
        # map_x is in OpenCV's integer-centre convention: pixel centre u <-> index u - 0.5.
        warp["map_x"] = (s * (warp["map_x"] + 0.5) - 0.5).astype(np.float32)
        warp["map_y"] = (s * (warp["map_y"] + 0.5) - 0.5).astype(np.float32)
    image_format = "png" if jpeg_quality is None else "jpeg"
    out_dir = Path(out_dir)
    with (
        NerfstudioWriter(
            out_dir, width, height, image_format, 95 if jpeg_quality is None else jpeg_quality
        ) as writer,
        tempfile.TemporaryDirectory(prefix="nerfreach_room_") as scratch,
    ):
        render_path, ground_truth = _render_source(mesh_path, writer.temporary_dir)
        background_meshes = []
        if in_room:
            background_meshes.append(
                write_room(Path(scratch) / "room.obj", room[0], room[1], seed=room_seed)
            )
        if placement is not None:
            for support in placement.supports:
                background_meshes.append(
                    write_support(support, Path(scratch) / f"{support.name}.obj")
                )
            atomic_write_json(writer.temporary_dir / "placement.json", placement.to_json())
        rig = CaptureRig(
            render_path,
            [opengl_to_drake(pose) for pose in poses],
            width=render_width,
            height=render_height,
            focal_x=render_focal_x,
            focal_y=render_focal_y,
            center_x=render_cx,
            center_y=render_cy,
            near=near,
            far=far,
            background=colour,
            background_meshes=background_meshes,
        )
        background_bytes = np.round(np.clip(colour, 0.0, 1.0) * 255.0).astype(np.uint8)
        object_pixels = 0
        for index in tqdm(
            range(len(poses)), desc="capture", unit="view", disable=not progress, leave=False
        ):
            view = rig.render(index, depth=not in_room)
            rgba, label, depth = view.rgba, view.label, view.depth
            if warp is not None:
                smooth = rgba.astype(np.float32)
                if s > 1:  # supersampled: a pixel's colour averages its footprint
                    tent = np.array([0.25, 0.5, 0.25], np.float32)
                    smooth = cv2.sepFilter2D(smooth, -1, tent, tent)
                rgba = cv2.remap(
                    smooth, warp["map_x"], warp["map_y"], cv2.INTER_LINEAR, cv2.BORDER_REPLICATE
                )
                rgba = np.clip(np.round(rgba), 0, 255).astype(np.uint8)
                label = cv2.remap(
                    label, warp["map_x"], warp["map_y"], cv2.INTER_NEAREST, cv2.BORDER_REPLICATE
                )
                depth = cv2.remap(
                    depth, warp["map_x"], warp["map_y"], cv2.INTER_NEAREST, cv2.BORDER_CONSTANT
                )
            mask = label == OBJECT_LABEL
            object_pixels += int(mask.sum())
            if in_room:
                writer.add_frame(
                    rgba[..., :3], None, poses[index], focal_x, focal_y, cx, cy,
                    camera_model=camera_model, distortion=coefficients,
                )  # fmt: skip
                continue
            rgba = rgba.copy()
            # The colour render is anti-aliased, the label render is not: background pixels
            # (by label) get the plain background colour, so alpha and colour agree.
            rgba[~mask, :3] = background_bytes
            rgba[..., 3] = np.where(mask, 255, 0).astype(np.uint8)
            image = rgba if jpeg_quality is None else rgba[..., :3]
            writer.add_frame(
                image, np.where(mask, depth, 0.0), poses[index], focal_x, focal_y, cx, cy,
                camera_model=camera_model, distortion=coefficients,
            )  # fmt: skip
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
            "background": "room" if in_room else [float(c) for c in colour],
            **({"placement": placement.name} if placement is not None else {}),
            "mesh_source": str(mesh_path),
            "ground_truth_frame": "mesh (no normalisation)",
            "alpha": not in_room and jpeg_quality is None,
            "depth": not in_room,
            "image_format": image_format,
            **({"jpeg_quality": int(jpeg_quality)} if jpeg_quality is not None else {}),
            **(
                {
                    "room_centre": np.asarray(room[0]).tolist(),
                    "room_half_extents_m": np.asarray(room[1]).tolist(),
                }
                if in_room
                else {}
            ),
            **((extra or {}).get("capture", {})),
        }
        return writer.commit(
            test_indices=test,
            ground_truth_mesh=ground_truth.name,
            extra={**(extra or {}), "capture": settings},
        )
