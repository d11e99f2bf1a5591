"""Training a voxel radiance field on a camera dataset, with checkpoints and pictures.

``train_model(dataset, out)`` writes into ``out``:

- ``checkpoint.pt``: field, optimiser, step, history, the training cameras (written
  atomically every ``checkpoint_every`` steps and at the end; an existing one is resumed);
- ``cameras.json``: the training cameras (what extraction re-renders from);
- ``train_metrics.json``: held-out PSNR and the run's figures;
- ``held_out_views.png`` (held-out views beside their renderings), ``training_curve.png``.

Training is seeded: ray batches come from a generator seeded by ``(seed, step)``, so a resumed
run draws the same batches as an uninterrupted one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as functional
from torch import nn

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_save, atomic_write_json
from nerfreach.nerf.config import TrainerConfig
from nerfreach.nerf.field import VoxelRadianceField, grid_shape_for
from nerfreach.nerf.rendering import render_rays, segment_sum
from nerfreach.nerf.sampling import all_camera_rays, carve_occupancy, intersect_box, scene_bounds

CHECKPOINT_NAME = "checkpoint.pt"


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
    return {
        "camera_to_world": np.asarray(dataset.camera_to_world[indices]).tolist(),
        "fx": np.asarray(dataset.fx[indices], float).tolist(),
        "fy": np.asarray(dataset.fy[indices], float).tolist(),
        "cx": np.asarray(dataset.cx[indices], float).tolist(),
        "cy": np.asarray(dataset.cy[indices], float).tolist(),
        "width": int(dataset.width),
        "height": int(dataset.height),
    }


@dataclass
class Cameras:
    """Pinhole cameras (a subset of a dataset) in the dataset's conventions."""

    camera_to_world: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    width: int
    height: int

    @classmethod
    def from_record(cls, record: dict) -> Cameras:
        """From :func:`_camera_record`'s dict."""
        return cls(
            camera_to_world=np.asarray(record["camera_to_world"], float),
            fx=np.asarray(record["fx"], float),
            fy=np.asarray(record["fy"], float),
            cx=np.asarray(record["cx"], float),
            cy=np.asarray(record["cy"], float),
            width=int(record["width"]),
            height=int(record["height"]),
        )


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
    """(V, H, W) bool foreground masks (alpha > 0.5) of the training views, when recorded."""


def _build_field(state: dict, config: TrainerConfig, device: torch.device) -> VoxelRadianceField:
    field = VoxelRadianceField(state["lower"], state["upper"], config.field)
    field.density = nn.Parameter(state["field"]["density"].clone())
    field.features = nn.Parameter(state["field"]["features"].clone())
    field.occupancy = state["field"]["occupancy"].clone()
    field.load_state_dict(state["field"])
    return field.to(device)


