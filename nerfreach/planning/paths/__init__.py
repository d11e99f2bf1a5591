"""Paths through free space (DESIGN §6b): the grid route (``grid``, ``route``), the corridor of
Iris regions along it (``corridor``), the optional global guide (``guide``,
``guide_tracker``), the GCS open-loop baseline (``gcs_open_loop``) and polylines
(``polyline``).
"""
