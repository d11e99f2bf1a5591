"""Camera rays: pixel rays of the cameras, box intersection, projection, the look-at point.

Conventions follow :class:`nerfreach.nerf.data.cameras.Cameras`: OpenGL camera axes
(x right, y up, looking along -z), pixel ``(row, col)`` centred at ``(col + 0.5, row + 0.5)``,
lens distortion undone per pixel (OpenCV radial-tangential and fisheye models).
Ray directions are unit vectors; ``z_scale`` converts a distance along a ray to the camera's
z-depth (``z = distance * z_scale``).
"""

from __future__ import annotations

import numpy as np
import torch

from nerfreach.nerf.data.cameras import Cameras, cameras_of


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
        camera_model, distortion: the lens (:mod:`nerfreach.nerf.data.cameras`; default pinhole).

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

    ``dataset`` is anything camera-like (a :class:`~nerfreach.nerf.data.cameras.Cameras`, a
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
