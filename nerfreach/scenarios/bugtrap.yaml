# Bug trap: the robot starts inside a cup whose open side faces away from the goal (issue 7,
# hard scene).
#
# The cup is five 0.2 m slabs: its bottom at x in [1.0, 1.2] (between the robot and the
# goal), two sides at y = ±1.1, a floor and a ceiling; its inside is x in [-1, 1],
# y in [-1, 1], z in [0.5, 2.0] and it is open towards -x. The goal lies 2.3 m behind the
# bottom: the robot must first fly away from it, out of the cup, and around.
name: bugtrap
seed: 0
arena:
  lower: [-3.0, -2.2, 0.0]
  upper: [4.5, 2.2, 2.7]
start:
  position: [0.5, 0.0, 1.25]
  velocity: [0.0, 0.0, 0.0]
goal:
  kind: point
  position: [3.5, 0.0, 1.25]
  tolerance: 0.25
body:
  kind: builtin
  name: quadrotor
obstacles:
  - {kind: box, size: [0.2, 2.4, 1.9], position: [1.1, 0.0, 1.25]}    # bottom, towards the goal
  - {kind: box, size: [2.0, 0.2, 1.9], position: [0.0, 1.1, 1.25]}    # side +y
  - {kind: box, size: [2.0, 0.2, 1.9], position: [0.0, -1.1, 1.25]}   # side -y
  - {kind: box, size: [2.0, 2.0, 0.2], position: [0.0, 0.0, 0.4]}     # floor
  - {kind: box, size: [2.0, 2.0, 0.2], position: [0.0, 0.0, 2.1]}     # ceiling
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
