"""Writing a nerfstudio dataset: ``transforms.json``, images, 16-bit depth in mm (0 for unknown).

:class:`NerfstudioWriter` writes frame by frame into a hidden folder and renames it when done,
so a crash never leaves a half-written dataset; :func:`write_nerfstudio_dataset` writes a
loaded :class:`~nerfreach.nerf.data.formats.base.CameraDataset`.
"""

from __future__ import annotations

import io
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_json, atomic_write_text
from nerfreach.nerf.data.cameras import CAMERA_MODELS, DISTORTION_KEYS
from nerfreach.nerf.data.formats.base import CameraDataset, default_split

__all__ = [
    "DEPTH_UNIT_SCALE_FACTOR",
    "NerfstudioWriter",
    "encode_depth_millimetres",
    "write_nerfstudio_dataset",
]

DEPTH_UNIT_SCALE_FACTOR = 1e-3
"""Depth PNGs hold millimetres: metres = stored value x this factor (nerfstudio's key)."""

_MAX_DEPTH_MM = 65535


def encode_depth_millimetres(depth: np.ndarray) -> np.ndarray:
    """(H, W) metres -> uint16 millimetres; 0 for unknown, non-finite or beyond 65.535 m."""
    depth = np.asarray(depth, dtype=np.float64)
    millimetres = np.round(np.where(np.isfinite(depth), depth, 0.0) / DEPTH_UNIT_SCALE_FACTOR)
    millimetres[(millimetres < 0) | (millimetres > _MAX_DEPTH_MM)] = 0
    return millimetres.astype(np.uint16)


def _image_bytes(array: np.ndarray, image_format: str, quality: int) -> bytes:
    buffer = io.BytesIO()
    if image_format == "jpeg":
        Image.fromarray(array).save(buffer, format="JPEG", quality=int(quality), subsampling=0)
    else:
        Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


def _lens_keys(model: str, coefficients) -> dict:
    """The transforms.json keys of a lens: ``camera_model`` and the coefficients it reads."""
    model = str(model)
    if model not in CAMERA_MODELS:
        raise NerfreachError(f"dataset writer: camera_model {model!r} is not supported")
    values = dict(zip(DISTORTION_KEYS, np.asarray(coefficients, float).reshape(8), strict=True))
    keys: dict = {"camera_model": model}
    for key in CAMERA_MODELS[model]:
        keys[key] = float(values[key])
    for key in DISTORTION_KEYS:
        if key not in CAMERA_MODELS[model] and values[key] != 0.0:
            raise NerfreachError(
                f"dataset writer: {key} = {values[key]} is not a coefficient of {model}"
            )
    return keys


