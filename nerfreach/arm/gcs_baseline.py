"""The open-loop baseline in joint space: a GCS path through the regions, played blind.

Drake's ``GcsTrajectoryOptimization`` (order 1: a polyline with one segment per region)
finds the shortest path from the current configuration to the goal through the same
certified regions the MPC uses. Each segment is then driven rest to rest with a discrete
bang-coast-bang profile along it (inputs inside U ⊖ W, speeds within v_max per joint), and
the inputs are applied without feedback: the actuation error W makes the arm drift off the
path, which the certified trajectory check then measures.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry.optimization import GraphOfConvexSetsOptions, HPolyhedron, Point
from pydrake.planning import GcsTrajectoryOptimization

from nerfreach.planning.paths.gcs_open_loop import rest_to_rest_inputs

__all__ = ["gcs_corners", "play_gcs_open_loop"]


def gcs_corners(regions, start: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
    """The corners of GCS's shortest polyline from ``start`` to ``goal`` (None: no path)."""
    n = len(start)
    gcs = GcsTrajectoryOptimization(n)
    sets = [HPolyhedron(F, g) for F, g in regions]
    main = gcs.AddRegions(sets, order=1, h_min=0.0, h_max=1e3, name="free")
    source = gcs.AddRegions([Point(start)], order=0, name="start")
    target = gcs.AddRegions([Point(goal)], order=0, name="goal")
    gcs.AddEdges(source, main)
    gcs.AddEdges(main, target)
    gcs.AddPathLengthCost()
    options = GraphOfConvexSetsOptions()
    options.max_rounded_paths = 5
    trajectory, result = gcs.SolvePath(source, target, options)
    if not result.is_success():
        return None
    corners = [start]
    for index in range(trajectory.get_number_of_segments()):
        segment = trajectory.segment(index)
        corners.append(segment.value(segment.end_time()).reshape(-1))
    corners.append(goal)
    points = np.array(corners)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])
    return points[keep]


def play_gcs_open_loop(plant, regions, goal: np.ndarray, scene, leg) -> None:
    """Plans the GCS polyline from the estimate and applies its inputs open loop."""
    q_hat, _ = plant.estimate()
    corners = gcs_corners(regions, q_hat, goal)
    if corners is None:
        leg.status = "GCS found no path"
        return
    h = scene.mpc.control_period_s
    nominal = scene.dynamics.max_acceleration - scene.dynamics.actuation_error
    inputs = rest_to_rest_inputs(corners, nominal, scene.dynamics.max_speed, h)
    started = plant.t
    for u in inputs:
        plant.apply(u, h)
    leg.time_s = plant.t - started
    leg.reached = bool(np.max(np.abs(plant.q - goal)) <= scene.goal_tolerance)
    leg.status = "reached" if leg.reached else "open loop ended off the goal"
