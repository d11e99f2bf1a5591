"""The region cameras constrain: the scene box about the look-at point, carved by every view.

A point survives carving when it lies inside every view's frustum and, where a view has a
silhouette (alpha), within the silhouette; :func:`scene_bounds` boxes the survivors and
:func:`carve_occupancy` marks a grid's cells inside this visual hull.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from nerfreach.errors import NerfreachError
from nerfreach.nerf.rendering.rays import look_at_center, project_points


def _carve(dataset, points: np.ndarray, radius: float, views: np.ndarray) -> np.ndarray:
    """Keeps points (with a ball of ``radius`` around each) seen inside every view's frustum
    and, where the view has a silhouette (alpha), within ``radius`` of it."""
    keep = np.ones(len(points), dtype=bool)
    height, width = dataset.height, dataset.width
    for index in views:
        alpha = dataset.images[index, :, :, 3]
        has_silhouette = bool((alpha < 0.5).any())
        distance = ndimage.distance_transform_edt(alpha <= 0.01) if has_silhouette else None
        candidates = np.flatnonzero(keep)
        uv, depth = project_points(dataset, index, points[candidates])
        in_front = depth > 1e-6
        focal = max(dataset.fx[index], dataset.fy[index])
        radius_pixels = np.where(in_front, radius * focal / np.maximum(depth, 1e-6), np.inf)
        u, v = uv[:, 0], uv[:, 1]
        inside = (
            in_front
            & (u >= -radius_pixels)
            & (u <= width + radius_pixels)
            & (v >= -radius_pixels)
            & (v <= height + radius_pixels)
        )
        ok = inside.copy()
        if distance is not None:
            cols = np.clip(np.floor(u).astype(np.int64), 0, width - 1)
            rows = np.clip(np.floor(v).astype(np.int64), 0, height - 1)
            ok &= distance[rows, cols] <= radius_pixels + 1.5
        keep[candidates[~ok]] = False
    return keep


@dataclass
class SceneBounds:
    """The region the cameras constrain: a box and a silhouette-carved occupancy inside it."""

    lower: np.ndarray
    """(3,) box corner."""
    upper: np.ndarray
    """(3,) box corner."""


def scene_bounds(dataset, views: np.ndarray, resolution: int = 96) -> SceneBounds:
    """The box around the visual hull of the views (silhouettes where alpha exists, frusta).

    Starts from a cube centred where the cameras look, half as wide as the nearest camera is
    far, carves it with each view, and pads the survivors' bounding box by two carve cells.
    Never looks at any ground-truth mesh.
    """
    center = look_at_center(dataset)
    distances = np.linalg.norm(dataset.camera_to_world[views, :3, 3] - center, axis=1)
    half = float(distances.min())
    lower, upper = center - half, center + half
    for _ in range(2):  # coarse, then a finer pass inside the first box
        extent = upper - lower
        cell = float(extent.max()) / resolution
        counts = np.maximum(np.ceil(extent / cell).astype(int), 2)
        points = cell_centres(lower, upper, counts)
        keep = _carve(dataset, points, 0.5 * np.sqrt(3.0) * cell, views)
        if not keep.any():
            raise NerfreachError(
                f"dataset {dataset.source}: the views share no common region (empty scene)"
            )
        kept = points[keep]
        lower = kept.min(axis=0) - 2.0 * cell
        upper = kept.max(axis=0) + 2.0 * cell
    return SceneBounds(lower=lower, upper=upper)


def cell_centres(lower, upper, shape) -> np.ndarray:
    """``(prod(shape), 3)`` centres of the cells of a ``shape`` grid over [lower, upper]
    (x slowest: ``reshape(shape)`` gives the grid)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    cell = (upper - lower) / np.asarray(shape, float)
    axes = [lower[i] + (np.arange(int(shape[i])) + 0.5) * cell[i] for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def carve_occupancy(dataset, views: np.ndarray, lower, upper, shape) -> np.ndarray:
    """Boolean (shape) grid of cells (centres over [lower, upper]) inside the visual hull."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    shape = tuple(int(s) for s in shape)
    cell = (upper - lower) / np.array(shape)
    points = cell_centres(lower, upper, shape)
    keep = _carve(dataset, points, 0.5 * float(np.linalg.norm(cell)), views)
    return keep.reshape(shape)
