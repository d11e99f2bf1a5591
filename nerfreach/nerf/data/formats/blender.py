"""The Blender synthetic format (NeRF's ``nerf_synthetic``): ``transforms_{train,val,test}.json``.

Each split file holds ``camera_angle_x`` (the horizontal field of view in radians) and frames
with a ``file_path`` (without suffix: ``.png`` is added) and a ``transform_matrix``; cameras
are pinhole with the principal point at the image centre.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.formats.base import (
    CameraDataset,
    check_downscale,
    check_size,
    frames_of,
    image_size,
    number,
    pose,
    read_image,
    read_json,
    resolve,
    shrink_image,
)

__all__ = ["blender_resolution", "read_blender"]


def _image_path(folder: Path, frame: dict) -> Path:
    image_path = resolve(folder, frame["file_path"])
    return image_path if image_path.suffix else image_path.with_name(image_path.name + ".png")


def blender_resolution(folder: Path) -> tuple[int, int]:
    """(width, height) of the first training image."""
    source = folder / "transforms_train.json"
    frames = frames_of(read_json(source), source)
    return image_size(_image_path(folder, frames[0]), source, "frames[0].file_path")


def read_blender(folder: Path, downscale: int = 1, include_val: bool = False) -> CameraDataset:
    """Reads a Blender synthetic dataset folder (``val`` as held-out views when asked)."""
    splits = ["train", "test"] + (["val"] if include_val else [])
    images, poses, focals, split_of = [], [], [], []
    width = height = full_width = None
    any_alpha = False
    for split in splits:
        source = folder / f"transforms_{split}.json"
        if split != "train" and not source.is_file():
            continue
        data = read_json(source)
        frames = frames_of(data, source)
        angle_x = number(data, "camera_angle_x", source, "")
        if angle_x is None or not 0.0 < angle_x < np.pi:
            raise NerfreachError(
                f"{source}: camera_angle_x (horizontal field of view in radians) is missing "
                "or out of (0, pi)"
            )
        for index, frame in enumerate(frames):
            image_path = _image_path(folder, frame)
            poses.append(
                pose(frame.get("transform_matrix"), source, f"frames[{index}].transform_matrix")
            )
            rgba, has_alpha = read_image(image_path, source, f"frames[{index}].file_path")
            any_alpha = any_alpha or has_alpha
            if full_width is None:
                full_height, full_width = rgba.shape[:2]
                check_downscale(full_width, full_height, downscale, source)
            check_size(
                rgba, full_width, full_height, source, f"frames[{index}] image {image_path.name}"
            )
            rgba = shrink_image(rgba, downscale)
            if width is None:
                height, width = rgba.shape[:2]
            images.append(rgba)
            focals.append(0.5 * full_width / np.tan(0.5 * angle_x) / downscale)
            split_of.append(split)
    split_array = np.asarray(split_of)
    focal = np.asarray(focals, dtype=np.float64)
    count = len(images)
    return CameraDataset(
        images=np.stack(images).astype(np.float32),
        depths=None,
        camera_to_world=np.stack(poses),
        fx=focal,
        fy=focal.copy(),
        cx=np.full(count, full_width / 2.0 / downscale),
        cy=np.full(count, full_height / 2.0 / downscale),
        width=int(width),
        height=int(height),
        camera_model="PINHOLE",
        train_indices=np.flatnonzero(split_array == "train").astype(np.int64),
        test_indices=np.flatnonzero(split_array != "train").astype(np.int64),
        ground_truth_mesh=None,
        source=folder,
        downscale=int(downscale),
        full_width=full_width,
        full_height=full_height,
        has_alpha=any_alpha,
    )
