"""From a trained field (or a point-cloud or splat PLY) to a safe convex hull of the object.

The cloud (:mod:`nerfreach.nerf.extraction.point_cloud`) is cropped to the object
(:mod:`nerfreach.nerf.extraction.crop`), cleaned with open3d, put in metres (``metres_per_unit``, or
``known_size`` of the object), hulled (:class:`nerfreach.geometry.Polytope`), optionally
reduced to a facet budget (:func:`nerfreach.geometry.simplify`) and inflated by a margin.
A splat's hull holds its Gaussians' ellipsoids instead (:mod:`nerfreach.nerf.extraction.splats`).

The object folder (its reader is :mod:`nerfreach.nerf.data.object_folder`):
``point_cloud.ply``, ``hull.obj``, ``hull.json`` (``A``, ``b``, ``vertices``, ``margin``,
``metres_per_unit``, ``flags``), ``point_cloud_hull.png`` (with the crop box),
``metrics.json`` (the crop, the units, the flags and, with a ground truth, ``iou``,
``chamfer_m``, ``coverage``, ``facets``) and ``summary.json``.

Honest failure: a model whose held-out PSNR was below its threshold, a hull that touches
the crop box (the crop cut the object) or a ground-truth coverage below 1 is reported in one
line on stderr and listed in ``flags`` (``failed`` true) in the JSON files.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.config import ExtractConfig
from nerfreach.nerf.data.cameras import replace_cameras
from nerfreach.nerf.data.object_folder import (
    CLOUD_NAME,
    HULL_NAME,
    ObjectFolder,
    load_object_folder,
    load_object_polytope,
)
from nerfreach.nerf.extraction.crop import CropBox, automatic_crop, complete_to_supports
from nerfreach.nerf.extraction.hull_outputs import flag, write_hull_outputs
from nerfreach.nerf.extraction.point_cloud import (
    PointCloud,
    captured_surface_points,
    clean_point_cloud,
    depth_step,
    field_colours,
    field_matter,
    field_point_cloud,
    read_ply,
    write_ply,
)
from nerfreach.nerf.extraction.splats import (
    SplatSettings,
    largest_cluster,
    read_dataparser_transforms,
    read_splat_ply,
    splat_polytope,
    to_dataset_frame,
)

__all__ = [
    "CLOUD_NAME",
    "HULL_NAME",
    "ObjectFolder",
    "extract_object",
    "hull_from_point_cloud",
    "hull_from_splats",
    "load_object_folder",
    "load_object_polytope",
    "read_ply",
    "write_ply",
]


def _scale_cameras(cameras, factor: float):
    if factor == 1.0:
        return cameras
    poses = np.array(cameras.camera_to_world, float, copy=True)
    poses[:, :3, 3] *= factor
    return replace_cameras(cameras, camera_to_world=poses)


def _check_positive(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise NerfreachError(f"{name}: expected a positive number, got {value}")
    return value


def _units(
    cloud: PointCloud, metres_per_unit: float | None, known_size: float | None, recorded
) -> tuple[float, str]:
    """The scale of the model's units and where it came from."""
    if metres_per_unit is not None and known_size is not None:
        raise NerfreachError("units: give --metres-per-unit or --known-size, not both")
    if metres_per_unit is not None:
        return metres_per_unit, "given"
    if known_size is not None:
        extent = float(np.ptp(cloud.points, axis=0).max()) if len(cloud) else 0.0
        if extent <= 0:
            raise NerfreachError("known_size: the cropped cloud has no extent to scale")
        return known_size / extent, f"known size {known_size} m over the cloud's longest side"
    if recorded is not None:
        return float(recorded), "recorded at training"
    return 1.0, "the dataset's units (assumed metres)"


