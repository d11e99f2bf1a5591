"""Cameras: poses, intrinsics and lens models, with pixel <-> ray maps that honour distortion.

One type, :class:`Cameras`, holds N cameras that share an image size. Poses are
camera-to-world in OpenGL camera axes (x right, y up, the camera looks along -z), as
nerfstudio and the Blender datasets store them. Intrinsics follow nerfstudio: a pixel's
centre is at integer + 0.5, so a camera whose optical axis passes through the middle of a
``w`` x ``h`` image has ``cx = w / 2``.

Lens models (per camera, nerfstudio / COLMAP names). Distortion acts on the normalised
coordinates of OpenCV's camera axes (x right, y down): ``x = X / Z``, ``y = Y / Z``,
``r^2 = x^2 + y^2``; the pixel is ``u = fx * x_d + cx``, ``v = fy * y_d + cy``.

- ``PINHOLE``, ``SIMPLE_PINHOLE``: no distortion.
- ``OPENCV`` (nerfstudio's reading): ``radial = 1 + k1 r^2 + k2 r^4 + k3 r^6 + k4 r^8``,
  ``x_d = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)``, ``y_d = y radial + p1 (r^2 + 2 y^2) +
  2 p2 x y``. With ``k4 = 0`` this is OpenCV's five-coefficient model.
- ``FULL_OPENCV`` (COLMAP, OpenCV's rational model): ``radial = (1 + k1 r^2 + k2 r^4 +
  k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)``, the same tangential terms.
- ``OPENCV_FISHEYE`` (equidistant, OpenCV's ``cv2.fisheye``): ``theta = atan(r)``,
  ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``,
  ``x_d = theta_d / r * x``.

Undistortion (pixel -> ray) solves these by Newton's method per pixel in float64; the
per-pixel ray grid of a camera is cached (cameras of one capture usually share it).
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from nerfreach.errors import NerfreachError

__all__ = [
    "CAMERA_MODELS",
    "DISTORTION_KEYS",
    "Cameras",
    "distort",
    "undistort",
]

DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2")
"""The order of :attr:`Cameras.distortion`'s columns."""

CAMERA_MODELS: dict[str, tuple[str, ...]] = {
    "PINHOLE": (),
    "SIMPLE_PINHOLE": (),
    "OPENCV": ("k1", "k2", "k3", "k4", "p1", "p2"),
    "FULL_OPENCV": ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2"),
    "OPENCV_FISHEYE": ("k1", "k2", "k3", "k4"),
}
"""The supported lens models and the distortion coefficients each one reads."""

_NEWTON_ITERATIONS = 20
_RAY_CACHE_SIZE = 8


def _check_model(model: str) -> str:
    if model not in CAMERA_MODELS:
        raise NerfreachError(
            f"camera_model {model!r} is not supported; expected one of {', '.join(CAMERA_MODELS)}"
        )
    return model


def _radial_tangential(
    x: np.ndarray, y: np.ndarray, k: np.ndarray, rational: bool, jacobian: bool = False
):
    """Distorted (x_d, y_d); with ``jacobian`` also d(x_d, y_d)/d(x, y) as (j11, j12, j21, j22)."""
    r2 = x * x + y * y
    k1, k2, k3, k4, k5, k6, p1, p2 = k
    if rational:
        numerator = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        denominator = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        radial = numerator / denominator
    else:
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * (k3 + r2 * k4)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    if not jacobian:
        return xd, yd
    if rational:
        d_numerator = k1 + r2 * (2 * k2 + r2 * 3 * k3)
        d_denominator = k4 + r2 * (2 * k5 + r2 * 3 * k6)
        d_radial = (d_numerator * denominator - numerator * d_denominator) / denominator**2
    else:
        d_radial = k1 + r2 * (2 * k2 + r2 * (3 * k3 + r2 * 4 * k4))
    cross = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y
    j11 = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x
    j22 = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x
    return xd, yd, (j11, cross, cross, j22)


def distort(model: str, coefficients, x: np.ndarray, y: np.ndarray):
    """Normalised undistorted ``(x, y)`` (OpenCV axes) -> distorted ``(x_d, y_d)``.

    Args:
        model: a key of :data:`CAMERA_MODELS`.
        coefficients: the 8 values in :data:`DISTORTION_KEYS` order.
        x, y: arrays of the same shape.
    """
    model = _check_model(model)
    k = np.asarray(coefficients, dtype=np.float64).reshape(8)
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if not CAMERA_MODELS[model]:
        return x.copy(), y.copy()
    if model == "OPENCV_FISHEYE":
        r = np.hypot(x, y)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
        scale = np.where(r > 1e-12, theta_d / np.maximum(r, 1e-12), 1.0)
        return x * scale, y * scale
    return _radial_tangential(x, y, k, rational=model == "FULL_OPENCV")


