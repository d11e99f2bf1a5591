"""nerfreach.nerf: object geometry from radiance fields.

Subpackages, one concept each:

- :mod:`nerfreach.nerf.data`: cameras and lens models, the dataset formats
  (``load_dataset``), poses from photos, the object folder (``load_object_folder``).
- :mod:`nerfreach.nerf.fields`: the voxel radiance field, the backgrounds behind it, the
  regions it may fill at the start.
- :mod:`nerfreach.nerf.rendering`: camera rays, ray marching, volume compositing.
- :mod:`nerfreach.nerf.training`: losses, one run's step (``TrainingRun``), the loop
  (``train_model``), checkpoints, held-out evaluation.
- :mod:`nerfreach.nerf.extraction`: point cloud, crop, hull and its checks
  (``extract_object``, ``hull_from_point_cloud``, ``hull_from_splats``).
- :mod:`nerfreach.nerf.capture`: built-in objects, camera placement, rooms and supports.
- :mod:`nerfreach.nerf.config` (the typed settings) and :mod:`nerfreach.nerf.figures`.

The main names are importable from here (``from nerfreach.nerf import train_model``). They
are loaded on first use, so that reading the built-in objects never loads torch or open3d.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "CameraDataset": "nerfreach.nerf.data.dataset",
    "Cameras": "nerfreach.nerf.data.cameras",
    "CropBox": "nerfreach.nerf.extraction.crop",
    "ExtractConfig": "nerfreach.nerf.config",
    "FieldConfig": "nerfreach.nerf.config",
    "LossConfig": "nerfreach.nerf.config",
    "OBJECTS": "nerfreach.nerf.capture.objects",
    "ObjectFolder": "nerfreach.nerf.data.object_folder",
    "SamplingConfig": "nerfreach.nerf.config",
    "SplatSettings": "nerfreach.nerf.extraction.splats",
    "TrainedModel": "nerfreach.nerf.training.checkpoint",
    "TrainerConfig": "nerfreach.nerf.config",
    "TrainingRun": "nerfreach.nerf.training.run",
    "VoxelRadianceField": "nerfreach.nerf.fields.voxel",
    "estimate_poses": "nerfreach.nerf.data.poses",
    "extract_object": "nerfreach.nerf.extraction.extract",
    "hull_from_point_cloud": "nerfreach.nerf.extraction.extract",
    "hull_from_splats": "nerfreach.nerf.extraction.extract",
    "load_dataset": "nerfreach.nerf.data.dataset",
    "load_mesh": "nerfreach.nerf.capture.objects",
    "load_model": "nerfreach.nerf.training.checkpoint",
    "load_object_folder": "nerfreach.nerf.data.object_folder",
    "read_ply": "nerfreach.nerf.extraction.point_cloud",
    "train_model": "nerfreach.nerf.training.loop",
    "write_object": "nerfreach.nerf.capture.objects",
}

__all__ = [
    "CameraDataset",
    "Cameras",
    "CropBox",
    "ExtractConfig",
    "FieldConfig",
    "LossConfig",
    "OBJECTS",
    "ObjectFolder",
    "SamplingConfig",
    "SplatSettings",
    "TrainedModel",
    "TrainerConfig",
    "TrainingRun",
    "VoxelRadianceField",
    "estimate_poses",
    "extract_object",
    "hull_from_point_cloud",
    "hull_from_splats",
    "load_dataset",
    "load_mesh",
    "load_model",
    "load_object_folder",
    "read_ply",
    "train_model",
    "write_object",
]

if TYPE_CHECKING:
    from nerfreach.nerf.capture.objects import OBJECTS, load_mesh, write_object
    from nerfreach.nerf.config import (
        ExtractConfig,
        FieldConfig,
        LossConfig,
        SamplingConfig,
        TrainerConfig,
    )
    from nerfreach.nerf.data.cameras import Cameras
    from nerfreach.nerf.data.dataset import CameraDataset, load_dataset
    from nerfreach.nerf.data.object_folder import ObjectFolder, load_object_folder
    from nerfreach.nerf.data.poses import estimate_poses
    from nerfreach.nerf.extraction.crop import CropBox
    from nerfreach.nerf.extraction.extract import (
        extract_object,
        hull_from_point_cloud,
        hull_from_splats,
    )
    from nerfreach.nerf.extraction.point_cloud import read_ply
    from nerfreach.nerf.extraction.splats import SplatSettings
    from nerfreach.nerf.fields.voxel import VoxelRadianceField
    from nerfreach.nerf.training.checkpoint import TrainedModel, load_model
    from nerfreach.nerf.training.loop import train_model
    from nerfreach.nerf.training.run import TrainingRun


def __getattr__(name: str) -> Any:
    """Imports the module of an exported name on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
