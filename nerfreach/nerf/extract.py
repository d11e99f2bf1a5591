"""From a trained field (or a point-cloud or splat PLY) to a safe convex hull of the object.

The cloud (:mod:`nerfreach.nerf.point_cloud`) is cropped to the object
(:mod:`nerfreach.nerf.crop`), cleaned with open3d, put in metres (``metres_per_unit``, or
``known_size`` of the object), hulled (:class:`nerfreach.geometry.Polytope`), optionally
reduced to a facet budget (:func:`nerfreach.geometry.simplify`) and inflated by a margin.
A splat's hull holds its Gaussians' ellipsoids instead (:mod:`nerfreach.nerf.splats`).

The object folder (its reader is :mod:`nerfreach.nerf.object_folder`):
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
import sys
import warnings
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, save_polytope_json, simplify
from nerfreach.io_utils import atomic_write_json, atomic_write_text
from nerfreach.nerf.cameras import replace_cameras
from nerfreach.nerf.config import ExtractConfig
from nerfreach.nerf.crop import CropBox, automatic_crop, complete_to_supports
from nerfreach.nerf.object_folder import (
    CLOUD_NAME,
    HULL_NAME,
    ObjectFolder,
    load_object_folder,
    load_object_polytope,
)
from nerfreach.nerf.photo_check import unexplained_matter
from nerfreach.nerf.point_cloud import (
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
from nerfreach.nerf.quality import hull_metrics, load_ground_truth
from nerfreach.nerf.silhouette import silhouette_margin
from nerfreach.nerf.splats import (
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


# ------------------------------------------------------------------------ the hull


def _flag(flags: list[str], message: str) -> None:
    flags.append(message)
    warnings.warn(message, stacklevel=3)
    print(f"warning: {message}", file=sys.stderr)


def _scale_cameras(cameras, factor: float):
    if factor == 1.0:
        return cameras
    poses = np.array(cameras.camera_to_world, float, copy=True)
    poses[:, :3, 3] *= factor
    return replace_cameras(cameras, camera_to_world=poses)


def _hull_and_outputs(
    cloud: PointCloud,
    out: Path,
    margin: float | None,
    max_facets: int | None,
    ground_truth,
    source: str,
    extra: dict,
    minimum_margin: float = 0.0,
    silhouettes: tuple | None = None,
    crop: CropBox | None = None,
    metres_per_unit: float = 1.0,
    flags: list[str] | None = None,
    photos: tuple | None = None,
    polytope: Polytope | None = None,
) -> dict:
    """Hull, margin, files and checks of a cloud already in metres (the crop in model units;
    ``photos``: the photo-consistency check's cameras, images, box corners, node spacing
    (model units) and :class:`ExtractConfig`; ``polytope``: the hull before the margin, when
    it is not the cloud's)."""
    import trimesh

    from nerfreach.nerf import figures

    flags = list(flags or [])
    points = cloud.points
    if len(points) < 4:
        raise NerfreachError(f"{source}: needs at least 4 points for a hull, got {len(points)}")
    if margin is not None and (not np.isfinite(margin) or margin < 0):
        raise NerfreachError(f"margin: expected a finite value >= 0, got {margin}")
    out.mkdir(parents=True, exist_ok=True)
    polytope = _polytope(points, max_facets) if polytope is None else polytope
    check = silhouette_margin(polytope, *silhouettes) if silhouettes is not None else None
    if margin is None:  # the default rule, grown until the silhouettes are covered
        margin = max(minimum_margin, check["margin_m"] if check else 0.0)
        rule = (
            "max(voxel / 2 + max(depth spread, depth rounding), silhouette residual)"
            if check
            else "minimum"
        )
    else:
        rule = "given"
    margin = float(margin)
    if check is not None:
        extra = {**extra, "silhouette_margin_m": check["margin_m"]}
        extra["silhouette_uncovered_pixels"] = check["uncovered_pixels"]
        extra["silhouette_foreground_pixels"] = check["foreground_pixels"]
    extra = {**extra, "margin_rule": rule, "metres_per_unit": metres_per_unit}
    hull = polytope.inflate(margin) if margin > 0 else polytope
    suspect_corners = None
    if photos is not None:
        cameras, images, lower, upper, spacing, settings, matter = photos
        outer_A, outer_b = _outer(hull, metres_per_unit)
        found = unexplained_matter(
            outer_A,
            outer_b,
            cameras,
            images,
            lower,
            upper,
            spacing,
            clearance=3.0 * spacing,
            tolerance=settings.photo_check_tolerance,
            agreement=settings.photo_check_agreement,
            matter=matter,
            min_nodes=settings.photo_check_min_nodes,
        )
        regions = found.pop("regions")
        extra["photo_check"] = found
        if found["largest_nodes"] >= settings.photo_check_min_nodes:
            box = np.array([found["largest_lower"], found["largest_upper"]]) * metres_per_unit
            centre = np.round(np.asarray(found["largest_centre"]) * metres_per_unit, 3)
            suspect_corners = _box_corners(box[0], box[1])
            _flag(
                flags,
                f"POSSIBLY MISSING PART: most training views agree on the colour of "
                f"{found['largest_nodes']} grid nodes around {centre.tolist()} m, more than "
                f"{3.0 * spacing * metres_per_unit * 1000:.0f} mm outside the hull: the "
                "background may have painted part of the object"
                + (", so the hull was grown to hold them" if settings.photo_check_grow else "")
                + " (red box in point_cloud_hull.png; retrain with another --seed or check "
                "the capture)",
            )
            if settings.photo_check_grow:  # safety first: hold each node's cell
                cells = regions[:, None, :] + _box_corners(-0.5 * spacing, 0.5 * spacing)
                held = np.vstack([points, cells.reshape(-1, 3) * metres_per_unit])
                polytope = _polytope(held, max_facets)
                hull = polytope.inflate(margin) if margin > 0 else polytope
                found["grown_by_nodes"] = int(len(regions))
    crop_corners = None
    if crop is not None:
        extra["crop"] = crop.to_dict()
        crop_corners = crop.corners() * metres_per_unit
        tolerance = 0.5 * float(extra.get("voxel_m", 0.0)) * metres_per_unit
        shrunk = crop.in_box(polytope.vertices / metres_per_unit, tol=-tolerance / metres_per_unit)
        if not shrunk.all() and "scene box" not in crop.method:
            _flag(
                flags,
                f"HULL CROSSES THE CROP BOX: {int((~shrunk).sum())} hull vertices lie within "
                f"{tolerance * 1000:.1f} mm of the crop box's faces or beyond; the crop may cut "
                "the object (give a larger --crop)",
            )
    cloud_path = write_ply(out / CLOUD_NAME, points, cloud.colours)
    hull_mesh = trimesh.convex.convex_hull(hull.vertices)
    obj_path = atomic_write_text(out / "hull.obj", hull_mesh.export(file_type="obj"))
    summary = {
        "object": str(out),
        "point_cloud": str(cloud_path),
        "hull_obj": str(obj_path),
        "hull_json": str(out / HULL_NAME),
        "points": int(len(points)),
        "facets": hull.num_facets,
        "hull_vertices": hull.num_vertices,
        "margin_m": float(margin),
        "hull_volume_m3": hull.volume(),
        **extra,
    }
    metrics: dict = {
        key: summary[key]
        for key in ("metres_per_unit", "crop", "margin_m", "facets", "splats")
        if key in summary
    }
    if ground_truth is not None:
        mesh_path = Path(ground_truth)
        mesh = load_ground_truth(mesh_path)
        metrics.update(
            {"ground_truth": str(mesh_path), **hull_metrics(hull, points, mesh, exact=polytope)}
        )
        summary.update({k: metrics[k] for k in ("iou", "chamfer_m", "coverage")})
        if metrics["coverage"] < 1.0:
            _flag(
                flags,
                f"UNSAFE HULL: coverage {metrics['coverage']:.4f} < 1: part of the ground-truth "
                f"surface lies up to {metrics['max_uncovered_m'] * 1000:.1f} mm outside the hull",
            )
    if any(flag.startswith("UNSAFE") for flag in flags):
        summary["warning"] = next(flag for flag in flags if flag.startswith("UNSAFE"))
    summary.update({"flags": flags, "failed": bool(flags)})
    metrics.update({"flags": flags, "failed": bool(flags)})
    save_polytope_json(
        out / HULL_NAME,
        hull,
        margin=float(margin),
        margin_rule=rule,
        max_facets=max_facets,
        source=source,
        units="m",
        metres_per_unit=metres_per_unit,
        flags=flags,
    )
    picture = figures.save_point_cloud_hull(
        points,
        hull_mesh.vertices,
        hull_mesh.faces,
        out / "point_cloud_hull.png",
        crop_corners=crop_corners,
        suspect_corners=suspect_corners,
    )
    summary["pictures"] = {"point_cloud_hull": str(picture)}
    summary["metrics"] = str(atomic_write_json(out / "metrics.json", metrics))
    atomic_write_json(out / "summary.json", summary)
    return summary


def _polytope(points: np.ndarray, max_facets: int | None) -> Polytope:
    """The convex hull of ``points``, or an outer one of at most ``max_facets`` facets."""
    exact = Polytope.from_points(points)
    return simplify(exact, int(max_facets)).polytope if max_facets is not None else exact


def _box_corners(lower, upper) -> np.ndarray:
    """(8, 3) corners of the box [lower, upper], corner ``a``'s bit ``i`` choosing axis i's
    end (the layout ``figures.save_point_cloud_hull`` draws; a side may be zero)."""
    bits = (np.arange(8)[:, None] >> np.arange(3)) & 1
    return np.where(bits == 1, np.asarray(upper, float), np.asarray(lower, float))


def _outer(hull: Polytope, metres_per_unit: float) -> tuple[np.ndarray, np.ndarray]:
    """Facets (model units) of an outer polytope of ``hull`` with at most 48 of them, for
    the photo-consistency check (which tests every node and line of sight against it)."""
    outer = simplify(hull, 48).polytope if hull.num_facets > 48 else hull
    return outer.A, outer.b / metres_per_unit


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
            pixels of the training views (see :func:`silhouette_margin`).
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
    from nerfreach.nerf.checkpoint import TrainedModel, is_scene_model, load_model
    from nerfreach.nerf.scene_crop import scene_crop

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
        if crop.planes:
            completed = complete_to_supports(cloud.points, crop, 2.0 * voxel)
            added = len(completed) - len(cloud)
            colours = cloud.colours
            if colours is not None and added:
                colours = np.vstack([colours, colours[:1].repeat(added, axis=0)])
            cloud = dataclasses.replace(cloud, points=completed, colours=colours)
    cloud = clean_point_cloud(cloud, 0.5 * voxel, config)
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
        _flag(
            flags,
            f"FAILED MODEL: held-out PSNR {psnr:.1f} dB < {threshold:.0f} dB: the hull comes "
            "from a field that does not reproduce its views",
        )
    silhouettes = photos = None
    if model.masks is not None:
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
    return _hull_and_outputs(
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
    return _hull_and_outputs(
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
    k-sigma ellipsoid (:func:`nerfreach.nerf.splats.splat_polytope`).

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
            :func:`nerfreach.nerf.splats.largest_cluster`), ``"none"`` or None.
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
    return _hull_and_outputs(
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
