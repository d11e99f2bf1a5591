# Slalom: three walls across the arena with 1 m slots at alternating sides (issue 7, hard
# scene).
#
# Each wall is normal to x, 0.2 m thick, floor to ceiling; its slot is open to one side of
# the arena (y in [0.5, 1.5], then [-1.5, -0.5], then [0.5, 1.5]), so the robot weaves
# left, right, left between start and goal on the centre line.
name: slalom
seed: 0
arena:
  lower: [-0.5, -1.5, 0.0]
  upper: [9.5, 1.5, 2.0]
start:
  position: [0.5, 0.0, 1.0]
  velocity: [0.0, 0.0, 0.0]
goal:
  kind: point
  position: [8.5, 0.0, 1.0]
  tolerance: 0.25
body:
  kind: builtin
  name: quadrotor
obstacles: []
# Openings in (u, v) = (y, z); each reaches past the arena's side and over its full height.
walls:
  - {axis: x, position: 2.5, thickness: 0.2, openings: [{center: [1.25, 1.0], size: [1.5, 3.0]}]}
  - {axis: x, position: 4.75, thickness: 0.2, openings: [{center: [-1.25, 1.0], size: [1.5, 3.0]}]}
  - {axis: x, position: 7.0, thickness: 0.2, openings: [{center: [1.25, 1.0], size: [1.5, 3.0]}]}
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
duration_s: 30.0
goal_tolerance_m: 0.05
reach_lookahead_s: 0.5
