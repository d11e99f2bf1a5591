"""Point clouds: from a trained field, cleaned with open3d, and the project's one PLY reader.

The cloud of a field comes from the field: median depth rendered from the training
cameras and back-projected where the accumulated opacity is high, together with the
density-grid nodes whose one-voxel opacity is high. Rendering is capped
(``ExtractConfig.max_depth_views`` views, each on a lattice of at most ``max_depth_pixels``
rays), so its cost does not grow with the capture's resolution.

Where training had depth images and masks, what they measured takes precedence
(``ExtractConfig.use_captured_depth``): an expected-depth point nearer than its own pixel's
measured depth by more than half a voxel is left out, the grid nodes are left out, and
:func:`captured_surface_points` gives the surface points they measured, which the
extraction adds to the cleaned cloud.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.nerf.config import ExtractConfig


@dataclass(frozen=True)
class PointCloud:
    """Points with optional colours, and what the field says about their accuracy."""

    points: np.ndarray
    """(K, 3) float64 positions."""
    colours: np.ndarray | None = None
    """(K, 3) colours in [0, 1], or None."""
    depth_spread_m: float = 0.0
    """Median over the back-projected (opaque) rays of the standard deviation of the
    ray-termination distance: how far a back-projected point may sit from the surface."""
    raw_points: int = 0
    """Points before cleaning (0 = not recorded)."""
    rendered_views: int = 0
    """Training views rendered for expected-depth points."""
    pixel_stride: int = 1
    """Stride of the pixel lattice those views were rendered on."""
    grid_points: int = 0
    """Occupied density-grid nodes among the points."""
    measured_free_space_points: int = 0
    """Expected-depth points left out because the captured depth of their own pixel lies
    more than half a voxel beyond them (they sit in space the sensor saw through)."""
    spreads: np.ndarray | None = None
    """(K,) per point: the standard deviation of its ray's termination distance (0 for
    grid nodes), so that the spread can be taken over the points a crop keeps."""
    views: np.ndarray | None = None
    """(K,) per point: the training view whose ray it lies on (-1 for grid nodes)."""

    @property
    def surface(self) -> np.ndarray | None:
        """(K,) bool per point: an expected-depth point (a surface a view sees), not a
        density-grid node."""
        return None if self.views is None else self.views >= 0

    def __len__(self) -> int:
        return int(len(self.points))

    def select(self, keep: np.ndarray) -> PointCloud:
        """The points where ``keep`` (a (K,) bool mask) is set."""
        pick = lambda values: None if values is None else values[keep]  # noqa: E731
        return replace(
            self,
            points=self.points[keep],
            colours=pick(self.colours),
            spreads=pick(self.spreads),
            views=pick(self.views),
        )

    def median_spread(self) -> float:
        """The median termination spread of the expected-depth points among these (the
        recorded ``depth_spread_m`` when the points carry no spreads)."""
        if self.spreads is None or self.surface is None or not self.surface.any():
            return self.depth_spread_m
        return float(np.median(self.spreads[self.surface]))

    def scaled(self, factor: float) -> PointCloud:
        """Positions multiplied by ``factor`` (a change of units)."""
        spreads = None if self.spreads is None else self.spreads * factor
        return replace(
            self,
            points=self.points * factor,
            depth_spread_m=self.depth_spread_m * factor,
            spreads=spreads,
        )


def _lattice_rays(cameras, index: int, stride: int):
    """Rays through every ``stride``-th pixel (rows and columns) of one view."""
    from nerfreach.nerf.rendering.rays import camera_rays

    offset = stride // 2
    rows, cols = np.meshgrid(
        np.arange(offset, cameras.height, stride),
        np.arange(offset, cameras.width, stride),
        indexing="ij",
    )
    if hasattr(cameras, "rays"):  # cameras with a lens model undistort their pixels
        return cameras.rays(index, rows.ravel(), cols.ravel())
    return camera_rays(
        cameras.camera_to_world[index],
        cameras.fx[index],
        cameras.fy[index],
        cameras.cx[index],
        cameras.cy[index],
        rows.ravel(),
        cols.ravel(),
    )


def depth_views(count: int, config: ExtractConfig) -> np.ndarray:
    """The training views rendered for depth points: at most ``max_depth_views``, spread."""
    if count <= config.max_depth_views:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, config.max_depth_views)).astype(int))


def field_point_cloud(model, config: ExtractConfig | None = None) -> PointCloud:
    """The cloud of a :class:`~nerfreach.nerf.training.checkpoint.TrainedModel` (uncleaned).

    Args:
        model: the trained model (its field and training cameras).
        config: which points to take and the rendering caps.
    """
    import torch

    with torch.no_grad():
        return _field_point_cloud(model, config or ExtractConfig())


def _field_point_cloud(model, config: ExtractConfig) -> PointCloud:
    import torch

    from nerfreach.nerf.rendering.compositing import render_rays, segment_sum

    field, trainer_config = model.field, model.config
    device = field.lower.device
    background = torch.tensor(trainer_config.background, dtype=torch.float32, device=device)
    points, colours, spreads, view_of_point = [], [], [], []
    cameras = model.cameras
    views = depth_views(len(cameras.fx), config)
    pixels = cameras.width * cameras.height
    stride = max(1, math.ceil(math.sqrt(pixels / max(1, config.max_depth_pixels))))
    measured = _measures_depth(model, config)
    tolerance = 0.5 * field.voxel_size
    grid_points = free_space = 0
    if config.use_depth_points:
        for index in views:
            origins, directions, z_scale = _lattice_rays(cameras, int(index), stride)
            origins = torch.as_tensor(origins, dtype=torch.float32, device=device)
            directions = torch.as_tensor(directions, dtype=torch.float32, device=device)
            z_scale = torch.as_tensor(np.asarray(z_scale), dtype=torch.float32, device=device)
            surface = torch.zeros_like(z_scale)  # the captured z-depth of each ray (0: none)
            if measured:
                offset = stride // 2
                depth = np.where(model.masks[index], model.depths[index], 0.0)
                lattice = depth[offset::stride, offset::stride].reshape(-1)
                surface = torch.as_tensor(lattice, dtype=torch.float32, device=device)
            for start in range(0, origins.shape[0], trainer_config.eval_chunk_rays):
                chunk = slice(start, start + trainer_config.eval_chunk_rays)
                output, samples = render_rays(
                    field, origins[chunk], directions[chunk], trainer_config.sampling, background
                )
                keep = output.opacity > config.opacity_threshold
                ahead = (surface[chunk] > 0) & (
                    output.distance * z_scale[chunk] < surface[chunk] - tolerance
                )
                free_space += int((keep & ahead).sum())
                keep &= ~ahead
                if not keep.any():
                    continue
                if samples.ray_index.numel() > 0:
                    offset = samples.distances - output.distance[samples.ray_index]
                    variance = segment_sum(
                        output.weights * offset.square(), samples.ray_index, keep.numel()
                    ) / output.opacity.clamp_min(1e-6)
                    spreads.append(variance[keep].clamp_min(0).sqrt().cpu().numpy())
                else:
                    spreads.append(np.zeros(int(keep.sum()), np.float32))
                distance = median_distance(output, samples, keep.numel())
                hit = origins[chunk][keep] + directions[chunk][keep] * distance[keep, None]
                points.append(hit.cpu().numpy())
                view_of_point.append(np.full(len(points[-1]), int(index)))
                colours.append(output.rgb[keep].clamp(0, 1).cpu().numpy())
    if config.use_grid_points and not measured:
        nodes, opacity = field.density_nodes()
        dense = nodes[opacity > config.density_threshold]
        grid_points = int(dense.shape[0])
        if dense.shape[0] > 0:
            points.append(dense.numpy())
            colours.append(field_colours(field, dense.numpy()))
    spread = float(np.median(np.concatenate(spreads))) if spreads else 0.0
    per_point = [*spreads, np.zeros(grid_points, np.float32)]
    view_of_point.append(np.full(grid_points, -1))
    rendered = len(views) if config.use_depth_points else 0
    counts = {"grid_points": grid_points, "measured_free_space_points": free_space}
    if not points:
        return PointCloud(np.zeros((0, 3)), None, spread, 0, rendered, stride, **counts)
    cloud = np.concatenate(points).astype(np.float64)
    return PointCloud(
        points=cloud,
        colours=np.concatenate(colours).astype(np.float64),
        depth_spread_m=spread,
        raw_points=len(cloud),
        rendered_views=rendered,
        pixel_stride=stride,
        spreads=np.concatenate(per_point).astype(np.float64),
        views=np.concatenate(view_of_point).astype(np.int64),
        **counts,
    )


def median_distance(output, samples, num_rays: int):
    """(R,) each ray's median termination distance: the first sample at which its
    accumulated weight reaches half its opacity (the expected distance where a ray has no
    samples).

    A ray that grazes an outline and ends on the surface behind splits its weight between
    two surfaces; its expected distance lies between them, in empty space (the "flying
    pixels" of depth maps), while the median lies on one of them.
    """
    import torch

    median = output.distance.clone()
    weights, index = output.weights, samples.ray_index
    if index.numel() == 0:
        return median
    total = torch.cumsum(weights.double(), dim=0)
    counts = torch.bincount(index, minlength=num_rays)
    starts = torch.cumsum(counts, dim=0) - counts
    before = torch.where(starts > 0, total[(starts - 1).clamp_min(0)], torch.zeros_like(total[:1]))
    reached = total - before[index] >= 0.5 * output.opacity.double()[index]
    order = torch.arange(index.numel(), device=index.device)
    first = torch.full((num_rays,), index.numel(), dtype=torch.long, device=index.device)
    first = first.scatter_reduce(0, index[reached], order[reached], reduce="amin")
    found = first < index.numel()
    median[found] = samples.distances[first[found]].to(median.dtype)
    return median


def _measures_depth(model, config: ExtractConfig) -> bool:
    """Whether the training views' depth images take precedence over the field."""
    return bool(config.use_captured_depth and model.depths is not None and model.masks is not None)


def field_colours(field, points: np.ndarray) -> np.ndarray:
    """The field's colour (K, 3) at ``points`` (K, 3), seen from above."""
    import torch

    device = field.lower.device
    positions = torch.as_tensor(np.asarray(points), dtype=torch.float32, device=device)
    down = torch.tensor([[0.0, 0.0, -1.0]], device=device).expand(positions.shape[0], 3)
    with torch.no_grad():
        return field.color(positions, down).cpu().numpy().astype(np.float64)


def field_matter(field, threshold: float = 0.1):
    """A function of points (K, 3) -> (K,) bool: where one voxel-length step of ``field``
    is more opaque than ``threshold`` in an occupied cell (matter the field holds, cropped
    or not)."""
    import torch

    device = field.lower.device

    def holds(points: np.ndarray) -> np.ndarray:
        positions = torch.as_tensor(np.asarray(points), dtype=torch.float32, device=device)
        with torch.no_grad():
            opacity = 1.0 - torch.exp(-field.density_per_voxel(positions))
            held = (opacity > threshold) & field.occupied(positions)  # what rendering sees
        return held.cpu().numpy()

    return holds


def captured_surface_points(model) -> np.ndarray | None:
    """The surface points (K, 3) that the training views' depth images measured on the
    object (model units), or None where training had no depth or no masks.

    Each foreground pixel with a depth ``z > 0`` saw the object at ``o + d z / z_scale``
    along the ray through its centre (depth images are point-sampled like the labels), so
    a hull that contains the object contains these points. A field eroded by the free-space
    term (a thin tube rendered thinner than it is) can leave some outside its own hull.
    """
    from nerfreach.nerf.rendering.rays import all_camera_rays

    if model.depths is None or model.masks is None:
        return None
    points = []
    for view in range(len(model.depths)):
        depth = np.where(model.masks[view], model.depths[view], 0.0).reshape(-1)
        known = depth > 0
        if known.any():
            origins, directions, z_scale = all_camera_rays(model.cameras, [view])
            points.append(
                origins[known] + directions[known] * (depth[known] / z_scale[known])[:, None]
            )
    return np.concatenate(points).astype(np.float64) if points else np.zeros((0, 3))


def depth_step(depths: np.ndarray) -> float:
    """The step of the values that depth images take, 0 where they vary continuously: the
    smallest gap between their distinct positive values, when every gap is a whole number of
    it. Depth saved as uint16 millimetres steps by 1 mm, so a measured point may sit up to
    half of that from the surface."""
    values = np.unique(np.asarray(depths, np.float32)[np.asarray(depths) > 0]).astype(np.float64)
    if len(values) < 2:
        return 0.0
    gaps = np.diff(values)
    step = float(gaps.min())
    if step <= 8 * np.finfo(np.float32).eps * float(values[-1]):
        return 0.0  # as fine as float32 resolves: continuous
    ratio = gaps / step
    if not np.all(np.abs(ratio - np.round(ratio)) < 0.01):
        return 0.0
    return float(np.median(gaps[np.round(ratio) == 1]))  # float32's error averages out


def clean_point_cloud(
    cloud: PointCloud, voxel_size: float, config: ExtractConfig | None = None
) -> PointCloud:
    """Voxel down-sampling then statistical outlier removal (open3d)."""
    import open3d

    config = config or ExtractConfig()
    o3d_cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(cloud.points))
    if cloud.colours is not None:
        o3d_cloud.colors = open3d.utility.Vector3dVector(np.clip(cloud.colours, 0, 1))
    if voxel_size > 0:
        o3d_cloud = o3d_cloud.voxel_down_sample(voxel_size)
    if config.outlier_neighbors > 0 and len(o3d_cloud.points) > config.outlier_neighbors + 1:
        o3d_cloud, _ = o3d_cloud.remove_statistical_outlier(
            nb_neighbors=config.outlier_neighbors, std_ratio=config.outlier_std_ratio
        )
    colours = np.asarray(o3d_cloud.colors) if o3d_cloud.has_colors() else None
    return replace(
        cloud,
        points=np.asarray(o3d_cloud.points),
        colours=colours,
        raw_points=cloud.raw_points or len(cloud),
        depth_spread_m=cloud.median_spread(),
        spreads=None,
        views=None,
    )


