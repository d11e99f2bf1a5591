"""The LLFF format: ``poses_bounds.npy`` beside an ``images/`` folder.

``poses_bounds.npy`` holds one row of 17 numbers per image, the images taken in the order of
their sorted file names: a 3x5 matrix flattened row-major, then the near and far depth
bounds. The matrix is ``[R | t | hwf]``: a camera-to-world rotation whose columns are the
camera's [down, right, backwards] axes, the camera centre, and the height, width and focal
length (pixels) of the images the poses were computed at. The cameras are pinhole with the
principal point at the image centre, one focal length for both axes.

The poses become OpenGL camera axes [right, up, backwards] as the LLFF loaders do (the
columns ``[1, -0, 2]``); the world frame is kept (the COLMAP frame LLFF's ``imgs2poses`` ran
in). ``hwf`` is scaled to the images actually read: ``images_N`` folders (LLFF's downscaled
copies) when present for ``downscale`` N, else the full-resolution files box-filtered.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.formats.base import (
    CameraDataset,
    check_downscale,
    check_size,
    choose_downscale,
    default_split,
    image_files,
    image_size,
    pose,
    read_image,
    shrink_image,
)

__all__ = ["read_llff"]

_COLUMNS = 17
_ASPECT_TOLERANCE_PX = 1.0
"""How far (pixels) an image's height may be from ``hwf``'s aspect ratio at its width."""


def _read_rows(source: Path) -> np.ndarray:
    try:
        rows = np.load(source, allow_pickle=False)
    except FileNotFoundError:
        raise NerfreachError(f"poses file {source} does not exist") from None
    except (OSError, ValueError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise NerfreachError(f"poses file {source} is not a readable .npy: {message}") from None
    if rows.ndim != 2 or rows.shape[1] != _COLUMNS or len(rows) == 0:
        raise NerfreachError(
            f"{source}: shape {rows.shape}, expected (N, {_COLUMNS}) (a 3x5 [R | t | hwf] "
            "row-major, then near and far, per image)"
        )
    rows = rows.astype(np.float64)
    if not np.all(np.isfinite(rows)):
        raise NerfreachError(f"{source}: non-finite entries")
    return rows


def _images(folder: Path, source: Path, count: int) -> list[Path]:
    images_dir = folder / "images"
    if not images_dir.is_dir():
        raise NerfreachError(f"{source}: no images/ folder beside it ({images_dir})")
    files = image_files(images_dir)
    if len(files) != count:
        raise NerfreachError(
            f"{source}: {count} pose rows but {len(files)} images in {images_dir}; expected "
            "one row per image (in sorted file-name order)"
        )
    return files


def _prescaled(folder: Path, factor: int, count: int) -> list[Path] | None:
    """LLFF's ``images_<factor>`` copies, when the folder holds one per pose row."""
    copies = folder / f"images_{factor}"
    if factor == 1 or not copies.is_dir():
        return None
    files = image_files(copies)
    return files if len(files) == count else None


def _hwf(matrix: np.ndarray, size: tuple[int, int], source: Path, index: int, path: Path):
    """A row's stated width and focal length, checked against the image's ``size``."""
    stated_height, stated_width, focal = matrix[:, 4]
    if min(stated_width, stated_height, focal) <= 0:
        raise NerfreachError(
            f"{source}: row {index}: hwf {[stated_height, stated_width, focal]} must be "
            "positive (height, width, focal length in pixels)"
        )
    width, height = size
    if abs(width * stated_height / stated_width - height) > _ASPECT_TOLERANCE_PX:
        raise NerfreachError(
            f"{source}: row {index}: hwf says {stated_width:g}x{stated_height:g} pixels but "
            f"image {path.name} is {width}x{height} (another aspect ratio)"
        )
    return stated_width, focal


def _camera_to_world(matrix: np.ndarray) -> np.ndarray:
    """A row's 3x5 ``[down, right, back | centre | hwf]`` as a 4x4 OpenGL camera-to-world
    (columns right, up = -down, back), as the LLFF loaders reorder it."""
    down, right, back, centre = (matrix[:, column] for column in range(4))
    camera_to_world = np.eye(4)
    camera_to_world[:3, :3] = np.stack([right, -down, back], axis=-1)
    camera_to_world[:3, 3] = centre
    return camera_to_world


def read_llff(
    source: Path, downscale: int | None = 1, max_image_side: int | None = None
) -> CameraDataset:
    """Reads an LLFF dataset from its ``poses_bounds.npy``.

    Args:
        source: the ``poses_bounds.npy`` file (``images/`` beside it).
        downscale: an integer factor to shrink the images by (``images_N`` when it holds
            one image per row, else a box filter). None: the smallest factor within
            ``max_image_side``.
        max_image_side: with ``downscale=None``, the cap on the longest side in pixels.

    Returns:
        The dataset (every 8th view held out), pinhole cameras, the bounds as
        ``metadata["near_far"]`` ((N, 2)).

    Raises:
        NerfreachError: one line naming the file: a missing or malformed poses file, a row
            count that differs from the images, a non-rigid pose, images of mixed sizes or
            of another aspect ratio than ``hwf``.
    """
    rows = _read_rows(source)
    count = len(rows)
    files = _images(source.parent, source, count)
    full_width, full_height = image_size(files[0], source, "images[0]")
    if downscale is None:
        downscale = choose_downscale(full_width, full_height, max_image_side)
    check_downscale(full_width, full_height, downscale, source)
    copies = _prescaled(source.parent, downscale, count)
    matrices = rows[:, :15].reshape(count, 3, 5)
    rgbas, poses, intrinsics = [], [], []
    any_alpha = False
    for index, path in enumerate(files):
        width, height = image_size(path, source, f"images[{index}]")
        if (width, height) != (full_width, full_height):
            raise NerfreachError(
                f"{source}: image {path} is {width}x{height} pixels, expected "
                f"{full_width}x{full_height} (mismatched image sizes)"
            )
        stated_width, focal = _hwf(matrices[index], (width, height), source, index, path)
        if copies is None:
            rgba, has_alpha = read_image(path, source, f"images[{index}]")
            rgba = shrink_image(rgba, downscale)
            # The box filter keeps the pixel grid's origin and cuts the remainder.
            scaled_width, scaled_height = width / downscale, height / downscale
        else:  # a resized copy of the whole image
            rgba, has_alpha = read_image(copies[index], source, f"images_{downscale}[{index}]")
            scaled_height, scaled_width = rgba.shape[:2]
        if rgbas:
            check_size(rgba, rgbas[0].shape[1], rgbas[0].shape[0], source, f"image {index}")
        rgbas.append(rgba)
        any_alpha = any_alpha or has_alpha
        intrinsics.append((focal * scaled_width / stated_width, scaled_width, scaled_height))
        poses.append(pose(_camera_to_world(matrices[index]), source, f"row {index}"))
    focal, scaled_width, scaled_height = np.asarray(intrinsics, dtype=np.float64).T
    height, width = rgbas[0].shape[:2]
    train_indices, test_indices = default_split(count)
    return CameraDataset(
        images=np.stack(rgbas).astype(np.float32),
        depths=None,
        camera_to_world=np.stack(poses),
        fx=focal,
        fy=focal.copy(),
        cx=scaled_width / 2.0,
        cy=scaled_height / 2.0,
        width=int(width),
        height=int(height),
        camera_model="PINHOLE",
        train_indices=train_indices,
        test_indices=test_indices,
        source=source,
        downscale=int(downscale),
        full_width=full_width,
        full_height=full_height,
        has_alpha=any_alpha,
        metadata={"near_far": rows[:, 15:17].copy()},
    )
