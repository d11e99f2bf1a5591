"""The object folder's files from a cloud in metres: the hull, its margin, its checks, its flags.

:func:`write_hull_outputs` hulls the cloud (optionally within a facet budget), grows the margin
until the training views' silhouettes are covered, runs the photo-consistency check, checks
the hull against the crop box and a ground truth, and writes ``point_cloud.ply``,
``hull.obj``, ``hull.json``, ``point_cloud_hull.png``, ``metrics.json`` and ``summary.json``.
A problem found is reported in one line on stderr and listed in ``flags`` (:func:`flag`).
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, save_polytope_json, simplify
from nerfreach.io_utils import atomic_write_json, atomic_write_text
from nerfreach.nerf.data.object_folder import CLOUD_NAME, HULL_NAME
from nerfreach.nerf.extraction.crop import CropBox
from nerfreach.nerf.extraction.photo_check import unexplained_matter
from nerfreach.nerf.extraction.point_cloud import PointCloud, write_ply
from nerfreach.nerf.extraction.quality import hull_metrics, load_ground_truth
from nerfreach.nerf.extraction.silhouette import silhouette_margin

__all__ = ["flag", "hull_polytope", "write_hull_outputs"]


def flag(flags: list[str], message: str) -> None:
    flags.append(message)
    warnings.warn(message, stacklevel=3)
    print(f"warning: {message}", file=sys.stderr)


def write_hull_outputs(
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
    polytope = hull_polytope(points, max_facets) if polytope is None else polytope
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
            flag(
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
                polytope = hull_polytope(held, max_facets)
                hull = polytope.inflate(margin) if margin > 0 else polytope
                found["grown_by_nodes"] = int(len(regions))
    crop_corners = None
    if crop is not None:
        extra["crop"] = crop.to_dict()
        crop_corners = crop.corners() * metres_per_unit
        tolerance = 0.5 * float(extra.get("voxel_m", 0.0)) * metres_per_unit
        shrunk = crop.in_box(polytope.vertices / metres_per_unit, tol=-tolerance / metres_per_unit)
        if not shrunk.all() and "scene box" not in crop.method:
            flag(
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
            flag(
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


def hull_polytope(points: np.ndarray, max_facets: int | None) -> Polytope:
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
