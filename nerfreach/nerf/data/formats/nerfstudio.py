"""The nerfstudio dataset format: ``transforms.json`` with images, depths and masks beside it.

Reading follows nerfstudio's ``nerfstudio-data`` parser: intrinsics and the lens model
(``camera_model``, ``k1 k2 k3 k4 p1 p2``; ``k5 k6`` for ``FULL_OPENCV``) at the top level or
per frame; ``depth_file_path`` and ``mask_path`` per frame; the split from
``train_filenames`` / ``val_filenames`` / ``test_filenames``; downscaled copies of the
images in ``images_N`` (and ``masks_N``, ``depths_N``) folders beside ``images``; sparse
points and instant-ngp's ``aabb_scale``, ``scale``, ``offset`` (recorded, not applied: the
poses stay in the file's frame) as :mod:`.extras` reads them. :mod:`.nerfstudio_writer`
writes the same layout.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.cameras import CAMERA_MODELS, DISTORTION_KEYS
from nerfreach.nerf.data.formats.base import (
    CameraDataset,
    check_downscale,
    check_size,
    default_split,
    frames_of,
    image_size,
    normalized,
    number,
    pose,
    read_depth,
    read_image,
    read_json,
    read_mask,
    resolve,
    shrink_depth,
    shrink_image,
    shrink_mask,
)
from nerfreach.nerf.data.formats.extras import nerfstudio_extras

__all__ = ["full_resolution", "prescaled_path", "read_nerfstudio"]

_DISTORTION_LIST_ORDER = ("k1", "k2", "k3", "k4", "p1", "p2")
"""nerfstudio's ``distortion_params`` order (as its ``camera_utils`` reads them)."""


# -------------------------------------------------------------------------- reading


def _intrinsic(frame: dict, top: dict, key: str, source: Path, index: int) -> float | None:
    value = number(frame, key, source, f"frames[{index}].")
    return value if value is not None else number(top, key, source, "")


def _lens(frame: dict, top: dict, source: Path, index: int) -> tuple[str, np.ndarray]:
    """The frame's camera model and its 8 coefficients (DISTORTION_KEYS order)."""
    model = frame.get("camera_model", top.get("camera_model", "OPENCV"))
    where = "frames[{index}].camera_model" if "camera_model" in frame else "camera_model"
    if not isinstance(model, str) or model not in CAMERA_MODELS:
        raise NerfreachError(
            f"{source}: {where.format(index=index)} {model!r} is not supported; expected one "
            f"of {', '.join(CAMERA_MODELS)}"
        )
    values = dict.fromkeys(DISTORTION_KEYS, 0.0)
    for container, prefix in ((top, ""), (frame, f"frames[{index}].")):
        if "distortion_params" in container:
            params = container["distortion_params"]
            if (
                not isinstance(params, list)
                or len(params) != len(_DISTORTION_LIST_ORDER)
                or not all(isinstance(p, int | float) and not isinstance(p, bool) for p in params)
            ):
                raise NerfreachError(
                    f"{source}: {prefix}distortion_params must be a list of "
                    f"{len(_DISTORTION_LIST_ORDER)} numbers ({' '.join(_DISTORTION_LIST_ORDER)}),"
                    f" got {params!r}"
                )
            values.update(zip(_DISTORTION_LIST_ORDER, map(float, params), strict=True))
        for key in DISTORTION_KEYS:
            value = number(container, key, source, prefix)
            if value is not None:
                values[key] = value
    used = CAMERA_MODELS[model]
    for key in DISTORTION_KEYS:
        if key not in used and values[key] != 0.0:
            raise NerfreachError(
                f"{source}: frames[{index}] {key} = {values[key]} is not a coefficient of "
                f"camera_model {model} (which reads {' '.join(used) or 'none'})"
            )
    return model, np.array([values[key] for key in DISTORTION_KEYS])


def prescaled_path(base: Path, relative: str, factor: int, kind: str = "images") -> Path:
    """nerfstudio's downscaled copy of a file: ``<base>/<kind>_<factor>/<file name>``."""
    return base / f"{kind}_{factor}" / Path(relative).name


