"""The object, not the room: an oriented crop box and the default crop found without ground truth.

The box follows nerfstudio's ``ns-export`` convention (``--obb-center``, ``--obb-rotation``,
``--obb-scale``): a centre, roll-pitch-yaw angles in radians with ``R = Rz(yaw) Ry(pitch)
Rx(roll)``, and the full side lengths; a point ``p`` is inside when
``|R^T (p - center)| <= scale / 2`` on every axis.

The default crop (:func:`automatic_crop`):

- images with alpha or masks: the silhouette-carved scene box (the field holds nothing else);
- images without: the matter of the field (grid nodes of high opacity) inside the frusta of
  most training cameras (``visible_fraction``: the region the cameras look at); up to two
  supporting planes (floor, table, wall) found with open3d's ``segment_plane`` and removed
  with what lies behind them
  (a plane counts as a support when it holds enough of the matter, has nearly all the rest
  on one side, spreads beyond that rest and fills its extent: a slab, not one face or the
  sparse flat part of the object, such as a quadrotor's rotor plane); then the
  connected components of what is left (26-connected grid nodes) that hold at least
  :data:`COMPONENT_MIN_FRACTION` of the largest one and :data:`COMPONENT_MIN_NODES` nodes
  (separate parts of the object stay, specks go), boxed with a small padding. The removed
  planes are part of the crop: points behind them are dropped, and the object is completed
  down to its support.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.config import ExtractConfig
from nerfreach.nerf.data.cameras import in_enough_frusta


def rotation_from_rpy(rpy) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (nerfstudio's ``OrientedBox.from_params``)."""
    roll, pitch, yaw = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class CropBox:
    """An oriented box (ns-export convention) plus supporting planes removed with it."""

    center: np.ndarray
    """(3,) centre."""
    rotation: np.ndarray
    """(3,) roll, pitch, yaw in radians."""
    scale: np.ndarray
    """(3,) full side lengths (all positive)."""
    planes: tuple[tuple[float, float, float, float], ...] = ()
    """Removed supports ``(n, d)``: points with ``n . p < d`` are dropped (``n`` points to the
    object)."""
    method: str = "given"
    """How the crop was chosen."""
    details: dict = field(default_factory=dict)
    """Figures of the automatic search (matter nodes, plane inliers, component size)."""
    near: np.ndarray | None = None
    """(M, 3) points of the object's surface (the scene crop's); with them, only points within
    ``near_distance`` of one are inside (the rest of a scene's box is its room)."""
    near_distance: float = 0.0
    """See ``near``."""

    def __post_init__(self) -> None:
        for name in ("center", "rotation", "scale"):
            value = np.asarray(getattr(self, name), float).reshape(-1)
            if value.shape != (3,) or not np.isfinite(value).all():
                raise NerfreachError(f"crop {name}: expected 3 finite numbers, got {value}")
            object.__setattr__(self, name, value)
        if not (self.scale > 0).all():
            raise NerfreachError(f"crop scale: expected 3 positive side lengths, got {self.scale}")

    @property
    def matrix(self) -> np.ndarray:
        """The box's rotation matrix R (box axes as columns)."""
        return rotation_from_rpy(self.rotation)

    def local(self, points: np.ndarray) -> np.ndarray:
        """Points (K, 3) in the box frame."""
        return (np.asarray(points, float) - self.center) @ self.matrix

    def in_box(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """(K,) bool: inside the box (grown by ``tol``), planes not applied."""
        return (np.abs(self.local(points)) <= self.scale / 2 + tol).all(axis=1)

    @functools.cached_property
    def _near_tree(self):
        """A k-d tree of ``near`` (built once: extraction asks :meth:`contains` several times)."""
        from scipy.spatial import cKDTree

        return cKDTree(self.near)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(K,) bool: inside the box and in front of every removed plane."""
        keep = self.in_box(points)
        for *normal, offset in self.planes:
            keep &= np.asarray(points, float) @ np.asarray(normal) >= offset
        if self.near is not None and keep.any():
            distances, _ = self._near_tree.query(
                np.asarray(points, float)[keep], distance_upper_bound=self.near_distance
            )
            keep[np.flatnonzero(keep)[~np.isfinite(distances)]] = False
        return keep

    def corners(self) -> np.ndarray:
        """(8, 3) corners (for drawing)."""
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        return self.center + (signs * self.scale / 2) @ self.matrix.T

    def to_dict(self) -> dict:
        """JSON-ready; :func:`parse_crop` reads it back from a file."""
        return {
            "center": self.center.tolist(),
            "rotation": self.rotation.tolist(),
            "scale": self.scale.tolist(),
            "planes": [list(plane) for plane in self.planes],
            "method": self.method,
            **({"details": self.details} if self.details else {}),
        }


def parse_crop(text: str) -> CropBox | str:
    """A crop from the command line: ``auto``, ``none``, a JSON file with ``center``,
    ``rotation`` and ``scale`` (as written into ``metrics.json``), or nine comma-separated
    numbers ``cx,cy,cz,roll,pitch,yaw,sx,sy,sz``. Returns ``"auto"``/``"none"`` as strings."""
    if text in ("auto", "none"):
        return text
    path = Path(text)
    if path.suffix.lower() == ".json" or path.is_file():
        if not path.is_file():
            raise NerfreachError(f"crop {path}: file not found")
        try:
            data = json.loads(path.read_text())
            data = data.get("crop", data)
            return CropBox(
                center=data["center"],
                rotation=data.get("rotation", (0.0, 0.0, 0.0)),
                scale=data["scale"],
                planes=tuple(tuple(float(v) for v in p) for p in data.get("planes", ())),
                method=f"file {path}",
            )
        except (ValueError, KeyError, TypeError, AttributeError) as error:
            raise NerfreachError(
                f"crop {path}: expected JSON with center, rotation and scale ({error!r})"
            ) from None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 9:
        raise NerfreachError(
            "crop: expected auto, none, a JSON file or cx,cy,cz,roll,pitch,yaw,sx,sy,sz;"
            f" got {text!r}"
        )
    return CropBox(center=values[:3], rotation=values[3:6], scale=values[6:])


def _in_plane_extent(points: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Points projected into the plane's 2-D frame."""
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    first = np.cross(normal, helper)
    first /= np.linalg.norm(first)
    second = np.cross(normal, first)
    return np.stack([points @ first, points @ second], axis=1)


def _robust_area(points_2d: np.ndarray) -> float:
    """Area of the 5-95 % percentile box of 2-D points (stray points do not count)."""
    low, high = np.percentile(points_2d, [5, 95], axis=0)
    return float(np.prod(high - low))


SUPPORT_MIN_FILL = 0.6
"""A support (floor, table top, wall) is a filled slab: at least this fraction of the cells
of its inliers' 5-95 % box (cells of one voxel) hold an inlier. The flat parts of an object
(a quadrotor's rotor plane: rings and arms) are sparse and stay."""


def _filled_fraction(points_2d: np.ndarray, cell: float) -> float:
    """The fraction of ``cell``-sized squares of the 5-95 % box of 2-D points holding one."""
    low, high = np.percentile(points_2d, [5, 95], axis=0)
    inside = np.all((points_2d >= low) & (points_2d <= high), axis=1)
    cells = np.floor((points_2d[inside] - low) / cell).astype(np.int64)
    counts = np.maximum(1, np.ceil((high - low) / cell).astype(np.int64))
    cells = np.minimum(cells, counts - 1)
    occupied = len(np.unique(cells[:, 0] * counts[1] + cells[:, 1]))
    return occupied / float(np.prod(counts))


def _find_support(points: np.ndarray, distance: float, config: ExtractConfig, cell: float):
    """A supporting plane ``(n, d)`` of ``points`` (n toward the rest), or None."""
    import open3d

    if len(points) < 50:
        return None
    cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(points))
    open3d.utility.random.seed(0)  # RANSAC draws from open3d's generator
    (a, b, c, d), inliers = cloud.segment_plane(
        distance_threshold=distance, ransac_n=3, num_iterations=400
    )
    inliers = np.asarray(inliers, int)
    normal = np.array([a, b, c], float)
    scale = np.linalg.norm(normal)
    normal, offset = normal / scale, -d / scale
    for _ in range(3):  # least-squares refit: RANSAC's plane may tilt inside a thick slab
        if len(inliers) < 3:
            return None
        centre = points[inliers].mean(axis=0)
        normal = np.linalg.svd(points[inliers] - centre, full_matrices=False)[2][-1]
        offset = float(normal @ centre)
        inliers = np.flatnonzero(np.abs(points @ normal - offset) <= distance)
    if len(inliers) < config.plane_min_fraction * len(points):
        return None
    rest = np.setdiff1d(np.arange(len(points)), inliers)
    if len(rest) < 10:
        return None
    signed = points[rest] @ normal - offset
    if np.count_nonzero(signed > 0) < np.count_nonzero(signed < 0):
        normal, offset = -normal, -offset
        signed = -signed
    above = rest[signed > distance]
    behind = np.count_nonzero(signed < -distance)
    if len(above) < 10 or behind > 0.1 * len(above):  # a plane through the matter, no support
        return None
    in_plane = _in_plane_extent(points[inliers], normal)
    plane_area = _robust_area(in_plane)
    rest_area = _robust_area(_in_plane_extent(points[above], normal))
    if plane_area <= 1.5 * rest_area:  # a face of the object, not a support beyond it
        return None
    fill = _filled_fraction(in_plane, cell)
    if fill < SUPPORT_MIN_FILL:  # a sparse flat part of the object, not a slab
        return None
    return normal, float(offset), int(len(inliers))