def extract_object(
    model,
    out,
    margin: float | None = None,
    max_facets: int | None = None,
    ground_truth=None,
    config: ExtractConfig | None = None,
    device: str = "cpu",
    crop: CropBox | str = "auto",
    metres_per_unit: float | None = None,
    known_size: float | None = None,
) -> dict:
    """Point cloud and inflated convex hull of the object in a trained model.

    Args:
        model: a model folder written by ``train_model`` (or a loaded ``TrainedModel``).
        out: the object folder to write.
        margin: inflation in metres; None = the default rule, from the field and the
            training views only: half a final voxel edge plus the field's depth spread at
            the opaque rays or, where the captured depth's points join the hull and it is
            larger, half the depth images' step (:func:`depth_step`: 0.5 mm for uint16
            millimetres), grown further where the hull's projection misses foreground
            pixels of the training views (see :func:`silhouette_margin`) or, where the
            dataset gave masks, any part of a masked pixel of any view, held-out ones too.
        max_facets: facet budget K of the hull (None = the exact hull).
        ground_truth: a mesh to score against (metres); None = the dataset's recorded one.
        config: extraction settings.
        device: torch device for the rendering.
        crop: a :class:`CropBox` (model units), ``"auto"`` (:func:`automatic_crop`) or
            ``"none"``.
        metres_per_unit: scale of the model's units (overrides the one recorded at training).
        known_size: the object's longest side in metres (sets the scale instead).

    Returns:
        A summary (paths, point and facet counts, margin, crop, flags, metrics when scored).
    """
    from nerfreach.nerf.extraction.scene_crop import scene_crop
    from nerfreach.nerf.training.checkpoint import TrainedModel, is_scene_model, load_model

    config = config or ExtractConfig()
    metres_per_unit = _check_positive("metres_per_unit", metres_per_unit)
    known_size = _check_positive("known_size", known_size)
    if not isinstance(model, TrainedModel):
        model = load_model(model, device=device)
    voxel = model.field.voxel_size
    margin = None if margin is None else float(margin)
    raw = field_point_cloud(model, config)
    if len(raw) < 4:
        raise NerfreachError(
            f"model directory {model.model_dir}: the field renders fewer than 4 surface points "
            "(empty model; train longer)"
        )
    scene = is_scene_model(model)
    if isinstance(crop, str):
        if crop not in ("auto", "none"):
            raise NerfreachError(f"crop: expected 'auto', 'none' or a CropBox, got {crop!r}")
        if crop == "none":
            crop = None
        elif scene:
            crop = scene_crop(model, raw.points[raw.surface], raw.views[raw.surface], config)
        else:
            crop = automatic_crop(model, config)
    cloud = raw
    if crop is not None:
        cloud = raw.select(crop.contains(raw.points))  # its depth spread: the kept points'
        if len(cloud) < 4:
            raise NerfreachError(
                f"crop: only {len(cloud)} of {len(raw)} points of {model.model_dir} lie inside "
                "the crop box (expected the object inside it)"
            )
    cloud = clean_point_cloud(cloud, 0.5 * voxel, config)
    if crop is not None and crop.planes:  # after cleaning: the projections are no outliers
        completed = complete_to_supports(cloud.points, crop, 2.0 * voxel)
        added = len(completed) - len(cloud)
        colours = cloud.colours
        if colours is not None and added:
            colours = np.vstack([colours, colours[:1].repeat(added, axis=0)])
        cloud = dataclasses.replace(cloud, points=completed, colours=colours)
    captured = captured_surface_points(model) if config.use_captured_depth else None
    rounding = 0.0  # how far a measured point may sit from the surface: half a depth step
    if captured is not None and len(captured):
        rounding = 0.5 * depth_step(model.depths)
        if crop is not None:
            captured = captured[crop.contains(captured)]
        colours = cloud.colours
        if colours is not None:  # the field's colour there, seen from above
            colours = np.vstack([colours, field_colours(model.field, captured)])
        cloud = dataclasses.replace(
            cloud, points=np.vstack([cloud.points, captured]), colours=colours
        )
    scale, scale_source = _units(cloud, metres_per_unit, known_size, model.metres_per_unit)
    cloud = cloud.scaled(scale)
    if ground_truth is None and model.ground_truth_mesh and Path(model.ground_truth_mesh).is_file():
        ground_truth = model.ground_truth_mesh
    flags = []
    psnr, threshold = model.held_out_psnr, model.config.min_held_out_psnr
    if psnr is not None and psnr < threshold:
        flag(
            flags,
            f"FAILED MODEL: held-out PSNR {psnr:.1f} dB < {threshold:.0f} dB: the hull comes "
            "from a field that does not reproduce its views",
        )
    silhouettes = photos = None
    if model.coverage_masks is not None:  # given masks: every view's, each pixel whole
        cameras = _scale_cameras(model.coverage_cameras, scale)
        silhouettes = (cameras, model.coverage_masks, True)
    elif model.masks is not None:
        silhouettes = (_scale_cameras(model.cameras, scale), model.masks)
    elif model.images is not None and config.photo_check_min_nodes > 0:
        field = model.field
        lower, upper = field.lower.cpu().numpy(), field.upper.cpu().numpy()
        if crop is not None and scene:  # the room is matter: search the crop
            corners = crop.corners()
            lower = np.maximum(lower, corners.min(axis=0))
            upper = np.minimum(upper, corners.max(axis=0))
        spacing = config.photo_check_spacing_voxels * voxel
        photos = (model.cameras, model.images, lower, upper, spacing, config, field_matter(field))
    return write_hull_outputs(
        cloud,
        Path(out),
        margin,
        max_facets,
        ground_truth,
        source=str(model.model_dir),
        extra={
            "model": str(model.model_dir),
            "raw_points": int(len(raw)),
            "cropped_points": int(cloud.raw_points),
            "depth_views_rendered": raw.rendered_views,
            "captured_depth_points": 0 if captured is None else int(len(captured)),
            "grid_points": raw.grid_points,
            "measured_free_space_points": raw.measured_free_space_points,
            "depth_pixel_stride": raw.pixel_stride,
            "voxel_m": voxel * scale,
            "depth_spread_m": cloud.depth_spread_m,
            "depth_rounding_m": rounding * scale,
            "held_out_psnr": psnr,
            "scale_source": scale_source,
        },
        minimum_margin=0.5 * voxel * scale + max(cloud.depth_spread_m, rounding * scale),
        silhouettes=silhouettes,
        crop=crop,
        metres_per_unit=scale,
        flags=flags,
        photos=photos,
    )


