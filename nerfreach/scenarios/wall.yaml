# Wall: a local minimum for the receding-horizon MPC (DESIGN §6, last bullet).
#
# A wall 0.5 m thick across the whole 8 m arena (x in [3.5, 4]) leaves one 2 m wide slot
# along the side y in [6.5, 8.5]. The goal is straight behind the wall from the start, so the
# plain MPC's objective pulls the robot into the wall, where it stalls (the point of the
# wall nearest the goal is a local minimum of the distance); with `mpc.global_guide: true`
# the MPC tracks a path through the slot found by Iris regions and GcsTrajectoryOptimization
# (nerfreach.planning.paths.guide) and reaches the goal.
name: wall
seed: 0
arena:
  lower: [-0.5, -0.5, -0.5]
  upper: [8.5, 8.5, 8.5]
start:
  position: [1.0, 2.0, 4.0]
  velocity: [0.0, 0.0, 0.0]
goal:
  kind: point
  position: [7.0, 2.0, 4.0]
  tolerance: 0.25
body:
  kind: builtin
  name: quadrotor
# One box from the arena's y = -0.5 side to y = 6.5, over the arena's full height.
obstacles:
  - {kind: box, size: [0.5, 7.0, 9.0], position: [3.75, 3.0, 4.0]}
random_obstacles:
  count: 0
dynamics:
  max_acceleration: 2.0
  max_speed: 2.0
  actuation_error: 0.05
  estimation_error_position: 0.01
  estimation_error_velocity: 0.01
# The paper's form of the MPC: one separating facet per obstacle and step (DESIGN §6).
mpc:
  mode: facets
  horizon: 20
  control_period_s: 0.1
  goal_weight: 10.0
  running_goal_weight: 0.1
  input_weight: 0.05
  global_guide: false
duration_s: 30.0
goal_tolerance_m: 0.05
reach_lookahead_s: 0.5