def load_model(model_dir: str | Path, device: str = "cpu") -> TrainedModel:
    """Loads ``model_dir/checkpoint.pt``; a folder without one is a one-line error."""
    model_dir = Path(model_dir)
    path = model_dir / CHECKPOINT_NAME
    if not model_dir.is_dir():
        raise NerfreachError(f"model directory {model_dir}: not a folder")
    if not path.is_file():
        raise NerfreachError(f"model directory {model_dir}: no {CHECKPOINT_NAME} (train it first)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
        config = TrainerConfig.from_dict(state["config"])
        field = _build_field(state, config, resolve_device(device))
    except NerfreachError:
        raise
    except Exception as error:  # a truncated or foreign file
        raise NerfreachError(f"checkpoint {path}: unreadable ({type(error).__name__})") from None
    gt = state.get("ground_truth_mesh")
    masks = state.get("masks")
    return TrainedModel(
        masks=None if masks is None else np.asarray(masks, bool),
        field=field,
        config=config,
        cameras=Cameras.from_record(state["cameras"]),
        ground_truth_mesh=Path(gt) if gt else None,
        step=int(state["step"]),
        model_dir=model_dir,
    )


def _make_optimizer(field: VoxelRadianceField, config: TrainerConfig) -> torch.optim.Adam:
    return torch.optim.Adam(
        [
            {"params": [field.density], "lr": config.learning_rate_density, "name": "density"},
            {"params": [field.features], "lr": config.learning_rate_features, "name": "features"},
            {
                "params": field.decoder.parameters(),
                "lr": config.learning_rate_decoder,
                "name": "mlp",
            },
        ],
        betas=(0.9, 0.99),
        eps=1e-15,
    )


def _set_learning_rates(optimizer, config: TrainerConfig, step: int) -> None:
    factor = config.learning_rate_decay ** (step / max(1, config.iterations))
    base = {
        "density": config.learning_rate_density,
        "features": config.learning_rate_features,
        "mlp": config.learning_rate_decoder,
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


def _total_variation(density: torch.Tensor) -> torch.Tensor:
    grid = density[0, 0]
    return (
        (grid[1:] - grid[:-1]).square().mean()
        + (grid[:, 1:] - grid[:, :-1]).square().mean()
        + (grid[:, :, 1:] - grid[:, :, :-1]).square().mean()
    )


def psnr_from_mse(mse: float) -> float:
    """Peak signal-to-noise ratio (dB) of images in [0, 1]."""
    return float(-10.0 * math.log10(max(mse, 1e-12)))


@torch.no_grad()
def render_views(
    field: VoxelRadianceField, cameras, indices, config: TrainerConfig, device
) -> dict[str, np.ndarray]:
    """Renders whole views: rgb (V, H, W, 3), opacity (V, H, W), z-depth (V, H, W)."""
    background = torch.tensor(config.background, dtype=torch.float32, device=device)
    height, width = cameras.height, cameras.width
    rgbs, opacities, depths = [], [], []
    for index in indices:
        origins, directions, z_scale = all_camera_rays(cameras, [index])
        origins = torch.as_tensor(origins, dtype=torch.float32, device=device)
        directions = torch.as_tensor(directions, dtype=torch.float32, device=device)
        z_scale = torch.as_tensor(z_scale, dtype=torch.float32, device=device)
        rgb, opacity, depth = [], [], []
        for start in range(0, origins.shape[0], config.eval_chunk_rays):
            chunk = slice(start, start + config.eval_chunk_rays)
            output, _ = render_rays(
                field, origins[chunk], directions[chunk], config.sampling, background
            )
            rgb.append(output.rgb)
            opacity.append(output.opacity)
            depth.append(output.distance * z_scale[chunk])
        rgbs.append(torch.cat(rgb).clamp(0, 1).cpu().numpy().reshape(height, width, 3))
        opacities.append(torch.cat(opacity).cpu().numpy().reshape(height, width))
        depths.append(torch.cat(depth).cpu().numpy().reshape(height, width))
    return {"rgb": np.stack(rgbs), "opacity": np.stack(opacities), "depth": np.stack(depths)}


def _composited_targets(images: np.ndarray, background) -> np.ndarray:
    alpha = images[..., 3:4]
    return images[..., :3] * alpha + np.asarray(background, np.float32) * (1.0 - alpha)


def _load_dataset_argument(dataset):
    if isinstance(dataset, (str, Path)):
        from nerfreach.nerf.dataset import load_dataset

        return load_dataset(dataset)
    return dataset


def train_model(
    dataset,
    out,
    preset: str = "fast",
    use_depth: bool = True,
    device: str = "cpu",
    seed: int = 0,
    max_iterations: int | None = None,
    progress: bool = True,
    config: TrainerConfig | None = None,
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

    Returns:
        The summary written to ``out/train_metrics.json``.
    """
    from tqdm import tqdm

    started = time.perf_counter()
    out = Path(out)
    torch_device = resolve_device(device)
    config = config or TrainerConfig.preset(preset)
    if max_iterations is not None:
        if int(max_iterations) < 0:
            raise NerfreachError(f"max_iterations: expected >= 0, got {max_iterations}")
        config = TrainerConfig.from_dict({**config.to_dict(), "iterations": int(max_iterations)})
    dataset = _load_dataset_argument(dataset)
    train_views = np.asarray(dataset.train_indices, dtype=np.int64)
    test_views = np.asarray(dataset.test_indices, dtype=np.int64)
    if train_views.size == 0:
        raise NerfreachError(f"dataset {dataset.source}: no training views")
    has_depth = use_depth and dataset.depths is not None and bool((dataset.depths > 0).any())
    checkpoint_path = out / CHECKPOINT_NAME
    out.mkdir(parents=True, exist_ok=True)

    # ----------------------------------------------------------------- set-up or resume
    resumed = checkpoint_path.is_file()
    if resumed:
        try:
            state = torch.load(checkpoint_path, map_location="cpu", weights_only=False)
        except Exception as error:
            raise NerfreachError(
                f"checkpoint {checkpoint_path}: unreadable ({type(error).__name__})"
            ) from None
        saved_config = TrainerConfig.from_dict(state["config"])
        config = TrainerConfig.from_dict(
            {**saved_config.to_dict(), "iterations": config.iterations}
        )
        field = _build_field(state, config, torch_device)
        silhouette = state["silhouette"].to(torch_device)
        optimizer = _make_optimizer(field, config)
        optimizer.load_state_dict(state["optimizer"])
        step, stage = int(state["step"]), int(state["stage"])
        history = state["history"]
        elapsed_before = float(state.get("train_seconds", 0.0))
    else:
        torch.manual_seed(seed)
        bounds = scene_bounds(dataset, train_views, config.sampling.carve_resolution)
        field = VoxelRadianceField(bounds.lower, bounds.upper, config.field)
        mask_shape = grid_shape_for(bounds.lower, bounds.upper, config.field.num_voxels_final // 8)
        silhouette = torch.as_tensor(
            carve_occupancy(dataset, train_views, bounds.lower, bounds.upper, mask_shape)
        )
        field.occupancy = silhouette.clone()
        field = field.to(torch_device)
        silhouette = silhouette.to(torch_device)
        optimizer = _make_optimizer(field, config)
        step, stage, history, elapsed_before = 0, 0, [], 0.0

    def save_checkpoint() -> None:
        state = {
            "step": step,
            "stage": stage,
            "config": config.to_dict(),
            "lower": field.lower.cpu().numpy(),
            "upper": field.upper.cpu().numpy(),
            "field": {k: v.detach().cpu() for k, v in field.state_dict().items()},
            "silhouette": silhouette.cpu(),
            "optimizer": optimizer.state_dict(),
            "history": history,
            "seed": seed,
            "use_depth": has_depth,
            "cameras": _camera_record(dataset, train_views),
            "masks": torch.as_tensor(dataset.images[train_views, :, :, 3] > 0.5),
            "ground_truth_mesh": str(dataset.ground_truth_mesh)
            if dataset.ground_truth_mesh
            else None,
            "dataset_source": str(dataset.source),
            "train_seconds": elapsed_before + time.perf_counter() - started,
        }
        atomic_save(checkpoint_path, lambda temporary: torch.save(state, temporary))

    # ------------------------------------------------------------------ training rays
    origins, directions, z_scale = all_camera_rays(dataset, train_views)
    targets = _composited_targets(dataset.images[train_views], config.background).reshape(-1, 3)
    alphas = dataset.images[train_views, :, :, 3].reshape(-1)
    depth_targets = dataset.depths[train_views].reshape(-1) if has_depth else np.zeros_like(alphas)
    as_tensor = lambda a: torch.as_tensor(np.asarray(a, np.float32), device=torch_device)  # noqa: E731
    origins, directions, z_scale = as_tensor(origins), as_tensor(directions), as_tensor(z_scale)
    targets, alphas, depth_targets = as_tensor(targets), as_tensor(alphas), as_tensor(depth_targets)
    t_near, t_far = intersect_box(origins, directions, field.lower, field.upper)
    useful = torch.nonzero(t_far > t_near).squeeze(-1)
    background = torch.tensor(config.background, dtype=torch.float32, device=torch_device)
    loss_config = config.loss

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
                optimizer = _make_optimizer(field, config)
            if step in config.occupancy_update_iterations and step > 0:
                field.update_occupancy(config.sampling.occupancy_threshold, silhouette)
            _set_learning_rates(optimizer, config, step)
            generator = torch.Generator().manual_seed(seed * 1_000_003 + step)
            pick = torch.randint(0, useful.numel(), (config.rays_per_batch,), generator=generator)
            offsets = torch.rand(config.rays_per_batch, generator=generator).to(torch_device)
            batch = useful[pick.to(torch_device)]
            output, samples = render_rays(
                field, origins[batch], directions[batch], config.sampling, background, offsets
            )
            rgb_loss = functional.mse_loss(output.rgb, targets[batch])
            loss = loss_config.rgb * rgb_loss
            loss = loss + loss_config.opacity * functional.mse_loss(output.opacity, alphas[batch])
            if loss_config.background_entropy > 0:
                opacity = output.opacity.clamp(1e-5, 1 - 1e-5)
                entropy = -(opacity * opacity.log() + (1 - opacity) * (1 - opacity).log())
                loss = loss + loss_config.background_entropy * entropy.mean()
            if has_depth and samples.ray_index.numel() > 0:
                depth_batch = depth_targets[batch]
                sample_depth = samples.distances * z_scale[batch][samples.ray_index]
                target = depth_batch[samples.ray_index]
                error = ((sample_depth - target) / field.voxel_size).square()
                error = error.clamp(max=loss_config.depth_clamp) * (target > 0)
                per_ray = segment_sum(output.weights * error, samples.ray_index, batch.numel())
                # Light that passes the ray's true depth counts as the largest error.
                per_ray = per_ray + (1.0 - output.opacity) * loss_config.depth_clamp
                has_target = depth_batch > 0
                count = has_target.sum().clamp_min(1)
                loss = loss + loss_config.depth * (per_ray * has_target).sum() / count
            if loss_config.total_variation > 0 and step % loss_config.total_variation_every == 0:
                loss = loss + loss_config.total_variation * _total_variation(field.density)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            step += 1
            psnr = psnr_from_mse(float(rgb_loss.detach()))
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
    views = test_views if test_views.size else train_views[: min(4, train_views.size)]
    rendered = render_views(field, dataset, views, config, torch_device)
    truth = _composited_targets(dataset.images[views], config.background)
    per_view = [
        psnr_from_mse(float(np.mean((r - t) ** 2)))
        for r, t in zip(rendered["rgb"], truth, strict=True)
    ]
    atomic_write_json(out / "cameras.json", _camera_record(dataset, train_views))
    from nerfreach.nerf import figures

    pictures = {
        "held_out_views": str(
            figures.save_view_comparison(truth, rendered["rgb"], out / "held_out_views.png")
        ),
        "training_curve": str(figures.save_training_curve(history, out / "training_curve.png")),
    }
    summary = {
        "model": str(out),
        "checkpoint": str(checkpoint_path),
        "step": step,
        "resumed": resumed,
        "preset": preset,
        "use_depth": has_depth,
        "device": str(torch_device),
        "seed": seed,
        "held_out_psnr": float(np.mean(per_view)),
        "held_out_psnr_per_view": per_view,
        "held_out_views": views.tolist(),
        "final_train_psnr": history[-1]["psnr"] if history else None,
        "grid_shape": list(field.grid_shape),
        "voxel_size_m": field.voxel_size,
        "scene_lower": field.lower.cpu().tolist(),
        "scene_upper": field.upper.cpu().tolist(),
        "train_seconds": train_seconds,
        "pictures": pictures,
    }
    atomic_write_json(out / "train_metrics.json", summary)
    return summary
