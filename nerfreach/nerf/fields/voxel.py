"""The radiance field ``F(x, d) -> (sigma, rgb)``: dense voxel grids plus a small decoder.

A dense density grid (trilinear, ``torch.nn.functional.grid_sample``) gives ``sigma``; a
coarser feature grid, decoded by a one-hidden-layer MLP together with a spherical-harmonic
encoding of the view direction, gives ``rgb``. Densities are stored in units of one voxel
edge (``sigma = softplus(raw + shift) / voxel``), so learning rates and initial opacity do
not depend on the scene's scale. An occupancy mask marks the cells that may hold matter;
samples elsewhere are skipped. This is the DirectVoxGO family (Sun et al., CVPR 2022).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as functional
from torch import nn

from nerfreach.nerf.config import FieldConfig
from nerfreach.nerf.rendering.compositing import colour_logit


def grid_shape_for(lower: np.ndarray, upper: np.ndarray, num_voxels: int) -> tuple[int, ...]:
    """Per-axis node counts giving cubic voxels and about ``num_voxels`` of them in the box."""
    extent = np.asarray(upper, float) - np.asarray(lower, float)
    voxel = float((np.prod(extent) / num_voxels) ** (1.0 / 3.0))
    return tuple(int(max(2, round(e / voxel))) for e in extent)


def spherical_harmonics(directions: torch.Tensor, degree: int) -> torch.Tensor:
    """Real spherical harmonics up to ``degree`` (0, 1 or 2) of unit directions (K, 3)."""
    x, y, z = directions.unbind(-1)
    terms = [torch.full_like(x, 0.28209479)]
    if degree >= 1:
        terms += [-0.48860251 * y, 0.48860251 * z, -0.48860251 * x]
    if degree >= 2:
        terms += [
            1.09254843 * x * y,
            -1.09254843 * y * z,
            0.31539157 * (2.0 * z * z - x * x - y * y),
            -1.09254843 * x * z,
            0.54627421 * (x * x - y * y),
        ]
    return torch.stack(terms, dim=-1)


class VoxelRadianceField(nn.Module):
    """Dense density grid + low-resolution feature grid + colour MLP, over a box.

    Args:
        lower, upper: (3,) corners of the scene box (world frame, metres).
        config: the field settings.
        num_voxels: the density grid's voxel budget (``config.num_voxels_initial`` if None).
    """

    def __init__(self, lower, upper, config: FieldConfig, num_voxels: int | None = None):
        super().__init__()
        self.config = config
        self.register_buffer("lower", torch.as_tensor(np.asarray(lower), dtype=torch.float32))
        self.register_buffer("upper", torch.as_tensor(np.asarray(upper), dtype=torch.float32))
        shape = grid_shape_for(lower, upper, num_voxels or config.num_voxels_initial)
        self.density = nn.Parameter(torch.zeros(1, 1, *shape))
        self.features = nn.Parameter(
            torch.zeros(1, config.feature_channels, *self._feature_shape())
        )
        encoding = (config.direction_degree + 1) ** 2 if config.direction_degree > 0 else 0
        self.decoder = nn.Sequential(
            nn.Linear(config.feature_channels + encoding, config.hidden_width),
            nn.ReLU(inplace=True),
            nn.Linear(config.hidden_width, 3),
        )
        self.register_buffer("occupancy", torch.ones(shape, dtype=torch.bool))

    def start_colour(self, rgb) -> None:
        """Sets the decoder's output bias so that an untrained field has about colour ``rgb``
        (3,) in (0, 1) everywhere (the rest of the decoder's output stays a small random
        term)."""
        with torch.no_grad():
            bias = self.decoder[-1].bias
            bias.copy_(colour_logit(rgb, bias))

    # ----------------------------------------------------------------- geometry of the grid
    @property
    def grid_shape(self) -> tuple[int, int, int]:
        """Node counts of the density grid along x, y, z."""
        return tuple(self.density.shape[2:])

    @property
    def voxel_size(self) -> float:
        """Edge length (metres) of one density voxel (mean over the axes)."""
        extent = (self.upper - self.lower).cpu().numpy()
        return float(np.mean(extent / (np.array(self.grid_shape) - 1)))

    @property
    def density_shift(self) -> float:
        """Bias so that an untrained voxel-length step has opacity ``alpha_init``."""
        return math.log(1.0 / (1.0 - self.config.alpha_init) - 1.0)

    def _feature_shape(self) -> tuple[int, int, int]:
        ratio = self.config.feature_voxel_ratio
        return tuple(max(2, int(round((s - 1) / ratio)) + 1) for s in self.density.shape[2:])

    def _affine(self, scale: torch.Tensor, offset: torch.Tensor, flip: bool):
        """``(matrix, bias)`` with ``positions @ matrix + bias`` = per-axis affine (one addmm)."""
        matrix = torch.diag(scale)
        if flip:
            matrix, offset = matrix.flip(-1), offset.flip(-1)
        return matrix.to(self.lower.dtype).contiguous(), offset.to(self.lower.dtype).contiguous()

    def _normalise(self, positions: torch.Tensor) -> torch.Tensor:
        """World positions (K, 3) -> grid_sample coordinates (1, K, 1, 1, 3), axes z, y, x."""
        key = (self.lower.data_ptr(), self.upper.data_ptr(), self.lower.device)
        cached = getattr(self, "_normalise_cache", None)
        if cached is None or cached[0] != key:
            scale = 2.0 / (self.upper - self.lower)
            cached = (key, self._affine(scale, -1.0 - self.lower * scale, flip=True))
            self._normalise_cache = cached
        matrix, bias = cached[1]
        return torch.addmm(bias, positions, matrix).view(1, -1, 1, 1, 3)

    # ------------------------------------------------------------------------- queries
    def raw_density(self, positions: torch.Tensor) -> torch.Tensor:
        """Trilinear raw density (K,) before the activation."""
        grid = self._normalise(positions)
        return functional.grid_sample(self.density, grid, align_corners=True).view(-1)

    def density_per_voxel(self, positions: torch.Tensor) -> torch.Tensor:
        """Density (K,) in units of 1 / voxel edge."""
        return functional.softplus(self.raw_density(positions) + self.density_shift)

    def density_per_metre(self, positions: torch.Tensor) -> torch.Tensor:
        """Density sigma (K,) in 1 / metre."""
        return self.density_per_voxel(positions) / self.voxel_size

    def color(
        self,
        positions: torch.Tensor,
        directions: torch.Tensor,
        ray_index: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Colour (K, 3) in [0, 1] at ``positions`` seen along unit ``directions``.

        ``directions`` is (K, 3), or (R, 3) per ray with ``ray_index`` (K,) naming each
        position's ray (the direction encoding is then computed once per ray).
        """
        grid = self._normalise(positions)
        features = functional.grid_sample(self.features, grid, align_corners=True)
        features = features.view(self.config.feature_channels, -1).t()
        inputs = [features]
        if self.config.direction_degree > 0:
            encoding = spherical_harmonics(directions, self.config.direction_degree)
            inputs.append(encoding if ray_index is None else encoding[ray_index])
        return torch.sigmoid(self.decoder(torch.cat(inputs, dim=-1)))

    def forward(
        self, positions: torch.Tensor, directions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``F(x, d)``: density sigma (K,) in 1/metre and colour (K, 3)."""
        return self.density_per_metre(positions), self.color(positions, directions)

    def dilated_occupancy(self, radius: int = 1) -> torch.Tensor:
        """The occupancy mask dilated by ``radius`` cells (cached per mask and radius)."""
        cached = getattr(self, "_dilated_cache", None)
        if cached is None or cached[0] is not self.occupancy or cached[1] != radius:
            grid = self.occupancy.float()[None, None]
            size = 2 * radius + 1
            dilated = functional.max_pool3d(grid, size, stride=1, padding=radius)[0, 0] > 0
            self._dilated_cache = (self.occupancy, radius, dilated)
        return self._dilated_cache[2]

    @property
    def occupancy_cell_size(self) -> float:
        """The smallest edge (metres) of an occupancy-mask cell."""
        extent = (self.upper - self.lower).cpu().numpy()
        return float(np.min(extent / np.array(self.occupancy.shape)))

    def occupied_dilated(self, positions: torch.Tensor, radius: int = 1) -> torch.Tensor:
        """Like :meth:`occupied` with the mask dilated by ``radius`` cells (coarse marching)."""
        return self.occupied(positions, self.dilated_occupancy(radius))

    def occupied(self, positions: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """(K,) bool: inside the box and in an occupied mask cell (nearest cell)."""
        mask = self.occupancy if mask is None else mask
        nx, ny, nz = mask.shape
        shape = torch.tensor(mask.shape, device=positions.device, dtype=positions.dtype)
        scale = shape / (self.upper - self.lower)
        # cell coordinates in [0, n] along each axis; outside the box maps to a padded
        # border of empty cells, so one gather answers both questions
        matrix, bias = self._affine(scale, 1.0 - self.lower * scale, flip=False)
        cells = torch.addmm(bias, positions, matrix).clamp_(0.0, float(max(nx, ny, nz) + 1))
        padded = self._padded_mask(mask)
        cells = cells.long()
        cells[:, 0].clamp_(max=nx + 1)
        cells[:, 1].clamp_(max=ny + 1)
        cells[:, 2].clamp_(max=nz + 1)
        flat = (cells[:, 0] * (ny + 2) + cells[:, 1]) * (nz + 2) + cells[:, 2]
        return padded.view(-1)[flat]

    def _padded_mask(self, mask: torch.Tensor) -> torch.Tensor:
        """``mask`` with one empty cell around it (cached per mask tensor)."""
        cache = getattr(self, "_padded_cache", {})
        key = id(mask)
        if key not in cache or cache[key][0] is not mask:
            padded = functional.pad(mask[None, None].float(), (1, 1, 1, 1, 1, 1))[0, 0] > 0
            cache = {k: v for k, v in cache.items() if v[0] is self.occupancy}
            cache[key] = (mask, padded)
            self._padded_cache = cache
        return cache[key][1]

    # --------------------------------------------------------------------- coarse to fine
    @torch.no_grad()
    def grow(self, num_voxels: int) -> None:
        """Resamples the density and feature grids (trilinear) to a finer voxel budget."""
        shape = grid_shape_for(self.lower.cpu().numpy(), self.upper.cpu().numpy(), num_voxels)
        if shape == self.grid_shape:
            return
        density = functional.interpolate(
            self.density.data, size=shape, mode="trilinear", align_corners=True
        )
        self.density = nn.Parameter(density)
        features = functional.interpolate(
            self.features.data, size=self._feature_shape(), mode="trilinear", align_corners=True
        )
        self.features = nn.Parameter(features)

    @torch.no_grad()
    def peak_opacity(self, cell_shape: tuple[int, int, int]) -> torch.Tensor:
        """Maximum one-voxel opacity of the density grid over each cell of ``cell_shape``."""
        raw = functional.adaptive_max_pool3d(self.density.data, cell_shape)[0, 0]
        return 1.0 - torch.exp(-functional.softplus(raw + self.density_shift))

    @torch.no_grad()
    def update_occupancy(self, threshold: float, silhouette: torch.Tensor | None) -> None:
        """Marks empty the cells whose peak opacity is below ``threshold`` (dilated by one
        cell), within the silhouette-carved cells ``silhouette`` when given."""
        shape = tuple(self.occupancy.shape)
        occupied = (self.peak_opacity(shape) > threshold).float()[None, None]
        occupied = functional.max_pool3d(occupied, 3, stride=1, padding=1)[0, 0] > 0
        if silhouette is not None:
            occupied &= silhouette
        self.occupancy = occupied

    def density_nodes(self) -> tuple[torch.Tensor, torch.Tensor]:
        """World positions (K, 3) of all density-grid nodes and their one-voxel opacity (K,)."""
        axes = [
            torch.linspace(float(self.lower[i]), float(self.upper[i]), self.grid_shape[i])
            for i in range(3)
        ]
        nodes = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, 3)
        with torch.no_grad():
            opacity = 1.0 - torch.exp(
                -functional.softplus(self.density.data.reshape(-1).cpu() + self.density_shift)
            )
            occupied = self.occupied(nodes.to(self.lower.device)).cpu()
        return nodes, torch.where(occupied, opacity, torch.zeros_like(opacity))
