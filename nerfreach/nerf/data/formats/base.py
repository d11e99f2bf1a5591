"""Posed images in memory (:class:`CameraDataset`), the checks every reader shares, resampling.

A :class:`CameraDataset` is :class:`~nerfreach.nerf.data.cameras.Cameras` (poses, intrinsics, lens
models) plus the images of those cameras (RGBA, optional z-depth) and the train/test split.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.cameras import Cameras

_ROTATION_TOLERANCE = 1e-3
"""Largest |R^T R - I| entry accepted for a pose's rotation block."""

DEFAULT_TEST_EVERY = 8
"""Without split keys, every 8th view (0, 8, 16, ...) is held out, as in LLFF/Blender practice."""

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
"""The image files a folder of photos holds (case-insensitive)."""


@dataclass(kw_only=True)
class CameraDataset(Cameras):
    """Posed images of one object, in the object's (world) frame.

    The cameras (:class:`~nerfreach.nerf.data.cameras.Cameras`' fields: poses, intrinsics at the
    images' resolution, lens models) plus the images and the split.
    """

    images: np.ndarray
    """(N, H, W, 4) float32 RGBA in [0, 1]; alpha is 1 where the object is (1 everywhere for
    images without alpha or mask)."""
    depths: np.ndarray | None
    """(N, H, W) float32 z-depth in metres (distance along the camera's -z); 0 = unknown."""
    train_indices: np.ndarray
    """Indices of the training views (int64)."""
    test_indices: np.ndarray
    """Indices of the held-out views (int64)."""
    ground_truth_mesh: Path | None = None
    """A mesh of the object in the same frame, when the dataset names one."""
    source: Path = Path(".")
    """The file the dataset was read from (transforms.json, the Blender folder, the COLMAP
    model folder or LLFF's poses_bounds.npy)."""
    downscale: int = 1
    """The factor by which these images are smaller than the dataset's full-resolution files."""
    full_width: int | None = None
    """The width of the full-resolution files (None: ``width``)."""
    full_height: int | None = None
    """The height of the full-resolution files (None: ``height``)."""
    has_alpha: bool = True
    """Whether any view carries a real alpha channel or mask (not just opaque pixels)."""
    sparse_points: np.ndarray | None = None
    """(M, 3) float64 points of the structure from motion (COLMAP's ``points3D``, or
    nerfstudio's ``ply_file_path``), in the same world frame as the poses; None when the
    dataset has none. Free geometry: a depth prior along the views, and the scene's bounds."""
    coverage_masks: np.ndarray | None = None
    """(N, H, W) bool, where the dataset gives masks (nerfstudio's ``mask_path``): the pixels
    any of whose full-resolution pixels the mask marks as the object's. A hull that holds
    the object covers each of them in every view, held-out views too; extraction checks
    that."""
    sparse_errors: np.ndarray | None = None
    """(M,) float64 mean reprojection error of each sparse point in pixels (COLMAP's
    ``error``), when known."""
    metadata: dict = field(default_factory=dict)
    """Keys of the dataset file that are recorded, not applied: instant-ngp's
    ``aabb_scale``, ``scale`` and ``offset``; LLFF's per-view ``near_far`` bounds ((N, 2)
    depths along the view axis)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        self.full_width = self.width if self.full_width is None else int(self.full_width)
        self.full_height = self.height if self.full_height is None else int(self.full_height)

    @property
    def num_views(self) -> int:
        """The number of views N."""
        return int(self.images.shape[0])

    @property
    def cameras(self) -> Cameras:
        """All the views' cameras as a plain :class:`~nerfreach.nerf.data.cameras.Cameras`."""
        return Cameras(**self.camera_fields())

    @property
    def resolution_note(self) -> str:
        """One line saying the resolution in use and where it came from."""
        if self.downscale == 1:
            return f"resolution {self.width}x{self.height} (full)"
        return (
            f"resolution {self.width}x{self.height} (downscale {self.downscale} of "
            f"{self.full_width}x{self.full_height})"
        )


def default_split(count: int) -> tuple[np.ndarray, np.ndarray]:
    """(train, test) indices: every :data:`DEFAULT_TEST_EVERY`-th view held out."""
    indices = np.arange(count)
    if count < 2:
        return indices, np.zeros(0, np.int64)
    test = indices[indices % DEFAULT_TEST_EVERY == 0]
    return np.setdiff1d(indices, test), test


def choose_downscale(width: int, height: int, max_image_side: int | None) -> int:
    """The smallest integer factor that brings the longest side to at most ``max_image_side``."""
    if max_image_side is None:
        return 1
    return max(1, math.ceil(max(width, height) / int(max_image_side)))


def image_files(folder: Path) -> list[Path]:
    """The images (:data:`IMAGE_SUFFIXES`) directly in ``folder``, sorted by file name."""
    return sorted(
        path
        for path in folder.iterdir()
        if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES
    )


