"""Camera rays, the scene box from the cameras, and ray marching with empty-space skipping.

Conventions follow :class:`nerfreach.nerf.cameras.Cameras`: OpenGL camera axes
(x right, y up, looking along -z), pixel ``(row, col)`` centred at ``(col + 0.5, row + 0.5)``,
lens distortion undone per pixel (OpenCV radial-tangential and fisheye models).
Ray directions are unit vectors; ``z_scale`` converts a distance along a ray to the camera's
z-depth (``z = distance * z_scale``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy import ndimage

from nerfreach.errors import NerfreachError
from nerfreach.nerf.cameras import Cameras, cameras_of


def camera_rays(
    camera_to_world: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    rows: np.ndarray,
    cols: np.ndarray,
    camera_model: str = "PINHOLE",
    distortion: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays through pixel centres of one camera, undistorted per pixel.

    Args:
        camera_to_world: (4, 4) pose, OpenGL camera axes.
        fx, fy, cx, cy: intrinsics in pixels.
        rows, cols: (K,) integer pixel indices.
        camera_model, distortion: the lens (:mod:`nerfreach.nerf.cameras`; default pinhole).

    Returns:
        origins (K, 3), unit directions (K, 3), z_scale (K,), all float64.
    """
    cameras = Cameras(
        camera_to_world=np.asarray(camera_to_world, float)[None],
        fx=[fx],
        fy=[fy],
        cx=[cx],
        cy=[cy],
        width=1,
        height=1,
        camera_model=camera_model,
        distortion=None if distortion is None else np.asarray(distortion, float)[None],
    )
    return cameras.rays(0, np.asarray(rows), np.asarray(cols))


