# No route: the goal is sealed off by a wall across the whole arena (issue 7, hard scene).
#
# The scenario is well posed (start and goal are free) but no path exists: the planner must
# say so ("no route") and hold the robot safely, never crash or collide.
name: noroute
seed: 0
arena:
  lower: [-0.5, -1.5, -1.5]
  upper: [6.5, 1.5, 1.5]
start:
  position: [0.5, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0]
goal:
  kind: point
  position: [5.5, 0.0, 0.0]
  tolerance: 0.25
body:
  kind: box
  size: [0.2, 0.2, 0.2]
obstacles: []
walls:
  - {axis: x, position: 3.0, thickness: 0.2, openings: []}
random_obstacles:
  count: 0
dynamics: {max_acceleration: 2.0, max_speed: 2.0, actuation_error: 0.05,
           estimation_error_position: 0.01, estimation_error_velocity: 0.01}
mpc:
  horizon: 20
  control_period_s: 0.1
  mode: corridor
  route_resolution: 0.1
  corridor_max_regions: 64
duration_s: 10.0
goal_tolerance_m: 0.05
reach_lookahead_s: 0.5
