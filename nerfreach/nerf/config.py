"""Typed settings of the radiance field, its training and the hull extraction.

Every field carries a docstring; :meth:`TrainerConfig.preset` gives the named presets
(``fast``: the CPU default, ``quality``: finer grids and more iterations).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from dataclasses import field as dataclass_field

from nerfreach.errors import NerfreachError

TRAINER_PRESETS = ("fast", "quality")
"""The names :meth:`TrainerConfig.preset` knows; the first is the default."""


@dataclass(frozen=True)
class FieldConfig:
    """The dense-grid radiance field (DirectVoxGO family)."""

    num_voxels_initial: int = 48**3
    """Density-grid voxel budget at the start of training (coarse)."""
    num_voxels_final: int = 176**3
    """Density-grid voxel budget after the last coarse-to-fine growth step."""
    feature_voxel_ratio: float = 3.0
    """The feature grid's voxel edge is this many density voxels (a coarser colour grid)."""
    feature_channels: int = 12
    """Channels of the feature grid decoded by the MLP."""
    hidden_width: int = 32
    """Width of the colour decoder's hidden layer."""
    direction_degree: int = 2
    """Spherical-harmonic degree (0-2) of the view-direction encoding; 0 = diffuse only."""
    alpha_init: float = 1e-2
    """Opacity of one voxel-length step at initialisation (sets the density shift)."""


@dataclass(frozen=True)
class SamplingConfig:
    """Ray marching."""

    step_ratio: float = 0.6
    """Distance between samples along a ray, in voxel edge lengths of the current grid."""
    max_samples_per_ray: int = 1024
    """Upper bound on samples per ray (before empty-space skipping)."""
    color_weight_threshold: float = 1e-4
    """Samples whose rendering weight is below this skip the colour decoder."""
    termination_transmittance: float = 1e-3
    """Training evaluates with gradients only samples whose transmittance exceeds this."""
    skip_alpha: float = 1e-5
    """... and whose opacity exceeds this (a forward-only pass finds them)."""
    occupancy_threshold: float = 1e-3
    """A mask voxel stays occupied while its peak one-voxel opacity is above this."""
    carve_resolution: int = 96
    """Longest-axis resolution of the silhouette carving that bounds the scene."""
    visible_fraction: float = 1.0
    """Images without alpha: the scene box, the initial occupancy and the automatic crop's
    region hold the points inside the frusta of at least this fraction of the training views
    (below 1 where an object that fills the frame leaves some views in part)."""


@dataclass(frozen=True)
class LossConfig:
    """Weights of the training losses."""

    rgb: float = 1.0
    """Photometric mean squared error on the composited colour."""
    opacity: float = 1.0
    """Squared error between accumulated opacity and the image alpha (with 0.1 the quadrotor's
    held-out PSNR was 0.2 dB lower: the silhouettes' pixels are where the error lies)."""
    depth: float = 0.01
    """Depth term: mean over rays with depth of sum_i w_i ((z_i - z) / voxel)^2 (clamped),
    plus the clamp times the transmittance left past the last sample."""
    free_space: float = 0.3
    """Images with depth: weight of the free-space term, the rendering weight a ray spends
    more than ``free_space_margin`` voxels before its depth target (depth-supervised NeRF's
    line-of-sight prior). The squared depth error barely charges a thin skin of density
    just in front of a surface, which a frontal ray crosses in one step, but a novel view
    grazing that surface crosses it for many: at the silhouettes the skin rendered a halo.
    White quadrotor, 0 -> 0.3: held-out PSNR 27.09/27.15/27.07 -> 28.21/28.19/28.17 dB
    (seeds 0-2; seeds 3-4: 28.12, 28.24). Hulls of the field's points alone: IoU
    0.940-0.942 -> 0.948-0.951, but in seed 4 the field eroded a landing skid's thin end by
    1.8 mm (coverage 0.9999; hence ``ExtractConfig.use_captured_depth``). Weights 0.1-3 and
    margins 0.25-0.5 gave 27.8-28.2 dB, the skid eroded in most of those runs."""
    free_space_margin: float = 0.25
    """Samples more than this many voxels (of the current grid) before the depth target count
    as in free space."""
    depth_clamp: float = 25.0
    """Clamp of the per-sample squared normalised depth error."""
    total_variation: float = 1e-5
    """Total variation of the density grid (applied every few iterations)."""
    total_variation_every: int = 4
    """Apply the total-variation term every this many iterations."""
    background_entropy: float = 1e-3
    """Binary entropy of the accumulated opacity (pushes it to 0 or 1)."""
    background_distortion: float = 0.01
    """Distortion of the background shells' weights along each ray (mip-NeRF 360): pulls
    each ray's background onto one depth, a surface, rather than a blend of shells (room
    capture: held-out PSNR 18.0 -> 19.5 dB)."""
    background_opacity_total_variation: float = 0.1
    """Total variation of the background shells' opacity textures (applied with the density
    grid's, every ``total_variation_every`` iterations): Plenoxels' prior on its
    multi-sphere background. Measured when each shell had a colour texture of its own, under
    one weight for both: room capture, background rate 0.03: none -> 1e-2 raised the
    held-out PSNR 20.3 -> 21.6 dB (seed 0) and 20.6 -> 22.2 dB (seed 1), the shells no
    longer fitting each training view's room texel by texel; at rate 0.05, 1e-2 -> 0.1
    raised it 22.5 -> 23.4 dB (quadrotor, seed 0), 21.6 -> 22.7 dB (mug)."""
    background_colour_total_variation: float = 0.025
    """Total variation of the shells' colour panorama (with the opacity's). Quadrotor room
    capture, seed 0, held-out PSNR: 0.005 -> 23.7 dB, 0.025 -> 24.1 dB, 0.1 -> 23.7 dB,
    0.4 -> 22.6 dB."""


