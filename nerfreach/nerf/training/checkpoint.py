"""A trained model on disk: the checkpoint format, loading, and what extraction reads.

A checkpoint holds tensors (field, background, optimiser; the training views' masks and
depth, or their colours where the images carry no alpha) and one JSON string (``meta``) with
the settings, step, history and training cameras. It is read with
``torch.load(weights_only=True)``: a checkpoint carrying any other pickled object is refused,
so opening a shared model cannot run code.
"""

from __future__ import annotations

import json
import pickle
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from nerfreach.errors import NerfreachError
from nerfreach.nerf.config import TrainerConfig
from nerfreach.nerf.data.cameras import Cameras, cameras_of
from nerfreach.nerf.fields.background import BackgroundField, ShellBackground
from nerfreach.nerf.fields.voxel import VoxelRadianceField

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


def camera_record(dataset, indices: np.ndarray) -> dict:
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
    coverage_masks: np.ndarray | None = None
    """(N, H, W) bool: every view's coverage mask (held-out views too), where the dataset
    gives masks (:attr:`~nerfreach.nerf.formats.base.CameraDataset.coverage_masks`)."""
    coverage_cameras: Cameras | None = None
    """The cameras of those N views."""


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


def build_field(state: dict, config: TrainerConfig, device: torch.device) -> VoxelRadianceField:
    field = VoxelRadianceField(state["lower"].numpy(), state["upper"].numpy(), config.field)
    field.density = nn.Parameter(state["field"]["density"].clone())
    field.features = nn.Parameter(state["field"]["features"].clone())
    field.occupancy = state["field"]["occupancy"].clone()
    field.load_state_dict(state["field"])
    return field.to(device)


def make_background(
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


def build_background(state: dict, field, config: TrainerConfig):
    if "background" not in state:
        return None
    kind = "shells" if "opacity" in state["background"] else "grid"
    background = make_background(field, config, kind)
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
        field = build_field(state, config, resolve_device(device))
        background = build_background(state, field, config)
        cameras = Cameras.from_record(meta["cameras"])
        coverage_record = meta.get("coverage_cameras")
        coverage_cameras = None if coverage_record is None else Cameras.from_record(coverage_record)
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
        coverage_masks=None
        if state.get("coverage_masks") is None
        else state["coverage_masks"].numpy().astype(bool),
        coverage_cameras=coverage_cameras,
    )
