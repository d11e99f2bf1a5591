"""Training a radiance field on a dataset: the settings checked, the loop over steps, the report.

``train_model(dataset, out)`` writes into ``out``:

- ``checkpoint.pt`` (:mod:`nerfreach.nerf.training.checkpoint`), written atomically every
  ``checkpoint_every`` steps and at the end; an existing one is resumed;
- ``cameras.json``: the training cameras (what extraction re-renders from);
- ``train_metrics.json``: held-out PSNR and the run's figures;
- ``held_out_views.png`` (held-out views beside their renderings), ``training_curve.png``.

A held-out PSNR below ``min_held_out_psnr`` is reported in one line and flagged (``failed``)
in the metrics. Each step is one
:meth:`~nerfreach.nerf.training.run.TrainingRun.train_iteration`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_write_json
from nerfreach.nerf.config import TRAINER_PRESETS, TrainerConfig
from nerfreach.nerf.fields.regions import has_alpha
from nerfreach.nerf.training.checkpoint import camera_record, resolve_device
from nerfreach.nerf.training.evaluation import evaluate_held_out
from nerfreach.nerf.training.run import TrainingRun

__all__ = ["MODEL_KINDS", "train_model"]

MODEL_KINDS = ("auto", "colour", "scene", "grid", "shells")
"""The values of ``TrainerConfig.background_model``."""


def _load_dataset_argument(dataset):
    if isinstance(dataset, (str, Path)):
        from nerfreach.nerf.data.dataset import load_dataset

        return load_dataset(dataset)
    return dataset


def _check_scale(metres_per_unit: float | None) -> float | None:
    if metres_per_unit is None:
        return None
    value = float(metres_per_unit)
    if not (np.isfinite(value) and value > 0):
        raise NerfreachError(f"metres_per_unit: expected a positive number, got {metres_per_unit}")
    return value


def _settings(config: TrainerConfig, max_iterations: int | None) -> TrainerConfig:
    """``config`` with the iteration override, checked."""
    if max_iterations is not None:
        if int(max_iterations) < 0:
            raise NerfreachError(f"max_iterations: expected >= 0, got {max_iterations}")
        config = TrainerConfig.from_dict({**config.to_dict(), "iterations": int(max_iterations)})
    if not 0.0 <= config.edge_ray_fraction <= 1.0:
        raise NerfreachError(
            f"edge_ray_fraction: expected a fraction in [0, 1], got {config.edge_ray_fraction}"
        )
    if config.background_model not in MODEL_KINDS:
        raise NerfreachError(
            f"background_model: expected one of {', '.join(MODEL_KINDS)},"
            f" got {config.background_model!r}"
        )
    return config


def _model_kind(config: TrainerConfig, alpha: bool, progress: bool) -> str:
    """The resolved ``background_model``: ``auto`` chooses from the data and says which."""
    if config.background_model != "auto":
        return config.background_model
    if progress:
        chosen = (
            "the images carry alpha or masks: the object alone, before the known colour"
            if alpha
            else "no alpha: the scene model (the field holds the room near the object, a "
            "contracted grid what lies beyond)"
        )
        print(f"train: {chosen}", file=sys.stderr)
    return "colour" if alpha else "scene"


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

    out = Path(out)
    torch_device = resolve_device(device)
    preset_schedule = config is None and max_iterations is None
    config = _settings(config or TrainerConfig.preset(preset), max_iterations)
    metres_per_unit = _check_scale(metres_per_unit)
    dataset = _load_dataset_argument(dataset)
    train_views = np.asarray(dataset.train_indices, dtype=np.int64)
    if train_views.size == 0:
        raise NerfreachError(f"dataset {dataset.source}: no training views")
    alpha = has_alpha(dataset.images[train_views])
    model_kind = _model_kind(config, alpha, progress)
    if preset_schedule and not alpha and config.unbounded_iteration_factor != 1.0:
        config = config.scaled_schedule(config.unbounded_iteration_factor)
        print(
            f"train: images without alpha: {config.iterations} iterations "
            f"({config.unbounded_iteration_factor:g} x the preset's)",
            file=sys.stderr,
        )
    out.mkdir(parents=True, exist_ok=True)
    run = TrainingRun(
        dataset, out, config, model_kind, torch_device, seed, use_depth, metres_per_unit
    )
    config = run.config
    bar = tqdm(
        total=config.iterations,
        initial=min(run.step, config.iterations),
        disable=not progress,
        desc="train",
        unit="it",
        dynamic_ncols=True,
    )
    try:
        while run.step < config.iterations:
            figures = run.train_iteration()
            if run.step % 10 == 0:
                bar.set_postfix(loss=f"{figures['loss']:.4f}", psnr=f"{figures['psnr']:.1f}")
            bar.update(1)
            if run.step % config.checkpoint_every == 0 and run.step < config.iterations:
                run.save_checkpoint()
    finally:
        bar.close()
    run.save_checkpoint()
    train_seconds = run.train_seconds
    return _evaluate_and_report(run, preset, train_seconds)


def _evaluate_and_report(run: TrainingRun, preset: str, train_seconds: float) -> dict:
    """Renders the held-out views, writes the pictures and ``train_metrics.json``."""
    from nerfreach.nerf import figures

    config, out, field = run.config, run.out, run.field
    held_out = evaluate_held_out(field, run.dataset, config, run.device, run.background, run.alpha)
    atomic_write_json(out / "cameras.json", camera_record(run.dataset, run.train_views))
    pictures = {
        "held_out_views": str(
            figures.save_view_comparison(
                held_out.truth, held_out.rendered, out / "held_out_views.png"
            )
        ),
        "training_curve": str(figures.save_training_curve(run.history, out / "training_curve.png")),
    }
    failed = held_out.psnr < config.min_held_out_psnr
    summary = {
        "model": str(out),
        "checkpoint": str(run.checkpoint_path),
        "step": run.step,
        "resumed": run.resumed,
        "preset": preset,
        "use_depth": run.has_depth,
        "has_alpha": run.alpha,
        "background_model": run.model_kind,
        "device": str(run.device),
        "seed": run.seed,
        "held_out_psnr": held_out.psnr,
        "held_out_psnr_per_view": held_out.per_view,
        "held_out_views": held_out.views.tolist(),
        "held_out_resolution": [int(run.dataset.width), int(run.dataset.height)],
        "evaluation_seconds": held_out.seconds,
        "min_held_out_psnr": config.min_held_out_psnr,
        "failed": failed,
        "final_train_psnr": run.history[-1]["psnr"] if run.history else None,
        "grid_shape": list(field.grid_shape),
        "voxel_size_m": field.voxel_size,
        "scene_lower": field.lower.cpu().tolist(),
        "scene_upper": field.upper.cpu().tolist(),
        "metres_per_unit": run.metres_per_unit,
        "train_seconds": train_seconds,
        "pictures": pictures,
    }
    if failed:
        message = (
            f"FAILED RUN: held-out PSNR {held_out.psnr:.1f} dB < {config.min_held_out_psnr:.0f}"
            " dB: the field does not reproduce the held-out views"
            f" (see {pictures['held_out_views']})"
        )
        print(f"warning: {message}", file=sys.stderr)
        summary["warning"] = message
    run.save_checkpoint({"held_out_psnr": held_out.psnr, "failed": failed})
    atomic_write_json(out / "train_metrics.json", summary)
    return summary