def full_resolution(transforms_path: Path) -> tuple[int, int]:
    """(width, height) of the first frame's full-resolution image (``w``, ``h`` if stated)."""
    data = read_json(transforms_path)
    frames = frames_of(data, transforms_path)
    width = number(frames[0], "w", transforms_path, "frames[0].") or number(
        data, "w", transforms_path, ""
    )
    height = number(frames[0], "h", transforms_path, "frames[0].") or number(
        data, "h", transforms_path, ""
    )
    if width and height:
        return int(width), int(height)
    return image_size(
        resolve(transforms_path.parent, frames[0]["file_path"]),
        transforms_path,
        "frames[0].file_path",
    )


def _file_at_scale(
    base: Path,
    relative: str,
    factor: int,
    kind: str,
    prescaled: bool | None,
    source: Path,
    field_name: str,
) -> tuple[Path, int]:
    """The file to read and the factor still to apply to it."""
    if factor == 1:
        return resolve(base, relative), 1
    candidate = prescaled_path(base, relative, factor, kind)
    if prescaled is not False and candidate.is_file():
        return candidate, 1
    if prescaled:
        folder = candidate.parent
        what = "folder" if not folder.is_dir() else "file"
        missing = folder if not folder.is_dir() else candidate
        raise NerfreachError(
            f"{source}: {field_name}: downscale {factor} asks for the {what} {missing}, which "
            "does not exist"
        )
    return resolve(base, relative), factor


