"""The subcommands that make an object: capture, poses, train, extract and hull.

Each ``add_<command>`` declares the subcommand's options on ``subcommands`` (the parent
parser's subparsers) and binds its ``_run_<command>``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nerfreach.cli.arguments import (
    default_of,
    non_negative_float,
    positive_int,
    print_summary,
    strict_status,
)
from nerfreach.errors import NerfreachError

__all__ = ["add_capture", "add_extract", "add_hull", "add_poses", "add_train"]


def _jpeg_quality(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 100:
        raise argparse.ArgumentTypeError(f"expected a JPEG quality in 1..100, got {text}")
    return value


_DISTORT_ORDER = {
    "OPENCV": (("k1", "k2", "p1", "p2"), ("k1", "k2", "p1", "p2", "k3")),
    "FULL_OPENCV": (("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),),
    "OPENCV_FISHEYE": (("k1", "k2", "k3", "k4"),),
}
"""--distort's coefficient orders per camera model (OpenCV's distCoeffs order); the first
model is the default of --camera-model."""


def _distortion_argument(text: str | None, camera_model: str) -> dict | None:
    if text is None:
        return None
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        raise NerfreachError(f"--distort: expected comma-separated numbers, got {text!r}") from None
    for order in _DISTORT_ORDER[camera_model]:
        if len(values) == len(order):
            return dict(zip(order, values, strict=True))
    orders = _DISTORT_ORDER[camera_model]
    expected = " or ".join(",".join(order) for order in orders)
    counts = " or ".join(str(len(order)) for order in orders)
    raise NerfreachError(
        f"--distort: camera model {camera_model} takes {expected} ({counts} numbers), "
        f"got {len(values)}"
    )


def add_capture(subcommands) -> None:
    """``capture MESH --out DIR``: render a mesh into a nerfstudio dataset."""
    from nerfreach.nerf.capture.views import (
        BACKGROUNDS,
        DEFAULT_HEIGHT,
        DEFAULT_VIEWS,
        DEFAULT_WIDTH,
    )

    capture = subcommands.add_parser(
        "capture",
        help="render multi-view RGB-D images of a mesh into a nerfstudio dataset",
        description="Render RGB, depth and label images of MESH from views on a sphere "
        "(Drake RenderEngineVtk) and write a nerfstudio dataset (transforms.json).",
    )
    capture.add_argument("mesh", type=Path, help="mesh file (OBJ, PLY, STL, GLB)")
    capture.add_argument("--out", type=Path, required=True, help="dataset folder to write")
    capture.add_argument(
        "--views", type=positive_int, default=DEFAULT_VIEWS, help="number of views (%(default)s)"
    )
    capture.add_argument(
        "--width", type=positive_int, default=DEFAULT_WIDTH, help="image width (px, %(default)s)"
    )
    capture.add_argument(
        "--height",
        type=positive_int,
        default=DEFAULT_HEIGHT,
        help="image height (px, %(default)s)",
    )
    capture.add_argument("--seed", type=int, default=0, help="seed of the view jitter")
    capture.add_argument(
        "--background",
        choices=BACKGROUNDS,
        default=BACKGROUNDS[0],
        help="white (the default): RGBA images with alpha and depth; room: the object inside "
        "a textured room, RGB only (no alpha, no depth), as a real capture",
    )
    from nerfreach.nerf.capture.placements import PLACEMENTS

    capture.add_argument(
        "--placement",
        choices=PLACEMENTS,
        default=PLACEMENTS[0],
        help="with --background room, where the object rests: floating (cameras all round), "
        "floor, table, wall (its -y side against it) or cushion (cameras on the free side); "
        "the dataset gets placement.json (the support's planes)",
    )
    capture.add_argument(
        "--distort",
        default=None,
        metavar="K1,K2,P1,P2",
        help="lens distortion to warp the images with (OpenCV's order; OPENCV also takes "
        "k1,k2,p1,p2,k3, FULL_OPENCV 8 numbers, OPENCV_FISHEYE k1,k2,k3,k4); written into "
        "transforms.json. Write --distort=-0.1,... when the first is negative",
    )
    capture.add_argument(
        "--camera-model",
        choices=list(_DISTORT_ORDER),
        default=next(iter(_DISTORT_ORDER)),
        help="the lens model of --distort (%(default)s)",
    )
    capture.add_argument(
        "--jpeg", type=_jpeg_quality, default=None, metavar="Q", help="save JPEGs of quality Q"
    )
    capture.set_defaults(run=_run_capture)


def _run_capture(args: argparse.Namespace) -> int:
    from nerfreach.diagrams.capture import capture_dataset

    transforms = capture_dataset(
        args.mesh,
        args.out,
        views=args.views,
        width=args.width,
        height=args.height,
        seed=args.seed,
        background=args.background,
        placement=args.placement,
        camera_model=args.camera_model,
        distortion=_distortion_argument(args.distort, args.camera_model),
        jpeg_quality=args.jpeg,
    )
    print(f"wrote {transforms}")
    return 0


def add_poses(subcommands) -> None:
    """``poses PHOTOS --out DIR``: camera poses by structure from motion."""
    from nerfreach.nerf.data.poses import COLMAP_CAMERA_MODELS, estimate_poses

    poses = subcommands.add_parser(
        "poses",
        help="camera poses from photos by structure from motion (COLMAP, CPU)",
        description="Run COLMAP's structure from motion (pycolmap) on the photos in "
        "PHOTOS_DIR (one camera shared by all) and write a nerfstudio dataset: the photos, "
        "transforms.json with the estimated camera model and poses, colmap/sparse/0.",
    )
    poses.add_argument("photos", type=Path, help="folder of photos (JPEG or PNG)")
    poses.add_argument("--out", type=Path, required=True, help="dataset folder to write")
    poses.add_argument(
        "--camera-model",
        default=default_of(estimate_poses, "camera_model"),
        choices=list(COLMAP_CAMERA_MODELS),
        help="COLMAP camera model to estimate (default %(default)s)",
    )
    poses.add_argument(
        "--max-image-size",
        type=positive_int,
        default=default_of(estimate_poses, "max_image_size"),
        metavar="PX",
        help="find features on photos shrunk to this longest side",
    )
    poses.add_argument(
        "--max-error",
        type=float,
        default=default_of(estimate_poses, "max_error"),
        metavar="PX",
        help="inlier threshold of the two-view RANSAC and the mapper's reprojection filter "
        "(default %(default)s px; COLMAP's is 4)",
    )
    poses.add_argument(
        "--seed", type=int, default=default_of(estimate_poses, "seed"), help="COLMAP's random seed"
    )
    poses.add_argument("--verbose", action="store_true", help="show COLMAP's log")
    poses.set_defaults(run=_run_poses)


def _run_poses(args: argparse.Namespace) -> int:
    from nerfreach.nerf.data.poses import estimate_poses

    summary = estimate_poses(
        args.photos,
        args.out,
        camera_model=args.camera_model,
        max_image_size=args.max_image_size,
        seed=args.seed,
        max_error=args.max_error,
        verbose=args.verbose,
    )
    if summary["unregistered"]:
        print(
            f"nerfreach poses: warning: {len(summary['unregistered'])} of {summary['photos']} "
            f"photos were not registered (left out): {', '.join(summary['unregistered'][:5])}",
            file=sys.stderr,
        )
    print_summary(summary)
    return 0


def add_train(subcommands) -> None:
    """``train DATASET --out DIR``: train a radiance field."""
    from nerfreach.nerf.config import TRAINER_PRESETS
    from nerfreach.nerf.data.dataset import DEFAULT_MAX_IMAGE_SIDE

    train = subcommands.add_parser(
        "train",
        help="train a radiance field on a dataset (CPU by default)",
        description="Train a dense-grid radiance field on DATASET (nerfstudio or instant-ngp "
        "transforms.json, a Blender synthetic folder, a COLMAP model (sparse/0, "
        "colmap/sparse/0 or the model folder, photos in images/), or LLFF poses_bounds.npy); "
        "writes a resumable checkpoint and pictures. Images with alpha or masks train the "
        "object alone; photos without train the scene model (the room near the object in the "
        "field, what lies beyond on a contracted grid), and extract's default crop then finds "
        "the object on its support. It says which it chose.",
    )
    train.add_argument(
        "dataset",
        type=Path,
        help="dataset folder, transforms.json, poses_bounds.npy or COLMAP model folder",
    )
    train.add_argument("--out", type=Path, required=True, help="model folder to write")
    train.add_argument(
        "--preset",
        choices=TRAINER_PRESETS,
        default=TRAINER_PRESETS[0],
        help="fast (the default): the CPU schedule; quality: finer grids, more iterations",
    )
    train.add_argument("--no-depth", action="store_true", help="ignore depth images (RGB only)")
    train.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda (cpu)")
    train.add_argument("--seed", type=int, default=0, help="seed of the initialization and rays")
    train.add_argument(
        "--iterations", type=positive_int, default=None, help="override the preset's count"
    )
    train.add_argument(
        "--downscale",
        type=int,
        default=None,
        metavar="N",
        help="train on images N times smaller (nerfstudio's images_N folders when present, "
        "else resampled); default: the smallest N within --max-image-side",
    )
    train.add_argument(
        "--max-image-side",
        type=int,
        default=DEFAULT_MAX_IMAGE_SIDE,
        metavar="PX",
        help="cap on the training images' longest side without --downscale (default %(default)s)",
    )
    train.add_argument(
        "--prescaled",
        action="store_true",
        help="with --downscale N: read nerfstudio's images_N folder (an error if missing)",
    )
    train.add_argument(
        "--metres-per-unit",
        type=float,
        default=None,
        help="scale of the dataset's units (COLMAP poses have none); extract writes metres",
    )
    train.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 when the held-out PSNR is below the failure threshold",
    )
    train.set_defaults(run=_run_train)


def _training_dataset(args: argparse.Namespace):
    """Loads the dataset at the training resolution and prints what was chosen."""
    from nerfreach.nerf.data.dataset import load_dataset

    if args.downscale is not None and args.downscale < 1:
        raise NerfreachError(f"--downscale must be a positive integer, got {args.downscale}")
    if args.max_image_side < 1:
        raise NerfreachError(f"--max-image-side must be positive, got {args.max_image_side}")
    dataset = load_dataset(
        args.dataset,
        downscale=args.downscale,
        max_image_side=None if args.downscale is not None else args.max_image_side,
        prescaled=True if args.prescaled else None,
    )
    if args.downscale is not None:
        why = f"--downscale {args.downscale}"
    elif dataset.downscale > 1:
        why = f"longest side capped at {args.max_image_side} px; --downscale N to choose"
    else:
        why = f"within the {args.max_image_side} px cap"
    print(f"training resolution: {dataset.resolution_note}, {why}")
    return dataset


def _run_train(args: argparse.Namespace) -> int:
    from nerfreach.nerf.training.loop import train_model

    summary = train_model(
        _training_dataset(args),
        args.out,
        preset=args.preset,
        use_depth=not args.no_depth,
        device=args.device,
        seed=args.seed,
        max_iterations=args.iterations,
        metres_per_unit=args.metres_per_unit,
    )
    print_summary(summary)
    return strict_status(args, summary)


def _add_hull_options(sub: argparse.ArgumentParser, crop_default: str) -> None:
    """The options ``extract`` and ``hull`` share: the output, the hull and its scale."""
    sub.add_argument("--out", type=Path, required=True, help="object folder to write")
    sub.add_argument(
        "--margin",
        type=non_negative_float,
        default=None,
        help="inflation margin in metres (extract: by default half a final voxel plus the "
        "larger of the field's depth spread and the depth images' rounding, grown until "
        "the silhouettes are covered; hull: 0)",
    )
    sub.add_argument(
        "--max-facets", type=positive_int, default=None, help="facet budget K of the hull"
    )
    sub.add_argument(
        "--ground-truth", type=Path, default=None, help="mesh to score the hull against"
    )
    sub.add_argument(
        "--crop",
        default=crop_default,
        help="oriented box in ns-export's convention: cx,cy,cz,roll,pitch,yaw,sx,sy,sz "
        "(radians, full side lengths) or a JSON file with center, rotation, scale; "
        "'none', or 'auto' (found without ground truth); default %(default)s",
    )
    units = sub.add_mutually_exclusive_group()
    units.add_argument(
        "--metres-per-unit", type=float, default=None, help="scale of the input's units"
    )
    units.add_argument(
        "--known-size",
        type=float,
        default=None,
        help="the object's longest side in metres (sets the scale)",
    )
    sub.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 when the result is flagged (failed model, crop cuts the object, "
        "matter the views agree on lay outside the field's hull, coverage below 1)",
    )


def _crop_argument(text: str):
    from nerfreach.nerf.extraction.crop import parse_crop

    return parse_crop(text)


def add_extract(subcommands) -> None:
    """``extract MODEL --out DIR``: point cloud and inflated hull of a trained model."""
    help_text = "extract a point cloud and inflated convex hull from a trained model"
    extract = subcommands.add_parser("extract", help=help_text, description=help_text + ".")
    extract.add_argument("model", type=Path, help="model folder written by `train`")
    _add_hull_options(extract, crop_default="auto")
    extract.set_defaults(run=_run_extract)


def _run_extract(args: argparse.Namespace) -> int:
    from nerfreach.nerf.extraction.extract import extract_object

    summary = extract_object(
        args.model,
        args.out,
        margin=args.margin,
        max_facets=args.max_facets,
        ground_truth=args.ground_truth,
        crop=_crop_argument(args.crop),
        metres_per_unit=args.metres_per_unit,
        known_size=args.known_size,
    )
    print_summary(summary)
    return strict_status(args, summary)


DEFAULT_K_SIGMA = 3.0
"""``hull``'s default k of a splat's k-sigma ellipsoids (``SplatSettings`` has the same; kept
here so that ``--help`` does not import the splat module)."""
DEFAULT_MIN_OPACITY = 0.05
"""``hull``'s default opacity threshold for splats (``SplatSettings`` has the same)."""


