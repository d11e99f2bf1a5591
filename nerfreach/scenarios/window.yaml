# Window: a wall across the arena with one square window 0.27 m wider than the body
# (issue 7, hard scene).
#
# The quadrotor is 0.477 m across in x and y and 0.155 m tall; the window is 0.747 m square,
# centred on the straight line from start to goal, so in C-space the passage is 0.27 m
# wide (in y) and 0.592 m tall. The wall spans the whole arena: the window is the only way.
name: window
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
  kind: builtin
  name: quadrotor
obstacles: []
# Wall normal to x at x = 3 (0.2 m thick); the opening's (u, v) are the world (y, z).
walls:
  - axis: x
    position: 3.0
    thickness: 0.2
    openings:
      - {center: [0.0, 0.0], size: [0.747, 0.747]}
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
duration_s: 20.0
goal_tolerance_m: 0.05
reach_lookahead_s: 0.5