def hull_from_point_cloud(
    points,
    out,
    margin: float = 0.0,
    max_facets: int | None = None,
    ground_truth=None,
    clean: bool = True,
    config: ExtractConfig | None = None,
    crop: CropBox | None = None,
    metres_per_unit: float | None = None,
    known_size: float | None = None,
    dataparser_transforms=None,
) -> dict:
    """The same outputs as :func:`extract_object` from a point-cloud PLY (e.g. ``ns-export``).

    Args:
        points: a PLY path (float x, y, z; optional colours and normals) or a (K, 3) array.
        out: the object folder.
        margin: inflation in metres (default 0).
        max_facets: facet budget K (None = exact hull).
        ground_truth: a mesh to score against.
        clean: apply open3d's statistical outlier removal first.
        config: extraction settings (outlier removal parameters).
        crop: keep only the points inside this box (the cloud's units).
        metres_per_unit: scale of the cloud's units.
        known_size: the object's longest side in metres (sets the scale instead).
        dataparser_transforms: nerfstudio's ``dataparser_transforms.json``: the points are in
            its normalised frame and are mapped back to the dataset's (before the crop).
    """
    config = config or ExtractConfig()
    metres_per_unit = _check_positive("metres_per_unit", metres_per_unit)
    known_size = _check_positive("known_size", known_size)
    if isinstance(points, (str, Path)):
        source = str(points)
        cloud = read_ply(points)
    else:
        source = "points"
        array = np.asarray(points, np.float64).reshape(-1, 3)
        cloud = PointCloud(points=array, raw_points=len(array))
    if len(cloud) < 4:
        raise NerfreachError(f"point cloud {source}: needs at least 4 points, got {len(cloud)}")
    raw = len(cloud)
    if dataparser_transforms is not None:
        rotation, translation, factor = read_dataparser_transforms(dataparser_transforms)
        cloud = dataclasses.replace(cloud, points=(cloud.points / factor - translation) @ rotation)
    if crop is not None:
        cloud = cloud.select(crop.contains(cloud.points))
    if clean:
        cloud = clean_point_cloud(cloud, 0.0, config)
    scale, scale_source = _units(cloud, metres_per_unit, known_size, None)
    return write_hull_outputs(
        cloud.scaled(scale),
        Path(out),
        float(margin),
        max_facets,
        ground_truth,
        source,
        extra={"raw_points": raw, "scale_source": scale_source},
        crop=crop,
        metres_per_unit=scale,
    )


