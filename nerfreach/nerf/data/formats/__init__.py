"""Dataset formats: :mod:`.nerfstudio` (reader; instant-ngp's transforms.json too, with
:mod:`.extras` for sparse points and instant-ngp's scene keys) and :mod:`.nerfstudio_writer`,
:mod:`.blender`, :mod:`.colmap` and :mod:`.llff` (readers), and :mod:`.base` (the in-memory
:class:`~nerfreach.nerf.data.formats.base.CameraDataset`, shared checks)."""
