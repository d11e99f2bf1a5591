"""Camera datasets: read a nerfstudio or Blender dataset at a chosen resolution.

:func:`load_dataset` finds the format, picks the resolution (``downscale``, or a cap on the
longest side) and returns a :class:`CameraDataset`: posed images with their cameras
(:class:`~nerfreach.nerf.cameras.Cameras`: OpenGL camera axes, nerfstudio intrinsics with
pixel centres at integer + 0.5, lens models). The formats live in
:mod:`nerfreach.nerf.formats`; their public names are re-exported here.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.formats.base import CameraDataset, default_split, downscaled
from nerfreach.nerf.formats.blender import blender_resolution, read_blender
from nerfreach.nerf.formats.nerfstudio import (
    DEPTH_UNIT_SCALE_FACTOR,
    NerfstudioWriter,
    encode_depth_millimetres,
    full_resolution,
    read_nerfstudio,
    write_nerfstudio_dataset,
)

__all__ = [
    "DEFAULT_MAX_IMAGE_SIDE",
    "DEPTH_UNIT_SCALE_FACTOR",
    "CameraDataset",
    "NerfstudioWriter",
    "choose_downscale",
    "default_split",
    "downscaled",
    "encode_depth_millimetres",
    "load_dataset",
    "write_nerfstudio_dataset",
]

DEFAULT_MAX_IMAGE_SIDE = 400
"""The training resolution's default cap on the longest image side, in pixels."""


def choose_downscale(width: int, height: int, max_image_side: int | None) -> int:
    """The smallest integer factor that brings the longest side to at most ``max_image_side``."""
    if max_image_side is None:
        return 1
    return max(1, math.ceil(max(width, height) / int(max_image_side)))


def _check_factor(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise NerfreachError(f"load_dataset: {name} must be a positive integer, got {value!r}")
    return int(value)


def load_dataset(
    path: str | os.PathLike,
    *,
    downscale: int | None = 1,
    include_val: bool = False,
    max_image_side: int | None = None,
    prescaled: bool | None = None,
) -> CameraDataset:
    """Reads a nerfstudio dataset (``transforms.json``) or a Blender synthetic dataset.

    Args:
        path: a nerfstudio ``transforms.json`` or its folder, or a Blender dataset folder
            (with ``transforms_train.json``, ``transforms_test.json``, ...) or one of its
            ``transforms_*.json`` files.
        downscale: an integer factor to shrink the images by (nerfstudio's ``images_N``
            folders when present, else a box filter); intrinsics follow. None: the
            smallest factor that satisfies ``max_image_side`` (1 without a cap).
        include_val: Blender only: also read ``transforms_val.json`` (as held-out views).
        max_image_side: with ``downscale=None``, the cap on the longest side in pixels.
        prescaled: nerfstudio only: True requires the ``images_N`` folder (an error names it
            when missing), False always resamples, None uses it when present.

    Returns:
        The dataset, poses in OpenGL camera axes, in the dataset's own world frame;
        ``downscale``, ``full_width`` and ``full_height`` say how it relates to the files.

    Raises:
        NerfreachError: one line naming the file and field, for a missing transforms file,
            missing or unreadable images, mismatched image sizes, missing intrinsics,
            unknown camera models, misplaced distortion coefficients, non-finite or
            non-rigid poses, bad split keys, or a bad or impossible downscale.
    """
    path = Path(path)
    if downscale is not None:
        downscale = _check_factor("downscale", downscale)
    if max_image_side is not None:
        max_image_side = _check_factor("max_image_side", max_image_side)
    kind, target = _locate(path)
    if kind == "blender":
        if downscale is None:
            width, height = blender_resolution(target)
            downscale = choose_downscale(width, height, max_image_side)
        return read_blender(target, downscale, include_val)
    if downscale is None:
        width, height = full_resolution(target)
        downscale = choose_downscale(width, height, max_image_side)
    return read_nerfstudio(target, downscale, prescaled)


def _locate(path: Path) -> tuple[str, Path]:
    if path.is_dir():
        if (path / "transforms.json").is_file():
            return "nerfstudio", path / "transforms.json"
        if (path / "transforms_train.json").is_file():
            return "blender", path
        raise NerfreachError(
            f"dataset folder {path} has no transforms.json (nerfstudio) or "
            "transforms_train.json (Blender)"
        )
    if path.is_file():
        if (
            path.name.startswith("transforms_")
            and (path.parent / "transforms_train.json").is_file()
        ):
            return "blender", path.parent
        return "nerfstudio", path
    raise NerfreachError(f"dataset {path} does not exist")