# -------------------------------------------------------------------------- field checks


def read_json(path: Path) -> dict:
    """A JSON object from ``path``; errors name the file."""
    try:
        with open(path, encoding="utf-8") as stream:
            data = json.load(stream)
    except FileNotFoundError:
        raise NerfreachError(f"transforms file {path} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        message = str(error).splitlines()[0]
        raise NerfreachError(f"transforms file {path} is not readable JSON: {message}") from None
    if not isinstance(data, dict):
        raise NerfreachError(f"transforms file {path}: expected a JSON object at the top level")
    return data


def frames_of(data: dict, source: Path) -> list[dict]:
    """The ``frames`` list, each with a ``file_path``."""
    frames = data.get("frames")
    if not isinstance(frames, list) or not frames:
        raise NerfreachError(f"{source}: field 'frames' is missing or empty")
    for index, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise NerfreachError(f"{source}: frames[{index}] is not an object")
        if not isinstance(frame.get("file_path"), str) or not frame["file_path"]:
            raise NerfreachError(f"{source}: frames[{index}].file_path is missing")
    return frames


def pose(value, source: Path, field_name: str) -> np.ndarray:
    """Validates a camera-to-world matrix: 4x4 (or 3x4), finite, rigid."""
    try:
        matrix = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise NerfreachError(f"{source}: {field_name} is not a numeric matrix") from None
    if matrix.shape == (3, 4):
        matrix = np.vstack([matrix, [0.0, 0.0, 0.0, 1.0]])
    if matrix.shape != (4, 4):
        raise NerfreachError(
            f"{source}: {field_name} has shape {matrix.shape}, expected 4x4 (or 3x4)"
        )
    if not np.all(np.isfinite(matrix)):
        raise NerfreachError(f"{source}: {field_name} has non-finite entries")
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise NerfreachError(f"{source}: {field_name} last row is not [0, 0, 0, 1]")
    rotation = matrix[:3, :3]
    orthonormality_error = np.max(np.abs(rotation.T @ rotation - np.eye(3)))
    if orthonormality_error > _ROTATION_TOLERANCE or np.linalg.det(rotation) < 0.0:
        raise NerfreachError(
            f"{source}: {field_name} is not a rigid pose (rotation not orthonormal with "
            f"determinant +1; |R^T R - I| = {orthonormality_error:.3g})"
        )
    return matrix


def number(container: dict, key: str, source: Path, where: str) -> float | None:
    """``container[key]`` as a finite float, None when absent."""
    if key not in container:
        return None
    value = container[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise NerfreachError(f"{source}: {where}{key} must be a finite number, got {value!r}")
    return float(value)


def image_size(path: Path, source: Path, field_name: str) -> tuple[int, int]:
    """(width, height) of an image file without decoding it."""
    if not path.is_file():
        raise NerfreachError(f"{source}: {field_name} names {path}, which does not exist")
    try:
        with Image.open(path) as image:
            return image.size
    except (OSError, ValueError) as error:
        message = str(error).splitlines()[0]
        raise NerfreachError(
            f"{source}: {field_name} names {path}, unreadable: {message}"
        ) from None


def read_image(path: Path, source: Path, field_name: str) -> tuple[np.ndarray, bool]:
    """(H, W, 4) float32 RGBA in [0, 1] (alpha 1 for images without alpha), and has-alpha."""
    if not path.is_file():
        raise NerfreachError(f"{source}: {field_name} names {path}, which does not exist")
    try:
        with Image.open(path) as image:
            image.load()
            if image.mode in ("I;16", "I;16B", "I;16L", "I"):
                grey = np.asarray(image, dtype=np.float32) / 65535.0
                rgba = np.dstack([grey, grey, grey, np.ones_like(grey)])
                has_alpha = False
            else:
                has_alpha = image.mode in ("RGBA", "LA", "PA") or "transparency" in image.info
                rgba = np.asarray(image.convert("RGBA"), dtype=np.float32) / 255.0
                if not has_alpha:
                    rgba[..., 3] = 1.0
    except (OSError, ValueError) as error:
        message = str(error).splitlines()[0]
        raise NerfreachError(
            f"{source}: {field_name} names {path}, unreadable: {message}"
        ) from None
    return rgba, has_alpha


def read_depth(path: Path, scale: float, source: Path, field_name: str) -> np.ndarray:
    """(H, W) float32 depth in metres (stored value times ``scale``); 0 = unknown."""
    if not path.is_file():
        raise NerfreachError(f"{source}: {field_name} names {path}, which does not exist")
    try:
        if path.suffix.lower() == ".npy":
            depth = np.load(path).astype(np.float64)
        else:
            with Image.open(path) as image:
                depth = np.asarray(image).astype(np.float64)
    except (OSError, ValueError) as error:
        message = str(error).splitlines()[0]
        raise NerfreachError(
            f"{source}: {field_name} names {path}, unreadable: {message}"
        ) from None
    if depth.ndim == 3:
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise NerfreachError(f"{source}: {field_name} {path} is not a single-channel image")
    depth = depth * scale
    depth[~np.isfinite(depth) | (depth < 0.0)] = 0.0
    return depth.astype(np.float32)


def read_mask(path: Path, source: Path, field_name: str) -> np.ndarray:
    """(H, W) float32 mask, 1 where the stored value is non-zero."""
    if not path.is_file():
        raise NerfreachError(f"{source}: {field_name} names {path}, which does not exist")
    try:
        with Image.open(path) as image:
            mask = np.asarray(image.convert("L"))
    except (OSError, ValueError) as error:
        message = str(error).splitlines()[0]
        raise NerfreachError(
            f"{source}: {field_name} names {path}, unreadable: {message}"
        ) from None
    return (mask > 0).astype(np.float32)


def resolve(base: Path, relative: str) -> Path:
    """``relative`` against ``base`` (absolute paths are kept)."""
    candidate = Path(relative)
    return candidate if candidate.is_absolute() else base / candidate


def normalized(base: Path, relative: str) -> str:
    """A normalised path string, for matching split lists to frames."""
    return os.path.normpath(str(resolve(base, relative)))


def check_size(array: np.ndarray, width: int, height: int, source: Path, what: str) -> None:
    """Errors when ``array`` is not ``height`` x ``width``."""
    if array.shape[0] != height or array.shape[1] != width:
        raise NerfreachError(
            f"{source}: {what} is {array.shape[1]}x{array.shape[0]} pixels, "
            f"expected {width}x{height} (mismatched image sizes)"
        )


# -------------------------------------------------------------------------- resampling


def check_downscale(width: int, height: int, factor: int, source: Path) -> None:
    """Errors when shrinking ``width`` x ``height`` by ``factor`` leaves no pixels."""
    if width // factor < 1 or height // factor < 1:
        raise NerfreachError(f"{source}: downscale {factor} leaves no pixels of {width}x{height}")


def shrink_image(rgba: np.ndarray, factor: int) -> np.ndarray:
    """(H, W, 4) -> (H // f, W // f, 4): box filter on premultiplied colour (edge remainder cut)."""
    if factor == 1:
        return rgba
    height, width = rgba.shape[0] // factor, rgba.shape[1] // factor
    blocks = rgba[: height * factor, : width * factor].reshape(height, factor, width, factor, 4)
    alpha = blocks[..., 3:4]
    alpha_mean = alpha.mean(axis=(1, 3))
    colour = (blocks[..., :3] * alpha).mean(axis=(1, 3)) / np.maximum(alpha_mean, 1e-8)
    plain = blocks[..., :3].mean(axis=(1, 3))
    colour = np.where(alpha_mean > 1e-8, colour, plain)
    return np.concatenate([colour, alpha_mean], axis=-1).astype(np.float32)


def shrink_depth(depth: np.ndarray, factor: int) -> np.ndarray:
    """(H, W) -> (H // f, W // f): block mean where the whole block is known, else 0."""
    if factor == 1:
        return depth
    height, width = depth.shape[0] // factor, depth.shape[1] // factor
    blocks = depth[: height * factor, : width * factor].reshape(height, factor, width, factor)
    valid = np.all(blocks > 0.0, axis=(1, 3))
    return np.where(valid, blocks.mean(axis=(1, 3)), 0.0).astype(np.float32)


def shrink_mask(mask: np.ndarray, factor: int) -> np.ndarray:
    """(H, W) -> (H // f, W // f): the block mean (a fractional coverage)."""
    if factor == 1:
        return mask
    height, width = mask.shape[0] // factor, mask.shape[1] // factor
    blocks = mask[: height * factor, : width * factor].reshape(height, factor, width, factor)
    return blocks.mean(axis=(1, 3)).astype(np.float32)


def downscaled(dataset: CameraDataset, factor: int) -> CameraDataset:
    """The dataset with images shrunk by an integer factor (box filter); intrinsics follow."""
    if factor == 1:
        return dataset
    width, height = dataset.width // factor, dataset.height // factor
    if width < 1 or height < 1:
        raise NerfreachError(
            f"{dataset.source}: downscale {factor} leaves no pixels of "
            f"{dataset.width}x{dataset.height}"
        )
    images = np.stack([shrink_image(image, factor) for image in dataset.images])
    depths = None
    if dataset.depths is not None:
        depths = np.stack([shrink_depth(depth, factor) for depth in dataset.depths])
    coverage = None
    if dataset.coverage_masks is not None:
        coverage = np.stack([shrink_mask(mask, factor) > 0 for mask in dataset.coverage_masks])
    return dataclasses.replace(
        dataset,
        images=images,
        depths=depths,
        coverage_masks=coverage,
        width=width,
        height=height,
        downscale=dataset.downscale * factor,
        **dataset.scaled(factor),
    )
