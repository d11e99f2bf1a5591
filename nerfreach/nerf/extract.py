"""From a trained field (or a point-cloud PLY) to a safe, inflated convex hull.

The point cloud comes from the field only: expected depth rendered from the training
cameras, back-projected where the accumulated opacity is high, together with the density-grid
nodes whose one-voxel opacity is high. The captured depth images are never used here.
The cloud is cleaned with open3d (statistical outlier removal, voxel down-sampling), hulled
(:class:`nerfreach.geometry.Polytope`), optionally reduced to a facet budget
(:func:`nerfreach.geometry.simplify`) and inflated by a margin (default: one voxel).

Outputs in the object folder: ``point_cloud.ply``, ``hull.obj``, ``hull.json``
(``A``, ``b``, ``vertices``, ``margin``), ``point_cloud_hull.png`` and, with a ground truth,
``metrics.json`` (``iou``, ``chamfer_m``, ``coverage``, ``facets``).
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope, load_polytope_json, save_polytope_json, simplify
from nerfreach.io_utils import atomic_write_json, atomic_write_text
from nerfreach.nerf.config import ExtractConfig

COVERAGE_TOLERANCE_M = 1e-6
"""A surface sample counts as covered within 1 micron of the hull (float32 PLY rounding)."""

# ------------------------------------------------------------------ the silhouette check


def _ray_margins(polytope: Polytope, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """For each ray ``o + t d`` (t >= 0), the smallest ``m >= 0`` with the ray meeting
    ``{x : A x <= b + m}``: ``min_t max_i (a_i . o - b_i + t a_i . d)``, a convex piecewise
    linear function of t, minimised by bisection on the sign of its slope."""
    offsets = origins @ polytope.A.T - polytope.b  # (R, m)
    slopes = directions @ polytope.A.T  # (R, m)
    reach = np.linalg.norm(polytope.vertices - origins[:, None, :], axis=2).max(axis=1)
    low, high = np.zeros(len(origins)), reach + 1.0
    rows = np.arange(len(origins))
    for _ in range(60):
        middle = 0.5 * (low + high)
        active = np.argmax(offsets + middle[:, None] * slopes, axis=1)
        rising = slopes[rows, active] > 0
        high = np.where(rising, middle, high)
        low = np.where(rising, low, middle)
    values = [(offsets + t[:, None] * slopes).max(axis=1) for t in (low, high, np.zeros_like(low))]
    return np.maximum(np.minimum.reduce(values), 0.0)


def silhouette_margin(polytope: Polytope, cameras, masks: np.ndarray) -> dict:
    """The smallest inflation of ``polytope`` whose projection covers every foreground pixel.

    Every training pixel whose mask is set sees the object along the ray through its centre
    (the label images are point-sampled), so any hull that contains the object meets each
    of these rays. This needs only the cameras and the masks, never a ground truth.

    Args:
        polytope: the (uninflated) hull.
        cameras: a :class:`~nerfreach.nerf.trainer.Cameras` (or dataset) of the views.
        masks: (V, H, W) bool foreground masks of those views (alpha > 0.5).

    Returns:
        ``{"margin_m", "uncovered_pixels", "foreground_pixels", "worst_view"}``.
    """
    from scipy.spatial import ConvexHull, QhullError

    from nerfreach.nerf.sampling import camera_rays, project_points

    masks = np.asarray(masks, bool)
    worst, worst_view, uncovered, total = 0.0, -1, 0, 0
    for view in range(len(masks)):
        rows, cols = np.nonzero(masks[view])
        total += rows.size
        if rows.size == 0:
            continue
        uv, depth = project_points(cameras, view, polytope.vertices)
        centres = np.stack([cols + 0.5, rows + 0.5], axis=1)
        outside = np.ones(rows.size, bool)
        if np.all(depth > 1e-6):
            try:
                outline = ConvexHull(uv).equations  # (k, 3): n . p + c <= 0 inside
                distance = (centres @ outline[:, :2].T + outline[:, 2]).max(axis=1)
                outside = distance > 0.0
            except QhullError:
                pass
        if not outside.any():
            continue
        origins, directions, _ = camera_rays(
            cameras.camera_to_world[view],
            cameras.fx[view],
            cameras.fy[view],
            cameras.cx[view],
            cameras.cy[view],
            rows[outside],
            cols[outside],
        )
        needed = _ray_margins(polytope, origins, directions)
        uncovered += int(np.count_nonzero(needed > 0))
        if needed.size and needed.max() > worst:
            worst, worst_view = float(needed.max()), view
    return {
        "margin_m": worst,
        "uncovered_pixels": uncovered,
        "foreground_pixels": int(total),
        "worst_view": int(worst_view),
    }


# --------------------------------------------------------------------- point clouds


@torch.no_grad()
def field_point_cloud(
    model, config: ExtractConfig | None = None, statistics: dict | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Points (K, 3) and colours (K, 3) from a :class:`~nerfreach.nerf.trainer.TrainedModel`.

    With ``statistics`` (a dict), also records ``depth_spread_m``: the median over the
    back-projected (opaque) rays of the standard deviation of the ray-termination distance
    (the rendering weights' spread along the ray), the field's own estimate of how far a
    back-projected point may sit from the surface.
    """
    from nerfreach.nerf.rendering import render_rays, segment_sum
    from nerfreach.nerf.sampling import all_camera_rays

    config = config or ExtractConfig()
    field, trainer_config = model.field, model.config
    device = field.lower.device
    background = torch.tensor(trainer_config.background, dtype=torch.float32, device=device)
    points, colours = [], []
    spreads = []
    if config.use_depth_points:
        cameras = model.cameras
        for index in range(len(cameras.fx)):
            origins, directions, _ = all_camera_rays(cameras, [index])
            origins = torch.as_tensor(origins, dtype=torch.float32, device=device)
            directions = torch.as_tensor(directions, dtype=torch.float32, device=device)
            for start in range(0, origins.shape[0], trainer_config.eval_chunk_rays):
                chunk = slice(start, start + trainer_config.eval_chunk_rays)
                output, samples = render_rays(
                    field, origins[chunk], directions[chunk], trainer_config.sampling, background
                )
                keep = output.opacity > config.opacity_threshold
                if keep.any() and samples.ray_index.numel() > 0:
                    offset = samples.distances - output.distance[samples.ray_index]
                    variance = segment_sum(
                        output.weights * offset.square(), samples.ray_index, keep.numel()
                    ) / output.opacity.clamp_min(1e-6)
                    spreads.append(variance[keep].clamp_min(0).sqrt().cpu().numpy())
                if keep.any():
                    hit = (
                        origins[chunk][keep] + directions[chunk][keep] * output.distance[keep, None]
                    )
                    points.append(hit.cpu().numpy())
                    colours.append(output.rgb[keep].clamp(0, 1).cpu().numpy())
    if config.use_grid_points:
        nodes, opacity = field.density_nodes()
        dense = nodes[opacity > config.density_threshold]
        if dense.shape[0] > 0:
            down = torch.tensor([[0.0, 0.0, -1.0]], device=device)
            rgb = field.color(dense.to(device), down.expand(dense.shape[0], 3)).cpu().numpy()
            points.append(dense.numpy())
            colours.append(rgb)
    if statistics is not None:
        statistics["depth_spread_m"] = float(np.median(np.concatenate(spreads))) if spreads else 0.0
    if not points:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(points).astype(np.float64), np.concatenate(colours).astype(np.float64)


