"""Volume rendering of packed ray samples (the emission-absorption quadrature).

For samples ``i`` of one ray with opacities ``alpha_i = 1 - exp(-sigma_i * delta)``, the
transmittance is ``T_i = prod_{j<i} (1 - alpha_j)`` and the weight ``w_i = T_i * alpha_i``;
accumulated opacity ``sum_i w_i = 1 - prod_i (1 - alpha_i)``.

Each sample stands for the interval of one step centred on it, of constant density. The
distance it contributes to a ray's expected depth is where the light that stops in that
interval stops on average (:func:`termination_fraction`), not its centre. In an opaque
interval light stops at its start, half a step before the centre, so surfaces rendered up to
half a step too deep, and depth supervision pulled the field's surfaces that far out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


def segment_sum(values: torch.Tensor, ray_index: torch.Tensor, num_rays: int) -> torch.Tensor:
    """Sums ``values`` (S, ...) per ray into (num_rays, ...)."""
    out = torch.zeros((num_rays, *values.shape[1:]), dtype=values.dtype, device=values.device)
    return out.index_add(0, ray_index, values)


def compositing_weights(
    alpha: torch.Tensor, ray_index: torch.Tensor, num_rays: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Weights ``w_i = T_i alpha_i`` and transmittances ``T_i`` of packed samples.

    Args:
        alpha: (S,) opacities in [0, 1) of samples sorted by ray.
        ray_index: (S,) non-decreasing ray of each sample.
        num_rays: the number of rays R.

    Returns:
        weights (S,), transmittance before each sample (S,).
    """
    if alpha.numel() == 0:
        return alpha, alpha
    log_one_minus = torch.log1p(-alpha.clamp(max=1.0 - 1e-7)).double()
    inclusive = torch.cumsum(log_one_minus, dim=0)
    exclusive = inclusive - log_one_minus
    counts = torch.bincount(ray_index, minlength=num_rays)
    starts = torch.cumsum(counts, dim=0) - counts
    segment_base = exclusive[starts.clamp(max=alpha.numel() - 1)]
    log_transmittance = exclusive - segment_base[ray_index]
    transmittance = torch.exp(log_transmittance).to(alpha.dtype)
    return transmittance * alpha, transmittance


def termination_fraction(optical_depth: torch.Tensor) -> torch.Tensor:
    """Where, as a fraction of its length, light that stops in an interval of constant
    density and optical depth ``x`` stops on average: ``1/x - 1/(e^x - 1)`` (1/2 for a faint
    interval, 0 for an opaque one)."""
    x = optical_depth
    far = x.clamp_min(1e-2)  # both branches are evaluated: keep this one finite
    exact = 1.0 / far - torch.exp(-far) / -torch.expm1(-far)
    return torch.where(x < 1e-2, 0.5 - x / 12.0 + x.pow(3) / 720.0, exact)


def colour_logit(rgb, like: torch.Tensor) -> torch.Tensor:
    """The sigmoid's inverse of a colour ``rgb`` (3,), clamped into [0.01, 0.99], with the
    dtype and device of ``like``: the pre-activation value at which a model shows that colour."""
    return torch.logit(torch.as_tensor(rgb).to(like).reshape(3).clamp(0.01, 0.99))


@dataclass
class RenderOutput:
    """Per-ray results of volume rendering."""

    rgb: torch.Tensor
    """(R, 3) colour composited over the background."""
    opacity: torch.Tensor
    """(R,) accumulated opacity."""
    distance: torch.Tensor
    """(R,) expected distance along the ray, normalised by the opacity (0 where empty)."""
    weights: torch.Tensor
    """(S,) sample weights."""


def composite(
    weights: torch.Tensor,
    colors: torch.Tensor,
    distances: torch.Tensor,
    ray_index: torch.Tensor,
    num_rays: int,
    background: torch.Tensor,
) -> RenderOutput:
    """Integrates colours and distances of packed samples with their weights.

    Args:
        weights: (S,) from :func:`compositing_weights`.
        colors: (S, 3) sample colours.
        distances: (S,) sample distances along their rays.
        ray_index: (S,) ray of each sample.
        num_rays: R.
        background: (3,) colour behind the scene.
    """
    opacity = segment_sum(weights, ray_index, num_rays)
    rgb = segment_sum(weights[:, None] * colors, ray_index, num_rays)
    rgb = rgb + (1.0 - opacity)[:, None] * background
    distance = segment_sum(weights * distances, ray_index, num_rays) / opacity.clamp_min(1e-6)
    return RenderOutput(rgb=rgb, opacity=opacity, distance=distance, weights=weights)


def render_rays(
    field,
    origins: torch.Tensor,
    directions: torch.Tensor,
    sampling,
    background: torch.Tensor,
    offsets: torch.Tensor | None = None,
) -> tuple[RenderOutput, object]:
    """Marches rays through ``field`` (a :class:`~nerfreach.nerf.fields.voxel.VoxelRadianceField`)
    and renders them; returns the per-ray output and the packed samples.

    Colour is decoded only where a sample's weight exceeds
    ``sampling.color_weight_threshold`` (the rest contribute at most that much).
    """
    from nerfreach.nerf.rendering.samplers import march_rays

    step_voxels = sampling.step_ratio
    step = step_voxels * field.voxel_size
    # Coarse marching: a coarse sample stands for k fine ones within k * step / 2 of it;
    # the mask dilated by r cells holds all of them when k * step / 2 < r * cell.
    radius = 2
    coarse_factor = max(1, math.ceil(2 * radius * field.occupancy_cell_size / step) - 1)
    samples = march_rays(
        origins,
        directions,
        field.lower,
        field.upper,
        step,
        sampling.max_samples_per_ray,
        field.occupied,
        offsets,
        coarse_occupied=lambda positions: field.occupied_dilated(positions, radius),
        coarse_factor=coarse_factor,
    )
    num_rays = origins.shape[0]
    positions, ray_index, distances = samples.positions, samples.ray_index, samples.distances
    if torch.is_grad_enabled() and positions.shape[0] > 0:
        # A forward-only pass finds the samples that matter (not yet terminated, not empty);
        # only those are evaluated again with gradients.
        with torch.no_grad():
            alpha = 1.0 - torch.exp(-field.density_per_voxel(positions) * step_voxels)
            weights, transmittance = compositing_weights(alpha, ray_index, num_rays)
            keep = (transmittance > sampling.termination_transmittance) & (
                alpha > sampling.skip_alpha
            )
            keep = torch.nonzero(keep).squeeze(-1)
        positions, ray_index, distances = positions[keep], ray_index[keep], distances[keep]
    optical_depth = field.density_per_voxel(positions) * step_voxels
    alpha = 1.0 - torch.exp(-optical_depth)
    weights, _ = compositing_weights(alpha, ray_index, num_rays)
    selected = torch.nonzero(weights.detach() > sampling.color_weight_threshold).squeeze(-1)
    colors = torch.zeros((weights.shape[0], 3), dtype=weights.dtype, device=weights.device)
    if selected.numel() > 0:
        decoded = field.color(positions[selected], directions, ray_index[selected])
        colors = colors.index_put((selected,), decoded)
    distances = distances + (termination_fraction(optical_depth) - 0.5) * step
    output = composite(weights, colors, distances, ray_index, num_rays, background)
    samples = type(samples)(positions, ray_index, distances, samples.step)
    return output, samples
