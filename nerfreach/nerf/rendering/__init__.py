"""Rendering: camera rays, ray marching with empty-space skipping, and volume compositing."""