@dataclass(frozen=True)
class TrainerConfig:
    """All settings of one training run."""

    iterations: int = 600
    """Optimisation steps."""
    rays_per_batch: int = 2048
    """Rays per step, drawn uniformly from the training pixels that meet the scene box."""
    edge_ray_fraction: float = 0.25
    """Images with alpha: this fraction of each batch is drawn from the pixels within one
    pixel of a silhouette's outline instead (where 80-90 % of a held-out view's error lies:
    which pixels the object covers); 0 draws every ray uniformly."""
    growth_iterations: tuple[int, ...] = (150, 350)
    """Steps at which the density grid grows toward ``num_voxels_final`` (coarse to fine)."""
    occupancy_update_iterations: tuple[int, ...] = (100, 150, 250, 350, 450)
    """Steps at which the empty-space mask is refreshed from the density."""
    learning_rate_density: float = 1.0
    """Adam learning rate of the density grid (high: with 0.1 the short run left surfaces
    soft, ray-termination spread about one voxel, which the default margin pays for)."""
    learning_rate_features: float = 0.1
    """Adam learning rate of the feature grid."""
    learning_rate_decoder: float = 2e-3
    """Adam learning rate of the colour MLP."""
    learning_rate_decay: float = 0.1
    """Factor by which the learning rates decay (exponentially) over the whole run."""
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Known background colour composited behind the object where the images carry alpha
    (or masks); ignored for images without alpha."""
    background_model: str = "auto"
    """What lies behind the object (:mod:`nerfreach.nerf.background`): ``colour`` (the known
    ``background``), ``shells`` (textured spherical shells around the object's box), ``grid``
    (a coarse grid over contracted far space), or ``auto``: ``colour`` when the images carry
    alpha or masks, ``shells`` otherwise (on the room capture with seed 0 and a background
    rate of 0.1: IoU 0.88 and coverage 1.0 against 0.46 and 0.61 with ``grid``; neither is
    reliable across seeds yet)."""
    background_resolution: int = 96
    """``grid``: nodes per axis of the contracted background grid."""
    background_samples: int = 40
    """``grid``: samples per ray in the background grid."""
    background_shells: int = 32
    """``shells``: number of shells, uniform in disparity."""
    background_texture_height: int = 128
    """``shells``: rows of each shell's opacity texture (equirectangular: columns twice as
    many). When each shell had a colour texture of this size, 128, 256 and 384 rows gave
    19.6, 19.5 and 18.5 dB held-out on the room capture (the finer textures fit the training
    views better and the held-out ones worse)."""
    background_colour_height: int = 512
    """``shells``: rows of the shells' one colour panorama (columns twice as many). Quadrotor
    room capture, seed 0, held-out PSNR: 512 rows 23.70 dB, 1024 rows 23.69 dB (colour total
    variation 0.1)."""
    background_far: float = 50.0
    """The background's last sample (``grid``: in radii of the scene box beyond it) or last
    shell (``shells``: in camera radii)."""
    unbounded_iteration_factor: float = 4.0
    """Images without alpha train this many times longer (the steps of the schedule scale
    with it): no silhouette constrains the geometry, only colour across the views. Applied
    when the preset's own count is used (not with ``max_iterations`` or an explicit config)."""
    learning_rate_background: float = 0.1
    """Adam learning rate of the background model (the grid's nodes, or the shells' opacity
    textures and colour panorama). A texel is seen by few rays, and Adam moves it by about
    this much at each sighting. Room capture of the quadrotor, held-out PSNR (coverage):
    - with a colour texture per shell, before the field and the shells started at the
      images' mean colour: at 0.1 the shells painted the body view by view in the first 100
      steps (seed 1: coverage 0.67); at 0.05 it formed (22.6 dB, 1.0); at 0.03 the 1080x1920
      capture became a blob (IoU 0.21);
    - with the mean-colour start and one colour panorama, 0.05 -> 0.1: seed 0 24.1 -> 24.9
      dB, seed 3 23.1 -> 23.8 dB (both 1.0 and 0.94, seed 3 missing a rotor ring either way),
      mug 23.2 -> 24.1 dB (1.0); 0.2 gave seed 0 no more (24.9 dB).
    The grid's figures in ``background_model`` were measured at 0.1."""
    checkpoint_every: int = 200
    """Write a checkpoint every this many steps (and at the end)."""
    eval_chunk_rays: int = 8192
    """Rays per chunk when rendering whole images without gradients."""
    eval_max_views: int = 8
    """At most this many held-out views are rendered (evenly spread over the held-out set)."""
    eval_max_seconds: float = 90.0
    """Held-out rendering stops after the view that passes this time (at least one view)."""
    min_held_out_psnr: float = 20.0
    """A run whose held-out PSNR is below this is flagged as failed (``--strict`` exits 1)."""
    field: FieldConfig = dataclass_field(default_factory=FieldConfig)
    """The radiance field."""
    sampling: SamplingConfig = dataclass_field(default_factory=SamplingConfig)
    """Ray marching."""
    loss: LossConfig = dataclass_field(default_factory=LossConfig)
    """Loss weights."""

    @classmethod
    def preset(cls, name: str) -> TrainerConfig:
        """Returns the named preset: ``fast`` (CPU default) or ``quality``."""
        if name == "fast":
            return cls()
        if name == "quality":
            return cls(
                iterations=5000,
                rays_per_batch=8192,
                growth_iterations=(1000, 2000, 3000),
                occupancy_update_iterations=(1000, 2000, 3000, 4000),
                field=FieldConfig(num_voxels_initial=64**3, num_voxels_final=200**3),
            )
        expected = " or ".join(repr(known) for known in TRAINER_PRESETS)
        raise NerfreachError(f"preset: expected {expected}, got {name!r}")

    def scaled_schedule(self, factor: float) -> TrainerConfig:
        """The same run ``factor`` times longer (iterations and every scheduled step)."""
        scale = lambda steps: tuple(int(round(s * factor)) for s in steps)  # noqa: E731
        return dataclasses.replace(
            self,
            iterations=int(round(self.iterations * factor)),
            growth_iterations=scale(self.growth_iterations),
            occupancy_update_iterations=scale(self.occupancy_update_iterations),
            checkpoint_every=int(round(self.checkpoint_every * factor)),
        )

    def to_dict(self) -> dict:
        """A JSON-ready copy (stored in checkpoints)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainerConfig:
        """Inverse of :meth:`to_dict` (keys this version does not know are errors)."""
        data = dict(data)
        unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise NerfreachError(f"trainer config: unknown keys {sorted(unknown)}")
        data["growth_iterations"] = tuple(data["growth_iterations"])
        data["occupancy_update_iterations"] = tuple(data["occupancy_update_iterations"])
        data["background"] = tuple(data["background"])
        data["field"] = FieldConfig(**data["field"])
        data["sampling"] = SamplingConfig(**data["sampling"])
        data["loss"] = LossConfig(**data["loss"])
        return cls(**data)


@dataclass(frozen=True)
class ExtractConfig:
    """Point-cloud extraction from a trained field."""

    opacity_threshold: float = 0.5
    """Rays whose accumulated opacity exceeds this are back-projected at their expected depth."""
    density_threshold: float = 0.5
    """Grid nodes whose one-voxel opacity exceeds this join the point cloud."""
    use_depth_points: bool = True
    """Include back-projected expected-depth points from the training views."""
    use_grid_points: bool = True
    """Include occupied density-grid nodes (not where the captured depth is used: below)."""
    use_captured_depth: bool = True
    """Where training had depth images and masks, what they measured takes precedence over
    the field:

    - the surface points they measured on the object join the cleaned cloud (after the
      outlier removal: a sensor's outliers would widen the hull);
    - an expected-depth point more than half a voxel nearer than the measured depth of its
      own pixel is left out (the sensor saw through that space);
    - the density-grid nodes are left out: their one-voxel opacity rule keeps the skin of
      density in front of the surfaces, and the measured points cover the thin parts they
      are there for.

    White quadrotor, seeds 0-4: coverage 1.0 in all, margin needed 0.76-0.94 mm against the
    rule's 1.6 mm, IoU 0.950-0.952 (with the measured points added but no field point left
    out: 0.943-0.945; without the measured points, coverage 0.9999 in seed 4, a skid end
    the free-space term eroded by 1.8 mm)."""
    photo_check_min_nodes: int = 64
    """Images without alpha: a region of at least this many photo-consistent grid nodes
    outside the hull is flagged as matter the field may have left out
    (:mod:`nerfreach.nerf.photo_check`; 0 disables the check). Largest region, quadrotor
    room capture: seeds 0-2 1 node, seed 3 (a rotor ring missing, coverage 0.94) 311; mug 2;
    1080x1920 capture 33 (at agreement 0.5: 24, 481, 31 and 165)."""
    photo_check_grow: bool = True
    """The flagged regions join the hull (each node as its cell of the check's grid), so
    that a hull which may miss a part errs on the safe side. Quadrotor room capture seed 3:
    coverage 0.938 -> 1.0, IoU 0.872 -> 0.880."""
    photo_check_spacing_voxels: float = 1.5
    """Spacing of the check's grid nodes, in final density voxels; only nodes more than three
    spacings outside the hull, and as far from the field's matter, are tested, each by the
    views (at least 3/8 of them) that see it with a line of sight clear of the hull."""
    photo_check_tolerance: float = 0.08
    """Two colours agree when no channel differs by more than this (colours in [0, 1])."""
    photo_check_agreement: float = 0.6
    """A node is photo-consistent when at least this fraction of the views that see it agree
    with their median colour."""
    outlier_neighbors: int = 16
    """Neighbours of open3d's statistical outlier removal (0 disables it)."""
    outlier_std_ratio: float = 3.0
    """Standard-deviation ratio of the statistical outlier removal."""
    max_depth_views: int = 64
    """At most this many training views are rendered for expected-depth points (evenly spread)."""
    max_depth_pixels: int = 160 * 160
    """Each of those views is rendered on a pixel lattice of at most this many rays (a stride
    over the training resolution), so extraction time does not grow with the image size."""
    crop_density_threshold: float = 0.5
    """Automatic crop: grid nodes whose one-voxel opacity exceeds this are matter."""
    plane_distance_voxels: float = 1.5
    """Automatic crop: points within this many voxels of a fitted plane are its inliers."""
    plane_min_fraction: float = 0.2
    """Automatic crop: a plane is a support (floor, table, wall) when it holds at least this
    fraction of the matter and its inliers spread beyond the rest (a slab, not a face)."""
    crop_padding_voxels: float = 3.0
    """Automatic crop: the box around the kept component is padded by this many voxels."""
