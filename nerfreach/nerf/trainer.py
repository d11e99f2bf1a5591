"""Training a voxel radiance field on a camera dataset, with checkpoints and pictures.

``train_model(dataset, out)`` writes into ``out``:

- ``checkpoint.pt``: tensors (field, background, optimiser; the training views' masks and
  depth, or their colours where the images carry no alpha) and one JSON string with the
  settings, step, history and training cameras (written atomically every
  ``checkpoint_every`` steps and at the end; an existing one is resumed). It is read with
  ``torch.load(weights_only=True)``: a checkpoint carrying any other pickled object is
  refused, so opening a shared model cannot run code;
- ``cameras.json``: the training cameras (what extraction re-renders from);
- ``train_metrics.json``: held-out PSNR and the run's figures;
- ``held_out_views.png`` (held-out views beside their renderings), ``training_curve.png``.

Images with alpha (or masks) are composited over the known background colour and their
alpha trains the opacity; images without alpha are rendered in front of a model of the room
beyond the object (textured spherical shells by default, :mod:`nerfreach.nerf.background`).
A held-out PSNR below ``min_held_out_psnr`` is reported in one line and flagged (``failed``)
in the metrics.

Training is seeded: ray batches come from a generator seeded by ``(seed, step)``, so a resumed
run draws the same batches as an uninterrupted one.
"""

from __future__ import annotations

import json
import math
import pickle
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_save, atomic_write_json
from nerfreach.nerf.background import BackgroundField, ShellBackground
from nerfreach.nerf.cameras import Cameras, cameras_of, in_enough_frusta
from nerfreach.nerf.config import TRAINER_PRESETS, TrainerConfig
from nerfreach.nerf.field import VoxelRadianceField, grid_shape_for
from nerfreach.nerf.losses import RayBatch, shell_loss, training_loss
from nerfreach.nerf.rendering import render_rays
from nerfreach.nerf.sampling import (
    all_camera_rays,
    carve_occupancy,
    cell_centres,
    intersect_box,
    look_at_center,
    scene_bounds,
)

CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = "nerfreach-checkpoint-4"
"""Checkpoints hold tensors and one JSON string (``meta``) and load with ``weights_only``."""


def resolve_device(device: str | torch.device) -> torch.device:
    """A torch device from a user string; errors name the argument."""
    try:
        resolved = torch.device(device)
    except (RuntimeError, TypeError) as error:
        raise NerfreachError(f"device: not a torch device: {device!r} ({error})") from None
    if resolved.type == "cuda" and not torch.cuda.is_available():
        raise NerfreachError(f"device: {device!r} requested but torch.cuda.is_available() is false")
    return resolved


def _camera_record(dataset, indices: np.ndarray) -> dict:
    """The cameras ``indices`` of a dataset with their lens models, as JSON-ready data."""
    return cameras_of(dataset).select(indices).to_record()


@dataclass
class TrainedModel:
    """A field loaded from a model folder, with what extraction needs."""

    field: VoxelRadianceField
    config: TrainerConfig
    cameras: Cameras
    ground_truth_mesh: Path | None
    step: int
    model_dir: Path
    masks: np.ndarray | None = None
    """(V, H, W) bool foreground masks (alpha > 0.5) of the training views, when the images
    carry alpha or masks."""
    depths: np.ndarray | None = None
    """(V, H, W) z-depth images of the training views (0 = unknown), when training used
    depth."""
    images: np.ndarray | None = None
    """(V, H, W, 3) uint8 colours of the training views, when the images carry no alpha."""
    background: BackgroundField | ShellBackground | None = None
    """The model of what lies beyond the object, for images without alpha."""
    metres_per_unit: float | None = None
    """The scale of the dataset's units, when training was told it."""
    held_out_psnr: float | None = None
    """The held-out PSNR measured after training (None before the evaluation)."""