def _expected_size(full: int, factor: int) -> tuple[int, ...]:
    return tuple({full // factor, int(round(full / factor)), -(-full // factor)})


def read_nerfstudio(
    transforms_path: Path, downscale: int = 1, prescaled: bool | None = None
) -> CameraDataset:
    """Reads a nerfstudio ``transforms.json``.

    Args:
        transforms_path: the file.
        downscale: an integer factor to shrink the images by; nerfstudio's ``images_N``
            (``masks_N``, ``depths_N``) copies are read where they exist, else the
            full-resolution files are box-filtered.
        prescaled: True: the ``images_N`` copies must exist (an error names the missing
            folder); False: always resample; None: use them when present.
    """
    data = read_json(transforms_path)
    source = transforms_path
    base = transforms_path.parent
    frames = frames_of(data, source)
    scale = number(data, "depth_unit_scale_factor", source, "")
    depth_scale = 1e-3 if scale is None else scale

    images, depths, poses, intrinsics, models, coefficients = [], [], [], [], [], []
    any_depth = any("depth_file_path" in frame for frame in frames)
    any_alpha = False
    coverage: dict[int, np.ndarray] = {}  # the masked frames' coverage masks
    width = height = full_width = full_height = None
    for index, frame in enumerate(frames):
        model, lens = _lens(frame, data, source, index)
        models.append(model)
        coefficients.append(lens)
        poses.append(
            pose(frame.get("transform_matrix"), source, f"frames[{index}].transform_matrix")
        )
        field_name = f"frames[{index}].file_path"
        image_path, factor = _file_at_scale(
            base, frame["file_path"], downscale, "images", prescaled, source, field_name
        )
        if factor == downscale:  # the full-resolution file
            frame_width, frame_height = image_size(image_path, source, field_name)
        else:
            frame_width, frame_height = image_size(
                resolve(base, frame["file_path"]), source, field_name
            )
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
        rgba, has_alpha = read_image(image_path, source, field_name)
        if full_width is None:
            full_width, full_height = frame_width, frame_height
            check_downscale(full_width, full_height, downscale, source)
        if (frame_width, frame_height) != (full_width, full_height):
            raise NerfreachError(
                f"{source}: frames[{index}] image {frame['file_path']} is "
                f"{frame_width}x{frame_height} pixels, expected {full_width}x{full_height} "
                "(mismatched image sizes)"
            )
        if factor == 1 and downscale > 1:
            if rgba.shape[1] not in _expected_size(full_width, downscale) or rgba.shape[
                0
            ] not in _expected_size(full_height, downscale):
                raise NerfreachError(
                    f"{source}: frames[{index}] {image_path} is {rgba.shape[1]}x{rgba.shape[0]}"
                    f" pixels, expected about {full_width // downscale}x"
                    f"{full_height // downscale} (downscale {downscale})"
                )
        rgba = shrink_image(rgba, factor)
        if width is None:
            height, width = rgba.shape[:2]
        check_size(rgba, width, height, source, f"frames[{index}] image {image_path}")
        if "mask_path" in frame:
            mask_path, mask_factor = _file_at_scale(
                base, frame["mask_path"], downscale, "masks", None, source, "mask_path"
            )
            mask = shrink_mask(
                read_mask(mask_path, source, f"frames[{index}].mask_path"), mask_factor
            )
            check_size(mask, width, height, source, f"frames[{index}] mask {mask_path}")
            rgba[..., 3] *= mask
            coverage[index] = mask > 0
            has_alpha = True
        any_alpha = any_alpha or has_alpha
        images.append(rgba)
        if any_depth:
            if "depth_file_path" in frame:
                depth_path, depth_factor = _file_at_scale(
                    base, frame["depth_file_path"], downscale, "depths", None, source, "depth"
                )
                depth = shrink_depth(
                    read_depth(depth_path, depth_scale, source, f"frames[{index}].depth_file_path"),
                    depth_factor,
                )
                check_size(depth, width, height, source, f"frames[{index}] depth {depth_path}")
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

    train_indices, test_indices = _split(data, frames, base, source)
    ground_truth = None
    if isinstance(data.get("ground_truth_mesh"), str):
        ground_truth = resolve(base, data["ground_truth_mesh"])
        if not ground_truth.is_file():
            warnings.warn(
                f"{source}: ground_truth_mesh {ground_truth} does not exist; ignored",
                stacklevel=2,
            )
            ground_truth = None
    intrinsics_array = np.asarray(intrinsics, dtype=np.float64) / float(downscale)
    return CameraDataset(
        images=np.stack(images).astype(np.float32),
        depths=np.stack(depths).astype(np.float32) if any_depth else None,
        camera_to_world=np.stack(poses),
        fx=intrinsics_array[:, 0],
        fy=intrinsics_array[:, 1],
        cx=intrinsics_array[:, 2],
        cy=intrinsics_array[:, 3],
        width=int(width),
        height=int(height),
        camera_model=models,
        distortion=np.stack(coefficients),
        train_indices=train_indices,
        test_indices=test_indices,
        ground_truth_mesh=ground_truth,
        source=source,
        downscale=int(downscale),
        full_width=full_width,
        full_height=full_height,
        has_alpha=any_alpha,
        coverage_masks=_coverage_masks(coverage, len(frames), width, height),
        **nerfstudio_extras(data, base, source),
    )


def _coverage_masks(masked: dict, count: int, width, height) -> np.ndarray | None:
    """(N, H, W) bool coverage masks, all False for a frame without a mask; None when no
    frame has one."""
    if not masked:
        return None
    masks = np.zeros((count, int(height), int(width)), bool)
    for index, mask in masked.items():
        masks[index] = mask
    return masks


def _split(
    data: dict, frames: list[dict], base: Path, source: Path
) -> tuple[np.ndarray, np.ndarray]:
    keys = [key for key in ("train_filenames", "val_filenames", "test_filenames") if key in data]
    if not keys:
        return default_split(len(frames))
    index_of = {normalized(base, frame["file_path"]): i for i, frame in enumerate(frames)}
    chosen: dict[str, np.ndarray] = {}
    for key in keys:
        names = data[key]
        if not isinstance(names, list) or not all(isinstance(name, str) for name in names):
            raise NerfreachError(f"{source}: {key} must be a list of file paths")
        indices = []
        for name in names:
            path = normalized(base, name)
            if path not in index_of:
                raise NerfreachError(f"{source}: {key} names {name!r}, which no frame has")
            indices.append(index_of[path])
        chosen[key] = np.asarray(sorted(set(indices)), dtype=np.int64)
    held_out = chosen.get("test_filenames", chosen.get("val_filenames"))
    if "train_filenames" in chosen:
        train = chosen["train_filenames"]
    else:
        train = np.setdiff1d(np.arange(len(frames)), held_out)
    if held_out is None:
        held_out = np.zeros(0, np.int64)
    return train.astype(np.int64), held_out.astype(np.int64)
