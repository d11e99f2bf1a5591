"""Data: cameras and lens models, the dataset formats read and written, poses from photos
(structure from motion), and the object folder that extraction writes."""
