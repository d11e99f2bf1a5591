"""nerfreach.nerf: object geometry from radiance fields.

Modules (import them directly; this package imports nothing eagerly, so that reading the
built-in objects never loads torch or open3d):

- :mod:`nerfreach.nerf.objects`: procedural coloured meshes (``OBJECTS``), OBJ export.
- :mod:`nerfreach.nerf.capture`: render a mesh from a sphere of cameras into a dataset.
- :mod:`nerfreach.nerf.dataset`: ``CameraDataset``, nerfstudio and Blender readers, writer.
- the radiance field, trainer and extraction (``field``, ``trainer``, ``extract``, ...).
"""
