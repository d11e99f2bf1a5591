"""Camera datasets: read a nerfstudio, instant-ngp, Blender, COLMAP or LLFF dataset.

:func:`load_dataset` finds the format, picks the resolution (``downscale``, or a cap on the
longest side) and returns a :class:`CameraDataset`: posed images with their cameras
(:class:`~nerfreach.nerf.data.cameras.Cameras`: OpenGL camera axes, nerfstudio intrinsics with
pixel centres at integer + 0.5, lens models). The formats live in
:mod:`nerfreach.nerf.data.formats`; their public names are re-exported here.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.formats.base import (
    CameraDataset,
    choose_downscale,
    default_split,
    downscaled,
)
from nerfreach.nerf.data.formats.blender import blender_resolution, read_blender
from nerfreach.nerf.data.formats.colmap import find_colmap_model, read_colmap
from nerfreach.nerf.data.formats.llff import read_llff
from nerfreach.nerf.data.formats.nerfstudio import full_resolution, read_nerfstudio
from nerfreach.nerf.data.formats.nerfstudio_writer import (
    DEPTH_UNIT_SCALE_FACTOR,
    NerfstudioWriter,
    encode_depth_millimetres,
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
    """Reads a dataset in any of the formats :mod:`nerfreach.nerf.data.formats` holds.

    The format is found from ``path``: a folder with ``transforms.json`` is nerfstudio (or
    instant-ngp: its ``aabb_scale``, ``scale``, ``offset`` go to ``metadata``); one with
    ``transforms_train.json`` is Blender; one with a COLMAP model (``sparse/0``,
    ``colmap/sparse/0``, or the model files themselves) is COLMAP; one with
    ``poses_bounds.npy`` is LLFF.

    Args:
        path: a dataset folder, or its ``transforms.json``, a Blender ``transforms_*.json``,
            LLFF's ``poses_bounds.npy``, a COLMAP model folder or one of its files.
        downscale: an integer factor to shrink the images by (nerfstudio's and LLFF's
            ``images_N`` folders when present, else a box filter); intrinsics follow. None:
            the smallest factor that satisfies ``max_image_side`` (1 without a cap).
        include_val: Blender only: also read ``transforms_val.json`` (as held-out views).
        max_image_side: with ``downscale=None``, the cap on the longest side in pixels.
        prescaled: nerfstudio only: True requires the ``images_N`` folder (an error names it
            when missing), False always resamples, None uses it when present.

    Returns:
        The dataset, poses in OpenGL camera axes, in the dataset's own world frame (COLMAP's
        for COLMAP and LLFF); ``downscale``, ``full_width`` and ``full_height`` say how it
        relates to the files; ``sparse_points`` where the dataset has them.

    Raises:
        NerfreachError: one line naming the file and field, for a missing transforms file
            or model file, missing or unreadable images, mismatched image sizes, missing
            intrinsics, unknown camera models, misplaced distortion coefficients, non-finite
            or non-rigid poses, a pose count that differs from the images, bad split keys,
            or a bad or impossible downscale.
    """
    path = Path(path)
    if downscale is not None:
        downscale = _check_factor("downscale", downscale)
    if max_image_side is not None:
        max_image_side = _check_factor("max_image_side", max_image_side)
    kind, target = _locate(path)
    if kind == "colmap":
        return read_colmap(target, None, downscale, max_image_side)
    if kind == "llff":
        return read_llff(target, downscale, max_image_side)
    if kind == "blender":
        if downscale is None:
            width, height = blender_resolution(target)
            downscale = choose_downscale(width, height, max_image_side)
        return read_blender(target, downscale, include_val)
    if downscale is None:
        width, height = full_resolution(target)
        downscale = choose_downscale(width, height, max_image_side)
    return read_nerfstudio(target, downscale, prescaled)


_COLMAP_FILES = tuple(
    f"{name}.{suffix}" for name in ("cameras", "images", "points3D") for suffix in ("bin", "txt")
)


def _locate(path: Path) -> tuple[str, Path]:
    """The format of the dataset at ``path`` and the file or folder its reader takes."""
    if path.is_dir():
        if (path / "transforms.json").is_file():
            return "nerfstudio", path / "transforms.json"
        if (path / "transforms_train.json").is_file():
            return "blender", path
        model = find_colmap_model(path)
        if model is not None:
            return "colmap", model
        if (path / "poses_bounds.npy").is_file():
            return "llff", path / "poses_bounds.npy"
        raise NerfreachError(
            f"dataset folder {path} has no transforms.json (nerfstudio, instant-ngp), "
            "transforms_train.json (Blender), sparse/0 or colmap/sparse/0 (COLMAP) or "
            "poses_bounds.npy (LLFF)"
        )
    if path.is_file():
        if (
            path.name.startswith("transforms_")
            and (path.parent / "transforms_train.json").is_file()
        ):
            return "blender", path.parent
        if path.name == "poses_bounds.npy":
            return "llff", path
        if path.name in _COLMAP_FILES:
            return "colmap", path.parent
        return "nerfstudio", path
    raise NerfreachError(f"dataset {path} does not exist")
