"""The training losses of the radiance field, one function per term.

:func:`training_loss` adds them with the weights of :class:`~nerfreach.nerf.config.LossConfig`
and returns the parts separately, so the trainer logs each one.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as functional

from nerfreach.nerf.config import LossConfig
from nerfreach.nerf.rendering.compositing import RenderOutput, segment_sum


@dataclass
class RayBatch:
    """What the images say about one batch of rays."""

    rgb: torch.Tensor
    """(R, 3) target colours (composited over the known background where there is one)."""
    alpha: torch.Tensor | None
    """(R,) target opacity (image alpha or mask), or None where the images carry none."""
    depth: torch.Tensor | None
    """(R,) target z-depth in metres (0 = unknown), or None without depth."""
    z_scale: torch.Tensor
    """(R,) factor from distance along the ray to z-depth."""


def photometric(output: RenderOutput, batch: RayBatch) -> torch.Tensor:
    """Mean squared error of the composited colour."""
    return functional.mse_loss(output.rgb, batch.rgb)


def opacity(output: RenderOutput, batch: RayBatch) -> torch.Tensor:
    """Mean squared error between accumulated opacity and the image alpha (0 without one)."""
    if batch.alpha is None:
        return output.opacity.new_zeros(())
    return functional.mse_loss(output.opacity, batch.alpha)


def opacity_entropy(output: RenderOutput) -> torch.Tensor:
    """Mean binary entropy of the accumulated opacity (pushes it to 0 or 1)."""
    value = output.opacity.clamp(1e-5, 1 - 1e-5)
    return -(value * value.log() + (1 - value) * (1 - value).log()).mean()


def depth(
    output: RenderOutput, samples, batch: RayBatch, voxel_size: float, clamp: float
) -> torch.Tensor:
    """Mean over rays with a depth target of ``sum_i w_i min(((z_i - z) / voxel)^2, clamp)``
    plus ``clamp`` times the transmittance left past the last sample (light that passes the
    true surface counts as the largest error)."""
    if batch.depth is None or samples.ray_index.numel() == 0:
        return output.opacity.new_zeros(())
    rays = batch.depth.shape[0]
    sample_depth = samples.distances * batch.z_scale[samples.ray_index]
    target = batch.depth[samples.ray_index]
    error = ((sample_depth - target) / voxel_size).square().clamp(max=clamp) * (target > 0)
    per_ray = segment_sum(output.weights * error, samples.ray_index, rays)
    per_ray = per_ray + (1.0 - output.opacity) * clamp
    has_target = batch.depth > 0
    return (per_ray * has_target).sum() / has_target.sum().clamp_min(1)


def free_space(
    output: RenderOutput, samples, batch: RayBatch, voxel_size: float, margin: float
) -> torch.Tensor:
    """Mean over rays with a depth target of the weight of their samples more than
    ``margin`` voxels before it: the light that stops where the depth image says space is
    empty."""
    if batch.depth is None or samples.ray_index.numel() == 0:
        return output.opacity.new_zeros(())
    rays = batch.depth.shape[0]
    sample_depth = samples.distances * batch.z_scale[samples.ray_index]
    target = batch.depth[samples.ray_index]
    ahead = (target > 0) & (sample_depth < target - margin * voxel_size)
    per_ray = segment_sum(output.weights * ahead, samples.ray_index, rays)
    has_target = batch.depth > 0
    return (per_ray * has_target).sum() / has_target.sum().clamp_min(1)


def _exclusive_segment_cumsum(values: torch.Tensor, ray_index: torch.Tensor) -> torch.Tensor:
    """Per sample, the sum of ``values`` over the earlier samples of its own ray (packed
    samples sorted by ray)."""
    inclusive = torch.cumsum(values, dim=0)
    exclusive = inclusive - values
    first = torch.ones_like(ray_index, dtype=torch.bool)
    first[1:] = ray_index[1:] != ray_index[:-1]
    starts = torch.cummax(torch.where(first, torch.arange(len(values)), 0), dim=0).values
    return exclusive - exclusive[starts]


def distortion(output: RenderOutput, samples, voxel_size: float) -> torch.Tensor:
    """Mean over rays of mip-NeRF 360's distortion of the field's sample weights, with
    distances in voxels: ``sum_ij w_i w_j |s_i - s_j| + 1/3 sum_i w_i^2 delta_i`` (Barron et
    al., CVPR 2022, eq. 15). It is small when a ray's light stops at one depth (a surface)
    and large when it is spread through space: without a silhouette, nothing else keeps a
    scene's density from filling the space in front of its surfaces. The pairwise sum, for
    samples in order along each ray, is ``2 sum_i w_i (s_i W_i - S_i)`` with ``W_i`` and
    ``S_i`` the sums of ``w_j`` and ``w_j s_j`` over the earlier samples ``j``."""
    if samples.ray_index.numel() == 0:
        return output.opacity.new_zeros(())
    weights = output.weights
    position = samples.distances / voxel_size
    before = _exclusive_segment_cumsum(weights, samples.ray_index)
    weighted_before = _exclusive_segment_cumsum(weights * position, samples.ray_index)
    pairwise = 2.0 * weights * (position * before - weighted_before)
    uniform = weights.square() * (samples.step / voxel_size) / 3.0
    return (pairwise + uniform).sum() / output.opacity.shape[0]


def total_variation(density: torch.Tensor) -> torch.Tensor:
    """Mean squared difference of neighbouring cells of a (1, 1, X, Y, Z) grid."""
    grid = density[0, 0]
    return (
        (grid[1:] - grid[:-1]).square().mean()
        + (grid[:, 1:] - grid[:, :-1]).square().mean()
        + (grid[:, :, 1:] - grid[:, :, :-1]).square().mean()
    )


def training_loss(
    output: RenderOutput,
    samples,
    batch: RayBatch,
    field,
    config: LossConfig,
    step: int,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The weighted sum of the terms, and each term (unweighted, detached) by name."""
    parts = {"rgb": photometric(output, batch)}
    total = config.rgb * parts["rgb"]
    if batch.alpha is not None and config.opacity > 0:
        parts["opacity"] = opacity(output, batch)
        total = total + config.opacity * parts["opacity"]
    if config.background_entropy > 0:
        parts["entropy"] = opacity_entropy(output)
        total = total + config.background_entropy * parts["entropy"]
    if batch.depth is not None and config.depth > 0:
        parts["depth"] = depth(output, samples, batch, field.voxel_size, config.depth_clamp)
        total = total + config.depth * parts["depth"]
    if batch.depth is not None and config.free_space > 0:
        parts["free_space"] = free_space(
            output, samples, batch, field.voxel_size, config.free_space_margin
        )
        total = total + config.free_space * parts["free_space"]
    if config.distortion > 0 and batch.alpha is None:
        parts["distortion"] = distortion(output, samples, field.voxel_size)
        total = total + config.distortion * parts["distortion"]
    if config.total_variation > 0 and step % config.total_variation_every == 0:
        parts["tv"] = total_variation(field.density)
        total = total + config.total_variation * parts["tv"]
    return total, {name: value.detach() for name, value in parts.items()}


def shell_loss(
    background, weights: torch.Tensor, distances: torch.Tensor, config: LossConfig, step: int
) -> tuple[torch.Tensor | None, dict[str, torch.Tensor]]:
    """The background shells' terms: the distortion of their weights (R, C) at their
    distances (R, C) along each ray, and the total variation of their opacity textures and
    of their colour panorama (every ``total_variation_every`` steps, with the density
    grid's). Returns their weighted sum (None when no term applies) and each term
    (unweighted, detached) by name."""
    terms = []
    parts = {}
    if config.background_distortion > 0:
        parts["distortion"] = background.distortion(weights, distances)
        terms.append(config.background_distortion * parts["distortion"])
    if step % config.total_variation_every == 0:
        priors = {
            "shell_opacity_tv": (
                config.background_opacity_total_variation,
                background.opacity_total_variation,
            ),
            "shell_colour_tv": (
                config.background_colour_total_variation,
                background.colour_total_variation,
            ),
        }
        for name, (weight, term) in priors.items():
            if weight > 0:
                parts[name] = term()
                terms.append(weight * parts[name])
    total = sum(terms[1:], terms[0]) if terms else None
    return total, {name: value.detach() for name, value in parts.items()}