def undistort(model: str, coefficients, xd: np.ndarray, yd: np.ndarray):
    """Distorted normalised ``(x_d, y_d)`` -> undistorted ``(x, y)`` (inverse of :func:`distort`).

    Newton's method from ``(x, y) = (x_d, y_d)`` with the exact 2x2 Jacobian (radial-tangential
    models) or on ``theta`` (fisheye).
    """
    model = _check_model(model)
    k = np.asarray(coefficients, dtype=np.float64).reshape(8)
    xd, yd = np.asarray(xd, np.float64), np.asarray(yd, np.float64)
    if not CAMERA_MODELS[model] or not np.any(k):
        return xd.copy(), yd.copy()
    if model == "OPENCV_FISHEYE":
        theta_d = np.hypot(xd, yd)
        theta = theta_d.copy()
        for _ in range(_NEWTON_ITERATIONS):
            t2 = theta * theta
            value = theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))) - theta_d
            slope = 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
            theta = theta - value / np.where(np.abs(slope) < 1e-12, 1e-12, slope)
        theta = np.clip(theta, 0.0, 0.5 * np.pi - 1e-6)
        scale = np.where(theta_d > 1e-12, np.tan(theta) / np.maximum(theta_d, 1e-12), 1.0)
        return xd * scale, yd * scale
    rational = model == "FULL_OPENCV"
    x, y = xd.copy(), yd.copy()
    for _ in range(_NEWTON_ITERATIONS):
        fx_, fy_, (j11, j12, j21, j22) = _radial_tangential(x, y, k, rational, jacobian=True)
        ex, ey = fx_ - xd, fy_ - yd
        if (
            float(np.max(np.abs(ex), initial=0.0)) < 1e-14
            and float(np.max(np.abs(ey), initial=0.0)) < 1e-14
        ):
            break
        determinant = j11 * j22 - j12 * j21
        determinant = np.where(np.abs(determinant) < 1e-12, 1e-12, determinant)
        x = x - (j22 * ex - j12 * ey) / determinant
        y = y - (j11 * ey - j21 * ex) / determinant
    return x, y


def _as_distortion(value, count: int) -> np.ndarray:
    if value is None:
        return np.zeros((count, 8))
    array = np.asarray(value, dtype=np.float64)
    if array.shape == (8,):
        array = np.broadcast_to(array, (count, 8)).copy()
    if array.shape != (count, 8):
        raise NerfreachError(f"cameras: distortion must be ({count}, 8), got {array.shape}")
    return array


def _as_models(value, count: int) -> np.ndarray:
    if value is None:
        value = "PINHOLE"
    if isinstance(value, str):
        value = [value] * count
    models = np.asarray([_check_model(str(m)) for m in value], dtype="<U16")
    if models.shape != (count,):
        raise NerfreachError(f"cameras: camera_model must have {count} entries")
    return models