def add_hull(subcommands) -> None:
    """``hull PLY --out DIR``: the same outputs from a point-cloud or Gaussian-splat PLY."""
    help_text = (
        "convex hull of a point cloud PLY (e.g. from ns-export pointcloud) or of a "
        "Gaussian-splat PLY (3DGS, splatfacto, gsplat)"
    )
    hull = subcommands.add_parser("hull", help=help_text, description=help_text + ".")
    hull.add_argument("points", type=Path, help="point cloud or Gaussian-splat PLY")
    _add_hull_options(hull, crop_default="none")
    hull.add_argument(
        "--k-sigma",
        type=float,
        default=None,
        metavar="K",
        help="splat PLY: cover each Gaussian out to its K-sigma ellipsoid "
        f"(default {DEFAULT_K_SIGMA:g}, the 3DGS rasterisers' footprint; 3.33 also holds the "
        "faint rim they may draw at alpha 1/255)",
    )
    hull.add_argument(
        "--min-opacity",
        type=float,
        default=None,
        metavar="P",
        help="splat PLY: drop Gaussians whose opacity (sigmoid of the PLY's logit) is below P "
        f"as floaters (default {DEFAULT_MIN_OPACITY:g}; lower is more conservative). "
        "--crop drops those whose mean is outside the box; --crop auto keeps the largest "
        "connected cluster of the means",
    )
    hull.add_argument(
        "--dataparser-transforms",
        type=Path,
        default=None,
        metavar="FILE",
        help="nerfstudio's dataparser_transforms.json: the PLY is in its normalised frame "
        "(splatfacto's, ns-export's); map it back to the dataset's frame and units",
    )
    hull.set_defaults(run=_run_hull)


