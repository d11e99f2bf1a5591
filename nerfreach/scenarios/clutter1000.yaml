# Clutter 1000: 1000 small random cuboids (0.1-0.3 m) around a 0.2 m box robot (issue 7,
# hard scene): the obstacle count at which the per-obstacle facet QP becomes slow.
#
# The S1/S2 arena (the 8 m cube enlarged by 0.5 m), start (0, 0, 0), goal (7.5, 7.5, 7.5).
name: clutter1000
seed: 0
arena:
  lower: [-0.5, -0.5, -0.5]
  upper: [8.5, 8.5, 8.5]
start:
  position: [0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
goal:
  kind: point
  position: [7.5, 7.5, 7.5]
  tolerance: 0.25
body:
  kind: box
  size: [0.2, 0.2, 0.2]
obstacles: []
random_obstacles:
  count: 1000
  min_size: [0.1, 0.1, 0.1]
  max_size: [0.3, 0.3, 0.3]
  clearance: 0.3
  max_tries: 100000
dynamics: {max_acceleration: 2.0, max_speed: 2.0, actuation_error: 0.05,
           estimation_error_position: 0.01, estimation_error_velocity: 0.01}
mpc:
  horizon: 20
  control_period_s: 0.1
  mode: corridor
  route_resolution: 0.1
  corridor_max_regions: 64
duration_s: 40.0
goal_tolerance_m: 0.05
reach_lookahead_s: 0.5
