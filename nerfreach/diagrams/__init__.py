"""Builders that wire the systems into Drake diagrams.

- :mod:`nerfreach.diagrams.navigation`: the safe-navigation diagram
  (``build_navigation_diagram``; runs and run folders are :mod:`nerfreach.runs`).
- :mod:`nerfreach.diagrams.open_loop`: the open-loop baseline (a fixed input schedule, the
  same plant and actuation error; campaigns' ``gcs_open_loop`` variant).
- :mod:`nerfreach.diagrams.capture`: the camera rig that renders a mesh for NeRF training.

The submodules are imported on demand (``from nerfreach.diagrams.navigation import
build_navigation_diagram``), so capturing does not load the planner and navigating does not
load the renderer.
"""

__all__ = ["capture", "navigation", "open_loop"]
