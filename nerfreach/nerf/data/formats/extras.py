"""What a ``transforms.json`` may add beyond cameras and images: sparse points, instant-ngp's box.

- Sparse points: nerfstudio's ``ply_file_path`` (``sparse_pc.ply``, written by
  ``ns-process-data`` in the frame of the file's poses); for a dataset written by
  :func:`nerfreach.nerf.data.poses.estimate_poses` (top-level ``colmap`` record), the COLMAP model
  in ``colmap/sparse/0`` beside it, whose frame is the poses' frame.
- instant-ngp's ``aabb_scale``, ``scale`` and ``offset`` are recorded, not applied. The
  poses stay in the file's frame, as nerfstudio reads them. instant-ngp itself maps a
  position ``p`` of the file to ``cycle(scale * p + offset)`` (``cycle``: x, y, z <- y, z, x;
  defaults ``scale`` 0.33, ``offset`` [0.5, 0.5, 0.5]) and bounds the scene by the cube of
  side ``aabb_scale`` centred at (0.5, 0.5, 0.5) there: :func:`ngp_scene_box` gives that cube
  in the file's frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.formats.base import number, resolve
from nerfreach.nerf.data.formats.colmap import load_colmap_model, read_colmap_points

__all__ = ["NGP_DEFAULT_OFFSET", "NGP_DEFAULT_SCALE", "nerfstudio_extras", "ngp_scene_box"]

NGP_DEFAULT_SCALE = 0.33
"""instant-ngp's ``scale`` when a transforms.json states none."""
NGP_DEFAULT_OFFSET = (0.5, 0.5, 0.5)
"""instant-ngp's ``offset`` when a transforms.json states none."""


def read_ply_points(path: Path, source: Path, field_name: str) -> np.ndarray:
    """(M, 3) float64 vertices of a PLY point cloud (or mesh)."""
    import trimesh

    if not path.is_file():
        raise NerfreachError(f"{source}: {field_name} names {path}, which does not exist")
    try:
        loaded = trimesh.load(path, file_type="ply", process=False)
        points = np.asarray(loaded.vertices, dtype=np.float64).reshape(-1, 3)
    except Exception as error:  # trimesh raises many kinds for a malformed file
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise NerfreachError(
            f"{source}: {field_name} names {path}, unreadable: {message}"
        ) from None
    if not np.all(np.isfinite(points)):
        raise NerfreachError(f"{source}: {field_name} {path} has non-finite points")
    return points


def _ngp_metadata(data: dict, source: Path) -> dict:
    metadata: dict = {}
    for key in ("aabb_scale", "scale"):
        value = number(data, key, source, "")
        if value is not None:
            if value <= 0.0:
                raise NerfreachError(f"{source}: {key} must be positive, got {value}")
            metadata[key] = value
    if "offset" in data:
        offset = data["offset"]
        if (
            not isinstance(offset, list)
            or len(offset) != 3
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in offset)
        ):
            raise NerfreachError(f"{source}: offset must be a list of 3 numbers, got {offset!r}")
        metadata["offset"] = [float(v) for v in offset]
    return metadata


def ngp_scene_box(metadata: dict) -> tuple[np.ndarray, float] | None:
    """instant-ngp's scene cube in the file's frame: (centre (3,), half side), or None when
    the dataset states no ``aabb_scale``."""
    if "aabb_scale" not in metadata:
        return None
    scale = float(metadata.get("scale", NGP_DEFAULT_SCALE))
    offset = np.asarray(metadata.get("offset", NGP_DEFAULT_OFFSET), dtype=np.float64)
    # The cube's centre (0.5, 0.5, 0.5) is fixed by the axis cycle, so only scale and
    # offset are undone.
    return (0.5 - offset) / scale, 0.5 * float(metadata["aabb_scale"]) / scale


def nerfstudio_extras(data: dict, base: Path, source: Path) -> dict:
    """The :class:`~nerfreach.nerf.data.formats.base.CameraDataset` fields a transforms.json adds:
    ``sparse_points``, ``sparse_errors`` and ``metadata``."""
    extras: dict = {"metadata": _ngp_metadata(data, source)}
    if "ply_file_path" in data:
        if not isinstance(data["ply_file_path"], str) or not data["ply_file_path"]:
            raise NerfreachError(f"{source}: ply_file_path must be a file path")
        path = resolve(base, data["ply_file_path"])
        extras["sparse_points"] = read_ply_points(path, source, "ply_file_path")
    elif isinstance(data.get("colmap"), dict) and (base / "colmap" / "sparse" / "0").is_dir():
        reconstruction, _ = load_colmap_model(base / "colmap" / "sparse" / "0")
        extras["sparse_points"], extras["sparse_errors"] = read_colmap_points(reconstruction)
    return extras
