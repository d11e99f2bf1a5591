"""Camera poses from photos: structure from motion with COLMAP (``pycolmap``, on the CPU).

:func:`estimate_poses` extracts SIFT features, matches every pair of photos, runs COLMAP's
incremental mapper and writes a nerfstudio dataset: the photos (copied as they are), a
``transforms.json`` with the estimated camera model and poses, and COLMAP's sparse model in
``colmap/sparse/0``, the layout of nerfstudio's ``ns-process-data``.

Conventions. COLMAP stores ``cam_from_world`` in OpenCV camera axes (x right, y down,
z forward) and puts the centre of the top-left pixel at (0.5, 0.5), as nerfstudio does. The
camera-to-world pose in OpenGL axes is ``inv([R | t]) @ diag(1, -1, -1, 1)``. The world
frame is COLMAP's (arbitrary origin, orientation and scale: poses from photos have no metric
scale, see ``--metres-per-unit``); nerfstudio's extra axis swap is not applied.

:func:`similarity_alignment` (Umeyama's method) maps such a frame onto another one, e.g.
onto known poses to measure the estimate.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.data.formats.base import IMAGE_SUFFIXES
from nerfreach.nerf.data.formats.colmap import (
    COLMAP_CAMERA_MODELS,
    OPENGL_FROM_OPENCV,
    colmap_camera_to_nerfstudio,
)
from nerfreach.nerf.data.formats.nerfstudio_writer import NerfstudioWriter

__all__ = [
    "COLMAP_CAMERA_MODELS",
    "IMAGE_SUFFIXES",
    "colmap_camera_to_nerfstudio",
    "estimate_poses",
    "similarity_alignment",
]


def similarity_alignment(source: np.ndarray, target: np.ndarray):
    """The similarity ``x -> scale * R @ x + t`` that best maps ``source`` onto ``target``.

    Umeyama's least-squares solution (1991) for (N, 3) point sets, N >= 3, not collinear.

    Returns:
        ``(scale, R, t)``.
    """
    source, target = np.asarray(source, float), np.asarray(target, float)
    if source.shape != target.shape or source.ndim != 2 or len(source) < 3:
        raise NerfreachError(
            f"similarity_alignment: need two (N, 3) point sets with N >= 3, got "
            f"{source.shape} and {target.shape}"
        )
    mean_source, mean_target = source.mean(axis=0), target.mean(axis=0)
    centred_source, centred_target = source - mean_source, target - mean_target
    covariance = centred_target.T @ centred_source / len(source)
    u, singular, vt = np.linalg.svd(covariance)
    signs = np.ones(source.shape[1])
    signs[-1] = np.sign(np.linalg.det(u @ vt)) or 1.0
    rotation = u @ np.diag(signs) @ vt
    variance = float(np.sum(centred_source**2)) / len(source)
    if variance <= 0.0:
        raise NerfreachError("similarity_alignment: the source points coincide")
    scale = float(np.sum(singular * signs)) / variance
    return scale, rotation, mean_target - scale * rotation @ mean_source


def _photos(photos_dir: Path) -> list[Path]:
    if not photos_dir.is_dir():
        raise NerfreachError(f"poses: photo folder {photos_dir} does not exist")
    photos = sorted(
        path
        for path in photos_dir.iterdir()
        if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES
    )
    if len(photos) < 3:
        raise NerfreachError(
            f"poses: photo folder {photos_dir} has {len(photos)} photos "
            f"({'/'.join(IMAGE_SUFFIXES)}); structure from motion needs at least 3"
        )
    return photos


def estimate_poses(
    photos_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    camera_model: str = "OPENCV",
    max_image_size: int | None = None,
    seed: int = 0,
    num_threads: int = -1,
    verbose: bool = False,
    max_error: float = 2.0,
) -> dict:
    """Structure from motion on a folder of photos; writes a nerfstudio dataset.

    One camera (intrinsics and lens) is shared by all photos, as for a phone video.

    Args:
        photos_dir: the folder of photos (JPEG or PNG; sub-folders are ignored).
        out_dir: the dataset folder to write (replaced when it already holds a dataset).
        camera_model: the COLMAP camera model to estimate (:data:`COLMAP_CAMERA_MODELS`);
            OPENCV (``k1 k2 p1 p2``) as nerfstudio's ``ns-process-data`` does.
        max_image_size: features are found on photos shrunk to this longest side (None:
            full size).
        seed: COLMAP's random seed (the matches' two-view RANSAC, the mapper): with it, runs
            repeat.
        num_threads: CPU threads (-1: all).
        verbose: show COLMAP's log.
        max_error: pixels: the two-view RANSAC's inlier threshold and the mapper's
            reprojection filter (a new image's pose: twice this). COLMAP's defaults are 4, 4
            and 12 px; tighter thresholds keep a few bad matches from pulling a camera off on
            small photos.

    Returns:
        ``{"transforms", "registered", "photos", "unregistered", "camera_model",
        "mean_reprojection_error_px", "points"}``.

    Raises:
        NerfreachError: a missing folder, fewer than 3 photos, an unknown camera model, or
            no reconstruction.
    """
    import pycolmap

    photos_dir, out_dir = Path(photos_dir), Path(out_dir)
    if not (np.isfinite(max_error) and max_error > 0):
        raise NerfreachError(
            f"poses: max error: expected a positive number of pixels, got {max_error}"
        )
    if camera_model not in COLMAP_CAMERA_MODELS:
        raise NerfreachError(
            f"poses: camera model {camera_model!r} is not supported; expected one of "
            f"{', '.join(COLMAP_CAMERA_MODELS)}"
        )
    photos = _photos(photos_dir)
    pycolmap.logging.minloglevel = 0 if verbose else 2
    pycolmap.set_random_seed(int(seed))
    with tempfile.TemporaryDirectory(prefix="nerfreach_colmap_") as scratch:
        workspace = Path(scratch)
        database = workspace / "database.db"
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = camera_model
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.num_threads = int(num_threads)
        if max_image_size is not None:
            extraction.max_image_size = int(max_image_size)
        pycolmap.extract_features(
            database,
            photos_dir,
            image_names=[photo.name for photo in photos],
            camera_mode=pycolmap.CameraMode.SINGLE,
            reader_options=reader,
            extraction_options=extraction,
            device=pycolmap.Device.cpu,
        )
        verification = pycolmap.TwoViewGeometryOptions()
        verification.ransac.random_seed = int(seed)
        verification.ransac.max_error = float(max_error)
        pycolmap.match_exhaustive(
            database, verification_options=verification, device=pycolmap.Device.cpu
        )
        options = pycolmap.IncrementalPipelineOptions()
        options.random_seed = int(seed)
        options.num_threads = int(num_threads)
        options.multiple_models = False
        options.mapper.filter_max_reproj_error = float(max_error)
        options.mapper.abs_pose_max_error = 2.0 * float(max_error)
        models = pycolmap.incremental_mapping(database, photos_dir, workspace / "sparse", options)
        if not models:
            raise NerfreachError(
                f"poses: structure from motion found no reconstruction in {photos_dir} "
                "(too little overlap or texture between the photos?)"
            )
        reconstruction = max(models.values(), key=lambda model: model.num_reg_images())
        registered = {}
        for image in reconstruction.images.values():
            camera = reconstruction.cameras[image.camera_id]
            world_to_camera = np.eye(4)
            world_to_camera[:3] = image.cam_from_world().matrix()
            registered[image.name] = (
                np.linalg.inv(world_to_camera) @ OPENGL_FROM_OPENCV,
                colmap_camera_to_nerfstudio(camera.model.name, camera.params, "poses"),
            )
        camera = next(iter(reconstruction.cameras.values()))
        with NerfstudioWriter(out_dir, int(camera.width), int(camera.height)) as writer:
            for photo in photos:  # in the folder's order
                if photo.name not in registered:
                    continue
                pose, intrinsics = registered[photo.name]
                writer.add_file(
                    photo,
                    pose,
                    intrinsics["fl_x"],
                    intrinsics["fl_y"],
                    intrinsics["cx"],
                    intrinsics["cy"],
                    camera_model=intrinsics["camera_model"],
                    distortion=intrinsics["distortion"],
                )
            unregistered = [photo.name for photo in photos if photo.name not in registered]
            sparse = writer.temporary_dir / "colmap" / "sparse" / "0"
            sparse.mkdir(parents=True)
            reconstruction.write(sparse)
            summary = {
                "photos": len(photos),
                "registered": len(registered),
                "unregistered": unregistered,
                "camera_model": camera_model,
                "mean_reprojection_error_px": float(
                    reconstruction.compute_mean_reprojection_error()
                ),
                "points": int(reconstruction.num_points3D()),
            }
            transforms = writer.commit(
                extra={
                    "colmap": {
                        **summary,
                        "pycolmap": pycolmap.__version__,
                        "world_frame": "COLMAP's (no metric scale)",
                        "source": str(photos_dir),
                    }
                }
            )
    return {"transforms": str(transforms), **summary}
