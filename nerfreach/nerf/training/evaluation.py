"""Held-out evaluation of a field: whole views rendered, PSNR against the photos.

:func:`evaluate_held_out` renders at most ``eval_max_views`` held-out views (evenly spread),
bounded in time by ``eval_max_seconds``, and returns a typed :class:`HeldOutEvaluation`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from nerfreach.nerf.config import TrainerConfig
from nerfreach.nerf.fields.voxel import VoxelRadianceField
from nerfreach.nerf.rendering.compositing import render_rays
from nerfreach.nerf.rendering.rays import all_camera_rays


def psnr_from_mse(mse: float) -> float:
    """Peak signal-to-noise ratio (dB) of images in [0, 1]."""
    return float(-10.0 * math.log10(max(mse, 1e-12)))


def background_colours(background, config: TrainerConfig, origins, directions, jitter=None):
    """Per-ray colour behind the object: the background model's, or the known colour."""
    if background is not None:
        return background.render(origins, directions, jitter)
    return torch.tensor(config.background, dtype=torch.float32, device=origins.device)


@torch.no_grad()
def render_views(
    field: VoxelRadianceField,
    cameras,
    indices,
    config: TrainerConfig,
    device,
    background=None,
    max_seconds: float | None = None,
) -> dict[str, np.ndarray]:
    """Renders whole views: rgb (V, H, W, 3), opacity (V, H, W), z-depth (V, H, W).

    With ``max_seconds``, stops after the view that passes that time (at least one view).
    """
    height, width = cameras.height, cameras.width
    started = time.perf_counter()
    rgbs, opacities, depths = [], [], []
    for index in indices:
        if max_seconds is not None and rgbs and time.perf_counter() - started > max_seconds:
            break
        origins, directions, z_scale = all_camera_rays(cameras, [index])
        origins = torch.as_tensor(origins, dtype=torch.float32, device=device)
        directions = torch.as_tensor(directions, dtype=torch.float32, device=device)
        z_scale = torch.as_tensor(z_scale, dtype=torch.float32, device=device)
        rgb, opacity, depth = [], [], []
        for start in range(0, origins.shape[0], config.eval_chunk_rays):
            chunk = slice(start, start + config.eval_chunk_rays)
            behind = background_colours(background, config, origins[chunk], directions[chunk])
            output, _ = render_rays(
                field, origins[chunk], directions[chunk], config.sampling, behind
            )
            rgb.append(output.rgb)
            opacity.append(output.opacity)
            depth.append(output.distance * z_scale[chunk])
        rgbs.append(torch.cat(rgb).clamp(0, 1).cpu().numpy().reshape(height, width, 3))
        opacities.append(torch.cat(opacity).cpu().numpy().reshape(height, width))
        depths.append(torch.cat(depth).cpu().numpy().reshape(height, width))
    return {"rgb": np.stack(rgbs), "opacity": np.stack(opacities), "depth": np.stack(depths)}


def target_colours(images: np.ndarray, background, alpha: bool) -> np.ndarray:
    """Target colours: composited over the known background when the images carry alpha."""
    if not alpha:
        return images[..., :3]
    weight = images[..., 3:4]
    return images[..., :3] * weight + np.asarray(background, np.float32) * (1.0 - weight)


def spread_views(indices: np.ndarray, count: int) -> np.ndarray:
    """At most ``count`` of ``indices``, evenly spread."""
    if indices.size <= count:
        return indices
    return indices[np.round(np.linspace(0, indices.size - 1, count)).astype(int)]


@dataclass(frozen=True)
class HeldOutEvaluation:
    """What the held-out views say about a trained field."""

    psnr: float
    """Mean PSNR (dB) over the rendered views."""
    per_view: list[float]
    """PSNR (dB) of each rendered view."""
    views: np.ndarray
    """The dataset indices of the rendered views."""
    truth: np.ndarray
    """(V, H, W, 3) their photos (composited over the known background where alpha exists)."""
    rendered: np.ndarray
    """(V, H, W, 3) their renderings."""
    seconds: float
    """Wall time of the evaluation."""


def evaluate_held_out(
    field, dataset, config: TrainerConfig, device, background, alpha: bool
) -> HeldOutEvaluation:
    """Renders the dataset's held-out views (the first training views when it holds none)."""
    started = time.perf_counter()
    test_views = np.asarray(dataset.test_indices, dtype=np.int64)
    train_views = np.asarray(dataset.train_indices, dtype=np.int64)
    views = test_views if test_views.size else train_views[: min(4, train_views.size)]
    views = spread_views(views, config.eval_max_views)
    rendered = render_views(
        field, dataset, views, config, device, background, config.eval_max_seconds
    )
    views = views[: len(rendered["rgb"])]
    truth = target_colours(dataset.images[views], config.background, alpha)
    per_view = [
        psnr_from_mse(float(np.mean((r - t) ** 2)))
        for r, t in zip(rendered["rgb"], truth, strict=True)
    ]
    return HeldOutEvaluation(
        psnr=float(np.mean(per_view)),
        per_view=per_view,
        views=views,
        truth=truth,
        rendered=rendered["rgb"],
        seconds=time.perf_counter() - started,
    )
