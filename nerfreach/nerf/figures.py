"""Pictures of NeRF training and extraction (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from nerfreach.io_utils import atomic_save


def _save(figure, path: Path) -> Path:
    atomic_save(path, lambda temporary: figure.savefig(temporary, dpi=110, bbox_inches="tight"))
    plt.close(figure)
    return Path(path)


def save_view_comparison(
    targets: np.ndarray, renders: np.ndarray, path, max_views: int = 4
) -> Path:
    """Held-out views (top row) beside their renderings (bottom row), with per-view PSNR."""
    count = min(max_views, len(targets))
    figure, axes = plt.subplots(2, max(count, 1), figsize=(2.6 * max(count, 1), 5.4), squeeze=False)
    for column in range(count):
        mse = float(np.mean((targets[column] - renders[column]) ** 2))
        psnr = -10.0 * np.log10(max(mse, 1e-12))
        axes[0, column].imshow(np.clip(targets[column], 0, 1))
        axes[0, column].set_title(f"held-out view {column}", fontsize=8)
        axes[1, column].imshow(np.clip(renders[column], 0, 1))
        axes[1, column].set_title(f"rendered, {psnr:.1f} dB", fontsize=8)
    for axis in axes.ravel():
        axis.axis("off")
    return _save(figure, path)


def save_training_curve(history: list[dict], path) -> Path:
    """Loss (log scale) and batch PSNR against the step."""
    figure, (loss_axis, psnr_axis) = plt.subplots(1, 2, figsize=(9, 3.2))
    steps = [entry["step"] for entry in history]
    loss_axis.semilogy(steps, [max(entry["loss"], 1e-12) for entry in history])
    loss_axis.set_xlabel("step")
    loss_axis.set_ylabel("loss")
    loss_axis.grid(True, alpha=0.3)
    psnr_axis.plot(steps, [entry["psnr"] for entry in history], color="tab:green")
    psnr_axis.set_xlabel("step")
    psnr_axis.set_ylabel("batch PSNR (dB)")
    psnr_axis.grid(True, alpha=0.3)
    figure.suptitle("radiance field training")
    return _save(figure, path)


def save_point_cloud_hull(
    points: np.ndarray,
    hull_vertices: np.ndarray,
    hull_faces: np.ndarray,
    path,
    title: str = "point cloud and inflated convex hull",
    max_points: int = 20000,
    crop_corners: np.ndarray | None = None,
    suspect_corners: np.ndarray | None = None,
) -> Path:
    """The point cloud with its hull's triangles (like the paper's Figs. 5-6), 2 views.

    With ``crop_corners`` ((8, 3), index bits x, y, z as in ``CropBox.corners``), the crop
    box's edges are drawn too; with ``suspect_corners`` (the same layout), a box in red
    around matter the views agree on but the hull leaves out.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    points = np.asarray(points)
    if len(points) > max_points:
        points = points[np.random.default_rng(0).choice(len(points), max_points, replace=False)]
    figure = plt.figure(figsize=(10, 4.6))
    lower = np.minimum(points.min(axis=0), hull_vertices.min(axis=0))
    upper = np.maximum(points.max(axis=0), hull_vertices.max(axis=0))
    for corners in (crop_corners, suspect_corners):
        if corners is not None:
            lower = np.minimum(lower, corners.min(axis=0))
            upper = np.maximum(upper, corners.max(axis=0))
    edges = [(a, a | bit) for a in range(8) for bit in (1, 2, 4) if not a & bit]
    center, half = (lower + upper) / 2, float((upper - lower).max()) / 2
    for column, (elevation, azimuth) in enumerate([(25, -60), (75, 30)]):
        axis = figure.add_subplot(1, 2, column + 1, projection="3d")
        axis.scatter(points[:, 0], points[:, 1], points[:, 2], s=0.5, c="tab:blue", alpha=0.6)
        triangles = hull_vertices[hull_faces]
        axis.add_collection3d(
            Poly3DCollection(
                triangles,
                facecolor=(1.0, 0.5, 0.1, 0.12),
                edgecolor=(0.8, 0.3, 0.0, 0.5),
                linewidths=0.3,
            )
        )
        for corners, colour in ((crop_corners, "tab:green"), (suspect_corners, "tab:red")):
            if corners is not None:
                for first, second in edges:
                    axis.plot(*corners[[first, second]].T, color=colour, linewidth=0.8)
        for setter, value in zip(
            (axis.set_xlim, axis.set_ylim, axis.set_zlim), center, strict=True
        ):
            setter(value - half, value + half)
        axis.set_box_aspect((1, 1, 1))
        axis.view_init(elev=elevation, azim=azimuth)
        axis.set_xlabel("x (m)")
        axis.set_ylabel("y (m)")
        axis.set_zlabel("z (m)")
    crop_text = ", crop box in green" if crop_corners is not None else ""
    crop_text += ", unexplained matter in red" if suspect_corners is not None else ""
    figure.suptitle(f"{title}: {len(points)} points, {len(hull_faces)} hull triangles{crop_text}")
    return _save(figure, path)