def is_scene_model(model: TrainedModel) -> bool:
    """Whether ``model`` is a scene model: its field holds the room near the object too (a
    wall, a table), the contracted grid only what lies beyond its box."""
    background = model.background
    return isinstance(background, BackgroundField) and bool(background.start_at_box)


def read_checkpoint(path: Path) -> tuple[dict, dict]:
    """The tensors and the ``meta`` JSON of a checkpoint, read with ``weights_only=True``.

    Raises:
        NerfreachError: one line when the file carries pickled Python objects (refused,
            never run), is not a checkpoint of this version, or is unreadable.
    """
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        found = re.search(r"GLOBAL ([\w.]+)", str(error))
        if found:
            raise NerfreachError(
                f"checkpoint {path}: refused: it carries a pickled Python object "
                f"({found.group(1)}), not only tensors; loading it could run code"
            ) from None
        raise NerfreachError(f"checkpoint {path}: unreadable (not a checkpoint)") from None
    except Exception as error:  # a truncated or foreign file
        raise NerfreachError(f"checkpoint {path}: unreadable ({type(error).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise NerfreachError(
            f"checkpoint {path}: format {found!r}, expected {CHECKPOINT_FORMAT!r} (retrain)"
        )
    try:
        meta = json.loads(state["meta"])
    except (KeyError, TypeError, ValueError):
        raise NerfreachError(f"checkpoint {path}: no readable 'meta' JSON") from None
    return state, meta


def _build_field(state: dict, config: TrainerConfig, device: torch.device) -> VoxelRadianceField:
    field = VoxelRadianceField(state["lower"].numpy(), state["upper"].numpy(), config.field)
    field.density = nn.Parameter(state["field"]["density"].clone())
    field.features = nn.Parameter(state["field"]["features"].clone())
    field.occupancy = state["field"]["occupancy"].clone()
    field.load_state_dict(state["field"])
    return field.to(device)


def _make_background(
    field: VoxelRadianceField,
    config: TrainerConfig,
    kind: str,
    camera_radius: float = 1.0,
) -> BackgroundField | ShellBackground:
    """The background model ``kind`` (``grid`` or ``shells``) around the field's box."""
    if kind == "scene":
        background: nn.Module = BackgroundField(
            field.lower.cpu(),
            field.upper.cpu(),
            resolution=config.background_resolution,
            samples=config.background_samples,
            far_factor=config.background_far,
            start_at_box=True,
        )
    elif kind == "shells":
        background: nn.Module = ShellBackground(
            field.lower.cpu(),
            field.upper.cpu(),
            camera_radius,
            shells=config.background_shells,
            height=config.background_texture_height,
            colour_height=config.background_colour_height,
            far_factor=config.background_far,
        )
    else:
        background = BackgroundField(
            field.lower.cpu(),
            field.upper.cpu(),
            resolution=config.background_resolution,
            samples=config.background_samples,
            far_factor=config.background_far,
        )
    return background.to(field.lower.device)


def _build_background(state: dict, field, config: TrainerConfig):
    if "background" not in state:
        return None
    kind = "shells" if "opacity" in state["background"] else "grid"
    background = _make_background(field, config, kind)
    background.load_state_dict(state["background"])  # the shells' radii and centre too
    return background


def load_model(model_dir: str | Path, device: str = "cpu") -> TrainedModel:
    """Loads ``model_dir/checkpoint.pt``; a folder without one is a one-line error."""
    model_dir = Path(model_dir)
    path = model_dir / CHECKPOINT_NAME
    if not model_dir.is_dir():
        raise NerfreachError(f"model directory {model_dir}: not a folder")
    if not path.is_file():
        raise NerfreachError(f"model directory {model_dir}: no {CHECKPOINT_NAME} (train it first)")
    state, meta = read_checkpoint(path)
    try:
        config = TrainerConfig.from_dict(meta["config"])
        field = _build_field(state, config, resolve_device(device))
        background = _build_background(state, field, config)
        cameras = Cameras.from_record(meta["cameras"])
    except NerfreachError:
        raise
    except Exception as error:  # a checkpoint whose parts do not fit together
        raise NerfreachError(f"checkpoint {path}: unreadable ({type(error).__name__})") from None
    gt = meta.get("ground_truth_mesh")
    masks, depths = state.get("masks"), state.get("depths")
    return TrainedModel(
        masks=None if masks is None else masks.numpy().astype(bool),
        depths=None if depths is None else depths.numpy().astype(np.float32),
        images=None if state.get("images") is None else state["images"].numpy(),
        field=field,
        config=config,
        cameras=cameras,
        ground_truth_mesh=Path(gt) if gt else None,
        step=int(meta["step"]),
        model_dir=model_dir,
        background=background,
        metres_per_unit=meta.get("metres_per_unit"),
        held_out_psnr=meta.get("held_out_psnr"),
    )


