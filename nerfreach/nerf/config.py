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
    """Squared error between accumulated opacity and the image alpha (the silhouettes'
    pixels are where most of a held-out view's error lies)."""
    depth: float = 0.01
    """Depth term: mean over rays with depth of sum_i w_i ((z_i - z) / voxel)^2 (clamped),
    plus the clamp times the transmittance left past the last sample."""
    free_space: float = 0.3
    """Images with depth: weight of the free-space term, the rendering weight a ray spends
    more than ``free_space_margin`` voxels before its depth target (depth-supervised NeRF's
    line-of-sight prior). The squared depth error barely charges a thin skin of density just
    in front of a surface, which a frontal ray crosses in one step but a grazing novel view
    crosses for many: at the silhouettes the skin renders a halo. The term can erode a thin
    part, which ``ExtractConfig.use_captured_depth`` makes up for."""
    free_space_margin: float = 0.25
    """Samples more than this many voxels (of the current grid) before the depth target count
    as in free space."""
    depth_clamp: float = 25.0
    """Clamp of the per-sample squared normalised depth error."""
    distortion: float = 1e-4
    """Images without alpha: weight of the distortion of the field's sample weights along
    each ray (:func:`nerfreach.nerf.training.losses.distortion`, distances in voxels), which pulls a
    ray's light onto one surface."""
    total_variation: float = 1e-5
    """Total variation of the density grid (applied every few iterations)."""
    total_variation_every: int = 4
    """Apply the total-variation term every this many iterations."""
    background_entropy: float = 1e-3
    """Binary entropy of the accumulated opacity (pushes it to 0 or 1)."""
    background_distortion: float = 0.01
    """Distortion of the background shells' weights along each ray (mip-NeRF 360): pulls
    each ray's background onto one depth, a surface, rather than a blend of shells."""
    background_opacity_total_variation: float = 0.1
    """Total variation of the background shells' opacity textures (applied with the density
    grid's, every ``total_variation_every`` iterations): Plenoxels' prior on its multi-sphere
    background, which keeps the shells from fitting each training view texel by texel."""
    background_colour_total_variation: float = 0.025
    """Total variation of the shells' colour panorama (with the opacity's)."""


@dataclass(frozen=True)
class TrainerConfig:
    """All settings of one training run."""

    iterations: int = 600
    """Optimisation steps."""
    rays_per_batch: int = 2048
    """Rays per step, drawn uniformly from the training pixels that meet the scene box."""
    edge_ray_fraction: float = 0.25
    """Images with alpha: this fraction of each batch is drawn from the pixels within one
    pixel of a silhouette's outline instead (where most of a held-out view's error lies:
    which pixels the object covers); 0 draws every ray uniformly."""
    growth_iterations: tuple[int, ...] = (150, 350)
    """Steps at which the density grid grows toward ``num_voxels_final`` (coarse to fine)."""
    occupancy_update_iterations: tuple[int, ...] = (100, 150, 250, 350, 450)
    """Steps at which the empty-space mask is refreshed from the density."""
    learning_rate_density: float = 1.0
    """Adam learning rate of the density grid (high: a low rate leaves surfaces soft, their
    ray termination spread over about a voxel, which the default margin then pays for)."""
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
    """What lies beyond the field (:mod:`nerfreach.nerf.fields.background`): ``colour`` (the known
    ``background``), ``scene`` (the field's box holds the cameras and the room near the object,
    a coarse grid over contracted space what lies beyond), ``shells`` (textured spherical
    shells around an object's box), ``grid`` (a coarse contracted grid around an object's
    box), or ``auto``: ``colour`` when the images carry alpha or masks, ``scene`` otherwise.
    ``shells`` and ``grid`` suit an object floating far from everything else; a real object
    touches a floor, a table or a wall, which lie inside any box around it."""
    scene_box_factor: float = 1.05
    """``scene``: the field's cube about the look-at point has this many times the largest
    camera distance as its half side (the cameras and the near scene lie inside it)."""
    scene_min_views: int = 3
    """``scene``: a cell of the field may hold matter when at least this many training views
    see it (fewer views do not constrain it)."""
    scene_camera_clearance: float = 0.3
    """``scene``: the field holds no matter within this fraction of each camera's distance
    to the look-at point around that camera (where floaters would hide the views)."""
    background_resolution: int = 96
    """``grid``: nodes per axis of the contracted background grid."""
    background_samples: int = 40
    """``grid``: samples per ray in the background grid."""
    background_shells: int = 32
    """``shells``: number of shells, uniform in disparity."""
    background_texture_height: int = 128
    """``shells``: rows of each shell's opacity texture (equirectangular: columns twice as
    many); finer textures fit the training views better and held-out views worse."""
    background_colour_height: int = 512
    """``shells``: rows of the shells' one colour panorama (columns twice as many)."""
    background_far: float = 50.0
    """The background's last sample (``grid``: in radii of the scene box beyond it) or last
    shell (``shells``: in camera radii)."""
    unbounded_iteration_factor: float = 2.0
    """Images without alpha train this many times longer (the steps of the schedule scale
    with it): no silhouette constrains the geometry, only colour across the views. Applied
    when the preset's own count is used (not with ``max_iterations`` or an explicit config)."""
    learning_rate_background: float = 0.1
    """Adam learning rate of the background model (the grid's nodes, or the shells' opacity
    textures and colour panorama). A texel is seen by few rays and Adam moves it by about this
    much at each sighting: too high and the background paints the object view by view, too
    low and it forms too slowly to explain the room."""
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
      are there for."""
    photo_check_min_nodes: int = 64
    """Images without alpha: a region of at least this many photo-consistent grid nodes
    outside the hull is flagged as matter the field may have left out
    (:mod:`nerfreach.nerf.extraction.photo_check`; 0 disables the check)."""
    photo_check_grow: bool = True
    """The flagged regions join the hull (each node as its cell of the check's grid), so
    that a hull which may miss a part errs on the safe side."""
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