COMPONENT_MIN_FRACTION = 0.01
"""The automatic crop keeps every connected component of the matter holding at least this
fraction of the largest one's nodes: the separate parts of an object stay, specks go. A
quadrotor's rotor rings do not touch its body (a gap around each motor) and each holds a
few per cent of the body's nodes, while the specks of a trained room field are single
nodes. Keeping too much only makes the hull larger; dropping a part makes it unsafe."""

COMPONENT_MIN_NODES = 3
"""... and at least this many nodes: one or two isolated nodes are a speck at any
resolution."""


def automatic_crop(model, config: ExtractConfig | None = None) -> CropBox:
    """The default crop of a trained model, found without ground truth (module docstring)."""
    from scipy import ndimage

    config = config or ExtractConfig()
    field_ = model.field
    lower = field_.lower.cpu().numpy().astype(float)
    upper = field_.upper.cpu().numpy().astype(float)
    if model.masks is not None:
        return CropBox(
            center=(lower + upper) / 2,
            rotation=(0.0, 0.0, 0.0),
            scale=upper - lower,
            method="scene box (the images carry alpha: the field holds only the object)",
        )
    voxel = field_.voxel_size
    nodes, opacity = field_.density_nodes()
    nodes, opacity = nodes.numpy().astype(float), opacity.numpy()
    shape = field_.grid_shape
    matter = opacity > config.crop_density_threshold
    index = np.flatnonzero(matter)
    fraction = model.config.sampling.visible_fraction if model.config is not None else 0.5
    index = index[in_enough_frusta(model.cameras, nodes[index], fraction)]
    details = {"matter_nodes": int(matter.sum()), "in_enough_views": int(len(index))}
    if len(index) == 0:
        raise NerfreachError(
            f"model directory {model.model_dir}: no matter in the region all cameras see "
            "(train longer, or give --crop)"
        )
    planes = []
    distance = config.plane_distance_voxels * voxel
    for _ in range(2):
        support = _find_support(nodes[index], distance, config, voxel)
        if support is None:
            break
        normal, offset, inliers = support
        planes.append((*normal.tolist(), offset + distance))
        index = index[nodes[index] @ normal >= offset + distance]
        details[f"plane_{len(planes)}_inliers"] = inliers
    grid = np.zeros(int(np.prod(shape)), bool)
    grid[index] = True
    grid = grid.reshape(shape)
    labels, count = ndimage.label(grid, structure=np.ones((3, 3, 3)))
    sizes = np.asarray(ndimage.sum(grid, labels, index=np.arange(1, count + 1)))
    large = (sizes >= COMPONENT_MIN_FRACTION * sizes.max()) & (sizes >= COMPONENT_MIN_NODES)
    kept = np.flatnonzero(large | (sizes == sizes.max())) + 1
    component = np.isin(labels, kept)
    details.update(
        {
            "components": int(count),
            "components_kept": int(len(kept)),
            "component_nodes": int(component.sum()),
        }
    )
    if planes:
        details["support_gap"] = distance
    points = nodes[component.reshape(-1)]
    pad = config.crop_padding_voxels * voxel
    box_lower, box_upper = points.min(axis=0) - pad, points.max(axis=0) + pad
    return CropBox(
        center=(box_lower + box_upper) / 2,
        rotation=(0.0, 0.0, 0.0),
        scale=box_upper - box_lower,
        planes=tuple(planes),
        method="automatic (matter the views see, supports removed, the larger components)",
        details=details,
    )


def complete_to_supports(points: np.ndarray, crop: CropBox, reach: float) -> np.ndarray:
    """Adds, for the lowest of the kept points over each removed support, their projection
    onto the support itself: an object resting on a floor reaches down to it.

    A support lies ``details["support_gap"]`` behind its plane (the inlier band that was
    removed), and whatever part of the object lies within that band went with it: a
    quadrotor's legs under its body, a mug's foot. So the points within ``reach`` of the
    lowest kept point are projected, when that point lies within ``gap + reach`` of the
    plane (the object touches the support; one floating higher is left as it is).
    """
    gap = float(crop.details.get("support_gap", 0.0))
    extra = []
    for *normal, offset in crop.planes:
        normal = np.asarray(normal)
        height = points @ normal - offset
        if not len(height) or height.min() > gap + reach:
            continue
        near = points[height <= max(float(height.min()), 0.0) + reach]
        extra.append(near - np.outer(near @ normal - (offset - gap), normal))
    return np.vstack([points, *extra]) if extra else points
