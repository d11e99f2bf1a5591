"""Whether a collision-free path from the start to the goal exists (a coarse C-space grid).

Usage::

    from nerfreach.scenarios import path_exists, resolve_scenario

    if not path_exists(resolved):            # resolved = resolve_scenario(...)
        print("no path: the run is not counted against the planner")

The check lays a grid of spacing at most ``resolution`` over Ω ⊖ S (the positions at which
the body is inside the arena). A grid node is free when its lower bound on the distance to
every C-space obstacle C_i = O_i ⊕ (−S), the largest facet slack max_j (a_j^T p − b_j), exceeds
half the spacing plus ``margin``; then the segment to any free 6-neighbour is collision free,
because each of its points is within half the spacing of one of its ends. The start and the
goal's centre are joined to the corners of their grid cells by sampled straight segments.
``True`` is therefore a certificate (a path with clearance ``margin`` exists); ``False``
means none was found at this resolution.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from nerfreach.scenarios.resolve import ResolvedScenario

__all__ = ["path_exists"]


def _lower_bound_distance(points: np.ndarray, regions) -> np.ndarray:
    """(k,) min over regions of the largest facet slack: a lower bound on the distance."""
    bound = np.full(len(points), np.inf)
    for region in regions:
        slack = points @ np.asarray(region.A).T - np.asarray(region.b)
        bound = np.minimum(bound, slack.max(axis=1))
    return bound


def _free_nodes(points: np.ndarray, regions, threshold: float) -> np.ndarray:
    """(k,) whether each point's distance lower bound to every region exceeds ``threshold``.

    Only the points inside a region's bounding box grown by ``threshold`` are tested against
    its facets: the others are farther than ``threshold`` from the box, hence from the region.
    """
    free = np.ones(len(points), dtype=bool)
    for region in regions:
        vertices = np.asarray(region.vertices, dtype=float)
        near = np.all(
            (points >= vertices.min(axis=0) - threshold)
            & (points <= vertices.max(axis=0) + threshold),
            axis=1,
        )
        candidates = np.nonzero(near & free)[0]
        if len(candidates) == 0:
            continue
        slack = points[candidates] @ np.asarray(region.A).T - np.asarray(region.b)
        free[candidates[slack.max(axis=1) <= threshold]] = False
    return free


def _segment_free(start: np.ndarray, end: np.ndarray, regions, margin: float) -> bool:
    """Whether the segment keeps ``margin`` from every region (samples every 1 cm)."""
    step = 0.01
    count = max(2, int(np.ceil(np.linalg.norm(end - start) / step)) + 1)
    fractions = np.linspace(0.0, 1.0, count)[:, None]
    points = start + fractions * (end - start)
    spacing = np.linalg.norm(end - start) / (count - 1)
    return bool(np.all(_lower_bound_distance(points, regions) > margin + spacing / 2.0))


def path_exists(resolved: ResolvedScenario, resolution: float = 0.2, margin: float = 0.0) -> bool:
    """Whether the grid finds a collision-free path for the body from start to goal.

    Args:
        resolved: The scenario.
        resolution: Largest grid spacing, metres.
        margin: Clearance the path must keep from every C-space obstacle, metres.

    Returns:
        True when a path was found (a certificate); False when none was found.
    """
    lower = np.asarray(resolved.free_lower, dtype=float)
    upper = np.asarray(resolved.free_upper, dtype=float)
    counts = np.maximum(2, np.ceil((upper - lower) / resolution).astype(int) + 1)
    axes = [np.linspace(lower[axis], upper[axis], counts[axis]) for axis in range(3)]
    spacing = float(max((upper - lower) / (counts - 1)))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    nodes = grid.reshape(-1, 3)
    regions = resolved.cspace_obstacles()
    free = _free_nodes(nodes, regions, spacing / 2.0 + margin).reshape(grid.shape[:3])

    def cell_corners(point: np.ndarray) -> list[tuple[int, int, int]]:
        index = np.clip(
            np.floor((point - lower) / np.maximum((upper - lower) / (counts - 1), 1e-12)),
            0,
            counts - 2,
        ).astype(int)
        corners = []
        for offset in np.ndindex(2, 2, 2):
            corner = tuple(int(value) for value in index + np.array(offset))
            if free[corner] and _segment_free(point, grid[corner], regions, margin):
                corners.append(corner)
        return corners

    start = resolved.start_position
    start_nodes = cell_corners(start)
    if not start_nodes:
        return False
    goal_vertices = np.asarray(resolved.goal.vertices, dtype=float)
    goal_centre = goal_vertices.mean(axis=0)
    in_goal_box = np.all(
        (nodes >= goal_vertices.min(axis=0)) & (nodes <= goal_vertices.max(axis=0)), axis=1
    )
    candidates = np.nonzero(in_goal_box)[0]
    goal_slack = nodes[candidates] @ np.asarray(resolved.goal.A).T - np.asarray(resolved.goal.b)
    goal_mask = np.zeros(len(nodes), dtype=bool)
    goal_mask[candidates[goal_slack.max(axis=1) <= 0.0]] = True
    goal_mask = goal_mask.reshape(grid.shape[:3]) & free
    inside_arena = np.all((goal_centre >= lower) & (goal_centre <= upper))
    if inside_arena and _lower_bound_distance(goal_centre[None, :], regions)[0] > margin:
        for corner in cell_corners(goal_centre):
            goal_mask[corner] = True
    if _segment_free(start, goal_centre, regions, margin) and inside_arena:
        return True
    labels, _ = ndimage.label(free)
    start_labels = {labels[node] for node in start_nodes} - {0}
    goal_labels = set(np.unique(labels[goal_mask]).tolist()) - {0}
    return bool(start_labels & goal_labels)