def _run_hull(args: argparse.Namespace) -> int:
    from nerfreach.nerf.extraction.extract import hull_from_point_cloud, hull_from_splats
    from nerfreach.nerf.extraction.splats import SplatSettings, is_splat_ply

    crop = _crop_argument(args.crop)
    common = {
        "margin": args.margin
        if args.margin is not None
        else default_of(hull_from_point_cloud, "margin"),
        "max_facets": args.max_facets,
        "ground_truth": args.ground_truth,
        "metres_per_unit": args.metres_per_unit,
        "known_size": args.known_size,
        "dataparser_transforms": args.dataparser_transforms,
    }
    if is_splat_ply(args.points):
        settings = SplatSettings(
            k_sigma=DEFAULT_K_SIGMA if args.k_sigma is None else args.k_sigma,
            min_opacity=DEFAULT_MIN_OPACITY if args.min_opacity is None else args.min_opacity,
        )
        summary = hull_from_splats(args.points, args.out, settings=settings, crop=crop, **common)
        counts = summary["splats"]
        print(
            f"{counts['gaussians']} Gaussians: {counts['not_finite']} not finite, "
            f"{counts['dropped_opacity']} below opacity {settings.min_opacity:g}, "
            f"{counts['dropped_crop']} outside the crop, {counts['kept']} kept"
        )
    else:
        for option, value in (("--k-sigma", args.k_sigma), ("--min-opacity", args.min_opacity)):
            if value is not None:
                raise NerfreachError(
                    f"{option}: {args.points} is a point cloud (its vertices have no opacity, "
                    "scale_* or rot_*); the option applies to Gaussian-splat PLYs"
                )
        crop = None if isinstance(crop, str) else crop
        summary = hull_from_point_cloud(args.points, args.out, crop=crop, **common)
    print_summary(summary)
    return strict_status(args, summary)
