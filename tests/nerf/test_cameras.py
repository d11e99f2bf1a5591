"""Lens models: rays undistorted per pixel invert OpenCV's own projection (the reference)."""

import cv2
import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.nerf.capture.views import look_at
from nerfreach.nerf.data.cameras import (
    CAMERA_MODELS,
    Cameras,
    distort,
    distortion_warp,
    undistort,
)
from nerfreach.nerf.rendering.rays import all_camera_rays, camera_rays, project_points

WIDTH, HEIGHT = 120, 90
FX, FY, CX, CY = 100.0, 104.0, 61.3, 44.2

# (model, our 8 coefficients k1 k2 k3 k4 k5 k6 p1 p2, OpenCV's distCoeffs, fisheye?)
LENSES = [
    (
        "OPENCV",
        [-0.21, 0.06, -0.01, 0, 0, 0, 0.0015, -0.002],
        [-0.21, 0.06, 0.0015, -0.002, -0.01],
        False,
    ),
    (
        "FULL_OPENCV",
        [-0.25, 0.08, 0.004, 0.05, 0.01, 0.002, 0.001, 0.0007],
        [-0.25, 0.08, 0.001, 0.0007, 0.004, 0.05, 0.01, 0.002],
        False,
    ),
    ("OPENCV_FISHEYE", [0.08, -0.03, 0.01, -0.002, 0, 0, 0, 0], [0.08, -0.03, 0.01, -0.002], True),
]


def _cameras(model, coefficients, count=2) -> Cameras:
    poses = np.stack([look_at(np.array([2.0, 0.3 * i, 0.8]), np.zeros(3)) for i in range(count)])
    return Cameras(
        camera_to_world=poses,
        fx=np.full(count, FX),
        fy=np.full(count, FY),
        cx=np.full(count, CX),
        cy=np.full(count, CY),
        width=WIDTH,
        height=HEIGHT,
        camera_model=model,
        distortion=np.asarray(coefficients, float),
    )


def _opencv_project(points_opencv, opencv_coefficients, fisheye) -> np.ndarray:
    """OpenCV's projection of points in OpenCV camera axes (x right, y down, z forward)."""
    K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])
    zero = np.zeros(3)
    coefficients = np.asarray(opencv_coefficients, float)
    if fisheye:
        uv, _ = cv2.fisheye.projectPoints(points_opencv[:, None, :], zero, zero, K, coefficients)
    else:
        uv, _ = cv2.projectPoints(points_opencv, zero, zero, K, coefficients)
    return uv.reshape(-1, 2)


def _to_opencv_camera(cameras, index, points_world):
    world_to_camera = np.linalg.inv(cameras.camera_to_world[index])
    p = points_world @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
    return p * np.array([1.0, -1.0, -1.0])  # OpenGL camera axes -> OpenCV's


@pytest.mark.parametrize(("model", "ours", "opencv", "fisheye"), LENSES)
def test_rays_through_pixel_centres_land_on_those_pixels_under_opencv(model, ours, opencv, fisheye):
    """Points along our (undistorted) ray of pixel (r, c) project to (c + .5, r + .5) in
    OpenCV, to below 0.01 px, over the whole image including its corners."""
    cameras = _cameras(model, ours)
    rows, cols = np.meshgrid(np.arange(HEIGHT), np.arange(WIDTH), indexing="ij")
    for index in range(cameras.num_cameras):
        origins, directions, z_scale = cameras.rays(index)  # every pixel, cached grid
        depth = np.random.default_rng(index).uniform(0.5, 5.0, len(directions))
        points = origins + directions * (depth / z_scale)[:, None]
        uv = _opencv_project(_to_opencv_camera(cameras, index, points), opencv, fisheye)
        expected = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], axis=1)
        assert np.abs(uv - expected).max() < 0.01
        # z_scale turns a distance along the ray into the camera's z-depth.
        np.testing.assert_allclose(_to_opencv_camera(cameras, index, points)[:, 2], depth)
        # Ignoring the lens would miss by pixels: the check is sensitive.
        pinhole = cameras.select([index])
        pinhole.distortion[:] = 0.0
        o, d, z = pinhole.rays(0)
        wrong = _opencv_project(
            _to_opencv_camera(cameras, index, o + d * (depth / z)[:, None]), opencv, fisheye
        )
        assert np.abs(wrong - expected).max() > 1.0