def clean_point_cloud(
    points: np.ndarray,
    colours: np.ndarray | None,
    voxel_size: float,
    config: ExtractConfig | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Voxel down-sampling then statistical outlier removal (open3d)."""
    import open3d

    config = config or ExtractConfig()
    cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(points))
    if colours is not None:
        cloud.colors = open3d.utility.Vector3dVector(np.clip(colours, 0, 1))
    if voxel_size > 0:
        cloud = cloud.voxel_down_sample(voxel_size)
    if config.outlier_neighbors > 0 and len(cloud.points) > config.outlier_neighbors + 1:
        cloud, _ = cloud.remove_statistical_outlier(
            nb_neighbors=config.outlier_neighbors, std_ratio=config.outlier_std_ratio
        )
    cleaned = np.asarray(cloud.points)
    cleaned_colours = np.asarray(cloud.colors) if cloud.has_colors() else None
    return cleaned, cleaned_colours


def write_ply(path, points: np.ndarray, colours: np.ndarray | None = None) -> Path:
    """Binary little-endian PLY with float x, y, z and (optionally) uchar red, green, blue."""
    points = np.asarray(points, np.float32)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colours is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    records = np.zeros(len(points), dtype=fields)
    records["x"], records["y"], records["z"] = points.T
    if colours is not None:
        rgb = np.clip(np.round(np.asarray(colours) * 255), 0, 255).astype(np.uint8)
        records["red"], records["green"], records["blue"] = rgb.T
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(points)}"]
    header += [f"property float {n}" for n in "xyz"]
    if colours is not None:
        header += [f"property uchar {n}" for n in ("red", "green", "blue")]
    header.append("end_header")
    from nerfreach.io_utils import atomic_write_bytes

    return atomic_write_bytes(path, ("\n".join(header) + "\n").encode("ascii") + records.tobytes())


def read_ply(path) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (K, 3) and colours (K, 3) in [0, 1] (or None) of a PLY point cloud."""
    import open3d

    path = Path(path)
    if not path.is_file():
        raise NerfreachError(f"point cloud {path}: file not found")
    with open(path, "rb") as stream:
        if stream.read(3) != b"ply":
            raise NerfreachError(f"point cloud {path}: not a PLY file (no 'ply' magic)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cloud = open3d.io.read_point_cloud(str(path), format="ply")
    points = np.asarray(cloud.points, dtype=np.float64)
    if points.size and not np.isfinite(points).all():
        finite = np.isfinite(points).all(axis=1)
        points = points[finite]
        colours = np.asarray(cloud.colors)[finite] if cloud.has_colors() else None
    else:
        colours = np.asarray(cloud.colors) if cloud.has_colors() else None
    return points, colours


# --------------------------------------------------------------------- ground truth


def load_ground_truth(path):
    """A trimesh of a ground-truth mesh file; errors name the file."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise NerfreachError(f"ground truth {path}: file not found")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as error:
        raise NerfreachError(f"ground truth {path}: unreadable mesh ({error})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise NerfreachError(f"ground truth {path}: no triangles")
    return mesh


def intersection_over_union(first: Polytope, second: Polytope) -> float:
    """Exact volume IoU of two convex polytopes (their intersection by halfspaces)."""
    try:
        both = Polytope.from_halfspaces(
            np.vstack([first.A, second.A]), np.concatenate([first.b, second.b])
        )
        common = both.volume()
    except NerfreachError:
        common = 0.0
    union = first.volume() + second.volume() - common
    return float(common / union) if union > 0 else 0.0


def hull_metrics(
    hull: Polytope, points: np.ndarray, mesh, samples: int = 20000, exact: Polytope | None = None
) -> dict:
    """IoU with the mesh's convex hull, symmetric Chamfer, coverage of the mesh surface."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    surface = mesh.sample(samples, seed=0) if hasattr(mesh, "sample") else None
    if surface is None:  # pragma: no cover - trimesh always has sample
        surface = mesh.vertices[rng.integers(0, len(mesh.vertices), samples)]
    reference = np.vstack([np.asarray(surface), np.asarray(mesh.vertices)])
    truth_hull = Polytope.from_points(mesh.vertices)
    iou = intersection_over_union(hull, truth_hull)
    to_mesh = cKDTree(reference).query(points)[0]
    to_cloud = cKDTree(points).query(np.asarray(surface))[0]
    slack = reference @ hull.A.T - hull.b
    outside = slack.max(axis=1)
    coverage = float(np.mean(outside <= COVERAGE_TOLERANCE_M))
    result = {
        "iou": iou,
        "chamfer_m": float(0.5 * (to_mesh.mean() + to_cloud.mean())),
        "chamfer_cloud_to_mesh_m": float(to_mesh.mean()),
        "chamfer_mesh_to_cloud_m": float(to_cloud.mean()),
        "coverage": coverage,
        "max_uncovered_m": float(max(0.0, outside.max())),
        "facets": hull.num_facets,
        "hull_volume_m3": hull.volume(),
        "ground_truth_hull_volume_m3": truth_hull.volume(),
        "surface_samples": int(len(reference)),
    }
    if exact is not None:  # the smallest margin that would have covered the surface
        needed = (reference @ exact.A.T - exact.b).max(axis=1).max()
        result["margin_needed_m"] = float(max(0.0, needed))
        result["exact_hull_iou"] = intersection_over_union(exact, truth_hull)
    return result


# ------------------------------------------------------------------------ the hull


def _hull_and_outputs(
    points: np.ndarray,
    colours: np.ndarray | None,
    out: Path,
    margin: float | None,
    max_facets: int | None,
    ground_truth,
    source: str,
    extra: dict,
    minimum_margin: float = 0.0,
    silhouettes: tuple | None = None,
) -> dict:
    import trimesh

    from nerfreach.nerf import figures

    if len(points) < 4:
        raise NerfreachError(f"{source}: needs at least 4 points for a hull, got {len(points)}")
    if margin is not None and (not np.isfinite(margin) or margin < 0):
        raise NerfreachError(f"margin: expected a finite value >= 0, got {margin}")
    out.mkdir(parents=True, exist_ok=True)
    exact = Polytope.from_points(points)
    polytope = simplify(exact, int(max_facets)).polytope if max_facets is not None else exact
    check = silhouette_margin(polytope, *silhouettes) if silhouettes is not None else None
    if margin is None:  # the default rule: one voxel, grown until the silhouettes are covered
        margin = max(minimum_margin, check["margin_m"] if check else 0.0)
        rule = "max(voxel + depth spread, silhouette residual)" if check else "minimum"
    else:
        rule = "given"
    margin = float(margin)
    if check is not None:
        extra = {**extra, "silhouette_margin_m": check["margin_m"]}
        extra["silhouette_uncovered_pixels"] = check["uncovered_pixels"]
        extra["silhouette_foreground_pixels"] = check["foreground_pixels"]
    extra = {**extra, "margin_rule": rule}
    hull = polytope.inflate(margin) if margin > 0 else polytope
    cloud_path = write_ply(out / "point_cloud.ply", points, colours)
    hull_mesh = trimesh.convex.convex_hull(hull.vertices)
    obj_path = atomic_write_text(out / "hull.obj", hull_mesh.export(file_type="obj"))
    json_path = save_polytope_json(
        out / "hull.json",
        hull,
        margin=float(margin),
        margin_rule=rule,
        max_facets=max_facets,
        source=source,
    )
    picture = figures.save_point_cloud_hull(
        points, hull_mesh.vertices, hull_mesh.faces, out / "point_cloud_hull.png"
    )
    summary = {
        "object": str(out),
        "point_cloud": str(cloud_path),
        "hull_obj": str(obj_path),
        "hull_json": str(json_path),
        "points": int(len(points)),
        "facets": hull.num_facets,
        "hull_vertices": hull.num_vertices,
        "margin_m": float(margin),
        "hull_volume_m3": hull.volume(),
        "pictures": {"point_cloud_hull": str(picture)},
        **extra,
    }
    if ground_truth is not None:
        mesh_path = Path(ground_truth)
        mesh = load_ground_truth(mesh_path)
        metrics = {
            "ground_truth": str(mesh_path),
            **hull_metrics(hull, points, mesh, exact=polytope),
        }
        metrics_path = atomic_write_json(out / "metrics.json", metrics)
        summary.update({k: metrics[k] for k in ("iou", "chamfer_m", "coverage")})
        summary["metrics"] = str(metrics_path)
        if metrics["coverage"] < 1.0:
            message = (
                f"UNSAFE HULL: coverage {metrics['coverage']:.4f} < 1: part of the ground-truth "
                f"surface lies up to {metrics['max_uncovered_m'] * 1000:.1f} mm outside the hull"
            )
            warnings.warn(message, stacklevel=3)
            print(f"warning: {message}", file=sys.stderr)
            summary["warning"] = message
    atomic_write_json(out / "summary.json", summary)
    return summary


def extract_object(
    model,
    out,
    margin: float | None = None,
    max_facets: int | None = None,
    ground_truth=None,
    config: ExtractConfig | None = None,
    device: str = "cpu",
) -> dict:
    """Point cloud and inflated convex hull of a trained model.

    Args:
        model: a model folder written by ``train_model`` (or a loaded ``TrainedModel``).
        out: the object folder to write.
        margin: inflation in metres; None = the default rule, from the field and the
            training views only: one final voxel edge plus the field's depth spread at the
            opaque rays (see :func:`field_point_cloud`), grown further where the hull's
            projection misses foreground pixels of the training views (to the smallest
            inflation that covers every one; see :func:`silhouette_margin`).
        max_facets: facet budget K of the hull (None = the exact hull).
        ground_truth: a mesh to score against; None = the dataset's recorded one, if any.
        config: extraction settings.
        device: torch device for the rendering.

    Returns:
        A summary (paths, point and facet counts, margin, metrics when scored).
    """
    from nerfreach.nerf.trainer import TrainedModel, load_model

    config = config or ExtractConfig()
    if not isinstance(model, TrainedModel):
        model = load_model(model, device=device)
    voxel = model.field.voxel_size
    margin = None if margin is None else float(margin)
    statistics: dict = {}
    raw_points, colours = field_point_cloud(model, config, statistics)
    if len(raw_points) < 4:
        raise NerfreachError(
            f"model directory {model.model_dir}: the field renders fewer than 4 surface points "
            "(empty model; train longer)"
        )
    points, colours = clean_point_cloud(raw_points, colours, 0.5 * voxel, config)
    if ground_truth is None and model.ground_truth_mesh and Path(model.ground_truth_mesh).is_file():
        ground_truth = model.ground_truth_mesh
    return _hull_and_outputs(
        points,
        colours,
        Path(out),
        margin,
        max_facets,
        ground_truth,
        source=str(model.model_dir),
        extra={
            "model": str(model.model_dir),
            "raw_points": int(len(raw_points)),
            "voxel_m": voxel,
            "depth_spread_m": statistics.get("depth_spread_m", 0.0),
        },
        minimum_margin=voxel + statistics.get("depth_spread_m", 0.0),
        silhouettes=(model.cameras, model.masks) if model.masks is not None else None,
    )


def hull_from_point_cloud(
    points,
    out,
    margin: float = 0.0,
    max_facets: int | None = None,
    ground_truth=None,
    clean: bool = True,
    config: ExtractConfig | None = None,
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
    """
    config = config or ExtractConfig()
    if isinstance(points, (str, Path)):
        source = str(points)
        cloud, colours = read_ply(points)
    else:
        source = "points"
        cloud, colours = np.asarray(points, np.float64).reshape(-1, 3), None
    if len(cloud) < 4:
        raise NerfreachError(f"point cloud {source}: needs at least 4 points, got {len(cloud)}")
    raw = len(cloud)
    if clean:
        cloud, colours = clean_point_cloud(cloud, colours, 0.0, config)
    return _hull_and_outputs(
        cloud,
        colours,
        Path(out),
        float(margin),
        max_facets,
        ground_truth,
        source,
        extra={"raw_points": raw},
    )


def load_object_polytope(object_dir_or_hull_json) -> Polytope:
    """The hull of an object folder (its ``hull.json``) or of a hull.json file."""
    path = Path(object_dir_or_hull_json)
    return load_polytope_json(path / "hull.json" if path.is_dir() else path)
