"""Fields: the voxel radiance field, the backgrounds behind it (one protocol, two models), and
the regions a field may fill at the start of training (visual hull, scene, visible region)."""