@pytest.mark.parametrize(("model", "ours", "opencv", "fisheye"), LENSES)
def test_projection_and_undistortion_match_opencv(model, ours, opencv, fisheye):
    generator = np.random.default_rng(1)
    points = np.column_stack(
        [generator.uniform(-0.55, 0.55, 400), generator.uniform(-0.42, 0.42, 400), np.ones(400)]
    ) * generator.uniform(0.5, 4.0, (400, 1))
    reference = _opencv_project(points, opencv, fisheye)
    x, y = points[:, 0] / points[:, 2], points[:, 1] / points[:, 2]
    xd, yd = distort(model, ours, x, y)
    np.testing.assert_allclose(np.column_stack([FX * xd + CX, FY * yd + CY]), reference, atol=1e-6)
    ux, uy = undistort(model, ours, (reference[:, 0] - CX) / FX, (reference[:, 1] - CY) / FY)
    error = np.hypot(FX * (ux - x), FY * (uy - y))
    assert error.max() < 0.01
    # Cameras.project (world points, OpenGL camera axes) agrees with OpenCV too.
    cameras = _cameras(model, ours, count=1)
    world = points * np.array([1.0, -1.0, -1.0])  # OpenCV camera axes -> OpenGL's
    world = world @ cameras.camera_to_world[0, :3, :3].T + cameras.camera_to_world[0, :3, 3]
    uv, depth = cameras.project(0, world)
    np.testing.assert_allclose(uv, reference, atol=1e-6)
    np.testing.assert_allclose(depth, points[:, 2])
    np.testing.assert_allclose(project_points(cameras, 0, world)[0], reference, atol=1e-6)


def test_nerfstudio_opencv_k4_is_the_r8_term():
    """nerfstudio's OPENCV reads k4 as the r^8 coefficient (its radial polynomial)."""
    x, y = np.array([0.3, -0.5]), np.array([0.4, 0.2])
    r2 = x * x + y * y
    xd, yd = distort("OPENCV", [0, 0, 0, 0.2, 0, 0, 0, 0], x, y)
    np.testing.assert_allclose(xd, x * (1 + 0.2 * r2**4))
    np.testing.assert_allclose(yd, y * (1 + 0.2 * r2**4))
    ux, uy = undistort("OPENCV", [0, 0, 0, 0.2, 0, 0, 0, 0], xd, yd)
    np.testing.assert_allclose(np.c_[ux, uy], np.c_[x, y], atol=1e-12)


def test_sampling_helpers_follow_the_lens():
    model, ours, opencv, fisheye = LENSES[0]
    cameras = _cameras(model, ours)
    origins, directions, z_scale = all_camera_rays(cameras, [1, 0])
    o, d, z = cameras.rays(0)
    n = WIDTH * HEIGHT
    np.testing.assert_allclose(directions[n:], d)
    np.testing.assert_allclose(z_scale[n:], z)
    rows, cols = np.array([0, 45, 89]), np.array([0, 60, 119])
    single = camera_rays(
        cameras.camera_to_world[0], FX, FY, CX, CY, rows, cols, camera_model=model, distortion=ours
    )
    np.testing.assert_allclose(single[1], d[rows * WIDTH + cols])
    # The pinhole default is the plain formula.
    plain = camera_rays(cameras.camera_to_world[0], FX, FY, CX, CY, rows, cols)[1]
    camera_frame = np.stack([(cols + 0.5 - CX) / FX, -(rows + 0.5 - CY) / FY, -np.ones(3)], 1)
    expected = camera_frame @ cameras.camera_to_world[0, :3, :3].T
    np.testing.assert_allclose(plain, expected / np.linalg.norm(expected, axis=1, keepdims=True))


def test_records_subsets_and_the_ray_cache():
    model, ours, _, _ = LENSES[2]
    cameras = _cameras(model, ours, count=3)
    again = Cameras.from_record(cameras.to_record())
    for name in ("camera_to_world", "fx", "cx", "distortion"):
        np.testing.assert_array_equal(getattr(again, name), getattr(cameras, name))
    assert list(again.camera_model) == [model] * 3
    subset = cameras.select([2, 0])
    np.testing.assert_array_equal(subset.camera_to_world, cameras.camera_to_world[[2, 0]])
    # An old pinhole record (no lens fields) loads as pinhole.
    record = cameras.to_record()
    del record["camera_model"], record["distortion"]
    assert not Cameras.from_record(record).is_distorted.any()
    # The cache is keyed by the lens: changing a coefficient changes the rays.
    first = cameras.rays(0)[1]
    cameras.distortion[0, 0] = 0.2
    assert np.abs(cameras.rays(0)[1] - first).max() > 1e-4
    assert set(CAMERA_MODELS) >= {"PINHOLE", "OPENCV", "FULL_OPENCV", "OPENCV_FISHEYE"}


def test_bad_lenses_are_one_line_errors():
    with pytest.raises(NerfreachError, match="camera_model 'EQUIRECTANGULAR' is not supported"):
        _cameras("EQUIRECTANGULAR", np.zeros(8))
    with pytest.raises(NerfreachError, match=r"distortion must be \(2, 8\)"):
        _cameras("OPENCV", np.zeros(5))
    # Strong barrel distortion folds the image's corners back: no pinhole render makes it.
    with pytest.raises(NerfreachError, match="not invertible|too strong") as error:
        distortion_warp(WIDTH, HEIGHT, FX, FY, CX, CY, "OPENCV", [-0.9, 0, 0, 0, 0, 0, 0, 0])
    assert "\n" not in str(error.value)
