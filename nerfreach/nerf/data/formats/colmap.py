"""The COLMAP model format: ``cameras``, ``images`` and ``points3D`` (``.bin`` or ``.txt``).

A COLMAP dataset is a folder with the photos in ``images/`` and the sparse model in
``sparse/0`` (COLMAP's layout) or ``colmap/sparse/0`` (nerfstudio's ``ns-process-data``);
the model folder itself may be given. The model is read with ``pycolmap``.

Conventions. COLMAP stores each image's ``cam_from_world`` in OpenCV camera axes (x right,
y down, z forward) and puts the centre of the top-left pixel at (0.5, 0.5), as nerfstudio
does. The camera-to-world pose in OpenGL axes is ``inv([R | t]) @ diag(1, -1, -1, 1)``, the
camera-axis flip of nerfstudio's ``colmap_to_json``. The world frame is COLMAP's (arbitrary
origin, orientation and scale): nerfstudio's extra world-axis swap is not applied, as in
:mod:`nerfreach.nerf.data.poses`, so a model read here and the ``transforms.json`` that ``poses``
writes beside it share one frame, and so do the sparse points.

Lens models: COLMAP's SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV,
OPENCV_FISHEYE and FULL_OPENCV are exactly :mod:`nerfreach.nerf.data.cameras`' models (SIMPLE_RADIAL
and RADIAL are OPENCV with ``k1`` or ``k1 k2`` alone); any other one is an error. Every image
may have its own camera, but all of them must share one image size.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.cameras import DISTORTION_KEYS
from nerfreach.nerf.data.formats.base import (
    CameraDataset,
    check_downscale,
    check_size,
    choose_downscale,
    default_split,
    read_image,
    shrink_image,
)

__all__ = [
    "COLMAP_CAMERA_MODELS",
    "OPENGL_FROM_OPENCV",
    "colmap_camera_to_nerfstudio",
    "colmap_images_folder",
    "find_colmap_model",
    "load_colmap_model",
    "read_colmap",
    "read_colmap_points",
]

COLMAP_CAMERA_MODELS: dict[str, tuple[str, tuple[str, ...]]] = {
    "SIMPLE_PINHOLE": ("PINHOLE", ("f", "cx", "cy")),
    "PINHOLE": ("PINHOLE", ("fx", "fy", "cx", "cy")),
    "SIMPLE_RADIAL": ("OPENCV", ("f", "cx", "cy", "k1")),
    "RADIAL": ("OPENCV", ("f", "cx", "cy", "k1", "k2")),
    "OPENCV": ("OPENCV", ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")),
    "OPENCV_FISHEYE": ("OPENCV_FISHEYE", ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")),
    "FULL_OPENCV": (
        "FULL_OPENCV",
        ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
    ),
}
"""The COLMAP camera models read and written: the nerfstudio model of each, and the order of
COLMAP's parameters."""

OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Right-multiplying a camera-to-world pose flips its camera axes between OpenCV and OpenGL."""

_MODEL_FILES = ("cameras", "images", "points3D")
_MODEL_FOLDERS = (Path("."), Path("sparse/0"), Path("colmap/sparse/0"))
"""Where a dataset folder holds its model, relative to the folder, in the order looked at."""


def colmap_camera_to_nerfstudio(model: str, params, where: str = "colmap") -> dict:
    """A COLMAP camera as nerfstudio intrinsics: ``fl_x fl_y cx cy``, ``camera_model`` and
    the 8 distortion coefficients (``distortion``, in ``DISTORTION_KEYS`` order).

    ``where`` starts the error message of an unsupported model (the file or the command)."""
    if model not in COLMAP_CAMERA_MODELS:
        raise NerfreachError(
            f"{where}: COLMAP camera model {model} is not supported; expected one of "
            f"{', '.join(COLMAP_CAMERA_MODELS)}"
        )
    nerfstudio_model, names = COLMAP_CAMERA_MODELS[model]
    values = dict(zip(names, np.asarray(params, float).tolist(), strict=True))
    if "f" in values:
        values["fx"] = values["fy"] = values.pop("f")
    distortion = np.array([values.get(key, 0.0) for key in DISTORTION_KEYS])
    return {
        "fl_x": values["fx"],
        "fl_y": values["fy"],
        "cx": values["cx"],
        "cy": values["cy"],
        "camera_model": nerfstudio_model,
        "distortion": distortion,
    }


def _model_file(folder: Path, name: str) -> Path | None:
    for suffix in (".bin", ".txt"):
        if (folder / f"{name}{suffix}").is_file():
            return folder / f"{name}{suffix}"
    return None


def _is_model(folder: Path) -> bool:
    return any(_model_file(folder, name) is not None for name in _MODEL_FILES)


def find_colmap_model(folder: Path) -> Path | None:
    """The COLMAP model folder of a dataset folder (itself, ``sparse/0``, ``colmap/sparse/0``),
    or None. A folder holding any of the model files counts, so a missing one is reported."""
    for relative in _MODEL_FOLDERS:
        candidate = folder / relative
        if candidate.is_dir() and _is_model(candidate):
            return candidate
    return None


def colmap_images_folder(model: Path) -> Path:
    """The ``images/`` folder of a model: beside the model or up to three folders above it."""
    model = model.resolve()
    candidates = [model / "images", *(parent / "images" for parent in model.parents[:3])]
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise NerfreachError(
        f"COLMAP model {model}: no images/ folder found beside it (looked in "
        f"{', '.join(str(c) for c in candidates)})"
    )


def load_colmap_model(model: Path):
    """The ``pycolmap.Reconstruction`` of a model folder; the source file to name in errors."""
    import pycolmap

    for name in _MODEL_FILES:
        if _model_file(model, name) is None:
            raise NerfreachError(
                f"COLMAP model {model}: {name}.bin (or {name}.txt) is missing; expected "
                f"{', '.join(_MODEL_FILES)} (.bin or .txt)"
            )
    source = _model_file(model, "images")
    try:
        return pycolmap.Reconstruction(model), source
    except (ValueError, RuntimeError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise NerfreachError(f"COLMAP model {model}: unreadable: {message}") from None


def _world_to_camera(image) -> np.ndarray:
    """An image's 4x4 ``cam_from_world`` (a method in pycolmap 3.12+, a property before)."""
    value = image.cam_from_world
    value = value() if callable(value) else value
    matrix = np.eye(4)
    matrix[:3] = value.matrix()
    return matrix