def _make_optimizer(
    field: VoxelRadianceField,
    config: TrainerConfig,
    background: BackgroundField | ShellBackground | None,
) -> torch.optim.Adam:
    groups = [
        {"params": [field.density], "lr": config.learning_rate_density, "name": "density"},
        {"params": [field.features], "lr": config.learning_rate_features, "name": "features"},
        {"params": field.decoder.parameters(), "lr": config.learning_rate_decoder, "name": "mlp"},
    ]
    if background is not None:
        groups.append(
            {
                "params": background.parameters(),
                "lr": config.learning_rate_background,
                "name": "background",
            }
        )
    # fused: one kernel per step over the dense grids (the same update, several times faster
    # on the CPU than the per-tensor loop, which made the optimiser a tenth of a training step)
    return torch.optim.Adam(groups, betas=(0.9, 0.99), eps=1e-15, fused=True)


def _set_learning_rates(optimizer, config: TrainerConfig, step: int) -> None:
    factor = config.learning_rate_decay ** (step / max(1, config.iterations))
    base = {
        "density": config.learning_rate_density,
        "features": config.learning_rate_features,
        "mlp": config.learning_rate_decoder,
        "background": config.learning_rate_background,
    }
    for group in optimizer.param_groups:
        group["lr"] = base[group["name"]] * factor


def _voxels_at(config: TrainerConfig, stage: int) -> int:
    """Voxel budget after ``stage`` growth steps (geometric from initial to final)."""
    stages = len(config.growth_iterations)
    if stages == 0:
        return config.field.num_voxels_final
    ratio = config.field.num_voxels_final / config.field.num_voxels_initial
    return int(round(config.field.num_voxels_initial * ratio ** (stage / stages)))


def psnr_from_mse(mse: float) -> float:
    """Peak signal-to-noise ratio (dB) of images in [0, 1]."""
    return float(-10.0 * math.log10(max(mse, 1e-12)))