@dataclass(kw_only=True)
class Cameras:
    """N posed cameras of one image size, with their lens models.

    The projection of a world point ``p_W`` into camera ``i`` (pinhole part):
    ``p_C = inv(camera_to_world[i]) @ [p_W, 1]`` (OpenGL axes), ``x = p_C.x / (-p_C.z)``,
    ``y = -p_C.y / (-p_C.z)`` (OpenCV axes), then the lens model, then
    ``u = fx * x_d + cx``, ``v = fy * y_d + cy``; pixel (row r, column c) covers
    ``[c, c + 1) x [r, r + 1)``.
    """

    camera_to_world: np.ndarray
    """(N, 4, 4) float64 camera-to-world poses, OpenGL camera axes."""
    fx: np.ndarray
    """(N,) focal lengths in pixels along x."""
    fy: np.ndarray
    """(N,) focal lengths in pixels along y."""
    cx: np.ndarray
    """(N,) principal points in pixels along x (pixel centres at integer + 0.5)."""
    cy: np.ndarray
    """(N,) principal points in pixels along y."""
    width: int
    """Image width in pixels."""
    height: int
    """Image height in pixels."""
    camera_model: np.ndarray | str | None = None
    """(N,) lens model names (keys of :data:`CAMERA_MODELS`); a single string or None
    (``PINHOLE``) is broadcast."""
    distortion: np.ndarray | None = None
    """(N, 8) coefficients in :data:`DISTORTION_KEYS` order (None: zeros)."""
    _ray_cache: OrderedDict = field(
        default_factory=OrderedDict, init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        self.camera_to_world = np.asarray(self.camera_to_world, dtype=np.float64)
        count = len(self.camera_to_world)
        for name in ("fx", "fy", "cx", "cy"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64).reshape(count))
        self.width, self.height = int(self.width), int(self.height)
        self.camera_model = _as_models(self.camera_model, count)
        self.distortion = _as_distortion(self.distortion, count)

    @property
    def num_cameras(self) -> int:
        """N."""
        return int(len(self.camera_to_world))

    @property
    def is_distorted(self) -> np.ndarray:
        """(N,) bool: the camera's model has a non-zero distortion coefficient."""
        used = np.array([bool(CAMERA_MODELS[m]) for m in self.camera_model])
        return used & np.any(self.distortion != 0.0, axis=1)

    def camera_fields(self) -> dict:
        """The :class:`Cameras` fields of this object (for building a subset or a copy)."""
        return {
            "camera_to_world": self.camera_to_world,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "camera_model": self.camera_model,
            "distortion": self.distortion,
        }

    def select(self, indices) -> Cameras:
        """A plain :class:`Cameras` of the cameras ``indices``."""
        indices = np.asarray(indices, dtype=np.int64)
        fields = self.camera_fields()
        for name in ("camera_to_world", "fx", "fy", "cx", "cy", "camera_model", "distortion"):
            fields[name] = fields[name][indices]
        return Cameras(**fields)

    def scaled(self, factor: float) -> dict:
        """The intrinsics of images shrunk by ``factor`` (distortion is unit-free, kept)."""
        return {
            "fx": self.fx / factor,
            "fy": self.fy / factor,
            "cx": self.cx / factor,
            "cy": self.cy / factor,
        }

    # ------------------------------------------------------------------ records
    def to_record(self) -> dict:
        """A JSON-able dict (inverse: :meth:`from_record`)."""
        return {
            "camera_to_world": self.camera_to_world.tolist(),
            "fx": self.fx.tolist(),
            "fy": self.fy.tolist(),
            "cx": self.cx.tolist(),
            "cy": self.cy.tolist(),
            "width": self.width,
            "height": self.height,
            "camera_model": [str(m) for m in self.camera_model],
            "distortion": self.distortion.tolist(),
        }

    @classmethod
    def from_record(cls, record: dict) -> Cameras:
        """From :meth:`to_record`'s dict (records without lens fields are pinhole)."""
        return cls(
            camera_to_world=np.asarray(record["camera_to_world"], float),
            fx=record["fx"],
            fy=record["fy"],
            cx=record["cx"],
            cy=record["cy"],
            width=int(record["width"]),
            height=int(record["height"]),
            camera_model=record.get("camera_model"),
            distortion=record.get("distortion"),
        )

    # ------------------------------------------------------------------ rays
    def _lens(self, index: int) -> tuple[str, np.ndarray]:
        return str(self.camera_model[index]), self.distortion[index]

    def pixel_directions(self, index: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Camera-frame ray directions (K, 3), OpenGL axes, z = -1 (not normalised)."""
        u = np.asarray(cols, np.float64) + 0.5
        v = np.asarray(rows, np.float64) + 0.5
        xd = (u - self.cx[index]) / self.fx[index]
        yd = (v - self.cy[index]) / self.fy[index]
        x, y = undistort(*self._lens(index), xd, yd)
        return np.stack([x, -y, -np.ones_like(x)], axis=-1)

    def _grid_directions(self, index: int) -> np.ndarray:
        """Camera-frame directions of every pixel (H*W, 3), cached by intrinsics and lens."""
        key = (
            float(self.fx[index]),
            float(self.fy[index]),
            float(self.cx[index]),
            float(self.cy[index]),
            str(self.camera_model[index]),
            tuple(float(k) for k in self.distortion[index]),
            self.width,
            self.height,
        )
        cached = self._ray_cache.get(key)
        if cached is None:
            rows, cols = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
            cached = self.pixel_directions(index, rows.ravel(), cols.ravel())
            self._ray_cache[key] = cached
            while len(self._ray_cache) > _RAY_CACHE_SIZE:
                self._ray_cache.popitem(last=False)
        else:
            self._ray_cache.move_to_end(key)
        return cached

    def rays(
        self, index: int, rows: np.ndarray | None = None, cols: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays through pixel centres of camera ``index`` (every pixel, row-major, by default).

        Returns:
            origins (K, 3), unit directions (K, 3) and z_scale (K,) (a distance along the
            ray times z_scale is the camera z-depth), all float64.
        """
        if rows is None or cols is None:
            directions_camera = self._grid_directions(index)
        else:
            directions_camera = self.pixel_directions(index, rows, cols)
        norms = np.linalg.norm(directions_camera, axis=-1)
        rotation = self.camera_to_world[index, :3, :3]
        directions = (directions_camera @ rotation.T) / norms[:, None]
        origins = np.broadcast_to(self.camera_to_world[index, :3, 3], directions.shape).copy()
        return origins, directions, 1.0 / norms

    def project(self, index: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates ``(u, v)`` (K, 2) and z-depth (K,) of world points in camera ``index``.

        Points behind the camera get a finite but meaningless pixel; check the depth.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        world_to_camera = np.linalg.inv(self.camera_to_world[index])
        p = points @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
        depth = -p[:, 2]
        safe = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
        x, y = p[:, 0] / safe, -p[:, 1] / safe
        xd, yd = distort(*self._lens(index), x, y)
        u = self.fx[index] * xd + self.cx[index]
        v = self.fy[index] * yd + self.cy[index]
        return np.stack([u, v], axis=-1), depth


def in_enough_frusta(cameras, points: np.ndarray, fraction: float, views=None) -> np.ndarray:
    """(K,) bool: ``points`` in front of and inside the image of at least ``fraction`` of
    ``views`` (indices into camera-like ``cameras``; None: all of them)."""
    cameras = cameras_of(cameras)
    views = range(len(cameras.fx)) if views is None else views
    count = np.zeros(len(points), int)
    for view in views:
        uv, depth = cameras.project(int(view), points)
        count += (
            (depth > 1e-6)
            & (uv[:, 0] >= 0)
            & (uv[:, 0] <= cameras.width)
            & (uv[:, 1] >= 0)
            & (uv[:, 1] <= cameras.height)
        )
    return count >= fraction * len(views)


def cameras_of(obj) -> Cameras:
    """``obj`` as :class:`Cameras`: itself, or a camera-like object's fields (pinhole if none)."""
    if isinstance(obj, Cameras):
        return obj
    return Cameras(
        camera_to_world=obj.camera_to_world,
        fx=obj.fx,
        fy=obj.fy,
        cx=obj.cx,
        cy=obj.cy,
        width=getattr(obj, "width", 0),  # unknown sizes: projection needs none
        height=getattr(obj, "height", 0),
        camera_model=getattr(obj, "camera_model", None),
        distortion=getattr(obj, "distortion", None),
    )


def replace_cameras(cameras: Cameras, **changes) -> Cameras:
    """``dataclasses.replace`` that keeps the subclass and drops the ray cache."""
    return dataclasses.replace(cameras, **changes)


def distortion_warp(
    width: int,
    height: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    model: str,
    coefficients,
    padding: int = 2,
    max_growth: float = 3.0,
) -> dict:
    """How to make a distorted image from a pinhole one (with OpenCV's ``remap``).

    For each pixel centre of the distorted ``width`` x ``height`` image, the pinhole pixel
    that sees the same ray. The pinhole image must cover all of them: it has the same focal
    lengths and a larger canvas (``pinhole_width`` x ``pinhole_height``, principal point
    ``pinhole_cx, pinhole_cy``).

    Returns:
        ``{"map_x", "map_y"}`` (float32, (H, W), OpenCV's integer-centre pixel convention,
        for ``cv2.remap`` on the pinhole image) and the pinhole canvas's
        ``pinhole_width, pinhole_height, pinhole_cx, pinhole_cy``.

    Raises:
        NerfreachError: the distortion needs a pinhole canvas more than ``max_growth``
            times the image's size along an axis (or bends rays behind the camera).
    """
    rows, cols = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    xd = (cols + 0.5 - cx) / fx
    yd = (rows + 0.5 - cy) / fy
    x, y = undistort(model, coefficients, xd, yd)
    check_x, check_y = distort(model, coefficients, x, y)
    residual = float(np.max(np.hypot(check_x - xd, check_y - yd)) * max(fx, fy))
    u, v = fx * x, fy * y  # relative to the principal point
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v))) or residual > 0.01:
        raise NerfreachError(
            f"distortion {model} {list(np.asarray(coefficients).tolist())}: not invertible over "
            f"the {width}x{height} image (residual {residual:.3g} px)"
        )
    left = int(np.floor(u.min())) - padding
    top = int(np.floor(v.min())) - padding
    pinhole_width = int(np.ceil(u.max())) + padding - left
    pinhole_height = int(np.ceil(v.max())) + padding - top
    if pinhole_width > max_growth * width or pinhole_height > max_growth * height:
        raise NerfreachError(
            f"distortion {model} {list(np.asarray(coefficients).tolist())}: too strong for a "
            f"{width}x{height} image (needs a {pinhole_width}x{pinhole_height} pinhole render)"
        )
    pinhole_cx, pinhole_cy = float(-left), float(-top)
    return {
        "map_x": (u + pinhole_cx - 0.5).astype(np.float32),
        "map_y": (v + pinhole_cy - 0.5).astype(np.float32),
        "pinhole_width": pinhole_width,
        "pinhole_height": pinhole_height,
        "pinhole_cx": pinhole_cx,
        "pinhole_cy": pinhole_cy,
    }