def _has_pose(image) -> bool:
    return bool(getattr(image, "has_pose", getattr(image, "registered", True)))


def read_colmap_points(reconstruction) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP's ``points3D`` in the order of their ids: (M, 3) positions and (M,) reprojection
    errors in pixels, in the model's world frame (the frame of :func:`read_colmap`'s poses)."""
    points = [point for _, point in sorted(reconstruction.points3D.items())]
    xyz = np.array([point.xyz for point in points], dtype=np.float64).reshape(-1, 3)
    errors = np.array([point.error for point in points], dtype=np.float64).reshape(-1)
    return xyz, errors


def _image_size(images, cameras, source: Path) -> tuple[int, int]:
    """The one image size of the images' cameras."""
    sizes = {(int(cameras[im.camera_id].width), int(cameras[im.camera_id].height)) for im in images}
    if len(sizes) > 1:
        listed = ", ".join(f"{w}x{h}" for w, h in sorted(sizes))
        raise NerfreachError(
            f"{source}: the cameras have different image sizes ({listed}); expected one size"
        )
    return sizes.pop()


def read_colmap(
    model: Path,
    images_dir: Path | None = None,
    downscale: int | None = 1,
    max_image_side: int | None = None,
) -> CameraDataset:
    """Reads a COLMAP model folder and its photos.

    Args:
        model: the folder of ``cameras``, ``images`` and ``points3D`` (``.bin`` or ``.txt``).
        images_dir: the photos, named as in the model (None: :func:`colmap_images_folder`).
        downscale: an integer factor to shrink the images by (a box filter); intrinsics
            follow. None: the smallest factor within ``max_image_side``.
        max_image_side: with ``downscale=None``, the cap on the longest side in pixels.

    Returns:
        The registered images sorted by name (every 8th held out), poses in OpenGL camera
        axes in COLMAP's world frame, and the model's points as ``sparse_points``.

    Raises:
        NerfreachError: one line naming the file: a missing model file, an unreadable model,
            an unsupported camera model, cameras of different image sizes, a photo that is
            missing, unreadable or not the size its camera states.
    """
    reconstruction, source = load_colmap_model(model)
    images_dir = colmap_images_folder(model) if images_dir is None else images_dir
    images = sorted(
        (image for image in reconstruction.images.values() if _has_pose(image)),
        key=lambda image: image.name,
    )
    if not images:
        raise NerfreachError(f"{source}: the model has no registered images")
    cameras = reconstruction.cameras
    full_width, full_height = _image_size(images, cameras, source)
    if downscale is None:
        downscale = choose_downscale(full_width, full_height, max_image_side)
    check_downscale(full_width, full_height, downscale, source)
    camera_file = _model_file(model, "cameras")
    rgbas, poses, intrinsics, models, coefficients = [], [], [], [], []
    any_alpha = False
    for image in images:
        camera = cameras[image.camera_id]
        lens = colmap_camera_to_nerfstudio(
            camera.model.name, camera.params, f"{camera_file}: camera {image.camera_id}"
        )
        field_name = f"image {image.image_id} ({image.name})"
        rgba, has_alpha = read_image(images_dir / image.name, source, field_name)
        check_size(rgba, full_width, full_height, source, f"{field_name} {images_dir / image.name}")
        rgbas.append(shrink_image(rgba, downscale))
        any_alpha = any_alpha or has_alpha
        poses.append(np.linalg.inv(_world_to_camera(image)) @ OPENGL_FROM_OPENCV)
        intrinsics.append([lens["fl_x"], lens["fl_y"], lens["cx"], lens["cy"]])
        models.append(lens["camera_model"])
        coefficients.append(lens["distortion"])
    intrinsics_array = np.asarray(intrinsics, dtype=np.float64) / float(downscale)
    points, errors = read_colmap_points(reconstruction)
    train_indices, test_indices = default_split(len(images))
    return CameraDataset(
        images=np.stack(rgbas).astype(np.float32),
        depths=None,
        camera_to_world=np.stack(poses),
        fx=intrinsics_array[:, 0],
        fy=intrinsics_array[:, 1],
        cx=intrinsics_array[:, 2],
        cy=intrinsics_array[:, 3],
        width=full_width // downscale,
        height=full_height // downscale,
        camera_model=models,
        distortion=np.stack(coefficients),
        train_indices=train_indices,
        test_indices=test_indices,
        source=model,
        downscale=int(downscale),
        full_width=full_width,
        full_height=full_height,
        has_alpha=any_alpha,
        sparse_points=points,
        sparse_errors=errors,
    )
