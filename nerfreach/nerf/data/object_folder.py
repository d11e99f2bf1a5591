"""The object folder that ``nerfreach extract`` and ``nerfreach hull`` write, and its one reader.

A folder holds ``hull.json`` (the inflated hull, metres) and, beside it, ``point_cloud.ply``
(the points it was built from). Every consumer (the Drake geometry source, scenarios, the
demo) reads objects through :func:`load_object_folder`. Importing this module loads
neither torch nor open3d (the PLY reader imports open3d when called).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, load_polytope_json

HULL_NAME = "hull.json"
"""The hull file of an object folder."""
CLOUD_NAME = "point_cloud.ply"
"""The point cloud beside it."""


@dataclass(frozen=True)
class ObjectFolder:
    """An object as ``extract``/``hull`` wrote it: its hull and (when present) its cloud."""

    polytope: Polytope
    """The inflated hull (metres)."""
    points: np.ndarray
    """(K, 3) point cloud beside the hull ((0, 3) when there is none)."""
    hull_path: Path
    """The ``hull.json`` read."""


def load_object_folder(path, point_cloud=None) -> ObjectFolder:
    """Reads an object folder or a ``hull.json`` and the ``point_cloud.ply`` beside it.

    Args:
        path: the folder, or its ``hull.json``.
        point_cloud: None (the PLY beside the hull, if any), a PLY path, or an (K, 3) array.
    """
    hull_path = Path(path)
    if hull_path.is_dir():
        hull_path = hull_path / HULL_NAME
    if not hull_path.is_file():
        raise NerfreachError(f"object {path}: no such hull file {hull_path}")
    polytope = load_polytope_json(hull_path)
    if point_cloud is None:
        beside = hull_path.with_name(CLOUD_NAME)
        points = _read_points(beside) if beside.is_file() else np.zeros((0, polytope.dim))
    elif isinstance(point_cloud, (str, os.PathLike)):
        points = _read_points(point_cloud)
    else:
        points = np.asarray(point_cloud, dtype=float).reshape(-1, polytope.dim)
    return ObjectFolder(polytope=polytope, points=points, hull_path=hull_path)


def load_object_polytope(object_dir_or_hull_json) -> Polytope:
    """The hull of an object folder (its ``hull.json``) or of a hull.json file."""
    return load_object_folder(object_dir_or_hull_json, point_cloud=np.zeros((0, 3))).polytope


def _read_points(path) -> np.ndarray:
    from nerfreach.nerf.extraction.point_cloud import read_ply

    return read_ply(path).points
