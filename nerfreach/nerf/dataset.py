"""Camera datasets: the nerfstudio and Blender formats, read into one in-memory form.

A :class:`CameraDataset` holds posed RGBA images (and optional z-depth) of one object.
Poses are camera-to-world in OpenGL camera axes (x right, y up, the camera looks along -z),
as both nerfstudio and the Blender synthetic datasets store them. Intrinsics follow
nerfstudio: a pixel's centre is at integer + 0.5, so a camera whose optical axis passes
through the middle of a ``w`` x ``h`` image has ``cx = w / 2``, ``cy = h / 2``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_json, atomic_write_text


@dataclass
class CameraDataset:
    """Posed images of one object, in the object's (world) frame.

    The projection of a world point ``p_W`` into view ``i``: ``p_C = inv(camera_to_world[i])
    @ [p_W, 1]`` (OpenGL axes), ``u = fx * p_C.x / (-p_C.z) + cx``, ``v = -fy * p_C.y /
    (-p_C.z) + cy``; the pixel with row ``r`` and column ``c`` covers ``[c, c + 1) x [r, r + 1)``.
    """

    images: np.ndarray
    """(N, H, W, 4) float32 RGBA in [0, 1]; alpha is 1 where the object is."""
    depths: np.ndarray | None
    """(N, H, W) float32 z-depth in metres (distance along the camera's -z); 0 = unknown."""
    camera_to_world: np.ndarray
    """(N, 4, 4) float64 camera-to-world poses, OpenGL camera axes."""
    fx: np.ndarray
    """(N,) focal lengths in pixels along x."""
    fy: np.ndarray
    """(N,) focal lengths in pixels along y."""
    cx: np.ndarray
    """(N,) principal points in pixels along x (pixel centres at integer + 0.5)."""
    cy: np.ndarray
    """(N,) principal points in pixels along y."""
    width: int
    """Image width in pixels."""
    height: int
    """Image height in pixels."""
    train_indices: np.ndarray
    """Indices of the training views (int64)."""
    test_indices: np.ndarray
    """Indices of the held-out views (int64)."""
    ground_truth_mesh: Path | None = None
    """A mesh of the object in the same frame, when the dataset names one."""
    source: Path = Path(".")
    """The file the dataset was read from (transforms.json or the Blender folder)."""

    @property
    def num_views(self) -> int:
        """The number of views N."""
        return int(self.images.shape[0])


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------

_ROTATION_TOLERANCE = 1e-3
"""Largest |R^T R - I| entry accepted for a pose's rotation block."""

_DEFAULT_TEST_EVERY = 8
"""Without split keys, every 8th view (0, 8, 16, ...) is held out, as in LLFF/Blender practice."""


def load_dataset(
    path: str | os.PathLike, *, downscale: int = 1, include_val: bool = False
) -> CameraDataset:
    """Reads a nerfstudio dataset (``transforms.json``) or a Blender synthetic dataset.

    Args:
        path: a nerfstudio ``transforms.json`` or its folder, or a Blender dataset folder
            (with ``transforms_train.json``, ``transforms_test.json``, ...) or one of its
            ``transforms_*.json`` files.
        downscale: an integer factor to shrink the images by (box filter); intrinsics follow.
        include_val: Blender only: also read ``transforms_val.json`` (as held-out views).

    Returns:
        The dataset, poses in OpenGL camera axes, in the dataset's own world frame.

    Raises:
        NerfreachError: one line naming the file and field, for a missing transforms file,
            missing or unreadable images, mismatched image sizes, missing intrinsics,
            non-finite or non-rigid poses, or bad split keys.
    """
    path = Path(path)
    if not isinstance(downscale, int | np.integer) or downscale < 1:
        raise NerfreachError(f"load_dataset: downscale must be a positive integer, got {downscale}")
    if path.is_dir():
        if (path / "transforms.json").is_file():
            return _load_nerfstudio(path / "transforms.json", int(downscale))
        if (path / "transforms_train.json").is_file():
            return _load_blender(path, int(downscale), include_val)
        raise NerfreachError(
            f"dataset folder {path} has no transforms.json (nerfstudio) or "
            "transforms_train.json (Blender)"
        )
    if path.is_file():
        if (
            path.name.startswith("transforms_")
            and (path.parent / "transforms_train.json").is_file()
        ):
            return _load_blender(path.parent, int(downscale), include_val)
        return _load_nerfstudio(path, int(downscale))
    raise NerfreachError(f"dataset {path} does not exist")


def _read_json(path: Path) -> dict:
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


def _frames_of(data: dict, source: Path) -> list[dict]:
    frames = data.get("frames")
    if not isinstance(frames, list) or not frames:
        raise NerfreachError(f"{source}: field 'frames' is missing or empty")
    for index, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise NerfreachError(f"{source}: frames[{index}] is not an object")
        if not isinstance(frame.get("file_path"), str) or not frame["file_path"]:
            raise NerfreachError(f"{source}: frames[{index}].file_path is missing")
    return frames


def _pose(value, source: Path, field_name: str) -> np.ndarray:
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


def _number(container: dict, key: str, source: Path, where: str) -> float | None:
    if key not in container:
        return None
    value = container[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise NerfreachError(f"{source}: {where}{key} must be a finite number, got {value!r}")
    return float(value)


def _read_image(path: Path, source: Path, field_name: str) -> np.ndarray:
    """(H, W, 4) float32 RGBA in [0, 1]; alpha 1 for images without alpha."""
    if not path.is_file():
        raise NerfreachError(f"{source}: {field_name} names {path}, which does not exist")
    try:
        with Image.open(path) as image:
            image.load()
            if image.mode in ("I;16", "I;16B", "I;16L", "I"):
                grey = np.asarray(image, dtype=np.float32) / 65535.0
                rgba = np.dstack([grey, grey, grey, np.ones_like(grey)])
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
    return rgba


def _read_depth(path: Path, scale: float, source: Path, field_name: str) -> np.ndarray:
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


def _read_mask(path: Path, source: Path, field_name: str) -> np.ndarray:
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


def _resolve(base: Path, relative: str) -> Path:
    candidate = Path(relative)
    return candidate if candidate.is_absolute() else base / candidate


def _normalized(base: Path, relative: str) -> str:
    return os.path.normpath(str(_resolve(base, relative)))


def _check_size(array: np.ndarray, width: int, height: int, source: Path, what: str) -> None:
    if array.shape[0] != height or array.shape[1] != width:
        raise NerfreachError(
            f"{source}: {what} is {array.shape[1]}x{array.shape[0]} pixels, "
            f"expected {width}x{height} (mismatched image sizes)"
        )


def _intrinsic(frame: dict, top: dict, key: str, source: Path, index: int) -> float | None:
    value = _number(frame, key, source, f"frames[{index}].")
    return value if value is not None else _number(top, key, source, "")


def _load_nerfstudio(transforms_path: Path, downscale: int) -> CameraDataset:
    data = _read_json(transforms_path)
    source = transforms_path
    base = transforms_path.parent
    frames = _frames_of(data, source)
    model = frame_model = data.get("camera_model", "OPENCV")
    scale = _number(data, "depth_unit_scale_factor", source, "")
    depth_scale = 1e-3 if scale is None else scale
    distortion_keys = ("k1", "k2", "k3", "k4", "p1", "p2")

    images, depths, poses = [], [], []
    intrinsics = []
    any_depth = any("depth_file_path" in frame for frame in frames)
    width = height = None
    for index, frame in enumerate(frames):
        frame_model = frame.get("camera_model", model)
        if frame_model not in ("OPENCV", "PINHOLE", "SIMPLE_PINHOLE"):
            raise NerfreachError(
                f"{source}: camera_model {frame_model!r} is not supported; expected OPENCV, "
                "PINHOLE or SIMPLE_PINHOLE"
            )
        for key in distortion_keys:
            coefficient = _intrinsic(frame, data, key, source, index)
            if coefficient not in (None, 0.0):
                warnings.warn(
                    f"{source}: lens distortion ({key} = {coefficient}) is ignored",
                    stacklevel=3,
                )
                break
        poses.append(
            _pose(frame.get("transform_matrix"), source, f"frames[{index}].transform_matrix")
        )
        rgba = _read_image(_resolve(base, frame["file_path"]), source, f"frames[{index}].file_path")
        frame_height, frame_width = rgba.shape[:2]
        stated_w = _intrinsic(frame, data, "w", source, index)
        stated_h = _intrinsic(frame, data, "h", source, index)
        if (stated_w is not None and int(stated_w) != frame_width) or (
            stated_h is not None and int(stated_h) != frame_height
        ):
            raise NerfreachError(
                f"{source}: frames[{index}] image {frame['file_path']} is "
                f"{frame_width}x{frame_height} pixels but w x h says "
                f"{stated_w and int(stated_w)}x{stated_h and int(stated_h)} (mismatched sizes)"
            )
        if width is None:
            width, height = frame_width, frame_height
        _check_size(rgba, width, height, source, f"frames[{index}] image {frame['file_path']}")
        if "mask_path" in frame:
            mask = _read_mask(
                _resolve(base, frame["mask_path"]), source, f"frames[{index}].mask_path"
            )
            _check_size(mask, width, height, source, f"frames[{index}] mask {frame['mask_path']}")
            rgba[..., 3] *= mask
        images.append(rgba)
        if any_depth:
            if "depth_file_path" in frame:
                depth = _read_depth(
                    _resolve(base, frame["depth_file_path"]),
                    depth_scale,
                    source,
                    f"frames[{index}].depth_file_path",
                )
                _check_size(
                    depth,
                    width,
                    height,
                    source,
                    f"frames[{index}] depth {frame['depth_file_path']}",
                )
            else:
                depth = np.zeros((height, width), np.float32)
            depths.append(depth)

        fl_x = _intrinsic(frame, data, "fl_x", source, index)
        fl_y = _intrinsic(frame, data, "fl_y", source, index)
        if fl_x is None:
            angle_x = _intrinsic(frame, data, "camera_angle_x", source, index)
            if angle_x is not None:
                fl_x = 0.5 * frame_width / np.tan(0.5 * angle_x)
        if fl_y is None:
            angle_y = _intrinsic(frame, data, "camera_angle_y", source, index)
            fl_y = 0.5 * frame_height / np.tan(0.5 * angle_y) if angle_y is not None else fl_x
        if fl_x is None or fl_x <= 0.0 or fl_y <= 0.0:
            raise NerfreachError(
                f"{source}: frames[{index}] has no intrinsics: expected positive fl_x (and "
                "fl_y) at the top level or in the frame, or camera_angle_x"
            )
        cx = _intrinsic(frame, data, "cx", source, index)
        cy = _intrinsic(frame, data, "cy", source, index)
        intrinsics.append(
            (
                fl_x,
                fl_y,
                frame_width / 2.0 if cx is None else cx,
                frame_height / 2.0 if cy is None else cy,
            )
        )

    train_indices, test_indices = _nerfstudio_split(data, frames, base, source)
    ground_truth = None
    if isinstance(data.get("ground_truth_mesh"), str):
        ground_truth = _resolve(base, data["ground_truth_mesh"])
        if not ground_truth.is_file():
            warnings.warn(
                f"{source}: ground_truth_mesh {ground_truth} does not exist; ignored",
                stacklevel=2,
            )
            ground_truth = None
    intrinsics_array = np.asarray(intrinsics, dtype=np.float64)
    dataset = CameraDataset(
        images=np.stack(images).astype(np.float32),
        depths=np.stack(depths).astype(np.float32) if any_depth else None,
        camera_to_world=np.stack(poses),
        fx=intrinsics_array[:, 0],
        fy=intrinsics_array[:, 1],
        cx=intrinsics_array[:, 2],
        cy=intrinsics_array[:, 3],
        width=int(width),
        height=int(height),
        train_indices=train_indices,
        test_indices=test_indices,
        ground_truth_mesh=ground_truth,
        source=source,
    )
    return _downscaled(dataset, downscale)


def _default_split(count: int) -> tuple[np.ndarray, np.ndarray]:
    indices = np.arange(count)
    if count < 2:
        return indices, np.zeros(0, np.int64)
    test = indices[indices % _DEFAULT_TEST_EVERY == 0]
    return np.setdiff1d(indices, test), test


def _nerfstudio_split(
    data: dict, frames: list[dict], base: Path, source: Path
) -> tuple[np.ndarray, np.ndarray]:
    keys = [key for key in ("train_filenames", "val_filenames", "test_filenames") if key in data]
    if not keys:
        return _default_split(len(frames))
    index_of = {_normalized(base, frame["file_path"]): i for i, frame in enumerate(frames)}
    chosen: dict[str, np.ndarray] = {}
    for key in keys:
        names = data[key]
        if not isinstance(names, list) or not all(isinstance(name, str) for name in names):
            raise NerfreachError(f"{source}: {key} must be a list of file paths")
        indices = []
        for name in names:
            normalized = _normalized(base, name)
            if normalized not in index_of:
                raise NerfreachError(f"{source}: {key} names {name!r}, which no frame has")
            indices.append(index_of[normalized])
        chosen[key] = np.asarray(sorted(set(indices)), dtype=np.int64)
    held_out = chosen.get("test_filenames", chosen.get("val_filenames"))
    if "train_filenames" in chosen:
        train = chosen["train_filenames"]
    else:
        train = np.setdiff1d(np.arange(len(frames)), held_out)
    if held_out is None:
        held_out = np.zeros(0, np.int64)
    return train.astype(np.int64), held_out.astype(np.int64)


def _load_blender(folder: Path, downscale: int, include_val: bool) -> CameraDataset:
    splits = ["train", "test"] + (["val"] if include_val else [])
    images, poses, focals, split_of = [], [], [], []
    width = height = None
    for split in splits:
        source = folder / f"transforms_{split}.json"
        if split != "train" and not source.is_file():
            continue
        data = _read_json(source)
        frames = _frames_of(data, source)
        angle_x = _number(data, "camera_angle_x", source, "")
        if angle_x is None or not 0.0 < angle_x < np.pi:
            raise NerfreachError(
                f"{source}: camera_angle_x (horizontal field of view in radians) is missing "
                "or out of (0, pi)"
            )
        for index, frame in enumerate(frames):
            image_path = _resolve(folder, frame["file_path"])
            if not image_path.suffix:
                image_path = image_path.with_name(image_path.name + ".png")
            poses.append(
                _pose(frame.get("transform_matrix"), source, f"frames[{index}].transform_matrix")
            )
            rgba = _read_image(image_path, source, f"frames[{index}].file_path")
            if width is None:
                height, width = rgba.shape[:2]
            _check_size(rgba, width, height, source, f"frames[{index}] image {image_path.name}")
            images.append(rgba)
            focals.append(0.5 * width / np.tan(0.5 * angle_x))
            split_of.append(split)
    split_array = np.asarray(split_of)
    focal = np.asarray(focals, dtype=np.float64)
    count = len(images)
    dataset = CameraDataset(
        images=np.stack(images).astype(np.float32),
        depths=None,
        camera_to_world=np.stack(poses),
        fx=focal,
        fy=focal.copy(),
        cx=np.full(count, width / 2.0),
        cy=np.full(count, height / 2.0),
        width=int(width),
        height=int(height),
        train_indices=np.flatnonzero(split_array == "train").astype(np.int64),
        test_indices=np.flatnonzero(split_array != "train").astype(np.int64),
        ground_truth_mesh=None,
        source=folder,
    )
    return _downscaled(dataset, downscale)


def _downscaled(dataset: CameraDataset, factor: int) -> CameraDataset:
    """Shrinks images by an integer factor (box filter on premultiplied colour)."""
    if factor == 1:
        return dataset
    width, height = dataset.width // factor, dataset.height // factor
    if width < 1 or height < 1:
        raise NerfreachError(
            f"load_dataset: downscale {factor} leaves no pixels of {dataset.width}x{dataset.height}"
        )
    count = dataset.num_views
    crop = dataset.images[:, : height * factor, : width * factor]
    blocks = crop.reshape(count, height, factor, width, factor, 4)
    alpha = blocks[..., 3:4]
    alpha_mean = alpha.mean(axis=(2, 4))
    colour = (blocks[..., :3] * alpha).mean(axis=(2, 4)) / np.maximum(alpha_mean, 1e-8)
    plain = blocks[..., :3].mean(axis=(2, 4))
    colour = np.where(alpha_mean > 1e-8, colour, plain)
    images = np.concatenate([colour, alpha_mean], axis=-1).astype(np.float32)
    depths = None
    if dataset.depths is not None:
        depth_blocks = dataset.depths[:, : height * factor, : width * factor].reshape(
            count, height, factor, width, factor
        )
        valid = np.all(depth_blocks > 0.0, axis=(2, 4))
        depths = np.where(valid, depth_blocks.mean(axis=(2, 4)), 0.0).astype(np.float32)
    return dataclasses.replace(
        dataset,
        images=images,
        depths=depths,
        fx=dataset.fx / factor,
        fy=dataset.fy / factor,
        cx=dataset.cx / factor,
        cy=dataset.cy / factor,
        width=width,
        height=height,
    )


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------

DEPTH_UNIT_SCALE_FACTOR = 1e-3
"""Depth PNGs hold millimetres: metres = stored value x this factor (nerfstudio's key)."""

_MAX_DEPTH_MM = 65535


def encode_depth_millimetres(depth: np.ndarray) -> np.ndarray:
    """(H, W) metres -> uint16 millimetres; 0 for unknown, non-finite or beyond 65.535 m."""
    depth = np.asarray(depth, dtype=np.float64)
    millimetres = np.round(np.where(np.isfinite(depth), depth, 0.0) / DEPTH_UNIT_SCALE_FACTOR)
    millimetres[(millimetres < 0) | (millimetres > _MAX_DEPTH_MM)] = 0
    return millimetres.astype(np.uint16)


def _png_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


class NerfstudioWriter:
    """Writes a nerfstudio dataset frame by frame into a hidden folder, then renames it.

    A crash leaves only the hidden temporary folder (``.<name>.partial-*``), never a
    half-written dataset under the final name. An existing ``out_dir`` is replaced only
    when it is empty or is itself a dataset (holds ``transforms.json``).

    Use as a context manager::

        with NerfstudioWriter(out_dir, width, height) as writer:
            writer.add_frame(rgba, depth, camera_to_world, fx, fy, cx, cy)
            transforms_path = writer.commit(test_indices=[0, 8])
    """

    def __init__(self, out_dir: str | os.PathLike, width: int, height: int) -> None:
        self.out_dir = Path(out_dir)
        if self.out_dir.exists():
            if not self.out_dir.is_dir():
                raise NerfreachError(f"output {self.out_dir} exists and is not a folder")
            if any(self.out_dir.iterdir()) and not (self.out_dir / "transforms.json").is_file():
                raise NerfreachError(
                    f"output folder {self.out_dir} is not empty and holds no transforms.json; "
                    "refusing to replace it"
                )
        self.out_dir.parent.mkdir(parents=True, exist_ok=True)
        self.width, self.height = int(width), int(height)
        self.temporary_dir = Path(
            tempfile.mkdtemp(prefix=f".{self.out_dir.name}.partial-", dir=self.out_dir.parent)
        )
        umask = os.umask(0)
        os.umask(umask)
        self.temporary_dir.chmod(0o777 & ~umask)  # mkdtemp makes it private (0700)
        (self.temporary_dir / "images").mkdir()
        (self.temporary_dir / "depth").mkdir()
        self._frames: list[dict] = []
        self._committed = False

    def __enter__(self) -> NerfstudioWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        if not self._committed:
            self.abort()

    @property
    def num_frames(self) -> int:
        """Frames added so far."""
        return len(self._frames)

    def add_frame(
        self,
        rgba: np.ndarray,
        depth: np.ndarray | None,
        camera_to_world: np.ndarray,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
    ) -> str:
        """Writes one frame's images; returns its ``file_path``.

        Args:
            rgba: (H, W, 4) uint8, or float in [0, 1]; (H, W, 3) gets alpha 1.
            depth: (H, W) z-depth in metres (0 = unknown), or None.
            camera_to_world: 4x4 pose, OpenGL camera axes.
            fx, fy, cx, cy: intrinsics in pixels, nerfstudio convention.
        """
        rgba = np.asarray(rgba)
        if rgba.dtype != np.uint8:
            rgba = np.round(np.clip(rgba, 0.0, 1.0) * 255.0).astype(np.uint8)
        if rgba.ndim == 3 and rgba.shape[2] == 3:
            rgba = np.dstack([rgba, np.full(rgba.shape[:2], 255, np.uint8)])
        if rgba.shape != (self.height, self.width, 4):
            raise NerfreachError(
                f"frame {len(self._frames)}: image shape {rgba.shape}, expected "
                f"({self.height}, {self.width}, 4)"
            )
        name = f"frame_{len(self._frames):05d}.png"
        frame: dict = {"file_path": f"images/{name}"}
        # Plain writes: the folder is hidden until commit() renames it into place.
        (self.temporary_dir / "images" / name).write_bytes(_png_bytes(rgba))
        if depth is not None:
            depth = np.asarray(depth)
            if depth.shape != (self.height, self.width):
                raise NerfreachError(
                    f"frame {len(self._frames)}: depth shape {depth.shape}, expected "
                    f"({self.height}, {self.width})"
                )
            (self.temporary_dir / "depth" / name).write_bytes(
                _png_bytes(encode_depth_millimetres(depth))
            )
            frame["depth_file_path"] = f"depth/{name}"
        frame["transform_matrix"] = np.asarray(camera_to_world, dtype=float).tolist()
        frame.update(fl_x=float(fx), fl_y=float(fy), cx=float(cx), cy=float(cy))
        self._frames.append(frame)
        return frame["file_path"]

    def commit(
        self,
        test_indices: Sequence[int] | None = None,
        ground_truth_mesh: str | None = None,
        extra: dict | None = None,
    ) -> Path:
        """Writes ``transforms.json`` and moves the dataset into place; returns its path.

        Args:
            test_indices: held-out frames (also written as ``val_filenames``); default
                every 8th frame.
            ground_truth_mesh: a file already written into :attr:`temporary_dir`, named
                relative to it; recorded under ``ground_truth_mesh``.
            extra: more top-level keys (e.g. capture settings).
        """
        if not self._frames:
            raise NerfreachError(f"dataset {self.out_dir}: no frames to write")
        count = len(self._frames)
        if test_indices is None:
            _, test = _default_split(count)
        else:
            test = np.unique(np.asarray(list(test_indices), dtype=np.int64))
        train = np.setdiff1d(np.arange(count), test)
        frames = [dict(frame) for frame in self._frames]
        transforms: dict = {"camera_model": "OPENCV"}
        intrinsic_keys = ("fl_x", "fl_y", "cx", "cy")
        if all(all(frame[key] == frames[0][key] for key in intrinsic_keys) for frame in frames):
            transforms.update({key: frames[0][key] for key in intrinsic_keys})
            for frame in frames:
                for key in intrinsic_keys:
                    del frame[key]
        transforms.update(w=self.width, h=self.height, k1=0.0, k2=0.0, p1=0.0, p2=0.0)
        if any("depth_file_path" in frame for frame in frames):
            transforms["depth_unit_scale_factor"] = DEPTH_UNIT_SCALE_FACTOR
        if ground_truth_mesh is not None:
            transforms["ground_truth_mesh"] = str(ground_truth_mesh)
        transforms["frames"] = frames
        transforms["train_filenames"] = [frames[i]["file_path"] for i in train]
        transforms["val_filenames"] = [frames[i]["file_path"] for i in test]
        transforms["test_filenames"] = [frames[i]["file_path"] for i in test]
        if extra:
            transforms.update(extra)
        atomic_write_json(self.temporary_dir / "transforms.json", transforms)
        _replace_directory(self.temporary_dir, self.out_dir)
        self._committed = True
        return self.out_dir / "transforms.json"

    def abort(self) -> None:
        """Deletes the temporary folder."""
        shutil.rmtree(self.temporary_dir, ignore_errors=True)


def _replace_directory(new: Path, target: Path) -> None:
    """Moves ``new`` onto ``target``; an old ``target`` is renamed aside first, then deleted."""
    old = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        old.rmdir()
        os.replace(target, old)
    try:
        os.replace(new, target)
    except BaseException:
        if old is not None:
            os.replace(old, target)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def write_nerfstudio_dataset(
    dataset: CameraDataset,
    out_dir: str | os.PathLike,
    *,
    copy_ground_truth: bool = True,
    extra: dict | None = None,
) -> Path:
    """Writes ``dataset`` as a nerfstudio dataset in ``out_dir``; returns ``transforms.json``.

    Images become RGBA PNGs, depths 16-bit millimetre PNGs; the split is kept; the ground
    truth mesh (and a ``.mtl`` beside it) is copied in when ``copy_ground_truth``.
    """
    with NerfstudioWriter(out_dir, dataset.width, dataset.height) as writer:
        for index in range(dataset.num_views):
            writer.add_frame(
                dataset.images[index],
                None if dataset.depths is None else dataset.depths[index],
                dataset.camera_to_world[index],
                dataset.fx[index],
                dataset.fy[index],
                dataset.cx[index],
                dataset.cy[index],
            )
        ground_truth = None
        if copy_ground_truth and dataset.ground_truth_mesh is not None:
            mesh_path = Path(dataset.ground_truth_mesh)
            ground_truth = f"ground_truth{mesh_path.suffix.lower()}"
            shutil.copyfile(mesh_path, writer.temporary_dir / ground_truth)
            if mesh_path.with_suffix(".mtl").is_file():
                shutil.copyfile(
                    mesh_path.with_suffix(".mtl"), writer.temporary_dir / "ground_truth.mtl"
                )
                _rename_mtllib(writer.temporary_dir / ground_truth, "ground_truth.mtl")
        return writer.commit(
            test_indices=dataset.test_indices, ground_truth_mesh=ground_truth, extra=extra
        )


def _rename_mtllib(obj_path: Path, mtl_name: str) -> None:
    if obj_path.suffix.lower() != ".obj":
        return
    text = obj_path.read_text(encoding="utf-8", errors="replace")
    lines = [
        f"mtllib {mtl_name}" if line.startswith("mtllib ") else line for line in text.splitlines()
    ]
    atomic_write_text(obj_path, "\n".join(lines) + "\n")
