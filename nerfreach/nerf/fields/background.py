r"""What lies beyond the object, for images without alpha: two models behind one protocol.

Both are :class:`Background`\ s: torch modules that start at a colour and give the colour seen
along each ray behind the field.

- :class:`ShellBackground` (the default): spherical shells of opacity around the object's box
  and one colour panorama, a multi-sphere image (its docstring says why a room needs 2-D
  textures, not a 3-D grid, and one colour panorama, not a colour texture per shell).
- :class:`BackgroundField`: a coarse grid over contracted far space (mip-NeRF 360).

For the grid, positions are normalised by the scene box (centre ``c``, half diagonal ``h``, so the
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
from typing import Protocol, runtime_checkable

import torch
import torch.nn.functional as functional
from torch import nn

from nerfreach.nerf.rendering.compositing import colour_logit
from nerfreach.nerf.rendering.rays import intersect_box


@runtime_checkable
class Background(Protocol):
    """What the renderer composites behind the field: a colour per ray."""

    def start_colour(self, rgb) -> None:
        """Starts the background at one colour (the images' mean), before training."""

    def render(
        self, origins: torch.Tensor, directions: torch.Tensor, jitter: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Colour (R, 3) seen behind the field along unit rays (``jitter``: (R,) sample
        offsets in [0, 1) while training)."""

    def parameters(self):
        """The trained tensors (a ``torch.nn.Module``'s)."""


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
        start_at_box: bool = False,
    ):
        super().__init__()
        lower = torch.as_tensor(lower, dtype=torch.float32)
        upper = torch.as_tensor(upper, dtype=torch.float32)
        self.register_buffer("lower", lower)
        self.register_buffer("upper", upper)
        self.register_buffer("start_at_box", torch.tensor(bool(start_at_box)))
        self.register_buffer("center", (lower + upper) / 2)
        self.register_buffer("radius", ((upper - lower) / 2).norm().reshape(()))
        self.samples = int(samples)
        self.far_factor = float(far_factor)
        shape = (int(resolution),) * 3
        self.grid = nn.Parameter(torch.zeros(1, 4, *shape))
        self.far_colour = nn.Parameter(torch.zeros(3))
        self.cell = 4.0 / (int(resolution) - 1)
        self.shift = math.log(1.0 / (1.0 - 1e-2) - 1.0)

    def start_colour(self, rgb) -> None:
        """Gives every node and the far colour the colour ``rgb`` (3,) in (0, 1)."""
        with torch.no_grad():
            logit = colour_logit(rgb, self.grid)
            self.grid[0, 1:] = logit.view(3, 1, 1, 1)
            self.far_colour.copy_(logit)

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
        if bool(self.start_at_box):
            # the scene model: the field's box holds the cameras and everything near; this
            # grid holds what lies beyond, from where each ray leaves the box
            _, exit_box = intersect_box(origins, directions, self.lower, self.upper)
            start = (exit_box / self.radius).clamp_min(1e-3)
        else:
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


class ShellBackground(nn.Module):
    """Concentric spherical shells of opacity around the object, coloured by one panorama (a
    multi-sphere image, as in layered-depth panoramas and NeRF++'s far field).

    Shell ``k`` has radius ``r_k`` about the centre of the object's box, the radii uniform in
    disparity from the ball that holds the box to ``far_factor`` camera radii; each holds an
    equirectangular texture of opacity (``height`` x ``2 height`` texels). The last shell is
    opaque (the environment at infinity). Colour is one equirectangular panorama
    (``colour_height`` x ``2 colour_height`` texels) about the same centre, which every shell
    reads at its crossing point's direction: where a ray's weight spreads over neighbouring
    shells, they read the colour of neighbouring directions, not each its own copy of the room.

    Why one panorama for colour:
    - A room seen from the object is one surface in every direction (it is star-shaped about
      the object), so its colour is a function of the direction alone, and a shell's opacity
      says only how far away that surface is.
    - With a colour texture per shell, each ray's weight spread over about two shells (the
      quadrotor's room capture), each with its own copy of the room to learn from the few
      rays that reach it, and the model fit its training views worse.
    - One panorama holds four times the resolution for fewer values: 512 x 1024 x 3, against
      32 shells x 128 x 256 x 3.
    - What it gives up: parts of a room hidden from the object's centre (behind a chair) take
      the colour of what hides them.

    A ray meets a shell where it leaves it and, when it starts outside, where it enters it.
    *Far* shells, outside every camera, are met once, behind anything else. *Near* shells,
    between the box and the cameras (a table, a floor), count only on rays that miss the
    box: on a ray through the box only the far shells lie behind the object, so the shells
    cannot paint the object's thin parts just behind it instead of its field forming them
    (with near shells on every ray, a quadrotor's rotor rings were painted, not formed).
    Along a ray the order is fixed: the entries from the
    outermost shell inward, then the exits from the innermost outward.

    Being a surface, a room is resolved far more finely by 2-D textures than by a 3-D grid of
    as many values (a 96^3 contracted grid has cells 5 cm across and 20 cm deep at 2 m).

    Args:
        lower, upper: (3,) corners of the object's box.
        camera_radius: the largest distance of a camera from the box's centre.
        shells: number of shells.
        height: opacity texture rows per shell (columns are twice as many).
        colour_height: rows of the colour panorama (columns are twice as many).
        far_factor: radius of the last shell in camera radii.
        alpha_init: initial opacity of every shell but the last.
    """

    def __init__(
        self,
        lower: torch.Tensor,
        upper: torch.Tensor,
        camera_radius: float,
        shells: int = 32,
        height: int = 128,
        colour_height: int = 512,
        far_factor: float = 50.0,
        alpha_init: float = 0.05,
    ):
        super().__init__()
        if shells < 2 or height < 2 or colour_height < 2:
            raise ValueError("ShellBackground: at least 2 shells and 2 texture rows")
        lower = torch.as_tensor(lower, dtype=torch.float32).reshape(3)
        upper = torch.as_tensor(upper, dtype=torch.float32).reshape(3)
        inner = float((upper - lower).norm()) / 2
        outer = 1.05 * max(float(camera_radius), inner)  # the far shells start here
        far = max(float(far_factor) * outer, 2.0 * inner)
        radii = 1.0 / torch.linspace(1.0 / inner, 1.0 / far, int(shells))
        self.register_buffer("lower", lower)
        self.register_buffer("upper", upper)
        self.register_buffer("center", (lower + upper) / 2)
        self.register_buffer("radii", radii)
        self.register_buffer("outer", torch.tensor(outer, dtype=torch.float32))
        self.height, self.width = int(height), 2 * int(height)
        self.colour_height, self.colour_width = int(colour_height), 2 * int(colour_height)
        self.opacity = nn.Parameter(torch.zeros(int(shells) * self.height * self.width))
        self.colour = nn.Parameter(torch.zeros(self.colour_height * self.colour_width, 3))
        # softplus^-1 of -log(1 - alpha_init): an untrained shell has that opacity
        self.shift = math.log(math.expm1(-math.log(1.0 - alpha_init)))

    def start_colour(self, rgb) -> None:
        """Gives the whole panorama the colour ``rgb`` (3,) in (0, 1)."""
        with torch.no_grad():
            self.colour[:] = colour_logit(rgb, self.colour)

    @property
    def shells(self) -> int:
        """Number of shells."""
        return int(self.radii.numel())

    @property
    def near(self) -> torch.Tensor:
        """(K,) bool: the shells inside ``1.05`` camera radii (a prefix: the radii grow)."""
        return self.radii < self.outer

    @property
    def crossing_shells(self) -> torch.Tensor:
        """The shells of the crossings along a ray, in order: the entries of the near shells,
        outermost first, then the exits of all shells, innermost first (the far shells hold
        every camera, so their entries are never ahead)."""
        shell = torch.arange(self.shells, device=self.radii.device)
        return torch.cat([shell[: int(self.near.sum())].flip(-1), shell])

    def hits(
        self, origins: torch.Tensor, directions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The crossings of rays (R, 3) with the shells, in order along each ray (origins
        within the camera radius, as every camera is).

        Returns:
            t (R, C): distances along the rays at the crossings of
            ``crossing_shells`` (C,): the entries of near shells N-1..0, then the exits of
            shells 0..K-1; valid (R, C) bool: the crossings that count (ahead of the origin;
            of a near shell only on rays that miss the box); unit (R, C, 3): the crossing
            points' directions from the centre.
        """
        relative = origins - self.center
        along = (relative * directions).sum(-1, keepdim=True)
        offset = relative.square().sum(-1, keepdim=True)
        discriminant = along.square() - (offset - self.radii.square())
        root = discriminant.clamp_min(0.0).sqrt()
        near = self.crossing_shells.numel() - self.shells
        entries = (-along[:, :1] - root[:, :near]).flip(-1)
        t = torch.cat([entries, -along + root], dim=1)
        enter, leave = intersect_box(origins, directions, self.lower, self.upper)
        allowed = ~self.near[None, :] | (leave <= enter)[:, None]  # near: rays missing the box
        shells = self.crossing_shells
        valid = (discriminant[:, shells] > 0) & (t > 0) & allowed[:, shells]
        points = relative[:, None, :] + t[..., None] * directions[:, None, :]
        return t, valid, points / self.radii[shells][None, :, None]

    @staticmethod
    def _bilinear(
        unit: torch.Tensor,
        height: int,
        width: int,
        first_row: torch.Tensor | int,
        valid: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The four texels around unit directions (..., 3) in an equirectangular texture of
        ``height`` x ``width`` (columns wrap around the azimuth) whose row 0 is row
        ``first_row`` (broadcast against (..., 4)) of a flat texel array: their flat indices
        (..., 4) and bilinear weights (..., 4). Directions not ``valid`` all read texel 0
        (they carry no weight, and one shared texel keeps the gather and its backward in
        cache)."""
        x, y, z = unit.unbind(-1)
        column = (torch.atan2(y, x) / (2 * math.pi) + 0.5) * width - 0.5
        row = torch.acos(z.clamp(-1.0, 1.0)) / math.pi * (height - 1)
        column0 = torch.floor(column)
        row0 = torch.floor(row).clamp(0, height - 2)
        fc, fr = column - column0, (row - row0).clamp(0.0, 1.0)
        column0 = column0.long() % width
        column1 = (column0 + 1) % width
        row0 = row0.long()
        rows = first_row + torch.stack([row0, row0, row0 + 1, row0 + 1], -1)
        index = rows * width + torch.stack([column0, column1, column0, column1], -1)
        if valid is not None:
            index = torch.where(valid[..., None], index, torch.zeros_like(index))
        weight = torch.stack([(1 - fr) * (1 - fc), (1 - fr) * fc, fr * (1 - fc), fr * fc], -1)
        return index, weight

    def _lookup(self, unit: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
        """Bilinear opacity and colour logits (R, C, 4) at the crossings' unit directions
        (R, C, 3) (shells in the order of :meth:`hits`): each crossing's shell's opacity
        texture and the one colour panorama."""
        first_row = (self.crossing_shells * self.height)[None, :, None]
        index, weight = self._bilinear(unit, self.height, self.width, first_row, valid)
        # index_select: its backward is one index_add (embedding's backward is dense over
        # the whole texture)
        opacity = (weight * self.opacity.index_select(0, index.reshape(-1)).view_as(weight)).sum(-1)
        index, weight = self._bilinear(unit, self.colour_height, self.colour_width, 0, valid)
        colour = self.colour.index_select(0, index.reshape(-1)).view(*weight.shape, 3)
        return torch.cat([opacity[..., None], (weight[..., None] * colour).sum(-2)], -1)

    def render_with_weights(
        self, origins: torch.Tensor, directions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Colour (R, 3) of the shells seen along unit rays, and the crossings' weights and
        distances (R, C), in the order of :meth:`hits` (what :meth:`distortion` takes)."""
        t, valid, unit = self.hits(origins, directions)
        values = self._lookup(unit, valid)
        alpha = 1.0 - torch.exp(-functional.softplus(values[..., 0] + self.shift))
        alpha = torch.where(valid, alpha, torch.zeros_like(alpha))
        alpha = torch.cat([alpha[:, :-1], torch.ones_like(alpha[:, -1:])], dim=1)
        transmittance = torch.cumprod(
            torch.cat([alpha.new_ones(alpha.shape[0], 1), 1.0 - alpha[:, :-1] + 1e-10], 1), 1
        )
        weights = alpha * transmittance
        return (weights[..., None] * torch.sigmoid(values[..., 1:])).sum(1), weights, t

    def render(
        self, origins: torch.Tensor, directions: torch.Tensor, jitter: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Colour (R, 3) of the shells seen along unit rays (``jitter`` is unused: the
        shells sit at fixed radii)."""
        del jitter
        return self.render_with_weights(origins, directions)[0]

    @staticmethod
    def _wrapped_total_variation(texture: torch.Tensor) -> torch.Tensor:
        """Mean squared difference of neighbouring texels of (..., rows, columns, channels):
        rows, and columns with the wrap around the azimuth."""
        rows = (texture[..., 1:, :, :] - texture[..., :-1, :, :]).square().mean()
        columns = (torch.roll(texture, -1, dims=-2) - texture).square().mean()
        return rows + columns

    def opacity_total_variation(self) -> torch.Tensor:
        """Total variation of the shells' opacity textures (before the activation):
        Plenoxels' prior on its multi-sphere background. The texels behind the object are
        seen only through it, so without a prior they can paint the object view by view;
        smooth, they take the depth of the room around it."""
        return self._wrapped_total_variation(
            self.opacity.view(self.shells, self.height, self.width, 1)
        )

    def colour_total_variation(self) -> torch.Tensor:
        """Total variation of the colour panorama (before the activation)."""
        return self._wrapped_total_variation(
            self.colour.view(self.colour_height, self.colour_width, 3)
        )

    def distortion(self, weights: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Mean over rays of mip-NeRF 360's distortion of the crossings' weights (R, C) at
        their distances ``t`` (R, C) along the ray over the last shell's radius: small when
        each ray's weight sits at one depth (a surface), large when it is spread (Barron et
        al., CVPR 2022, eq. 15, its pairwise term). The crossings that count are in order
        along the ray, so ``sum_ij w_i w_j |s_i - s_j| = 2 sum_i w_i (s_i W_i - S_i)`` with
        ``W_i``, ``S_i`` the sums of ``w_j`` and ``w_j s_j`` over ``j < i`` (the others have
        no weight)."""
        position = t.clamp_min(0.0) / self.radii[-1]
        weighted = weights * position
        before = torch.cumsum(weights, dim=1) - weights
        weighted_before = torch.cumsum(weighted, dim=1) - weighted
        return (2.0 * (weighted * before - weights * weighted_before).sum(-1)).mean()