class NerfstudioWriter:
    """Writes a nerfstudio dataset frame by frame into a hidden folder, then renames it.

    A crash leaves only the hidden temporary folder (``.<name>.partial-*``), never a
    half-written dataset under the final name. An existing ``out_dir`` is replaced only
    when it is empty or is itself a dataset (holds ``transforms.json``).

    Use as a context manager::

        with NerfstudioWriter(out_dir, width, height) as writer:
            writer.add_frame(rgba, depth, camera_to_world, fx, fy, cx, cy)
            transforms_path = writer.commit(test_indices=[0, 8])

    Args:
        out_dir: the dataset folder.
        width, height: the image size.
        image_format: ``png`` or ``jpeg``.
        jpeg_quality: 1..100 for JPEG.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike,
        width: int,
        height: int,
        image_format: str = "png",
        jpeg_quality: int = 95,
    ) -> None:
        if image_format not in ("png", "jpeg"):
            raise NerfreachError(
                f"dataset writer: image_format must be png or jpeg, got {image_format!r}"
            )
        if not 1 <= int(jpeg_quality) <= 100:
            raise NerfreachError(
                f"dataset writer: JPEG quality must be in 1..100, got {jpeg_quality}"
            )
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
        self.image_format, self.jpeg_quality = image_format, int(jpeg_quality)
        self.temporary_dir = Path(
            tempfile.mkdtemp(prefix=f".{self.out_dir.name}.partial-", dir=self.out_dir.parent)
        )
        umask = os.umask(0)
        os.umask(umask)
        self.temporary_dir.chmod(0o777 & ~umask)  # mkdtemp makes it private (0700)
        (self.temporary_dir / "images").mkdir()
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
        camera_model: str = "OPENCV",
        distortion=None,
    ) -> str:
        """Writes one frame's images; returns its ``file_path``.

        Args:
            rgba: (H, W, 4) uint8, or float in [0, 1] (an RGBA image); (H, W, 3): an RGB
                image without alpha (the only kind JPEG holds).
            depth: (H, W) z-depth in metres (0 = unknown), or None.
            camera_to_world: 4x4 pose, OpenGL camera axes.
            fx, fy, cx, cy: intrinsics in pixels, nerfstudio convention.
            camera_model: the lens model (:data:`~nerfreach.nerf.data.cameras.CAMERA_MODELS`).
            distortion: its 8 coefficients in ``DISTORTION_KEYS`` order (None: zeros).
        """
        rgba = np.asarray(rgba)
        if rgba.dtype != np.uint8:
            rgba = np.round(np.clip(rgba, 0.0, 1.0) * 255.0).astype(np.uint8)
        channels = rgba.shape[2] if rgba.ndim == 3 else 0
        if rgba.shape[:2] != (self.height, self.width) or channels not in (3, 4):
            raise NerfreachError(
                f"frame {len(self._frames)}: image shape {rgba.shape}, expected "
                f"({self.height}, {self.width}, 4) or ({self.height}, {self.width}, 3)"
            )
        if self.image_format == "jpeg":
            if channels == 4 and np.any(rgba[..., 3] != 255):
                raise NerfreachError(
                    f"frame {len(self._frames)}: JPEG holds no alpha; pass an RGB image"
                )
            rgba = rgba[..., :3]
        suffix = "jpg" if self.image_format == "jpeg" else "png"
        name = f"frame_{len(self._frames):05d}.{suffix}"
        frame: dict = {"file_path": f"images/{name}"}
        # Plain writes: the folder is hidden until commit() renames it into place.
        (self.temporary_dir / "images" / name).write_bytes(
            _image_bytes(np.ascontiguousarray(rgba), self.image_format, self.jpeg_quality)
        )
        if depth is not None:
            depth = np.asarray(depth)
            if depth.shape != (self.height, self.width):
                raise NerfreachError(
                    f"frame {len(self._frames)}: depth shape {depth.shape}, expected "
                    f"({self.height}, {self.width})"
                )
            depth_name = f"frame_{len(self._frames):05d}.png"
            (self.temporary_dir / "depth").mkdir(exist_ok=True)
            (self.temporary_dir / "depth" / depth_name).write_bytes(
                _image_bytes(encode_depth_millimetres(depth), "png", 0)
            )
            frame["depth_file_path"] = f"depth/{depth_name}"
        return self._append(frame, camera_to_world, fx, fy, cx, cy, camera_model, distortion)

    def add_file(
        self,
        image_path: str | os.PathLike,
        camera_to_world: np.ndarray,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        camera_model: str = "OPENCV",
        distortion=None,
    ) -> str:
        """Copies an image file as it is (no re-encoding) as the next frame; returns its
        ``file_path``. The arguments after the file are those of :meth:`add_frame`."""
        image_path = Path(image_path)
        name = image_path.name
        if (self.temporary_dir / "images" / name).exists():
            raise NerfreachError(f"frame {len(self._frames)}: two images named {name}")
        shutil.copyfile(image_path, self.temporary_dir / "images" / name)
        frame: dict = {"file_path": f"images/{name}"}
        return self._append(frame, camera_to_world, fx, fy, cx, cy, camera_model, distortion)

    def _append(
        self, frame: dict, camera_to_world, fx, fy, cx, cy, camera_model, distortion
    ) -> str:
        """Adds the pose, intrinsics and lens keys to ``frame``, records it and returns its
        ``file_path``."""
        frame["transform_matrix"] = np.asarray(camera_to_world, dtype=float).tolist()
        frame.update(fl_x=float(fx), fl_y=float(fy), cx=float(cx), cy=float(cy))
        frame.update(_lens_keys(camera_model, np.zeros(8) if distortion is None else distortion))
        self._frames.append(frame)
        return frame["file_path"]

    def commit(
        self,
        test_indices: Sequence[int] | None = None,
        ground_truth_mesh: str | None = None,
        extra: dict | None = None,
    ) -> Path:
        """Writes ``transforms.json`` and moves the dataset into place; returns its path.

        Intrinsics and lens keys shared by every frame go to the top level, the others stay
        per frame.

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
            _, test = default_split(count)
        else:
            test = np.unique(np.asarray(list(test_indices), dtype=np.int64))
        train = np.setdiff1d(np.arange(count), test)
        frames = [dict(frame) for frame in self._frames]
        transforms: dict = {}
        lens_keys = ("camera_model", *DISTORTION_KEYS)
        same_lens = all(
            all(frame.get(key) == frames[0].get(key) for key in lens_keys) for frame in frames
        )
        if same_lens:
            for key in lens_keys:
                if key in frames[0]:
                    transforms[key] = frames[0][key]
                for frame in frames:
                    frame.pop(key, None)
        intrinsic_keys = ("fl_x", "fl_y", "cx", "cy")
        if all(all(frame[key] == frames[0][key] for key in intrinsic_keys) for frame in frames):
            transforms.update({key: frames[0][key] for key in intrinsic_keys})
            for frame in frames:
                for key in intrinsic_keys:
                    del frame[key]
        transforms.update(w=self.width, h=self.height)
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

    Images become PNGs (RGBA when the dataset has alpha, else RGB), depths 16-bit millimetre
    PNGs; the split and the lens models are kept; the ground truth mesh (and a ``.mtl``
    beside it) is copied in when ``copy_ground_truth``.
    """
    with NerfstudioWriter(out_dir, dataset.width, dataset.height) as writer:
        for index in range(dataset.num_views):
            image = dataset.images[index]
            writer.add_frame(
                image if dataset.has_alpha else image[..., :3],
                None if dataset.depths is None else dataset.depths[index],
                dataset.camera_to_world[index],
                dataset.fx[index],
                dataset.fy[index],
                dataset.cx[index],
                dataset.cy[index],
                camera_model=str(dataset.camera_model[index]),
                distortion=dataset.distortion[index],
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