def view_rays(
    cameras, index: int, rows: np.ndarray | None = None, cols: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays of view ``index`` of any camera-like object (its lens model honoured)."""
    return cameras_of(cameras).rays(index, rows, cols)


def all_camera_rays(dataset, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays through every pixel of the views ``indices``, view-major, row-major inside a view.

    ``dataset`` is anything camera-like (a :class:`~nerfreach.nerf.cameras.Cameras`, a
    dataset); lens distortion is undone per pixel, the per-pixel directions are cached.
    """
    cameras = cameras_of(dataset)
    origins, directions, z_scale = [], [], []
    for index in indices:
        o, d, z = cameras.rays(int(index))
        origins.append(o)
        directions.append(d)
        z_scale.append(z)
    return np.concatenate(origins), np.concatenate(directions), np.concatenate(z_scale)


def intersect_box(
    origins: torch.Tensor, directions: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Slab test: entry and exit distances of rays through the box [lower, upper].

    Returns ``(t_near, t_far)``; a ray misses the box where ``t_far <= t_near``. Entry is
    clamped at 0 (the camera centre).
    """
    safe = torch.where(directions.abs() < 1e-12, torch.full_like(directions, 1e-12), directions)
    t0 = (lower - origins) / safe
    t1 = (upper - origins) / safe
    t_near = torch.minimum(t0, t1).amax(dim=-1).clamp_min(0.0)
    t_far = torch.maximum(t0, t1).amin(dim=-1)
    return t_near, t_far


def project_points(dataset, index: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates ``(u, v)`` (K, 2) and z-depth (K,) of world points in view ``index``.

    The lens model of camera-like ``dataset`` is applied (distorted pixel coordinates).
    """
    return cameras_of(dataset).project(index, points)


def look_at_center(dataset) -> np.ndarray:
    """The point nearest (least squares) to all optical axes: where the cameras look."""
    centres = dataset.camera_to_world[:, :3, 3]
    forwards = -dataset.camera_to_world[:, :3, 2]
    forwards = forwards / np.linalg.norm(forwards, axis=1, keepdims=True)
    projector = np.eye(3)[None] - forwards[:, :, None] * forwards[:, None, :]
    matrix = projector.sum(axis=0)
    vector = np.einsum("nij,nj->i", projector, centres)
    if np.linalg.cond(matrix) > 1e8:
        return centres.mean(axis=0)
    return np.linalg.solve(matrix, vector)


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


@dataclass
class RaySamples:
    """Packed samples of a ray batch after empty-space skipping, sorted by ray."""

    positions: torch.Tensor
    """(S, 3) sample positions."""
    ray_index: torch.Tensor
    """(S,) int64 index of each sample's ray (non-decreasing)."""
    distances: torch.Tensor
    """(S,) distance of each sample along its ray."""
    step: float
    """Distance between consecutive samples (the quadrature interval)."""


def march_rays(
    origins: torch.Tensor,
    directions: torch.Tensor,
    lower: torch.Tensor,
    upper: torch.Tensor,
    step: float,
    max_samples: int,
    occupied,
    offsets: torch.Tensor | None = None,
    coarse_occupied=None,
    coarse_factor: int = 1,
) -> RaySamples:
    """Evenly spaced samples inside the box, keeping only those where ``occupied`` is true.

    With ``coarse_occupied`` (a conservative, dilated version of ``occupied``) and
    ``coarse_factor`` k > 1, rays are first marched with step ``k * step`` and only the
    coarse intervals that may be occupied are refined into k fine samples each.

    Args:
        origins, directions: (R, 3) rays (unit directions).
        lower, upper: (3,) the scene box.
        step: sample spacing (metres).
        max_samples: cap on fine samples per ray.
        occupied: callable (K, 3) positions -> (K,) bool (the empty-space mask).
        offsets: (R,) in [0, 1): per-ray jitter of the samples (0.5 when None).
        coarse_occupied: callable like ``occupied``, true wherever a fine sample within
            ``k * step / 2`` may be occupied.
        coarse_factor: k.
    """
    t_near, t_far = intersect_box(origins, directions, lower, upper)
    hits = torch.nonzero(t_far > t_near).squeeze(-1)
    device = origins.device
    if hits.numel() == 0:
        empty = torch.zeros(0, device=device)
        return RaySamples(empty.view(0, 3), empty.long(), empty, step)
    t_near, t_far = t_near[hits], t_far[hits]
    offset = torch.full_like(t_near, 0.5) if offsets is None else offsets[hits]
    k = max(1, int(coarse_factor)) if coarse_occupied is not None else 1
    coarse_step = k * step
    counts = torch.ceil((t_far - t_near) / coarse_step).clamp(1, -(-max_samples // k)).long()
    longest = int(counts.max())
    j = torch.arange(longest, device=device, dtype=origins.dtype)[None, :]
    if k > 1:
        # the middle of each coarse interval's part inside the box (a last, partial
        # interval's centre may lie beyond the box, where nothing counts as occupied)
        starts = t_near[:, None] + j * coarse_step
        centres = 0.5 * (starts + torch.minimum(starts + coarse_step, t_far[:, None]))
        valid = j < counts[:, None]
        rows, cols = torch.nonzero(valid, as_tuple=True)
        coarse_positions = origins[hits[rows]] + directions[hits[rows]] * centres[rows, cols, None]
        keep = coarse_occupied(coarse_positions)
        rows, cols = rows[keep], cols[keep]
        fine = cols[:, None] * k + torch.arange(k, device=device)[None, :]
        rows = rows[:, None].expand_as(fine).reshape(-1)
        fine = fine.reshape(-1).to(origins.dtype)
    else:
        valid = j < counts[:, None]
        rows, cols = torch.nonzero(valid, as_tuple=True)
        fine = cols.to(origins.dtype)
    distances = t_near[rows] + (fine + offset[rows]) * step
    within = (distances < t_far[rows]) & (fine < max_samples)
    rows, distances = rows[within], distances[within]
    ray_index = hits[rows]
    positions = origins[ray_index] + directions[ray_index] * distances[:, None]
    keep = occupied(positions)
    return RaySamples(positions[keep], ray_index[keep], distances[keep], step)
