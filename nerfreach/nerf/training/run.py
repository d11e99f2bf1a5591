"""One training run of a voxel radiance field: its state, one optimisation step, checkpoints.

Images with alpha (or masks) are composited over the known background colour and their
alpha trains the opacity; images without alpha train the scene model (the field holds the
room near the object, :mod:`nerfreach.nerf.fields.background` what lies beyond).

:class:`TrainingRun` holds one run's state and takes one optimisation step at a time
(:meth:`TrainingRun.train_iteration`); the losses come from :mod:`nerfreach.nerf.training.losses`
and the loop over steps is :func:`nerfreach.nerf.training.loop.train_model`.
Training is seeded: ray batches come from a generator seeded by ``(seed, step)``, so a resumed
run draws the same batches as an uninterrupted one.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from nerfreach.io_utils import atomic_save
from nerfreach.nerf.config import TrainerConfig
from nerfreach.nerf.fields.background import ShellBackground
from nerfreach.nerf.fields.regions import edge_pixels, has_alpha, scene_region, visible_region
from nerfreach.nerf.fields.visual_hull import carve_occupancy, scene_bounds
from nerfreach.nerf.fields.voxel import VoxelRadianceField, grid_shape_for
from nerfreach.nerf.rendering.compositing import render_rays
from nerfreach.nerf.rendering.rays import all_camera_rays, intersect_box
from nerfreach.nerf.training.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    build_background,
    build_field,
    camera_record,
    make_background,
    read_checkpoint,
)
from nerfreach.nerf.training.evaluation import background_colours, psnr_from_mse, target_colours
from nerfreach.nerf.training.losses import RayBatch, shell_loss, training_loss

__all__ = ["TrainingRun"]


def _make_optimizer(field: VoxelRadianceField, config: TrainerConfig, background):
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
    # on the CPU than the per-tensor loop)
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


class TrainingRun:
    """One training run: the field, its background and optimiser, the training rays, the step.

    Built fresh, or resumed from ``out/checkpoint.pt`` when one exists (its settings win, but
    for the number of iterations).

    Args:
        dataset: the loaded dataset.
        out: the model folder.
        config: the settings.
        model_kind: the resolved ``background_model`` (``colour``, ``scene``, ...).
        device: torch device.
        seed: seeds the decoder's initialisation and the ray batches.
        use_depth: train on the dataset's depth images where it has some.
        metres_per_unit: the dataset's scale, recorded in the model.
    """

    def __init__(
        self,
        dataset,
        out: Path,
        config: TrainerConfig,
        model_kind: str,
        device: torch.device,
        seed: int,
        use_depth: bool,
        metres_per_unit: float | None,
    ):
        self.dataset, self.out, self.device, self.seed = dataset, out, device, seed
        self.started = time.perf_counter()
        self.train_views = np.asarray(dataset.train_indices, dtype=np.int64)
        self.alpha = has_alpha(dataset.images[self.train_views])
        self.has_depth = (
            use_depth and dataset.depths is not None and bool((dataset.depths > 0).any())
        )
        self.model_kind = model_kind
        self.metres_per_unit = metres_per_unit
        self.checkpoint_path = out / CHECKPOINT_NAME
        self.resumed = self.checkpoint_path.is_file()
        if self.resumed:
            self._resume(config)
        else:
            self._start(config)
        self._training_rays()

    # ------------------------------------------------------------------ set-up or resume
    def _resume(self, config: TrainerConfig) -> None:
        state, meta = read_checkpoint(self.checkpoint_path)
        saved = TrainerConfig.from_dict(meta["config"])
        self.config = TrainerConfig.from_dict({**saved.to_dict(), "iterations": config.iterations})
        self.field = build_field(state, self.config, self.device)
        self.background = build_background(state, self.field, self.config)
        self.silhouette = state["silhouette"].to(self.device)
        self.optimizer = _make_optimizer(self.field, self.config, self.background)
        self.optimizer.load_state_dict(state["optimizer"])
        self.step, self.stage = int(meta["step"]), int(meta["stage"])
        self.history = meta["history"]
        self.elapsed_before = float(meta.get("train_seconds", 0.0))
        if self.metres_per_unit is None:
            self.metres_per_unit = meta.get("metres_per_unit")

    def _start(self, config: TrainerConfig) -> None:
        dataset, views = self.dataset, self.train_views
        self.config = config
        torch.manual_seed(self.seed)
        if self.alpha:
            bounds = scene_bounds(dataset, views, config.sampling.carve_resolution)
            lower, upper = bounds.lower, bounds.upper
            mask_shape = grid_shape_for(lower, upper, config.field.num_voxels_final // 8)
            carved = carve_occupancy(dataset, views, lower, upper, mask_shape)
        elif self.model_kind == "scene":
            lower, upper, carved = scene_region(dataset, views, config)
        else:
            lower, upper, carved = visible_region(dataset, views, config)
        field = VoxelRadianceField(lower, upper, config.field)
        self.silhouette = torch.as_tensor(carved).to(self.device)
        field.occupancy = torch.as_tensor(carved).clone()
        self.field = field.to(self.device)
        self.background = None
        if self.model_kind != "colour":
            centre = (lower + upper) / 2
            radius = float(np.linalg.norm(dataset.camera_to_world[:, :3, 3] - centre, axis=1).max())
            self.background = make_background(self.field, config, self.model_kind, radius)
            # The field and the background start at the images' mean colour. Otherwise the
            # first steps' density gradient has the sign of which of the two untrained colours
            # is nearer the room's, everywhere at once, and Adam moves every voxel by the full
            # rate: the field can turn opaque over the whole visible region within a few
            # dozen steps (a blob painted with the room).
            start = dataset.images[views, :, :, :3].reshape(-1, 3).mean(axis=0)
            self.field.start_colour(start)
            self.background.start_colour(start)
        self.optimizer = _make_optimizer(self.field, config, self.background)
        self.step, self.stage, self.history, self.elapsed_before = 0, 0, [], 0.0

    def _training_rays(self) -> None:
        """Every training pixel's ray and target, and what the checkpoint keeps of the views."""
        dataset, views, device = self.dataset, self.train_views, self.device
        self.masks = torch.as_tensor(dataset.images[views, :, :, 3] > 0.5) if self.alpha else None
        self.coverage_masks = None  # every view's, held-out ones too: what the hull covers
        if getattr(dataset, "coverage_masks", None) is not None:
            self.coverage_masks = torch.as_tensor(np.asarray(dataset.coverage_masks, bool))
        self.depths = None
        if self.has_depth:
            self.depths = torch.as_tensor(dataset.depths[views], dtype=torch.float32)
        self.photos = None
        if not self.alpha:  # what extraction's photo-consistency check reads
            colours = np.clip(dataset.images[views, :, :, :3], 0.0, 1.0) * 255.0
            self.photos = torch.as_tensor(np.round(colours).astype(np.uint8))
        origins, directions, z_scale = all_camera_rays(dataset, views)
        targets = target_colours(dataset.images[views], self.config.background, self.alpha)

        def as_tensor(values):
            return torch.as_tensor(np.asarray(values, np.float32), device=device)

        self.origins, self.directions = as_tensor(origins), as_tensor(directions)
        self.z_scale, self.targets = as_tensor(z_scale), as_tensor(targets.reshape(-1, 3))
        self.alphas = as_tensor(dataset.images[views, :, :, 3].reshape(-1))
        self.depth_targets = None
        if self.depths is not None:
            self.depth_targets = self.depths.reshape(-1).to(device)
        if self.background is None:
            t_near, t_far = intersect_box(
                self.origins, self.directions, self.field.lower, self.field.upper
            )
            self.useful = torch.nonzero(t_far > t_near).squeeze(-1)
        else:  # every pixel sees something: the field or the background
            self.useful = torch.arange(self.origins.shape[0], device=device)
        self.edge_rays, self.edge_count = None, 0
        if self.masks is not None:
            edges = edge_pixels(self.masks.numpy())
            if edges.size:
                self.edge_rays = torch.as_tensor(edges, device=device)
                self.edge_count = int(round(self.config.edge_ray_fraction * self.rays_per_batch))

    @property
    def rays_per_batch(self) -> int:
        """Rays per optimisation step."""
        return self.config.rays_per_batch

    # ------------------------------------------------------------------------ one step
    def _schedule(self) -> None:
        """Coarse-to-fine growth, occupancy refreshes and the learning-rate decay."""
        config = self.config
        if self.stage < len(config.growth_iterations):
            if self.step >= config.growth_iterations[self.stage]:
                self.stage += 1
                self.field.grow(_voxels_at(config, self.stage))
                self.optimizer = _make_optimizer(self.field, config, self.background)
        if self.step in config.occupancy_update_iterations and self.step > 0:
            self.field.update_occupancy(config.sampling.occupancy_threshold, self.silhouette)
        _set_learning_rates(self.optimizer, config, self.step)

    def _batch(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The step's rays (indices into the training pixels) and their sample jitter."""
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + self.step)
        pick = torch.randint(
            0, self.useful.numel(), (self.rays_per_batch - self.edge_count,), generator=generator
        )
        offsets = torch.rand(self.rays_per_batch, generator=generator).to(self.device)
        batch = self.useful[pick.to(self.device)]
        if self.edge_count:
            edge = torch.randint(0, self.edge_rays.numel(), (self.edge_count,), generator=generator)
            batch = torch.cat([batch, self.edge_rays[edge.to(self.device)]])
        return batch, offsets

    def train_iteration(self) -> dict[str, float]:
        """One optimisation step; returns its loss and batch PSNR."""
        self._schedule()
        batch, offsets = self._batch()
        origins, directions = self.origins[batch], self.directions[batch]
        shell_weights = shell_distances = None
        if isinstance(self.background, ShellBackground):
            behind, shell_weights, shell_distances = self.background.render_with_weights(
                origins, directions
            )
        else:
            behind = background_colours(self.background, self.config, origins, directions, offsets)
        output, samples = render_rays(
            self.field, origins, directions, self.config.sampling, behind, offsets
        )
        rays = RayBatch(
            rgb=self.targets[batch],
            alpha=self.alphas[batch] if self.alpha else None,
            depth=None if self.depth_targets is None else self.depth_targets[batch],
            z_scale=self.z_scale[batch],
        )
        loss, parts = training_loss(output, samples, rays, self.field, self.config.loss, self.step)
        if shell_weights is not None:
            extra, shell_parts = shell_loss(
                self.background, shell_weights, shell_distances, self.config.loss, self.step
            )
            if extra is not None:
                loss = loss + extra
            parts.update(shell_parts)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.step += 1
        figures = {"loss": float(loss.detach()), "psnr": psnr_from_mse(float(parts["rgb"]))}
        if self.step % 10 == 0 or self.step == self.config.iterations:
            self.history.append({"step": self.step, **figures})
        return figures

    # ---------------------------------------------------------------------- checkpoints
    @property
    def train_seconds(self) -> float:
        """Training time so far, over every resumption."""
        return self.elapsed_before + time.perf_counter() - self.started

    def _meta(self, extra: dict | None) -> str:
        dataset = self.dataset
        meta = {
            "step": self.step,
            "stage": self.stage,
            "config": self.config.to_dict(),
            "history": self.history,
            "seed": self.seed,
            "use_depth": self.has_depth,
            "has_alpha": self.alpha,
            "cameras": camera_record(dataset, self.train_views),
            "coverage_cameras": None
            if self.coverage_masks is None
            else camera_record(dataset, np.arange(len(self.coverage_masks))),
            "ground_truth_mesh": str(dataset.ground_truth_mesh)
            if dataset.ground_truth_mesh
            else None,
            "dataset_source": str(dataset.source),
            "train_seconds": self.train_seconds,
            "metres_per_unit": self.metres_per_unit,
            **(extra or {}),
        }
        return json.dumps(meta)

    def save_checkpoint(self, extra: dict | None = None) -> None:
        """Writes ``checkpoint.pt`` atomically (``extra``: more ``meta`` keys)."""
        state = {
            "format": CHECKPOINT_FORMAT,
            "meta": self._meta(extra),
            "lower": self.field.lower.cpu(),
            "upper": self.field.upper.cpu(),
            "field": {k: v.detach().cpu() for k, v in self.field.state_dict().items()},
            "silhouette": self.silhouette.cpu(),
            "optimizer": self.optimizer.state_dict(),
        }
        if self.background is not None:
            state["background"] = {
                k: v.detach().cpu() for k, v in self.background.state_dict().items()
            }
        tensors = (("masks", self.masks), ("depths", self.depths))
        for key, value in (*tensors, ("coverage_masks", self.coverage_masks)):
            if value is not None:
                state[key] = value
        if self.photos is not None:
            state["images"] = self.photos
        atomic_save(self.checkpoint_path, lambda temporary: torch.save(state, temporary))
