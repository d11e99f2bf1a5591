# Clutter 100: 100 small random cuboids (0.1-0.3 m) around a 0.2 m box robot (issue 7,
# hard scene).
#
# The arena is a 4.2 m cube, so the obstacle density (about 1.35 cuboids per m^3) is that of
# clutter1000 in the 9 m cube; start and goal are opposite corners of the free box.
name: clutter100
seed: 0
arena:
  lower: [-0.3, -0.3, -0.3]
  upper: [3.9, 3.9, 3.9]
start:
  position: [0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
goal:
  kind: point
  position: [3.6, 3.6, 3.6]
  tolerance: 0.2
body:
  kind: box
  size: [0.2, 0.2, 0.2]
obstacles: []
random_obstacles:
  count: 100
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
duration_s: 20.0
goal_tolerance_m: 0.05
reach_lookahead_s: 0.5
