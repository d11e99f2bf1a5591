"""What lies beyond the object: a coarse grid over contracted far space (mip-NeRF 360).

Positions are normalised by the scene box (centre ``c``, half diagonal ``h``, so the
unit ball holds the box):
``u = (x - c) / h``; the contraction ``contract(u) = u`` for ``|u| <= 1`` and
``(2 - 1 / |u|) u / |u|`` beyond maps all of space into the ball of radius 2, so a dense
grid over ``[-2, 2]^3`` holds a room of any size, ever coarser with distance
(Barron et al., CVPR 2022). Each ray is sampled from where it leaves the scene box (or, if it
misses the box, from where it passes closest to it) to ``far_factor`` box radii, uniformly
in disparity, and the samples are composited behind the object's field. Light that passes
the last sample takes a learned constant colour.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as functional
from torch import nn


def contract(u: torch.Tensor) -> torch.Tensor:
    """mip-NeRF 360's contraction of normalised positions (K, 3) into the radius-2 ball."""
    norm = u.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return torch.where(norm <= 1.0, u, (2.0 - 1.0 / norm) * u / norm)


class BackgroundField(nn.Module):
    """Density and colour on a dense grid over contracted space around a scene box.

    Args:
        lower, upper: (3,) corners of the scene box.
        resolution: grid nodes per axis over ``[-2, 2]``.
        samples: samples per ray.
        far_factor: the last sample's distance beyond the box, in box radii.
    """

    def __init__(
        self,
        lower: torch.Tensor,
        upper: torch.Tensor,
        resolution: int = 64,
        samples: int = 32,
        far_factor: float = 200.0,
    ):
        super().__init__()
        lower = torch.as_tensor(lower, dtype=torch.float32)
        upper = torch.as_tensor(upper, dtype=torch.float32)
        self.register_buffer("center", (lower + upper) / 2)
        self.register_buffer("radius", ((upper - lower) / 2).norm().reshape(()))
        self.samples = int(samples)
        self.far_factor = float(far_factor)
        shape = (int(resolution),) * 3
        self.grid = nn.Parameter(torch.zeros(1, 4, *shape))
        self.far_colour = nn.Parameter(torch.zeros(3))
        self.cell = 4.0 / (int(resolution) - 1)
        self.shift = math.log(1.0 / (1.0 - 1e-2) - 1.0)

    def _query(self, contracted: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        grid = (contracted / 2.0).flip(-1).view(1, -1, 1, 1, 3)
        values = functional.grid_sample(self.grid, grid, align_corners=True).view(4, -1).t()
        return functional.softplus(values[:, 0] + self.shift), torch.sigmoid(values[:, 1:])

    def render(
        self, origins: torch.Tensor, directions: torch.Tensor, jitter: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Colour (R, 3) of the far scene seen along unit rays, composited over its far colour.

        Args:
            origins, directions: (R, 3) rays.
            jitter: (R,) offsets in [0, 1) of the samples inside their intervals (training).
        """
        rays = origins.shape[0]
        u_origin = (origins - self.center) / self.radius
        # leave the unit ball around the box (contracted space is linear inside it)
        along = -(u_origin * directions).sum(-1)
        closest = (u_origin + along[:, None] * directions).square().sum(-1)
        exit_distance = along + (1.0 - closest).clamp_min(0).sqrt()
        start = exit_distance.clamp_min(along.clamp_min(0)).clamp_min(1e-3)
        end = start + self.far_factor
        steps = torch.arange(self.samples + 1, dtype=origins.dtype, device=origins.device)
        fraction = steps / self.samples  # interval edges, uniform in disparity
        edges = 1.0 / (1.0 / start[:, None] * (1.0 - fraction) + 1.0 / end[:, None] * fraction)
        offset = 0.5 if jitter is None else jitter[:, None]
        mids = edges[:, :-1] + (edges[:, 1:] - edges[:, :-1]) * offset
        u = u_origin[:, None, :] + mids[..., None] * directions[:, None, :]
        contracted = contract(u.reshape(-1, 3))
        density, colour = self._query(contracted)
        spacing = contract(u_origin[:, None, :] + edges[..., None] * directions[:, None, :])
        lengths = (spacing[:, 1:] - spacing[:, :-1]).norm(dim=-1)  # contracted interval lengths
        alpha = 1.0 - torch.exp(-density.view(rays, self.samples) * lengths / self.cell)
        transmittance = torch.cumprod(
            torch.cat([alpha.new_ones(rays, 1), 1.0 - alpha + 1e-10], dim=1), dim=1
        )
        weights = alpha * transmittance[:, :-1]
        rgb = (weights[..., None] * colour.view(rays, self.samples, 3)).sum(1)
        return rgb + transmittance[:, -1:] * torch.sigmoid(self.far_colour)
