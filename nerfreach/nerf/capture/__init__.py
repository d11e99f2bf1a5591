"""Capture: built-in objects, where the cameras go, the room and the supports an object rests
on (the Drake rendering lives in :mod:`nerfreach.diagrams.capture`)."""
