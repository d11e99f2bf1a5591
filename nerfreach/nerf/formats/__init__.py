"""Dataset formats: :mod:`.nerfstudio` (reader and writer), :mod:`.blender` (reader), and
:mod:`.base` (the in-memory :class:`~nerfreach.nerf.formats.base.CameraDataset`, shared checks)."""
