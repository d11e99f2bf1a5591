"""Dataset formats: :mod:`.nerfstudio` (reader and writer; instant-ngp's transforms.json too,
with :mod:`.extras` for sparse points and instant-ngp's scene keys), :mod:`.blender`,
:mod:`.colmap` and :mod:`.llff` (readers), and :mod:`.base` (the in-memory
:class:`~nerfreach.nerf.formats.base.CameraDataset`, shared checks)."""