def _visible_region(dataset, views: np.ndarray, config: TrainerConfig):
    """Scene box and occupancy for images without alpha: what enough views see."""
    centre = look_at_center(dataset)
    half = float(np.linalg.norm(dataset.camera_to_world[views, :3, 3] - centre, axis=1).min())
    lower, upper = centre - half, centre + half
    shape = (48, 48, 48)
    points = cell_centres(lower, upper, shape)
    fraction = config.sampling.visible_fraction
    kept = points[in_enough_frusta(dataset, points, fraction, views)]
    if len(kept) == 0:
        raise NerfreachError(f"dataset {dataset.source}: the views share no common region")
    cell = 2 * half / shape[0]
    lower, upper = kept.min(axis=0) - cell, kept.max(axis=0) + cell
    mask_shape = grid_shape_for(lower, upper, config.field.num_voxels_final // 8)
    centres = cell_centres(lower, upper, mask_shape)
    occupancy = in_enough_frusta(dataset, centres, fraction, views).reshape(mask_shape)
    return lower, upper, occupancy


def _scene_region(dataset, views: np.ndarray, config: TrainerConfig):
    """Scene box and occupancy for the scene model: a cube about the look-at point that holds
    every camera (so the near scene, a wall or a table the object stands on, lies inside the
    field), its cells occupied where at least ``config.scene_min_views`` views see them."""
    centre = look_at_center(dataset)
    reach = np.linalg.norm(dataset.camera_to_world[views, :3, 3] - centre, axis=1).max()
    half = float(config.scene_box_factor * reach)
    lower, upper = centre - half, centre + half
    mask_shape = grid_shape_for(lower, upper, config.field.num_voxels_final // 8)
    centres = cell_centres(lower, upper, mask_shape)
    fraction = min(1.0, config.scene_min_views / max(1, len(views)))
    occupancy = in_enough_frusta(dataset, centres, fraction, views)
    # nothing stands right in front of a camera: matter there would be a floater that only
    # the views beside it constrain, and it hides much of every view that passes near it
    eyes = dataset.camera_to_world[views, :3, 3]
    clearance = config.scene_camera_clearance * np.linalg.norm(eyes - centre, axis=1)
    from scipy.spatial import cKDTree

    tree = cKDTree(centres)
    for eye, radius in zip(eyes, clearance, strict=True):
        occupancy[tree.query_ball_point(eye, radius)] = False
    occupancy = occupancy.reshape(mask_shape)
    if not occupancy.any():
        raise NerfreachError(f"dataset {dataset.source}: the views share no common region")
    return lower, upper, occupancy


def _edge_pixels(masks: np.ndarray) -> np.ndarray:
    """Flat indices (view-major, row-major) of the pixels within one pixel (8-neighbours) of
    an outline of the (V, H, W) bool masks: both sides of every silhouette edge."""
    from scipy import ndimage

    structure = np.zeros((3, 3, 3), bool)
    structure[1] = True  # within one view only
    band = ndimage.binary_dilation(masks, structure) & ~ndimage.binary_erosion(
        masks, structure, border_value=1
    )
    return np.flatnonzero(band)


def has_alpha(images: np.ndarray) -> bool:
    """Whether RGBA images carry a silhouette (alpha or a mask): some alpha below 0.5."""
    return bool((images[..., 3] < 0.5).any())


def _background_colours(background, config: TrainerConfig, origins, directions, jitter=None):
    """Per-ray colour behind the object: the background model's, or the known colour."""
    if background is not None:
        return background.render(origins, directions, jitter)
    return torch.tensor(config.background, dtype=torch.float32, device=origins.device)


@torch.no_grad()
def render_views(
    field: VoxelRadianceField,
    cameras,
    indices,
    config: TrainerConfig,
    device,
    background: BackgroundField | None = None,
    max_seconds: float | None = None,
) -> dict[str, np.ndarray]:
    """Renders whole views: rgb (V, H, W, 3), opacity (V, H, W), z-depth (V, H, W).

    With ``max_seconds``, stops after the view that passes that time (at least one view).
    """
    height, width = cameras.height, cameras.width
    started = time.perf_counter()
    rgbs, opacities, depths = [], [], []
    for index in indices:
        if max_seconds is not None and rgbs and time.perf_counter() - started > max_seconds:
            break
        origins, directions, z_scale = all_camera_rays(cameras, [index])
        origins = torch.as_tensor(origins, dtype=torch.float32, device=device)
        directions = torch.as_tensor(directions, dtype=torch.float32, device=device)
        z_scale = torch.as_tensor(z_scale, dtype=torch.float32, device=device)
        rgb, opacity, depth = [], [], []
        for start in range(0, origins.shape[0], config.eval_chunk_rays):
            chunk = slice(start, start + config.eval_chunk_rays)
            behind = _background_colours(background, config, origins[chunk], directions[chunk])
            output, _ = render_rays(
                field, origins[chunk], directions[chunk], config.sampling, behind
            )
            rgb.append(output.rgb)
            opacity.append(output.opacity)
            depth.append(output.distance * z_scale[chunk])
        rgbs.append(torch.cat(rgb).clamp(0, 1).cpu().numpy().reshape(height, width, 3))
        opacities.append(torch.cat(opacity).cpu().numpy().reshape(height, width))
        depths.append(torch.cat(depth).cpu().numpy().reshape(height, width))
    return {"rgb": np.stack(rgbs), "opacity": np.stack(opacities), "depth": np.stack(depths)}


def _targets(images: np.ndarray, background, alpha: bool) -> np.ndarray:
    """Target colours: composited over the known background when the images carry alpha."""
    if not alpha:
        return images[..., :3]
    weight = images[..., 3:4]
    return images[..., :3] * weight + np.asarray(background, np.float32) * (1.0 - weight)


def _load_dataset_argument(dataset):
    if isinstance(dataset, (str, Path)):
        from nerfreach.nerf.dataset import load_dataset

        return load_dataset(dataset)
    return dataset


def _spread(indices: np.ndarray, count: int) -> np.ndarray:
    """At most ``count`` of ``indices``, evenly spread."""
    if indices.size <= count:
        return indices
    return indices[np.round(np.linspace(0, indices.size - 1, count)).astype(int)]


def _check_scale(metres_per_unit: float | None) -> float | None:
    if metres_per_unit is None:
        return None
    value = float(metres_per_unit)
    if not (np.isfinite(value) and value > 0):
        raise NerfreachError(f"metres_per_unit: expected a positive number, got {metres_per_unit}")
    return value


def train_model(
    dataset,
    out,
    preset: str = TRAINER_PRESETS[0],
    use_depth: bool = True,
    device: str = "cpu",
    seed: int = 0,
    max_iterations: int | None = None,
    progress: bool = True,
    config: TrainerConfig | None = None,
    metres_per_unit: float | None = None,
) -> dict:
    """Trains (or resumes) a radiance field on ``dataset`` and writes the model folder ``out``.

    Args:
        dataset: a dataset folder / transforms.json, or a loaded ``CameraDataset``.
        out: the model folder; a ``checkpoint.pt`` there is resumed.
        preset: ``fast`` or ``quality`` (ignored when ``config`` is given).
        use_depth: add the depth loss where the dataset has depth.
        device: torch device string (``cpu``, ``cuda``, ...).
        seed: seeds the decoder's initialisation and the ray batches.
        max_iterations: overrides the preset's number of steps.
        progress: show a tqdm bar with loss and PSNR.
        config: explicit settings instead of a preset.
        metres_per_unit: the scale of the dataset's units (COLMAP poses have none); recorded
            in the model, and extraction writes the hull in metres with it.

    Returns:
        The summary written to ``out/train_metrics.json``; ``failed`` is true (with a
        ``warning`` line) when the held-out PSNR is below ``config.min_held_out_psnr``.
    """
    from tqdm import tqdm

    started = time.perf_counter()
    out = Path(out)
    torch_device = resolve_device(device)
    preset_schedule = config is None and max_iterations is None
    config = config or TrainerConfig.preset(preset)
    metres_per_unit = _check_scale(metres_per_unit)
    if max_iterations is not None:
        if int(max_iterations) < 0:
            raise NerfreachError(f"max_iterations: expected >= 0, got {max_iterations}")
        config = TrainerConfig.from_dict({**config.to_dict(), "iterations": int(max_iterations)})
    if not 0.0 <= config.edge_ray_fraction <= 1.0:
        raise NerfreachError(
            f"edge_ray_fraction: expected a fraction in [0, 1], got {config.edge_ray_fraction}"
        )
    if config.background_model not in ("auto", "colour", "scene", "grid", "shells"):
        raise NerfreachError(
            "background_model: expected 'auto', 'colour', 'scene', 'grid' or 'shells',"
            f" got {config.background_model!r}"
        )
    dataset = _load_dataset_argument(dataset)
    train_views = np.asarray(dataset.train_indices, dtype=np.int64)
    test_views = np.asarray(dataset.test_indices, dtype=np.int64)
    if train_views.size == 0:
        raise NerfreachError(f"dataset {dataset.source}: no training views")
    has_depth = use_depth and dataset.depths is not None and bool((dataset.depths > 0).any())
    alpha = has_alpha(dataset.images[train_views])
    model_kind = config.background_model
    if model_kind == "auto":
        model_kind = "colour" if alpha else "scene"
        if progress:
            chosen = (
                "the images carry alpha or masks: the object alone, before the known colour"
                if alpha
                else "no alpha: the scene model (the field holds the room near the object, a "
                "contracted grid what lies beyond)"
            )
            print(f"train: {chosen}", file=sys.stderr)
    if preset_schedule and not alpha and config.unbounded_iteration_factor != 1.0:
        config = config.scaled_schedule(config.unbounded_iteration_factor)
        print(
            f"train: images without alpha: {config.iterations} iterations "
            f"({config.unbounded_iteration_factor:g} x the preset's)",
            file=sys.stderr,
        )
    checkpoint_path = out / CHECKPOINT_NAME
    out.mkdir(parents=True, exist_ok=True)

    # ----------------------------------------------------------------- set-up or resume
    resumed = checkpoint_path.is_file()
    if resumed:
        state, meta = read_checkpoint(checkpoint_path)
        saved_config = TrainerConfig.from_dict(meta["config"])
        config = TrainerConfig.from_dict(
            {**saved_config.to_dict(), "iterations": config.iterations}
        )
        field = _build_field(state, config, torch_device)
        background = _build_background(state, field, config)
        silhouette = state["silhouette"].to(torch_device)
        optimizer = _make_optimizer(field, config, background)
        optimizer.load_state_dict(state["optimizer"])
        step, stage = int(meta["step"]), int(meta["stage"])
        history = meta["history"]
        elapsed_before = float(meta.get("train_seconds", 0.0))
        if metres_per_unit is None:
            metres_per_unit = meta.get("metres_per_unit")
    else:
        torch.manual_seed(seed)
        if alpha:
            bounds = scene_bounds(dataset, train_views, config.sampling.carve_resolution)
            lower, upper = bounds.lower, bounds.upper
            mask_shape = grid_shape_for(lower, upper, config.field.num_voxels_final // 8)
            carved = carve_occupancy(dataset, train_views, lower, upper, mask_shape)
        elif model_kind == "scene":
            lower, upper, carved = _scene_region(dataset, train_views, config)
        else:
            lower, upper, carved = _visible_region(dataset, train_views, config)
        field = VoxelRadianceField(lower, upper, config.field)
        silhouette = torch.as_tensor(carved)
        field.occupancy = silhouette.clone()
        field = field.to(torch_device)
        silhouette = silhouette.to(torch_device)
        background = None
        if model_kind != "colour":
            centre = (lower + upper) / 2
            radius = float(np.linalg.norm(dataset.camera_to_world[:, :3, 3] - centre, axis=1).max())
            background = _make_background(field, config, model_kind, radius)
            # The field and the background start at the images' mean colour. Otherwise the
            # first steps' density gradient has the sign of which of the two untrained colours
            # is nearer the room's, everywhere at once, and Adam moves every voxel by the full
            # rate: the field can turn opaque over the whole visible region within a few
            # dozen steps (a blob painted with the room).
            start = dataset.images[train_views, :, :, :3].reshape(-1, 3).mean(axis=0)
            field.start_colour(start)
            background.start_colour(start)
        optimizer = _make_optimizer(field, config, background)
        step, stage, history, elapsed_before = 0, 0, [], 0.0
    masks = torch.as_tensor(dataset.images[train_views, :, :, 3] > 0.5) if alpha else None
    depths = (
        torch.as_tensor(dataset.depths[train_views], dtype=torch.float32) if has_depth else None
    )
    photos = None
    if not alpha:  # what extraction's photo-consistency check reads
        colours = np.clip(dataset.images[train_views, :, :, :3], 0.0, 1.0) * 255.0
        photos = torch.as_tensor(np.round(colours).astype(np.uint8))

    def checkpoint_meta(extra: dict | None = None) -> str:
        meta = {
            "step": step,
            "stage": stage,
            "config": config.to_dict(),
            "history": history,
            "seed": seed,
            "use_depth": has_depth,
            "has_alpha": alpha,
            "cameras": _camera_record(dataset, train_views),
            "ground_truth_mesh": str(dataset.ground_truth_mesh)
            if dataset.ground_truth_mesh
            else None,
            "dataset_source": str(dataset.source),
            "train_seconds": elapsed_before + time.perf_counter() - started,
            "metres_per_unit": metres_per_unit,
            **(extra or {}),
        }
        return json.dumps(meta)

    def save_checkpoint(extra: dict | None = None) -> None:
        state = {
            "format": CHECKPOINT_FORMAT,
            "meta": checkpoint_meta(extra),
            "lower": field.lower.cpu(),
            "upper": field.upper.cpu(),
            "field": {k: v.detach().cpu() for k, v in field.state_dict().items()},
            "silhouette": silhouette.cpu(),
            "optimizer": optimizer.state_dict(),
        }
        if background is not None:
            state["background"] = {k: v.detach().cpu() for k, v in background.state_dict().items()}
        if masks is not None:
            state["masks"] = masks
        if depths is not None:
            state["depths"] = depths
        if photos is not None:
            state["images"] = photos
        atomic_save(checkpoint_path, lambda temporary: torch.save(state, temporary))

    # ------------------------------------------------------------------ training rays
    origins, directions, z_scale = all_camera_rays(dataset, train_views)
    targets = _targets(dataset.images[train_views], config.background, alpha).reshape(-1, 3)
    alphas = dataset.images[train_views, :, :, 3].reshape(-1)
    as_tensor = lambda a: torch.as_tensor(np.asarray(a, np.float32), device=torch_device)  # noqa: E731
    origins, directions, z_scale = as_tensor(origins), as_tensor(directions), as_tensor(z_scale)
    targets, alphas = as_tensor(targets), as_tensor(alphas)
    depth_targets = None if depths is None else depths.reshape(-1).to(torch_device)
    if background is None:
        t_near, t_far = intersect_box(origins, directions, field.lower, field.upper)
        useful = torch.nonzero(t_far > t_near).squeeze(-1)
    else:  # every pixel sees something: the object or the background
        useful = torch.arange(origins.shape[0], device=torch_device)
    edge_rays = _edge_pixels(masks.numpy()) if masks is not None else None
    edge_count = 0
    if edge_rays is not None and edge_rays.size:
        edge_rays = torch.as_tensor(edge_rays, device=torch_device)
        edge_count = int(round(config.edge_ray_fraction * config.rays_per_batch))

    # ---------------------------------------------------------------------- the loop
    bar = tqdm(
        total=config.iterations,
        initial=min(step, config.iterations),
        disable=not progress,
        desc="train",
        unit="it",
        dynamic_ncols=True,
    )
    try:
        while step < config.iterations:
            if stage < len(config.growth_iterations) and step >= config.growth_iterations[stage]:
                stage += 1
                field.grow(_voxels_at(config, stage))
                optimizer = _make_optimizer(field, config, background)
            if step in config.occupancy_update_iterations and step > 0:
                field.update_occupancy(config.sampling.occupancy_threshold, silhouette)
            _set_learning_rates(optimizer, config, step)
            generator = torch.Generator().manual_seed(seed * 1_000_003 + step)
            pick = torch.randint(
                0, useful.numel(), (config.rays_per_batch - edge_count,), generator=generator
            )
            offsets = torch.rand(config.rays_per_batch, generator=generator).to(torch_device)
            batch = useful[pick.to(torch_device)]
            if edge_count:
                edge = torch.randint(0, edge_rays.numel(), (edge_count,), generator=generator)
                batch = torch.cat([batch, edge_rays[edge.to(torch_device)]])
            shell_weights = shell_distances = None
            if isinstance(background, ShellBackground):
                behind, shell_weights, shell_distances = background.render_with_weights(
                    origins[batch], directions[batch]
                )
            else:
                behind = _background_colours(
                    background, config, origins[batch], directions[batch], offsets
                )
            output, samples = render_rays(
                field, origins[batch], directions[batch], config.sampling, behind, offsets
            )
            rays = RayBatch(
                rgb=targets[batch],
                alpha=alphas[batch] if alpha else None,
                depth=None if depth_targets is None else depth_targets[batch],
                z_scale=z_scale[batch],
            )
            loss, parts = training_loss(output, samples, rays, field, config.loss, step)
            if shell_weights is not None:
                extra, shell_parts = shell_loss(
                    background, shell_weights, shell_distances, config.loss, step
                )
                if extra is not None:
                    loss = loss + extra
                parts.update(shell_parts)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            step += 1
            psnr = psnr_from_mse(float(parts["rgb"]))
            if step % 10 == 0 or step == config.iterations:
                history.append({"step": step, "loss": float(loss.detach()), "psnr": psnr})
                bar.set_postfix(loss=f"{float(loss.detach()):.4f}", psnr=f"{psnr:.1f}")
            bar.update(1)
            if step % config.checkpoint_every == 0 and step < config.iterations:
                save_checkpoint()
    finally:
        bar.close()
    save_checkpoint()
    train_seconds = elapsed_before + time.perf_counter() - started

    # ------------------------------------------------------------------ evaluation
    evaluation_started = time.perf_counter()
    views = test_views if test_views.size else train_views[: min(4, train_views.size)]
    views = _spread(views, config.eval_max_views)
    rendered = render_views(
        field, dataset, views, config, torch_device, background, config.eval_max_seconds
    )
    views = views[: len(rendered["rgb"])]
    truth = _targets(dataset.images[views], config.background, alpha)
    per_view = [
        psnr_from_mse(float(np.mean((r - t) ** 2)))
        for r, t in zip(rendered["rgb"], truth, strict=True)
    ]
    held_out_psnr = float(np.mean(per_view))
    atomic_write_json(out / "cameras.json", _camera_record(dataset, train_views))
    from nerfreach.nerf import figures

    pictures = {
        "held_out_views": str(
            figures.save_view_comparison(truth, rendered["rgb"], out / "held_out_views.png")
        ),
        "training_curve": str(figures.save_training_curve(history, out / "training_curve.png")),
    }
    failed = held_out_psnr < config.min_held_out_psnr
    summary = {
        "model": str(out),
        "checkpoint": str(checkpoint_path),
        "step": step,
        "resumed": resumed,
        "preset": preset,
        "use_depth": has_depth,
        "has_alpha": alpha,
        "background_model": model_kind,
        "device": str(torch_device),
        "seed": seed,
        "held_out_psnr": held_out_psnr,
        "held_out_psnr_per_view": per_view,
        "held_out_views": views.tolist(),
        "held_out_resolution": [int(dataset.width), int(dataset.height)],
        "evaluation_seconds": time.perf_counter() - evaluation_started,
        "min_held_out_psnr": config.min_held_out_psnr,
        "failed": failed,
        "final_train_psnr": history[-1]["psnr"] if history else None,
        "grid_shape": list(field.grid_shape),
        "voxel_size_m": field.voxel_size,
        "scene_lower": field.lower.cpu().tolist(),
        "scene_upper": field.upper.cpu().tolist(),
        "metres_per_unit": metres_per_unit,
        "train_seconds": train_seconds,
        "pictures": pictures,
    }
    if failed:
        message = (
            f"FAILED RUN: held-out PSNR {held_out_psnr:.1f} dB < {config.min_held_out_psnr:.0f} dB:"
            f" the field does not reproduce the held-out views (see {out / 'held_out_views.png'})"
        )
        print(f"warning: {message}", file=sys.stderr)
        summary["warning"] = message
    save_checkpoint({"held_out_psnr": held_out_psnr, "failed": failed})
    atomic_write_json(out / "train_metrics.json", summary)
    return summary