def hull_from_splats(
    path,
    out,
    margin: float = 0.0,
    max_facets: int | None = None,
    ground_truth=None,
    settings: SplatSettings | None = None,
    crop: CropBox | str | None = None,
    dataparser_transforms=None,
    metres_per_unit: float | None = None,
    known_size: float | None = None,
) -> dict:
    """The object folder of a Gaussian-splat PLY: a hull holding every kept Gaussian's
    k-sigma ellipsoid (:func:`nerfreach.nerf.extraction.splats.splat_polytope`).

    Gaussians are dropped, in this order, when not finite, when their opacity is below
    ``settings.min_opacity``, and when their mean lies outside the crop (taken in the
    dataset's frame, after ``dataparser_transforms``); the counts are ``splats`` in the
    summary and ``metrics.json``. ``point_cloud.ply`` holds the kept means.

    Args:
        path: the splat PLY.
        out: the object folder.
        margin: inflation in metres beyond the ellipsoids (default 0).
        max_facets: facet budget K (None: one facet per useful direction).
        ground_truth: a mesh to score against.
        settings: ``k_sigma``, ``min_opacity`` and the direction sets.
        crop: a :class:`CropBox`, ``"auto"`` (the largest connected cluster of the means,
            :func:`nerfreach.nerf.extraction.splats.largest_cluster`), ``"none"`` or None.
        dataparser_transforms: nerfstudio's ``dataparser_transforms.json``: the PLY is in its
            normalised frame (splatfacto's) and is mapped back to the dataset's frame and units.
        metres_per_unit: scale of the dataset's units.
        known_size: the object's longest side in metres (sets the scale instead).
    """
    settings = settings or SplatSettings()
    metres_per_unit = _check_positive("metres_per_unit", metres_per_unit)
    known_size = _check_positive("known_size", known_size)
    _check_positive("k_sigma", settings.k_sigma)
    if not 0.0 <= settings.min_opacity <= 1.0:
        raise NerfreachError(f"min_opacity: expected a value in [0, 1], got {settings.min_opacity}")
    gaussians, not_finite = read_splat_ply(path)
    total = len(gaussians) + not_finite
    if dataparser_transforms is not None:
        gaussians = to_dataset_frame(gaussians, *read_dataparser_transforms(dataparser_transforms))
    opaque = gaussians.select(gaussians.opacities >= settings.min_opacity)
    extra: dict = {"raw_points": total}
    if isinstance(crop, CropBox):
        kept = opaque.select(crop.contains(opaque.means))
    elif crop == "auto":
        keep, cell = largest_cluster(opaque.means, settings.cluster_spacing)
        kept = opaque.select(keep)
        extra["crop"] = {
            "method": f"auto: the largest connected cluster of the means (cell {cell:.4g})"
        }
        crop = None
    elif crop in (None, "none"):
        kept, crop = opaque, None
    else:
        raise NerfreachError(f"crop: expected 'auto', 'none' or a CropBox, got {crop!r}")
    extra["splats"] = {
        "gaussians": total,
        "not_finite": not_finite,
        "dropped_opacity": len(gaussians) - len(opaque),
        "dropped_crop": len(opaque) - len(kept),
        "kept": len(kept),
        "k_sigma": float(settings.k_sigma),
        "min_opacity": float(settings.min_opacity),
        "dataparser_transforms": None
        if dataparser_transforms is None
        else str(dataparser_transforms),
    }
    if len(kept) < 4:
        raise NerfreachError(
            f"splat PLY {path}: {len(kept)} of {total} Gaussians kept (opacity >= "
            f"{settings.min_opacity}, mean inside the crop); expected at least 4"
        )
    cloud = PointCloud(points=kept.means, colours=kept.colours, raw_points=total)
    scale, extra["scale_source"] = _units(cloud, metres_per_unit, known_size, None)
    return write_hull_outputs(
        cloud.scaled(scale),
        Path(out),
        float(margin),
        max_facets,
        ground_truth,
        str(path),
        extra=extra,
        crop=crop,
        metres_per_unit=scale,
        polytope=splat_polytope(kept.scaled(scale), settings, max_facets),
    )
