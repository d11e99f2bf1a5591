# Forest: 24 thin full-height pillars between start and goal (issue 7, hard scene).
#
# Pillars 0.3 m square from floor to ceiling, centres at least 1.25 m apart (seeded draw in
# the rectangle x in [1.5, 9.5], y in [-0.5, 7.5]), so nothing passes above or below them;
# the quadrotor (0.48 m across) fits between any two with room to spare. About two pillars
# stand on the straight line from start to goal, where the plain MPC stalls.
name: forest
seed: 0
arena:
  lower: [-0.5, -0.5, 0.0]
  upper: [11.5, 7.5, 2.0]
start:
  position: [0.3, 3.5, 1.0]
  velocity: [0.0, 0.0, 0.0]
goal:
  kind: point
  position: [10.5, 3.5, 1.0]
  tolerance: 0.25
body:
  kind: builtin
  name: quadrotor
obstacles: []
pillars:
  count: 24
  side: 0.3
  height: 0.0          # 0: the arena's full height
  lower: [1.5, -0.5]
  upper: [9.5, 7.5]
  min_spacing: 1.25
  clearance: 0.3
  max_tries: 20000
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
