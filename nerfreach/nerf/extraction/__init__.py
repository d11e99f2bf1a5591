"""Extraction: from a trained field, a point cloud or a splat PLY to a safe convex hull of the
object: the cloud, the crop (object and scene), the hull and its margin, and the checks
(silhouette, photo consistency, ground-truth quality)."""
