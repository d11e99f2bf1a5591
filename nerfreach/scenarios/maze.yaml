# Maze: a serpentine of three full-height walls under a low ceiling (issue 7, hard scene).
#
# Walls normal to y at y = 1.35, 2.7 and 4.05 leave 1.2 m gaps at alternating ends
# (x > 3.8, then x < 1.2, then x > 3.8), so the route from the bottom-left corridor to the
# top-left one turns six times. The ceiling at 1 m keeps the robot from flying over.
name: maze
seed: 0
arena:
  lower: [0.0, 0.0, 0.0]
  upper: [5.0, 5.4, 1.0]
start:
  position: [0.6, 0.6, 0.5]
  velocity: [0.0, 0.0, 0.0]
goal:
  kind: point
  position: [0.6, 4.8, 0.5]
  tolerance: 0.2
body:
  kind: builtin
  name: quadrotor
obstacles: []
# Openings in (u, v) = (x, z); each reaches past the arena's side and over its full height.
walls:
  - {axis: y, position: 1.35, thickness: 0.2, openings: [{center: [4.6, 0.5], size: [1.6, 2.0]}]}
  - {axis: y, position: 2.7, thickness: 0.2, openings: [{center: [0.4, 0.5], size: [1.6, 2.0]}]}
  - {axis: y, position: 4.05, thickness: 0.2, openings: [{center: [4.6, 0.5], size: [1.6, 2.0]}]}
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
duration_s: 40.0
goal_tolerance_m: 0.05
reach_lookahead_s: 0.5
