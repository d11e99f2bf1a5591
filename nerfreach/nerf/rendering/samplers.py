"""Ray marching with empty-space skipping: samples only where the field may hold matter."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nerfreach.nerf.rendering.rays import intersect_box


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
