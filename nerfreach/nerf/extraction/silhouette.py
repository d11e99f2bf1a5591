"""The silhouette check: the smallest inflation of a hull whose projection covers every
foreground pixel of the training views (needs only cameras and masks, never ground truth)."""

from __future__ import annotations

import numpy as np

from nerfreach.geometry import Polytope


def ray_margins(polytope: Polytope, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """For each ray ``o + t d`` (t >= 0), the smallest ``m >= 0`` with the ray meeting
    ``{x : A x <= b + m}``: ``min_t max_i (a_i . o - b_i + t a_i . d)``, a convex piecewise
    linear function of t, minimised by bisection on the sign of its slope."""
    offsets = origins @ polytope.A.T - polytope.b  # (R, m)
    slopes = directions @ polytope.A.T  # (R, m)
    reach = np.linalg.norm(polytope.vertices - origins[:, None, :], axis=2).max(axis=1)
    low, high = np.zeros(len(origins)), reach + 1.0
    rows = np.arange(len(origins))
    for _ in range(60):
        middle = 0.5 * (low + high)
        active = np.argmax(offsets + middle[:, None] * slopes, axis=1)
        rising = slopes[rows, active] > 0
        high = np.where(rising, middle, high)
        low = np.where(rising, low, middle)
    values = [(offsets + t[:, None] * slopes).max(axis=1) for t in (low, high, np.zeros_like(low))]
    return np.maximum(np.minimum.reduce(values), 0.0)


def pixel_corners(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The corners of a mask's set pixels, as the fractional (row, col) "pixel indices" whose
    centre they are (pixel ``(r, c)`` spans ``[c, c + 1] x [r, r + 1]``, its centre at
    index ``(r, c)``, its top-left corner at ``(r - 0.5, c - 0.5)``); each corner once."""
    padded = np.pad(np.asarray(mask, bool), 1)
    corner = padded[:-1, :-1] | padded[:-1, 1:] | padded[1:, :-1] | padded[1:, 1:]
    rows, cols = np.nonzero(corner)  # corner (i, j) lies at image point (j, i)
    return rows - 0.5, cols - 0.5


def silhouette_margin(
    polytope: Polytope, cameras, masks: np.ndarray, corners: bool = False
) -> dict:
    """The smallest inflation of ``polytope`` whose projection covers every foreground pixel.

    Every training pixel whose mask is set sees the object along the ray through its centre
    (the label images are point-sampled), so any hull that contains the object meets each
    of these rays. With ``corners``, the rays through the four corners of each set pixel
    must meet it instead: the projection of a convex hull is convex, so it then covers the
    whole of each pixel (a mask set where any of a pixel's full-resolution pixels is: the
    hull then covers the full-resolution mask).

    Args:
        polytope: the (uninflated) hull.
        cameras: a :class:`~nerfreach.nerf.data.cameras.Cameras` (or dataset) of the views.
        masks: (V, H, W) bool foreground masks of those views (alpha > 0.5).
        corners: test the pixels' corners rather than their centres.

    Returns:
        ``{"margin_m", "uncovered_pixels", "foreground_pixels", "worst_view"}`` (with
        ``corners``, the pixels counted are corners).
    """
    from scipy.spatial import ConvexHull, QhullError

    from nerfreach.nerf.rendering.rays import camera_rays, project_points

    masks = np.asarray(masks, bool)
    worst, worst_view, uncovered, total = 0.0, -1, 0, 0
    for view in range(len(masks)):
        rows, cols = pixel_corners(masks[view]) if corners else np.nonzero(masks[view])
        total += rows.size
        if rows.size == 0:
            continue
        uv, depth = project_points(cameras, view, polytope.vertices)
        centres = np.stack([cols + 0.5, rows + 0.5], axis=1)
        outside = np.ones(rows.size, bool)
        if np.all(depth > 1e-6):
            try:
                outline = ConvexHull(uv).equations  # (k, 3): n . p + c <= 0 inside
                distance = (centres @ outline[:, :2].T + outline[:, 2]).max(axis=1)
                outside = distance > 0.0
            except QhullError:
                pass
        if not outside.any():
            continue
        if hasattr(cameras, "rays"):  # cameras with a lens model undistort their pixels
            origins, directions, _ = cameras.rays(view, rows[outside], cols[outside])
        else:
            origins, directions, _ = camera_rays(
                cameras.camera_to_world[view],
                cameras.fx[view],
                cameras.fy[view],
                cameras.cx[view],
                cameras.cy[view],
                rows[outside],
                cols[outside],
            )
        needed = ray_margins(polytope, origins, directions)
        uncovered += int(np.count_nonzero(needed > 0))
        if needed.size and needed.max() > worst:
            worst, worst_view = float(needed.max()), view
    return {
        "margin_m": worst,
        "uncovered_pixels": uncovered,
        "foreground_pixels": int(total),
        "worst_view": int(worst_view),
    }