def write_ply(path, points: np.ndarray, colours: np.ndarray | None = None) -> Path:
    """Binary little-endian PLY with float x, y, z and (optionally) uchar red, green, blue."""
    from nerfreach.io_utils import atomic_write_bytes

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
    return atomic_write_bytes(path, ("\n".join(header) + "\n").encode("ascii") + records.tobytes())


def read_ply(path) -> PointCloud:
    """The points (and colours, if any) of a PLY point cloud or of a PLY mesh's vertices.

    This is the project's one PLY reader (open3d; ASCII or binary, as ``ns-export`` writes).
    Non-finite points are dropped.
    """
    import open3d

    path = Path(path)
    if not path.is_file():
        raise NerfreachError(f"point cloud {path}: file not found")
    with open(path, "rb") as stream:
        if stream.read(3) != b"ply":
            raise NerfreachError(f"point cloud {path}: not a PLY file (no 'ply' magic)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        o3d_cloud = open3d.io.read_point_cloud(str(path), format="ply")
    points = np.asarray(o3d_cloud.points, dtype=np.float64)
    colours = np.asarray(o3d_cloud.colors, dtype=np.float64) if o3d_cloud.has_colors() else None
    finite = np.isfinite(points).all(axis=1) if points.size else np.ones(0, bool)
    if not finite.all():
        points = points[finite]
        colours = None if colours is None else colours[finite]
    return PointCloud(points=points.reshape(-1, 3), colours=colours, raw_points=len(points))
